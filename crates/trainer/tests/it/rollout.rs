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
/// the sequential rollout: the same actions drawn from the same noise, the same episodes, the
/// same losses. Not bit for bit: candle's kernels round differently for a batch of 2 than for
/// halves of it, so the logged values agree to f32 rounding (a misplaced environment, belief
/// or recurrent state would move them by orders of magnitude more).
#[test]
fn overlapped_rollout_trains_like_the_sequential_one() {
    let metrics = |dir: &std::path::Path| -> Vec<serde_json::Map<String, serde_json::Value>> {
        std::fs::read_to_string(dir.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = v.as_object_mut().unwrap();
                o.retain(|k, _| !k.starts_with("time_") && k != "steps_per_s" && k != "wall_s");
                o.clone()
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
        train(&cfg, &opts(&dir, false, 3)).expect("3 updates");
        runs.push(metrics(&dir));
    }
    let (seq, ovl) = (&runs[0], &runs[1]);
    assert_eq!(seq.len(), 3);
    assert!(
        seq.iter().any(|r| r["episodes"].as_f64() > Some(0.0)),
        "episodes must end inside the rollouts for the test to mean something"
    );
    for (a, b) in seq.iter().zip(ovl) {
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (k, x) in a {
            let (x, y) = (x.as_f64().unwrap(), b[k].as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-4 * x.abs().max(1.0),
                "update {}: {k} {x} (sequential) vs {y} (overlapped)",
                a["update"]
            );
        }
        for k in [
            "env_steps",
            "episodes",
            "success",
            "timeout",
            "human_collision",
        ] {
            assert_eq!(a[k], b[k], "{k} exactly");
        }
    }
}

/// Resume is exact with the overlap too: each group's pool is restored from its slice of the
/// saved environment states.
#[test]
fn overlapped_two_updates_then_resume_one_equals_three_updates() {
    let mut cfg = tiny_config();
    cfg.num_envs = 3;
    cfg.overlap_rollout = true;
    let a = run_dir("overlap-straight");
    let straight = train(&cfg, &opts(&a, false, 3)).expect("3 updates");
    let b = run_dir("overlap-resumed");
    train(&cfg, &opts(&b, false, 2)).expect("2 updates");
    let resumed = train(&cfg, &opts(&b, true, 1)).expect("resume 1 update");
    assert_eq!(resumed.updates, 3);
    assert_eq!(resumed.env_steps, straight.env_steps);
    assert_eq!(resumed.params_hash, straight.params_hash);
}
