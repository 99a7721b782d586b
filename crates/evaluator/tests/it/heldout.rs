//! `--all-checkpoints`: a run with three checkpoints gives three rows, each equal to a single
//! `--checkpoint FILE` evaluation; the curve, CSV and TensorBoard scalars hold the same numbers.

use evaluator::heldout::{HeldoutConfig, HeldoutRow, evaluate_all_checkpoints, read_rows};
use evaluator::{AgentSpec, EvalConfig, evaluate};

use crate::{dataset, scratch};

/// A three-update run of a tiny depth-only policy, a checkpoint after every update.
fn three_checkpoint_run(dir: &std::path::Path) -> std::path::PathBuf {
    let mut c = runtime::preset_config(runtime::Preset::Quickstart, "baseline").unwrap();
    // RL alone: the quickstart's imitation warm-up is the trainer's to test
    c.imitation = runtime::ImitationConfig::default();
    c.num_envs = 2;
    c.policy.image_size = (36, 36);
    c.camera.width = 36;
    c.camera.height = 36;
    c.policy.hidden = 16;
    c.policy.visual_features = 16;
    c.ppo.num_steps = 4;
    c.ppo.ppo_epoch = 1;
    c.backend = render::Backend::Raycast;
    c.checkpoint_interval = 1;
    c.keep_checkpoints = 0;
    c.eval.episodes = 0;
    c.task.max_steps = 30;
    c.dataset.root = dataset();
    c.dataset.split = "val".into();
    c.dataset.max_scenes = 1;
    let run = dir.join("run");
    let mut o = trainer::TrainOptions::new(&run);
    o.max_updates = Some(3);
    o.quiet = true;
    trainer::train(&c, &o).expect("three updates train");
    run
}

fn eval_cfg(out: std::path::PathBuf) -> EvalConfig {
    EvalConfig {
        dataset: dataset(),
        split: "val".into(),
        episodes: Some(2),
        seeds: 2,
        backend: render::Backend::Raycast,
        out,
        ..EvalConfig::default()
    }
}

#[test]
fn all_checkpoints_gives_one_row_per_checkpoint_equal_to_single_evaluations() {
    let dir = scratch("heldout");
    let run = three_checkpoint_run(&dir);
    let ckpts = evaluator::heldout::run_checkpoints(&run);
    assert_eq!(ckpts.len(), 3, "{ckpts:?}");

    let out = run.join("heldout_val");
    let sweep = evaluate_all_checkpoints(
        &HeldoutConfig {
            run_dir: run.clone(),
            eval: eval_cfg(out.clone()),
            follow: None,
        },
        &|_| {},
    )
    .expect("sweep");
    assert_eq!(sweep.rows.len(), 3);
    assert_eq!(read_rows(&out.join("heldout.jsonl")).unwrap(), sweep.rows);
    let csv = std::fs::read_to_string(out.join("heldout.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(out.join("heldout_curve.png").is_file());

    for ((update, path), row) in ckpts.iter().zip(&sweep.rows) {
        let single = evaluate(&EvalConfig {
            agents: vec![AgentSpec::Checkpoint(path.clone())],
            ..eval_cfg(dir.join(format!("single{update}")))
        })
        .expect("single evaluation");
        let meta = runtime::load_policy(path, &candle_core::Device::Cpu).unwrap();
        assert_eq!(meta.update, *update);
        assert_eq!(
            row,
            &HeldoutRow::of(&single.report, meta.update, meta.env_steps, path)
        );
        assert!(row.success.is_finite() && row.episodes == 4, "{row:?}");
    }
    let steps: Vec<u64> = sweep.rows.iter().map(|r| r.env_steps).collect();
    assert_eq!(steps, vec![8, 16, 24]);

    let points = tblog::read_scalars(&out).unwrap();
    let tb: Vec<(i64, f32)> = points
        .iter()
        .filter(|(t, _, _)| t == "heldout/success")
        .map(|(_, s, v)| (*s, *v))
        .collect();
    let want: Vec<(i64, f32)> = sweep
        .rows
        .iter()
        .map(|r| (r.env_steps as i64, r.success as f32))
        .collect();
    assert_eq!(tb, want);
}

#[test]
fn all_checkpoints_of_a_folder_without_checkpoints_is_a_one_line_error() {
    let dir = scratch("heldout_empty");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let e = evaluate_all_checkpoints(
        &HeldoutConfig {
            run_dir: run.clone(),
            eval: eval_cfg(run.join("heldout_val")),
            follow: None,
        },
        &|_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(!e.contains('\n') && e.contains("no checkpoint"), "{e}");
    assert!(e.contains(&run.display().to_string()), "{e}");
}
