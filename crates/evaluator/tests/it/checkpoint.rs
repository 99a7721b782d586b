use evaluator::{AgentSpec, EvalConfig, evaluate};

use crate::{dataset, scratch};

fn with_checkpoint(path: std::path::PathBuf, out: std::path::PathBuf) -> EvalConfig {
    EvalConfig {
        agents: vec![AgentSpec::Checkpoint(path)],
        dataset: dataset(),
        episodes: Some(2),
        seeds: 1,
        out,
        ..EvalConfig::default()
    }
}

fn one_line_naming(err: &str, file: &std::path::Path) {
    assert!(!err.contains('\n'), "not one line: {err}");
    assert!(
        err.contains(&file.display().to_string()),
        "does not name the file: {err}"
    );
}

#[test]
fn missing_and_malformed_checkpoints_fail_in_one_line_and_leave_no_report() {
    let dir = scratch("bad_ckpt");
    let out = dir.join("report");
    let missing = dir.join("nope.safetensors");
    let e = evaluate(&with_checkpoint(missing.clone(), out.clone()))
        .unwrap_err()
        .to_string();
    one_line_naming(&e, &missing);
    assert!(e.contains("no such file"), "{e}");
    assert!(!out.exists());

    let garbage = dir.join("garbage.safetensors");
    std::fs::write(&garbage, b"this is not a checkpoint").unwrap();
    let e = evaluate(&with_checkpoint(garbage.clone(), out.clone()))
        .unwrap_err()
        .to_string();
    one_line_naming(&e, &garbage);
    assert!(!out.exists());
}

#[test]
fn a_failed_evaluation_leaves_the_previous_report_untouched() {
    let dir = scratch("keep_old");
    let out = dir.join("report");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("metrics.json"), b"{\"old\": true}").unwrap();
    let garbage = dir.join("garbage.safetensors");
    std::fs::write(&garbage, [0u8; 64]).unwrap();
    assert!(evaluate(&with_checkpoint(garbage, out.clone())).is_err());
    assert_eq!(
        std::fs::read(out.join("metrics.json")).unwrap(),
        b"{\"old\": true}"
    );
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2); // report/ and the garbage file
}

/// A tiny `proximity_aux` image policy (36 × 36 depth, 16 wide) on two environments, 4-step
/// rollouts, one PPO epoch, the ray caster, the test dataset's `val` split (one scene).
fn tiny_image_config() -> runtime::TrainConfig {
    let mut c = runtime::preset_config(runtime::Preset::Quickstart, "proximity_aux").unwrap();
    // RL alone: the quickstart's imitation warm-up is the trainer's to test
    c.imitation = runtime::ImitationConfig::default();
    c.num_envs = 2;
    c.policy.image_size = (36, 36);
    c.camera.width = 36;
    c.camera.height = 36;
    c.policy.hidden = 16;
    c.policy.visual_features = 16;
    c.policy.goal_embed = 8;
    c.policy.prev_action_embed = 8;
    c.ppo.num_steps = 4;
    c.ppo.ppo_epoch = 1;
    c.backend = render::Backend::Raycast;
    c.dataset.root = dataset();
    c.dataset.split = "val".into();
    c.dataset.max_scenes = 1;
    c
}

/// A one-update run of a tiny image policy, evaluated with the ray caster: the checkpoint
/// loads, its episodes run batched, visibility comes from the rendered mask.
#[test]
fn a_trained_checkpoint_is_rebuilt_and_evaluated_with_images() {
    let dir = scratch("trained");
    let mut c = tiny_image_config();
    c.total_steps = 1_000_000;
    c.checkpoint_interval = 1;
    c.eval.episodes = 0;
    c.task.max_steps = 40;
    let run = dir.join("runs").join("tiny");
    let mut o = trainer::TrainOptions::new(&run);
    o.max_updates = Some(1);
    o.quiet = true;
    trainer::train(&c, &o).expect("one update trains");
    // the default agent is the newest checkpoint under runs/
    let ck = runtime::newest_checkpoint(&dir.join("runs")).expect("a checkpoint");
    let loaded = runtime::load_policy(&ck, &candle_core::Device::Cpu).expect("loads");
    assert_eq!(loaded.config.model, "proximity_aux");
    // the run folder stands for the checkpoint its `latest` names
    let by_run = runtime::load_policy(&run, &candle_core::Device::Cpu).expect("run folder");
    assert_eq!(by_run.path, ck);
    let e = runtime::load_policy(&dir, &candle_core::Device::Cpu)
        .unwrap_err()
        .to_string();
    one_line_naming(&e, &dir);
    assert!(e.contains("not a run folder"), "{e}");
    let cfg = EvalConfig {
        agents: Vec::new(),
        runs_dir: dir.join("runs"),
        backend: render::Backend::Raycast,
        num_envs: 2,
        episodes: Some(3),
        seeds: 1,
        dataset: dataset(),
        out: dir.join("report"),
        ..EvalConfig::default()
    };
    let got = evaluate(&cfg).expect("checkpoint evaluates");
    let a = &got.report.agents[0];
    assert_eq!(
        (a.kind.as_str(), a.visibility.as_str()),
        ("checkpoint", "mask")
    );
    assert_eq!(a.runs[0].episodes, 3);
    let logs = encounters::read_jsonl(dir.join("report/trajectories.jsonl")).unwrap();
    assert_eq!(logs.len(), 3);
    // max_steps 40: every episode ends within 40 actions
    assert!(logs.iter().all(|l| l.steps.len() <= 41));
}

/// Issue 16: a checkpoint with flipped data bytes or all-NaN weights evaluated with exit 0 and
/// a plausible table; now both are a one-line error naming the file, and no report is written.
#[test]
fn corrupt_checkpoints_are_rejected_naming_the_file() {
    let dir = scratch("corrupt_ckpt");
    let dev = candle_core::Device::Cpu;
    let mut cfg = runtime::preset_config(runtime::Preset::Quickstart, "baseline").unwrap();
    cfg.policy.hidden = 16;
    let (varmap, _) = runtime::build_policy(&cfg.policy, cfg.seed, &dev).unwrap();
    let vars = runtime::named_vars(&varmap);
    let meta = serde_json::json!({
        "format": runtime::CHECKPOINT_FORMAT,
        "update": 1,
        "env_steps": 8,
        "wall_s": 1.0,
        "world_size": 1,
        "params_hash": runtime::params_hash(&vars).unwrap(),
        "config": cfg.to_toml().unwrap(),
    });
    let ck = dir.join("ckpt-000001.safetensors");
    ppo::save_checkpoint(&ck, &ppo::var_tensors(&vars), None, &meta).unwrap();
    runtime::load_policy(&ck, &dev).expect("the good checkpoint loads");

    // one mantissa bit of one weight: still finite, no longer the stored weights
    let mut bytes = std::fs::read(&ck).unwrap();
    let data = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    bytes[data + 40] ^= 1;
    let flipped = dir.join("flipped.safetensors");
    std::fs::write(&flipped, &bytes).unwrap();
    let out = dir.join("report");
    let e = evaluate(&with_checkpoint(flipped.clone(), out.clone()))
        .unwrap_err()
        .to_string();
    one_line_naming(&e, &flipped);
    assert!(e.contains("params_hash"), "{e}");
    assert!(!out.exists());

    let nan = dir.join("nan.safetensors");
    let tensors: Vec<(String, candle_core::Tensor)> = ppo::var_tensors(&vars)
        .into_iter()
        .map(|(n, t)| (n, (t.ones_like().unwrap() * f64::NAN).unwrap()))
        .collect();
    ppo::save_checkpoint(&nan, &tensors, None, &meta).unwrap();
    let e = runtime::load_policy(&nan, &dev).unwrap_err().to_string();
    one_line_naming(&e, &nan);
    assert!(e.contains("non-finite"), "{e}");
}

/// Issue 25: one road for evaluating a policy. The trainer's final evaluation and `evaluator
/// --checkpoint` of the checkpoint it ends with, on the same split, episodes, environments
/// and seed, write the same per-episode records byte for byte (the logs, the one record of an
/// episode, carry every measure; only `agent` names the two callers differently).
#[test]
fn the_trainers_final_evaluation_and_the_evaluator_write_the_same_records() {
    let dir = scratch("same_records");
    let mut c = tiny_image_config();
    c.total_steps = 8;
    c.checkpoint_interval = 1;
    c.task.max_steps = 30;
    c.eval.split = "val".into();
    c.eval.episodes = 3;
    c.eval.at_start = false;
    c.eval.at_end = true;
    c.eval.deterministic = true;
    c.eval.people = runtime::PeopleMode::Stored;
    c.eval.videos = 1;
    let run = dir.join("runs").join("tiny");
    let mut o = trainer::TrainOptions::new(&run);
    o.quiet = true;
    let s = trainer::train(&c, &o).expect("one update and the final evaluation");
    let ck = s.last_checkpoint.expect("the final checkpoint");
    let cfg = EvalConfig {
        agents: vec![AgentSpec::Checkpoint(ck)],
        backend: render::Backend::Raycast,
        split: "val".into(),
        num_envs: 2,
        episodes: Some(3),
        seeds: 1,
        // the trainer's evaluation seed
        first_seed: c.seed ^ 0xe7a1,
        deterministic: true,
        dataset: dataset(),
        out: dir.join("report"),
        ..EvalConfig::default()
    };
    evaluate(&cfg).expect("the checkpoint evaluates");
    let records = |path: std::path::PathBuf| -> Vec<String> {
        encounters::read_jsonl(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .into_iter()
            .map(|mut l| {
                assert!(l.simulator.is_some(), "{}: simulator facts", l.episode_id);
                l.agent = None;
                serde_json::to_string(&l).unwrap()
            })
            .collect()
    };
    let trained = records(run.join("eval_end/trajectories.jsonl"));
    let evaluated = records(dir.join("report/trajectories.jsonl"));
    assert_eq!(trained.len(), 3);
    assert!(trained == evaluated, "the two roads' records differ");
}
