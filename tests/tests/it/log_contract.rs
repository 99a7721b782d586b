//! The trajectory-log contract: what `task` writes with `EpisodeLog::write_json_line`,
//! `encounters::read_jsonl` reads back unchanged, and the metrics `encounters` computes from
//! the log alone agree with the ones `task` measured while running.

use std::io::{BufWriter, Write};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::HouseConfig;
use task::{
    Agent, Env, EpisodeMetrics, Oracle, OracleConfig, ProceduralConfig, RandomAgent, TaskConfig,
    procedural_episodes, run_episode,
};

const SEED: u64 = 11;

/// Runs procedural episodes with 3 people under the oracle and the random agent, recording
/// their logs.
fn run_logged() -> (TaskConfig, Vec<(task::EpisodeLog, EpisodeMetrics)>) {
    let cfg = TaskConfig {
        record_log: true,
        max_steps: 300,
        ..TaskConfig::paper()
    };
    let pcfg = ProceduralConfig {
        num_scenes: 1,
        max_geodesic_m: 8.0,
        spawn: pedsim::SpawnConfig {
            num_people: 3,
            ..pedsim::SpawnConfig::paper()
        },
        ..ProceduralConfig::default()
    };
    let eps = procedural_episodes(SEED, 3, &HouseConfig::default(), &pcfg).unwrap();
    let scene = eps.scenes[0].clone();
    let mut runs = Vec::new();
    for (k, spec) in eps.episodes.iter().enumerate() {
        assert_eq!(spec.people.len(), 3, "episode {k} has 3 people");
        let agents: [(&str, Box<dyn Agent>); 2] = [
            ("oracle", Box::new(Oracle::new(OracleConfig::default()))),
            ("random", Box::new(RandomAgent)),
        ];
        for (name, mut agent) in agents {
            let mut env = Env::new(cfg.clone(), scene.clone(), spec.clone()).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(SEED + k as u64);
            let m = run_episode(&mut env, agent.as_mut(), &mut rng).unwrap();
            let mut log = env.take_log().expect("record_log is on");
            log.agent = Some(name.into());
            log.seed = Some(SEED);
            runs.push((log, m));
        }
    }
    (cfg, runs)
}

#[test]
fn task_logs_read_back_through_encounters_with_the_same_steps_and_metrics() {
    let (cfg, runs) = run_logged();
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("socnav-log-contract-{}.jsonl", std::process::id()));
    {
        let mut w = BufWriter::new(std::fs::File::create(&path).unwrap());
        for (log, _) in &runs {
            log.write_json_line(&mut w).unwrap();
        }
        w.flush().unwrap();
    }
    let back = encounters::read_jsonl(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(back.len(), runs.len(), "one episode per line");

    let metrics_cfg = encounters::LogMetricsConfig {
        psc_threshold_m: cfg.psc_distance_m,
    };
    let mut successes = 0;
    let mut failures = 0;
    for ((ours, m), theirs) in runs.iter().zip(&back) {
        let id = format!(
            "{} ({})",
            ours.episode_id,
            theirs.agent.as_deref().unwrap_or("?")
        );
        theirs.validate().unwrap_or_else(|e| panic!("{id}: {e}"));
        assert_eq!(theirs.schema_version, encounters::SCHEMA_VERSION);
        assert_eq!(ours.schema_version, theirs.schema_version);
        assert_eq!(theirs.episode_id, ours.episode_id);
        assert_eq!(theirs.scene_id, ours.scene_id);
        assert_eq!(theirs.agent, ours.agent);
        assert_eq!(theirs.seed, Some(SEED));
        assert_eq!(
            theirs.goal_position,
            ours.goal_position.map(|g| g.to_array())
        );
        assert_eq!(theirs.start_goal_geodesic_m, ours.start_goal_geodesic_m);

        // Same steps, same values.
        assert_eq!(
            ours.steps.len(),
            m.steps as usize + 1,
            "{id}: reset + one per step"
        );
        assert_eq!(theirs.steps.len(), ours.steps.len(), "{id}: step count");
        assert_eq!(theirs.people_count(), 3, "{id}");
        for (a, b) in ours.steps.iter().zip(&theirs.steps) {
            let t = a.t;
            assert_eq!(b.t, t, "{id}");
            assert_eq!(b.agent.position, a.agent.position.to_array(), "{id} t={t}");
            assert_eq!(b.agent.yaw_rad, a.agent.yaw_rad, "{id} t={t}");
            assert_eq!(b.action, a.action, "{id} t={t}");
            assert_eq!(b.lin_vel_norm, a.lin_vel_norm, "{id} t={t}");
            assert_eq!(b.human_collision, a.human_collision, "{id} t={t}");
            assert_eq!(b.hit_navmesh, a.hit_navmesh, "{id} t={t}");
            assert_eq!(b.people.len(), a.people.len(), "{id} t={t}");
            for (p, q) in a.people.iter().zip(&b.people) {
                assert_eq!(q.position, p.position.to_array(), "{id} t={t}");
                assert_eq!(q.yaw_rad, p.yaw_rad, "{id} t={t}");
                assert_eq!(q.visible, p.visible, "{id} t={t}");
                assert_eq!(q.euclidean_m, p.euclidean_m, "{id} t={t}");
                assert_eq!(
                    q.geodesic_m,
                    p.geodesic_m.unwrap_or(f32::INFINITY),
                    "{id} t={t}"
                );
                assert_eq!(q.collision, p.collision, "{id} t={t}");
            }
        }

        // Flags agree with task's measures.
        assert_eq!(theirs.success, m.success, "{id}: success");
        assert_eq!(theirs.human_collision, m.human_collision, "{id}: collision");
        let last = theirs.steps.last().unwrap();
        assert_eq!(
            last.human_collision, m.human_collision,
            "{id}: the last step ends it"
        );
        let flagged = theirs.steps.iter().filter(|s| s.human_collision).count();
        assert_eq!(
            flagged,
            usize::from(m.human_collision),
            "{id}: collisions end episodes"
        );
        if m.human_collision {
            assert!(
                last.people.iter().any(|p| p.collision),
                "{id}: a person is blamed"
            );
        }

        // Metrics from the log alone agree with task's.
        let e = encounters::episode_metrics(theirs, &metrics_cfg);
        assert_eq!(e.success, m.success, "{id}");
        assert_eq!(e.human_collision, m.human_collision, "{id}");
        assert_eq!(e.steps, m.steps as usize, "{id}: steps");
        let spl = e.spl.expect("the log carries ℓ");
        assert!(
            (spl - f64::from(m.spl)).abs() < 1e-4,
            "{id}: spl {spl} vs {}",
            m.spl
        );
        let p = f64::from(m.path_length_m);
        assert!(
            (e.path_length_m - p).abs() < 1e-4 * p.max(1.0),
            "{id}: path {} vs {p}",
            e.path_length_m
        );
        // PSC as task defines it (share of the `steps` moves ending with everyone ≥ the
        // threshold), recomputed from the log's records t ≥ 1.
        let threshold = cfg.psc_distance_m;
        let complies =
            |s: &encounters::TrajectoryStep| s.people.iter().all(|p| p.euclidean_m >= threshold);
        let moves_ok = theirs.steps[1..].iter().filter(|s| complies(s)).count();
        let psc_moves = moves_ok as f64 / m.steps as f64;
        assert!(
            (psc_moves - f64::from(m.psc)).abs() < 1e-6,
            "{id}: psc {psc_moves} vs {}",
            m.psc
        );
        // encounters scores PSC from the log alone; it must agree with task exactly.
        let psc = e.psc.expect("the log has moves");
        assert!(
            (psc - psc_moves).abs() < 1e-12,
            "{id}: encounters psc {psc} vs {psc_moves}"
        );
        // task's minimum is continuous over each step, the log's only at the step ends.
        let (lo, hi) = (
            m.min_person_distance_m.unwrap(),
            e.min_person_distance_m.unwrap(),
        );
        assert!(
            hi >= f64::from(lo) - 1e-5,
            "{id}: min distance {hi} below task's {lo}"
        );
        if m.success {
            successes += 1;
            assert!(spl > 0.0, "{id}");
        } else {
            failures += 1;
            assert_eq!(spl, 0.0, "{id}");
        }
    }
    // Both outcomes are covered, so the comparisons above are not vacuous.
    assert!(
        successes > 0 && failures > 0,
        "{successes} successes, {failures} failures"
    );
}
