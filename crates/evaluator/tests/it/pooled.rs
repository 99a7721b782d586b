//! Issue 24's reporting: every run's episodes pooled, with 95 % intervals over episodes, by goal
//! distance (ℓ ≤ 4, 4–8, 8–12, > 12 m, upper edges included), the authors' end-of-step
//! collision measure beside our swept test, and the kind of each collision. Six hand-made
//! episodes in two runs, worked by hand; `table.md` against a committed snapshot
//! (`tests/it/snapshots/pooled_table.md`, refreshed with `UPDATE_EXPECT=1`).

use encounters::{
    CollisionClass, EncounterConfig, EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep,
};
use evaluator::RunOutput;
use evaluator::summary::{
    self, AgentInfo, DISTANCE_EDGES_M, PooledEpisodes, Report, distance_bin, episode_records,
    markdown_table, summarise_run,
};

type Track = Vec<(f32, f32)>;

fn line(a: (f32, f32), step: (f32, f32), n: usize) -> Track {
    (0..=n)
        .map(|t| (a.0 + step.0 * t as f32, a.1 + step.1 * t as f32))
        .collect()
}

fn still(p: (f32, f32), n: usize) -> Track {
    vec![p; n + 1]
}

/// What ended an episode.
#[derive(Clone, Copy, PartialEq)]
enum End {
    Goal,
    Collision,
    Failed,
}

/// An episode of one agent track and one person track (the geodesic stands in by the straight
/// line); a collision is flagged at the last record, as the simulator does.
fn episode(id: &str, seed: u64, ell_m: f32, agent: Track, person: Track, end: End) -> EpisodeLog {
    let mut log = EpisodeLog::new(id, "hand_made.glb");
    log.agent = Some("hand_made".into());
    log.seed = Some(seed);
    log.start_goal_geodesic_m = Some(ell_m);
    log.success = end == End::Goal;
    log.human_collision = end == End::Collision;
    for (t, (&a, &p)) in agent.iter().zip(&person).enumerate() {
        let d = (p.0 - a.0).hypot(p.1 - a.1);
        let v = if t == 0 {
            0.0
        } else {
            (a.0 - agent[t - 1].0).hypot(a.1 - agent[t - 1].1) / 0.25
        };
        log.steps.push(TrajectoryStep {
            t: t as u32,
            agent: PoseRecord {
                position: [a.0, 0.0, a.1],
                yaw_rad: 0.0,
            },
            action: [v, 0.0],
            lin_vel_norm: v,
            people: vec![PersonRecord {
                position: [p.0, 0.0, p.1],
                yaw_rad: 0.0,
                visible: true,
                geodesic_m: d,
                euclidean_m: d,
                collision: false,
            }],
            human_collision: false,
            hit_navmesh: false,
        });
    }
    if end == End::Collision {
        let last = log.steps.last_mut().unwrap();
        last.human_collision = true;
        last.people[0].collision = true;
    }
    log.validate().expect("hand-made log is valid");
    log
}

/// Run 0 (seed 0): a 3 m straight success (SPL 1), a head-on collision at ℓ = 4 m (the ≤ 4 bin's
/// upper edge), a 6 m goal over a 7.5 m path (SPL 0.8). Run 1 (seed 1): a person walking into
/// the standing agent at ℓ = 8 m (4–8's edge), a failure at 10 m with a person 0.29 m away at
/// the end of step 10 (the authors' collision, not ours), a collision at step 2 at 12.5 m.
fn runs() -> Vec<Vec<EpisodeLog>> {
    let down = (0.0, -0.25);
    vec![
        vec![
            episode(
                "e1",
                0,
                3.0,
                line((0.0, 0.0), down, 12),
                still((5.0, 0.0), 12),
                End::Goal,
            ),
            episode(
                "e2",
                0,
                4.0,
                line((0.0, 0.0), down, 8),
                line((0.0, -6.0), (0.0, 0.5), 8),
                End::Collision,
            ),
            episode(
                "e3",
                0,
                6.0,
                line((0.0, 0.0), down, 30),
                still((5.0, 0.0), 30),
                End::Goal,
            ),
        ],
        vec![
            episode(
                "e4",
                1,
                8.0,
                still((0.0, 0.0), 9),
                line((0.0, -4.5), (0.0, 0.5), 9),
                End::Collision,
            ),
            episode(
                "e5",
                1,
                10.0,
                line((0.0, 0.0), down, 20),
                still((0.29, -2.5), 20),
                End::Failed,
            ),
            episode(
                "e6",
                1,
                12.5,
                line((0.0, 0.0), down, 2),
                line((0.0, -1.5), (0.0, 0.5), 2),
                End::Collision,
            ),
        ],
    ]
}

fn report() -> Report {
    let enc = EncounterConfig::default();
    let ccfg = encounters::CollisionConfig::default();
    let runs: Vec<RunOutput> = runs()
        .into_iter()
        .enumerate()
        .map(|(s, logs)| RunOutput::of_logs(s as u64, logs, 0.5))
        .collect();
    let rs = runs.iter().map(|r| summarise_run(r, &enc)).collect();
    let records: Vec<_> = runs
        .iter()
        .enumerate()
        .flat_map(|(i, r)| episode_records(i, r, &ccfg))
        .collect();
    let info = AgentInfo {
        name: "hand_made".into(),
        kind: "logs".into(),
        checkpoint: None,
        model: None,
        visibility: "the log's visible flags".into(),
    };
    let agent = summary::agent_report(
        info,
        rs,
        PooledEpisodes::of(&records, &ccfg),
        runs.iter().flat_map(|r| r.logs.iter()),
        &enc,
    );
    Report {
        schema: summary::REPORT_SCHEMA.into(),
        dataset: "hand-made".into(),
        split: summary::SCORED_LOGS.into(),
        episodes_per_run: 3,
        rejected_episodes: 0,
        seeds: vec![0, 1],
        resample_people: false,
        psc_threshold_m: 0.5,
        encounter_config: enc,
        agents: vec![agent],
    }
}

fn close(what: &str, got: f64, want: f64) {
    assert!((got - want).abs() < 1e-4, "{what}: got {got}, want {want}");
}

#[test]
fn goal_distances_bin_with_upper_edges_included() {
    assert_eq!(DISTANCE_EDGES_M, [4.0, 8.0, 12.0]);
    for (d, bin) in [
        (0.0, 0),
        (4.0, 0),
        (4.0001, 1),
        (8.0, 1),
        (8.0001, 2),
        (12.0, 2),
        (12.0001, 3),
        (30.0, 3),
    ] {
        assert_eq!(distance_bin(d), bin, "{d} m");
    }
    // ℓ as the task stores it (f32) lands on the same side of an edge
    assert_eq!(distance_bin(f64::from(4.0f32)), 0);
}

#[test]
fn pooled_episodes_by_goal_distance_with_intervals_worked_by_hand() {
    let r = report();
    let p = &r.agents[0].pooled;
    assert_eq!(p.episodes, 6);
    let labels: Vec<&str> = p.by_distance.iter().map(|b| b.label.as_str()).collect();
    assert_eq!(labels, ["≤ 4 m", "4–8 m", "8–12 m", "> 12 m"]);
    let counts: Vec<usize> = p.by_distance.iter().map(|b| b.episodes).collect();
    assert_eq!(counts, [2, 2, 1, 1]);

    // all: success 2 of 6, Wilson: p = 1/3, z² = 3.8415, centre (1/3 + z²/12) / (1 + z²/6)
    // = 0.39839, half-width 1.96 · √(1/3 · 2/3 / 6 + z²/144) / (1 + z²/6) = 0.30162
    let all = &p.all;
    let s = all.success.unwrap();
    assert_eq!((s.k, s.n), (2, 6));
    close("success lo", s.lo, 0.096771);
    close("success hi", s.hi, 0.700007);
    // SPL 1, 0, 0.8, 0, 0, 0: mean 0.3, s = 0.46904, t(5) = 2.570582: half 0.49223
    let spl = all.spl.unwrap();
    close("spl", spl.mean, 0.3);
    close("spl lo", spl.lo, 0.0);
    close("spl hi", spl.hi, 0.792229);
    // our swept test: e2, e4, e6; the authors' end-of-step test also counts e5 (0.29 m)
    assert_eq!(all.human_collision.unwrap().k, 3);
    assert_eq!(all.end_of_step_collision.unwrap().k, 4);
    // logs alone have no STL and no timeout
    assert_eq!((all.stl, all.timeout), (None, None));
    // success per run: 2/3 and 0/3
    let per_run = all.success_per_run.unwrap();
    close("per run", per_run.mean, 1.0 / 3.0);
    close("per run std", per_run.std, (2.0f64 / 9.0).sqrt());

    // ≤ 4 m: e1 (3 m, success) and e2 (4 m exactly, collision), both of run 0
    let b = &p.by_distance[0];
    assert_eq!(b.success.unwrap().k, 1);
    assert_eq!(b.human_collision.unwrap().k, 1);
    assert_eq!(b.success_per_run.unwrap().n, 1);
    // 4–8 m: e3 (run 0, SPL 0.8) and e4 (8 m exactly, run 1): a spread over the two runs
    let b = &p.by_distance[1];
    close("4-8 spl", b.spl.unwrap().mean, 0.4);
    let m = b.success_per_run.unwrap();
    assert_eq!(m.n, 2);
    close("4-8 per run std", m.std, 0.5f64.sqrt());
    // 8–12 m: e5, no collision of ours, one of the authors'
    let b = &p.by_distance[2];
    assert_eq!(
        (
            b.human_collision.unwrap().k,
            b.end_of_step_collision.unwrap().k
        ),
        (0, 1)
    );

    // one collision of each of three kinds
    let k = &p.collisions;
    assert_eq!(k.total, 3);
    assert_eq!(k.counts[&CollisionClass::HeadOn], 1);
    assert_eq!(k.counts[&CollisionClass::StationaryAgent], 1);
    assert_eq!(k.counts[&CollisionClass::AtStart], 1);
    assert_eq!(k.counts[&CollisionClass::FromBehind], 0);

    // metrics.json carries it, and a report written before these fields still reads
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["agents"][0]["pooled"]["by_distance"][0]["success"]["lo"].is_number());
    // (the runs' STL and timeout from logs alone are NaN, written as null, which `RunSummary`
    // cannot read back: numbers stand in for them here)
    let mut old = json.clone();
    for run in old["agents"][0]["runs"].as_array_mut().unwrap() {
        run["stl"] = 0.0.into();
        run["timeout"] = 0.0.into();
    }
    old["agents"][0].as_object_mut().unwrap().remove("pooled");
    let back: Report = serde_json::from_value(old).expect("an old report reads");
    assert_eq!(back.agents[0].pooled, PooledEpisodes::default());
}

#[test]
fn table_md_shows_the_per_distance_rows_with_intervals() {
    let got = markdown_table(&report());
    let path = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/it/snapshots/pooled_table.md"
    ));
    if std::env::var_os("UPDATE_EXPECT").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, &got).unwrap();
    }
    let want = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        got == want,
        "table.md differs from {} (UPDATE_EXPECT=1 refreshes it):\n{got}",
        path.display()
    );
}

/// Issue 24's "with the test you used for significance": a second learned row against the
/// first, worked by hand. `hand_made` succeeds in 2/3 and 0/3 episodes of its two runs; `other`
/// (its copy with other outcomes) in 3/3 and 2/3, so 5/6 pooled against 2/6.
#[test]
fn table_md_tests_each_learned_row_against_the_first() {
    let mut r = report();
    let mut other = r.agents[0].clone();
    other.name = "other".into();
    for (run, (succ, spl, coll)) in other
        .runs
        .iter_mut()
        .zip([(1.0, 0.9, 0.0), (2.0 / 3.0, 0.5, 1.0 / 3.0)])
    {
        (run.success, run.spl, run.human_collision) = (succ, spl, coll);
    }
    other.pooled.all.success = encounters::RateCi::wilson(5, 6);
    other.pooled.all.human_collision = encounters::RateCi::wilson(1, 6);
    r.agents.push(other);
    let md = markdown_table(&r);
    assert!(
        md.contains("## Model comparisons (each row against hand_made"),
        "{md}"
    );
    // success per run 1, 2/3 against 2/3, 0: se² = (1/18)/2 + (2/9)/2 = 5/36
    let se2 = 5.0 / 36.0;
    let t = 0.5 / f64::sqrt(se2);
    let df = se2 * se2 / ((1.0f64 / 36.0).powi(2) + (1.0f64 / 9.0).powi(2));
    let p = trajectory::student_t_two_sided_p(t, df);
    // 5/6 against 2/6 pooled: p̄ = 7/12, se = √(p̄(1 − p̄)·(1/6 + 1/6))
    let z = 0.5 / f64::sqrt(7.0 / 12.0 * 5.0 / 12.0 / 3.0);
    let pz = trajectory::normal_two_sided_p(z);
    let row = format!(
        "| other | 2 vs 2 | Success ↑ | +50.0 | {t:.2} ({df:.1}), {p:.3} | {z:.2}, {pz:.3} |"
    );
    assert!(md.contains(&row), "want {row} in\n{md}");
    assert!((t - 1.3416).abs() < 1e-4 && (z - 1.7566).abs() < 1e-4);
    // SPL has no pooled test; H-collision does
    assert!(md.contains("| other | 2 vs 2 | SPL ↑ |"), "{md}");
    let spl_row = md.lines().find(|l| l.contains("| SPL ↑ |")).unwrap();
    assert!(spl_row.ends_with("| – |"), "{spl_row}");
    assert!(md.contains("| other | 2 vs 2 | H-Collision ↓ |"), "{md}");
    // one learned row (the snapshot's report) compares nothing
    assert!(!markdown_table(&report()).contains("Model comparisons"));
}
