use runtime::latest_checkpoint;
use trainer::{TrainError, train};

use crate::common::{opts, run_dir, tiny_config};

#[test]
fn two_updates_then_resume_one_equals_three_updates() {
    let cfg = tiny_config();
    let a = run_dir("straight");
    let straight = train(&cfg, &opts(&a, false, 3)).expect("3 updates");
    assert_eq!(straight.updates, 3);

    let b = run_dir("resumed");
    let first = train(&cfg, &opts(&b, false, 2)).expect("2 updates");
    assert_eq!(first.updates, 2);
    assert_ne!(
        first.params_hash, straight.params_hash,
        "2 updates must differ from 3"
    );
    let second = train(&cfg, &opts(&b, true, 1)).expect("resume 1 update");
    assert_eq!(second.updates, 3);
    assert_eq!(second.env_steps, straight.env_steps);
    assert_eq!(
        second.params_hash, straight.params_hash,
        "resume must continue the run exactly"
    );

    // the logs agree too (losses and episode statistics of update 3; timings aside)
    let row3 = |dir: &std::path::Path| -> serde_json::Value {
        let text = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
        let mut v: serde_json::Value =
            serde_json::from_str(text.lines().nth(2).expect("three rows")).unwrap();
        let o = v.as_object_mut().unwrap();
        o.retain(|k, _| !k.starts_with("time_") && k != "steps_per_s" && k != "wall_s");
        v
    };
    assert_eq!(
        std::fs::read_to_string(b.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    assert_eq!(row3(&a), row3(&b));
}

#[test]
fn non_finite_loss_stops_and_keeps_the_last_good_checkpoint() {
    let mut cfg = tiny_config();
    let dir = run_dir("nan");
    train(&cfg, &opts(&dir, false, 1)).expect("one good update");
    let ckpt = latest_checkpoint(&dir).expect("a checkpoint");
    let before = std::fs::read(&ckpt).unwrap();
    cfg.ppo.lr = 1e30;
    // a resume may not change ppo.lr (runtime::RESUME_MAY_CHANGE): edit the run's config.toml
    // by hand, the deliberate way to change a refused key
    std::fs::write(dir.join("config.toml"), cfg.to_toml().unwrap()).unwrap();
    let err = train(&cfg, &opts(&dir, true, 3)).expect_err("lr 1e30 must blow up");
    assert!(matches!(err, TrainError::NonFinite { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("non-finite") && msg.contains(&ckpt.display().to_string()),
        "{msg}"
    );
    assert!(!msg.contains('\n'), "one line: {msg}");
    assert_eq!(latest_checkpoint(&dir).as_deref(), Some(ckpt.as_path()));
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        before,
        "last good checkpoint untouched"
    );
}

#[test]
fn a_new_run_refuses_an_existing_run_folder() {
    let cfg = tiny_config();
    let dir = run_dir("twice");
    train(&cfg, &opts(&dir, false, 1)).expect("first run");
    let err = train(&cfg, &opts(&dir, false, 1)).expect_err("second fresh run in the same folder");
    assert!(err.to_string().contains("--resume"), "{err}");
}

#[test]
fn evaluation_runs_each_requested_episode_once_and_is_deterministic() {
    use std::sync::Arc;
    let mut cfg = tiny_config();
    cfg.task.max_steps = 30;
    let data = Arc::new(runtime::load_dataset(&cfg.dataset, "val", &cfg.task).expect("val split"));
    let (_, policy) =
        runtime::build_policy(&cfg.policy, 1, &candle_core::Device::Cpu).expect("policy");
    let s = trainer::evaluate(
        &policy,
        &cfg,
        data.clone(),
        trainer::EvalPlan {
            episodes: 5,
            deterministic: true,
            seed: 0,
        },
    )
    .expect("eval");
    assert_eq!(s.episodes, 5);
    assert_eq!(
        s.success + s.human_collision + s.timeout,
        1.0,
        "every episode ends one way: {s:?}"
    );
    let all = trainer::evaluate(
        &policy,
        &cfg,
        data.clone(),
        trainer::EvalPlan {
            episodes: 1000,
            deterministic: true,
            seed: 0,
        },
    )
    .expect("eval all");
    assert_eq!(all.episodes, data.episodes.len());
    assert_eq!(
        trainer::evaluate(
            &policy,
            &cfg,
            data,
            trainer::EvalPlan {
                episodes: 5,
                deterministic: true,
                seed: 0
            }
        )
        .expect("eval again"),
        s
    );
}

/// A data-parallel run (`ppo.data_parallel`: each minibatch of 4 environments in 2 shards on
/// their own threads) is deterministic and resumes exactly: the shards' generators are seeded
/// from the adapter's checkpointed RNG. It trains a different run from the unsharded one (other
/// dropout / subsample draws), so the test can fail.
#[test]
fn data_parallel_runs_repeat_and_resume_exactly() {
    let mut cfg = tiny_config();
    cfg.num_envs = 4;
    cfg.ppo.num_mini_batch = 1;
    cfg.ppo.data_parallel = 2;
    let a = run_dir("dp-straight");
    let straight = train(&cfg, &opts(&a, false, 3)).expect("3 updates");
    let again = run_dir("dp-again");
    let repeat = train(&cfg, &opts(&again, false, 3)).expect("3 updates again");
    assert_eq!(
        repeat.params_hash, straight.params_hash,
        "not deterministic"
    );
    let b = run_dir("dp-resumed");
    train(&cfg, &opts(&b, false, 2)).expect("2 updates");
    let resumed = train(&cfg, &opts(&b, true, 1)).expect("resume 1 update");
    assert_eq!(resumed.updates, 3);
    assert_eq!(
        resumed.params_hash, straight.params_hash,
        "resume is not exact"
    );
    cfg.ppo.data_parallel = 1;
    let c = run_dir("dp-off");
    let unsharded = train(&cfg, &opts(&c, false, 3)).expect("3 updates unsharded");
    assert_ne!(unsharded.params_hash, straight.params_hash);
}
