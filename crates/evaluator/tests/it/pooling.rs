//! Table 1 pools independently trained runs: `pool_by_model` merges the checkpoints of one
//! model into one row (mean ± std over them), and an explicit `task_preset` replaces the task a
//! checkpoint was trained with (here a 30-step timeout) by the preset's (500 steps).

use std::path::PathBuf;

use evaluator::{AgentSpec, EvalConfig, evaluate};

use crate::{dataset, scratch};

/// A one-update run of a tiny depth-only policy with a 30-step training timeout.
fn tiny_checkpoint(dir: &std::path::Path, seed: u64) -> PathBuf {
    let mut c = runtime::preset_config(runtime::Preset::Quickstart, "baseline").unwrap();
    // RL alone: the quickstart's imitation warm-up is the trainer's to test
    c.imitation = runtime::ImitationConfig::default();
    c.seed = seed;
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
    c.eval.episodes = 0;
    c.task.max_steps = 30;
    c.dataset.root = dataset();
    c.dataset.split = "val".into();
    c.dataset.max_scenes = 1;
    let run = dir.join(format!("seed{seed}"));
    let mut o = trainer::TrainOptions::new(&run);
    o.max_updates = Some(1);
    o.quiet = true;
    trainer::train(&c, &o).expect("one update trains");
    runtime::newest_checkpoint(dir).expect("a checkpoint")
}

#[test]
fn checkpoints_of_one_model_pool_into_one_row_under_the_given_task() {
    let dir = scratch("pooling");
    let a = tiny_checkpoint(&dir.join("runs-a"), 1);
    let b = tiny_checkpoint(&dir.join("runs-b"), 2);
    let base = EvalConfig {
        agents: vec![
            AgentSpec::Checkpoint(a.clone()),
            AgentSpec::Checkpoint(b.clone()),
            AgentSpec::Scripted("oracle".into()),
        ],
        backend: render::Backend::Raycast,
        num_envs: 2,
        episodes: Some(2),
        seeds: 1,
        dataset: dataset(),
        ..EvalConfig::default()
    };

    // unpooled, each checkpoint runs its own (30-step) training task: one row each
    let own = evaluate(&EvalConfig {
        out: dir.join("report-own"),
        ..base.clone()
    })
    .expect("evaluates");
    assert_eq!(own.report.agents.len(), 3);
    let own_steps: Vec<f64> = own.report.agents[..2]
        .iter()
        .map(|r| r.table.steps.as_ref().expect("steps").mean)
        .collect();
    assert!(own_steps.iter().all(|&s| s <= 30.0), "{own_steps:?}");

    // pooled under the paper's rules: one row for the model, its runs both checkpoints'
    let pooled = evaluate(&EvalConfig {
        pool_by_model: true,
        task_preset: Some("paper".into()),
        out: dir.join("report-pooled"),
        ..base
    })
    .expect("evaluates");
    let rows = &pooled.report.agents;
    assert_eq!(rows.len(), 2, "one pooled row + the oracle");
    assert_eq!(rows[0].name, "baseline (2 runs)");
    assert_eq!(rows[0].runs.len(), 2);
    let files = rows[0].checkpoint.as_deref().expect("checkpoint files");
    assert!(
        files.contains(&a.display().to_string()) && files.contains(&b.display().to_string()),
        "{files}"
    );
    // the pooled mean is the mean of the two checkpoints' own results under the same task
    let per_run: Vec<f64> = rows[0].runs.iter().map(|r| r.success).collect();
    let m = rows[0].table.success.as_ref().expect("success").mean;
    assert!((m - (per_run[0] + per_run[1]) / 2.0).abs() < 1e-9);
    // the untrained policies barely move: under the paper's 500-step timeout some episode
    // outlasts the 30 steps they were trained with
    let steps = rows[0].table.steps.as_ref().expect("steps").mean;
    assert!(steps > 30.0, "mean steps {steps} under the paper task");
    assert_eq!(rows[1].name, "oracle");
    // the heading names the pooled spread, not "one run, no spread" above 2-run rows
    assert!(
        pooled
            .table_md
            .contains("mean ± std over each row's runs, up to 2")
            && !pooled.table_md.contains("one run, no spread"),
        "{}",
        pooled.table_md.lines().next().unwrap_or_default()
    );
}
