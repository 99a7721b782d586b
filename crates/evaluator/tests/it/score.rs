//! `evaluator score`: logs of a second simulator, in its own (made-up, line-based) format,
//! converted to the trajectory schema and scored into the report an evaluation writes. The
//! two episodes are worked out by hand: a frontal pass that reaches the goal (SPL 0.8) and a
//! walk into a standing person (a frontal encounter ending in a collision).

use std::fmt::Write as _;

use encounters::{EncounterClass, EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep};
use evaluator::{ScoreConfig, score_logs};

use crate::scratch;

/// "othersim" writes centimetres on its own ground plane (x right, y forward = our −z), the
/// heading in degrees clockwise from +y, speed in m/s (v_max 0.25), one person block per
/// person:
/// `EP id scene seed result goal_x goal_y geodesic` then `ST t x y heading speed ; px py ph vis …`.
fn othersim_text() -> String {
    let mut s = String::from("# othersim 0.3 episode dump\n");
    // A: the agent walks 60 steps of 10 cm forward from (0, 0); a person walks towards it,
    // 50 cm to its right, from 600 cm ahead, 10 cm a step; the goal is reached, ℓ = 4.8 m
    // over a 6 m path: SPL 0.8.
    s.push_str("EP a1 apt_a.glb 3 success 0 600 480\n");
    for t in 0..=60 {
        let _ = writeln!(s, "ST {t} 0 {} 0 0.1 ; 50 {} 180 1", 10 * t, 600 - 10 * t);
    }
    // B: the agent walks 30 steps of 10 cm towards a person standing 320 cm ahead, facing
    // it: it ends 20 cm from the person, a collision (the episode id repeats in another scene).
    s.push_str("EP a1 apt_b.glb 3 collision 0 900 900\n");
    for t in 0..=30 {
        let _ = writeln!(s, "ST {t} 0 {} 0 0.1 ; 0 320 180 1", 10 * t);
    }
    s
}

/// The converter a user of that simulator writes: units, axes, heading convention.
fn convert(text: &str) -> Vec<EpisodeLog> {
    let cm = |v: &str| v.parse::<f32>().unwrap() / 100.0;
    let pos = |x: &str, y: &str| [cm(x), 0.0, -cm(y)];
    let yaw = |deg: &str| -deg.parse::<f32>().unwrap().to_radians();
    let mut logs: Vec<EpisodeLog> = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split_whitespace().collect();
        match f[0] {
            "EP" => {
                let mut log = EpisodeLog::new(f[1], f[2]);
                log.agent = Some("othersim-planner".into());
                log.seed = Some(f[3].parse().unwrap());
                log.success = f[4] == "success";
                log.human_collision = f[4] == "collision";
                log.goal_position = Some(pos(f[5], f[6]));
                log.start_goal_geodesic_m = Some(cm(f[7]));
                logs.push(log);
            }
            "ST" => {
                let log = logs.last_mut().unwrap();
                let agent = pos(f[2], f[3]);
                let people = f[7..]
                    .chunks(4)
                    .map(|p| {
                        let q = pos(p[0], p[1]);
                        let d = (q[0] - agent[0]).hypot(q[2] - agent[2]);
                        PersonRecord {
                            position: q,
                            yaw_rad: yaw(p[2]),
                            visible: p[3] == "1",
                            // othersim has no navmesh query: the straight line stands in
                            geodesic_m: d,
                            euclidean_m: d,
                            collision: false,
                        }
                    })
                    .collect();
                let t: u32 = f[1].parse().unwrap();
                let v = f[5].parse::<f32>().unwrap() / 0.25;
                log.steps.push(TrajectoryStep {
                    t,
                    agent: PoseRecord {
                        position: agent,
                        yaw_rad: yaw(f[4]),
                    },
                    action: [if t == 0 { 0.0 } else { v }, 0.0],
                    lin_vel_norm: if t == 0 { 0.0 } else { v },
                    people,
                    human_collision: false,
                    hit_navmesh: false,
                });
            }
            other => panic!("unknown othersim record {other}"),
        }
    }
    for log in &mut logs {
        if log.human_collision {
            let last = log.steps.last_mut().unwrap();
            last.human_collision = true;
            last.people[0].collision = true;
        }
    }
    logs
}

#[test]
fn logs_of_another_simulator_score_into_the_evaluation_report() {
    let dir = scratch("score");
    let logs = convert(&othersim_text());
    let file = dir.join("othersim.jsonl");
    encounters::write_jsonl(&file, &logs).unwrap();
    let out = dir.join("report");
    let got = score_logs(&ScoreConfig {
        logs: vec![file.clone()],
        out: out.clone(),
        ..ScoreConfig::default()
    })
    .expect("scoring runs");
    assert_eq!(got.episodes, 2);
    let r = &got.report;
    assert_eq!(r.seeds, vec![3]);
    let a = &r.agents[0];
    assert_eq!((a.name.as_str(), a.runs.len()), ("othersim-planner", 1));
    let t = &a.table;
    // by hand: success 1 of 2, SPL (0.8 + 0) / 2, collision 1 of 2; no STL or timeout
    assert!((t.success.unwrap().mean - 0.5).abs() < 1e-9);
    assert!((t.spl.unwrap().mean - 0.4).abs() < 1e-6, "{:?}", t.spl);
    assert!((t.human_collision.unwrap().mean - 0.5).abs() < 1e-9);
    assert!(t.stl.is_none() && t.timeout.is_none());
    assert!((t.min_distance_m.unwrap().mean - (0.5 + 0.2) / 2.0).abs() < 1e-5);
    // two frontal encounters, the second ending in the collision: pooled ESR 0.5
    let f = a.encounters.pooled.class(EncounterClass::Frontal);
    assert_eq!(
        (f.count, f.collisions),
        (2, 1),
        "{:#?}",
        a.encounters.pooled
    );
    assert_eq!(a.encounters.pooled.all.count, 2);

    // the same files as an evaluation report
    for file in [
        "metrics.json",
        "table.md",
        "trajectories.jsonl",
        "index.html",
        "encounter_esr.png",
        "map_frontal_0.png",
        ".socnav-report",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.contains("| othersim-planner | 50.0 | 40.0 | 50.0 |"),
        "{table}"
    );
    // no table row prints a spread (the pooled table's legend names "mean ± std")
    assert!(
        table.contains("one run, no spread")
            && !table
                .lines()
                .filter(|l| l.starts_with('|'))
                .any(|l| l.contains('±')),
        "{table}"
    );
    // pooled over episodes: ℓ = 4.8 m (4–8) succeeded, ℓ = 9 m (8–12) walked into the standing
    // person, which also ends 0.2 m from it (the authors' end-of-step collision); Wilson 1 of 2
    // = [9.5, 90.5] %, 1 of 1 = [20.7, 100] %
    for row in [
        "| othersim-planner | all | 2 | 50.0 [9.5, 90.5] | 50.0 | 40.0 [0.0, 100.0] | 50.0 [9.5, 90.5] | 50.0 [9.5, 90.5] |",
        "| othersim-planner | 4–8 m | 1 | 100.0 [20.7, 100.0] | 100.0 | 80.0 [0.0, 100.0] | 0.0 [0.0, 79.3] | 0.0 [0.0, 79.3] |",
        "| othersim-planner | 8–12 m | 1 | 0.0 [0.0, 79.3] | 0.0 | 0.0 [0.0, 100.0] | 100.0 [20.7, 100.0] | 100.0 [20.7, 100.0] |",
        "| othersim-planner | ≤ 4 m | 0 | – | – | – | – | – |",
    ] {
        assert!(table.contains(row), "{row} missing from\n{table}");
    }
    let kinds = &a.pooled.collisions;
    assert_eq!(kinds.total, 1);
    assert_eq!(kinds.counts[&encounters::CollisionClass::StandingPerson], 1);
    assert!(
        table.contains("| othersim-planner | 1 | 0 (0 %) | 0 (0 %) | 1 (100 %) |"),
        "{table}"
    );
    assert!(
        table.contains("| othersim-planner | Frontal | 2.0 | 2 | 50.0 | 50.0 |"),
        "{table}"
    );
    let back = encounters::read_jsonl(out.join("trajectories.jsonl")).unwrap();
    assert_eq!(back, logs);
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("othersim-planner") && html.contains("data:image/png;base64,"));
}

#[test]
fn a_broken_log_is_refused_naming_the_file_and_episode() {
    let dir = scratch("score_bad");
    let mut logs = convert(&othersim_text());
    logs[1].steps[5].t = 99;
    let file = dir.join("bad.jsonl");
    encounters::write_jsonl(&file, &logs).unwrap();
    let e = score_logs(&ScoreConfig {
        logs: vec![file],
        out: dir.join("report"),
        ..ScoreConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("bad.jsonl") && e.contains("a1") && e.contains("step 5"),
        "{e}"
    );
    assert!(!dir.join("report").exists());
    let e = score_logs(&ScoreConfig {
        logs: vec![dir.join("missing.jsonl")],
        out: dir.join("report"),
        ..ScoreConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("missing.jsonl"), "{e}");
}
