use trainer::{group_ranges, train};

use crate::common::{opts, run_dir, tiny_config};

#[test]
fn groups_split_the_environments_in_two_halves() {
    assert_eq!(group_ranges(8, true), vec![(0, 4), (4, 4)]);
    assert_eq!(group_ranges(5, true), vec![(0, 3), (3, 2)]);
    assert_eq!(group_ranges(2, true), vec![(0, 1), (1, 1)]);
    assert_eq!(group_ranges(1, true), vec![(0, 1)]);
    assert_eq!(group_ranges(8, false), vec![(0, 8)]);
}

/// The overlapped rollout (two environment groups, stepping one while acting on the other) is
/// the sequential rollout: same actions drawn, same episodes, same parameters after the update.
#[test]
fn overlapped_rollout_trains_exactly_like_the_sequential_one() {
    let metrics = |dir: &std::path::Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(dir.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = v.as_object_mut().unwrap();
                o.retain(|k, _| !k.starts_with("time_") && k != "steps_per_s" && k != "wall_s");
                v
            })
            .collect()
    };
    let mut cfg = tiny_config();
    cfg.num_envs = 3; // uneven groups (2 + 1)
    // short episodes, so resets happen inside the rollouts
    cfg.task.max_steps = 6;
    let mut runs = Vec::new();
    for overlap in [false, true] {
        cfg.overlap_rollout = overlap;
        let dir = run_dir(&format!("overlap-{overlap}"));
        let s = train(&cfg, &opts(&dir, false, 2)).expect("2 updates");
        runs.push((s.params_hash, metrics(&dir)));
    }
    assert!(
        runs[0].1.iter().any(|r| r["episodes"].as_f64() > Some(0.0)),
        "episodes must end inside the rollouts for the test to mean something"
    );
    assert_eq!(runs[0].1, runs[1].1, "same losses and episode statistics");
    assert_eq!(runs[0].0, runs[1].0, "same parameters");
}
