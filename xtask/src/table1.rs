//! `cargo xtask table1`: the paper's Table 1 as one command. Trains every (model, seed) run
//! with the release `trainer` (finished runs are skipped, unfinished ones resumed), then scores
//! every final checkpoint with the release `evaluator` on one split under one task preset
//! (the paper's rules by default, whatever task the runs trained with), pooling the runs of a
//! model into one row: mean ± std over independently trained runs, as the paper's Table 1.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};

use crate::ci::{run as run_cmd, workspace_root};
use clap::Parser;

/// Train every (model, seed) run and pool each model's runs into one Table-1 row.
///
/// Runs live in RUNS_DIR/{model}-{preset}-seed{seed}; a run whose metrics reach the total steps
/// is skipped, one with a checkpoint is resumed (`trainer --resume`), anything else starts
/// over. The evaluation report (one row per model, encounter analysis included) goes to OUT,
/// and OUT/table1.md adds each run's wall time.
#[derive(Debug, Parser)]
#[command(name = "xtask table1")]
struct Args {
    /// Table-1 model rows, comma-separated (trainer --model names).
    #[arg(long, value_delimiter = ',', default_value = "baseline,proximity_aux")]
    models: Vec<String>,
    /// Independently trained runs per model (seeds 0..K).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Trainer preset: quickstart, cpu or paper.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Environment steps per run (default: the preset's).
    #[arg(long, value_name = "N")]
    total_steps: Option<u64>,
    /// Extra trainer override for every run (repeatable), e.g. `--set num_envs=16`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Folder of the training runs.
    #[arg(long, value_name = "DIR", default_value = "runs/table1")]
    runs_dir: PathBuf,
    /// Split the final checkpoints are scored on.
    #[arg(long, default_value = "test")]
    split: String,
    /// Task preset of the evaluation (applies to every checkpoint): paper or reference.
    #[arg(long, default_value = "paper")]
    task_preset: String,
    /// Evaluation seeds per checkpoint (1 suffices for a deterministic policy on stored people).
    #[arg(long, default_value_t = 1)]
    eval_seeds: usize,
    /// Scripted reference rows scored beside the models on the same episodes and people
    /// (comma-separated: oracle, oracle_yield, random; empty for none).
    #[arg(long, value_delimiter = ',', default_value = "oracle,oracle_yield")]
    scripted: Vec<String>,
    /// Draw fresh people per (seed, episode) in the evaluation.
    #[arg(long)]
    resample_people: bool,
    /// Renderer of every run's training and evaluation: auto, wgpu or raycast. A run is scored
    /// on the renderer it trained on: at CPU scale the learned result moves with the pixels.
    #[arg(long, value_name = "NAME", default_value = "auto")]
    backend: String,
    /// Report folder.
    #[arg(long, value_name = "DIR", default_value = "report-table1")]
    out: PathBuf,
    /// Extra cargo features for the two binaries (e.g. `cuda` on a GPU machine).
    #[arg(long, value_name = "LIST")]
    features: Option<String>,
    /// Train only (no evaluation).
    #[arg(long)]
    no_eval: bool,
    /// Also score every checkpoint of every run on this split (`evaluator --all-checkpoints`)
    /// and draw each model's held-out curve, pooled over its seeds, to OUT/heldout_curves.png.
    #[arg(long, value_name = "SPLIT")]
    heldout_curves: Option<String>,
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RunState {
    /// No folder, or a folder with nothing to resume from.
    Fresh,
    /// A checkpoint exists and the metrics stop short of the total.
    Resume,
    /// The metrics reach the total steps and a checkpoint exists.
    Done,
}

/// What `trainer --run-status` says of a run folder: the trainer is the one reader of run
/// folders (the checkpoint `latest` names, the metrics rows); xtask never parses them.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
struct RunStatus {
    /// The checkpoint `checkpoints/latest` names, when it exists.
    latest: Option<PathBuf>,
    /// Environment steps of the last metrics row.
    env_steps: u64,
    /// The metrics rows' update times summed, seconds.
    time_total_s: f64,
}

/// Asks `trainer` what the run folder `dir` holds.
fn run_status(trainer: &Path, dir: &Path) -> anyhow::Result<RunStatus> {
    let out = Command::new(trainer)
        .arg("--run-status")
        .arg(dir)
        .output()
        .with_context(|| format!("cannot start {}", trainer.display()))?;
    if !out.status.success() {
        bail!(
            "trainer --run-status {}: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    serde_json::from_slice(&out.stdout)
        .with_context(|| format!("trainer --run-status {}: not a run status", dir.display()))
}

/// Where a run stands: fresh without a checkpoint, done when its metrics reach `total`.
fn run_state(s: &RunStatus, total: u64) -> RunState {
    if s.latest.is_none() {
        RunState::Fresh
    } else if s.env_steps >= total {
        RunState::Done
    } else {
        RunState::Resume
    }
}

/// Total steps a run of `preset` trains for, as the trainer resolves it.
fn preset_total_steps(trainer: &Path, a: &Args, model: &str) -> anyhow::Result<u64> {
    let out = Command::new(trainer)
        .args(["--preset", &a.preset, "--model", model, "--print-config"])
        .args(a.sets.iter().flat_map(|s| ["--set", s.as_str()]))
        .output()
        .with_context(|| format!("cannot start {}", trainer.display()))?;
    if !out.status.success() {
        bail!(
            "trainer --print-config failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| {
            l.strip_prefix("total_steps = ")
                .and_then(|v| v.trim().parse().ok())
        })
        .context("trainer --print-config shows no total_steps")
}

pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a = Args::try_parse_from(args).unwrap_or_else(|e| e.exit());
    if a.models.is_empty() || a.seeds == 0 {
        bail!("table1: need at least one model and one seed");
    }
    let root = workspace_root();
    let mut build = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    build.args(["build", "--release", "-p", "trainer", "-p", "evaluator"]);
    if let Some(f) = &a.features {
        build.args(["--features", f]);
    }
    run_cmd(&mut build)?;
    let trainer = root.join("target/release/trainer");
    let evaluator = root.join("target/release/evaluator");
    let runs_dir = if a.runs_dir.is_absolute() {
        a.runs_dir.clone()
    } else {
        root.join(&a.runs_dir)
    };

    let mut walls: Vec<(String, u64, RunState, f64)> = Vec::new();
    let mut checkpoints = Vec::new();
    for model in &a.models {
        let total = match a.total_steps {
            Some(t) => t,
            None => preset_total_steps(&trainer, &a, model)?,
        };
        for seed in 0..a.seeds {
            let name = format!("{model}-{}-seed{seed}", a.preset);
            let dir = runs_dir.join(&name);
            let state = run_state(&run_status(&trainer, &dir)?, total);
            let t0 = Instant::now();
            let mut cmd = Command::new(&trainer);
            match state {
                RunState::Done => eprintln!("xtask table1: {name} finished, skipped"),
                RunState::Resume => {
                    cmd.arg("--resume").arg(&dir);
                    cmd.args(["--total-steps", &total.to_string(), "--no-progress"]);
                    run_cmd(&mut cmd)?;
                }
                RunState::Fresh => {
                    cmd.args(["--preset", &a.preset, "--model", model]);
                    cmd.args(["--set", &format!("seed={seed}")]);
                    cmd.args([
                        "--set",
                        &format!("runs_dir={:?}", runs_dir.display().to_string()),
                    ]);
                    cmd.args(["--run-name", &name, "--total-steps", &total.to_string()]);
                    cmd.args(["--backend", &a.backend]);
                    cmd.args(a.sets.iter().flat_map(|s| ["--set", s.as_str()]));
                    if dir.exists() {
                        // a folder with nothing to resume from (killed before its first
                        // checkpoint): start it over
                        cmd.arg("--overwrite");
                    }
                    cmd.arg("--no-progress");
                    run_cmd(&mut cmd)?;
                }
            }
            let ckpt = run_status(&trainer, &dir)?
                .latest
                .with_context(|| format!("{}: no checkpoint after training", dir.display()))?;
            walls.push((name, seed, state, t0.elapsed().as_secs_f64()));
            checkpoints.push(ckpt);
        }
    }
    if a.no_eval {
        return Ok(());
    }
    let mut cmd = Command::new(&evaluator);
    for c in &checkpoints {
        cmd.arg("--checkpoint").arg(c);
    }
    for agent in a.scripted.iter().filter(|s| !s.is_empty()) {
        cmd.args(["--agent", agent]);
    }
    cmd.args(["--pool-by-model", "--task-preset", &a.task_preset]);
    cmd.args(["--split", &a.split, "--seeds", &a.eval_seeds.to_string()]);
    if a.resample_people {
        cmd.arg("--resample-people");
    }
    cmd.args(["--backend", &a.backend]);
    cmd.arg("--out").arg(&a.out).arg("--quiet");
    run_cmd(&mut cmd)?;

    // wall times from each run's own metrics (the training loop's clock), not this invocation
    let out_dir = if a.out.is_absolute() {
        a.out.clone()
    } else {
        root.join(&a.out)
    };
    let mut rows = Vec::with_capacity(walls.len());
    for (name, _, state, _) in &walls {
        let status = run_status(&trainer, &runs_dir.join(name))?;
        rows.push(RunRow {
            name: name.clone(),
            steps: status.env_steps,
            wall_s: status.time_total_s,
            state: *state,
        });
    }
    if let Some(split) = &a.heldout_curves {
        heldout_curves(&evaluator, &a, split, &runs_dir, &out_dir)?;
    }
    let table = std::fs::read_to_string(out_dir.join("table.md")).unwrap_or_default();
    let md = table1_markdown(&rows, a.seeds, &table);
    let path = out_dir.join("table1.md");
    let mut f =
        std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
    f.write_all(md.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("{md}");
    println!("report: {}/index.html", out_dir.display());
    Ok(())
}

/// `--heldout-curves SPLIT`: every checkpoint of every (model, seed) run scored on SPLIT
/// (`evaluator --checkpoint RUN_DIR --all-checkpoints`, into `RUN_DIR/heldout_SPLIT`), then
/// each model's curve pooled over its seeds (`evaluator heldout-curves`) into
/// OUT/heldout_curves.png.
fn heldout_curves(
    evaluator: &Path,
    a: &Args,
    split: &str,
    runs_dir: &Path,
    out_dir: &Path,
) -> anyhow::Result<()> {
    let mut curves = Command::new(evaluator);
    curves.arg("heldout-curves");
    for model in &a.models {
        let mut sweeps = Vec::new();
        for seed in 0..a.seeds {
            let dir = runs_dir.join(format!("{model}-{}-seed{seed}", a.preset));
            let mut cmd = Command::new(evaluator);
            cmd.arg("--checkpoint").arg(&dir).arg("--all-checkpoints");
            cmd.args(["--backend", &a.backend]);
            cmd.args(["--task-preset", &a.task_preset, "--split", split]);
            cmd.args(["--seeds", &a.eval_seeds.to_string(), "--quiet"]);
            run_cmd(&mut cmd)?;
            sweeps.push(dir.join(format!("heldout_{split}")).display().to_string());
        }
        curves.args(["--model", &format!("{model}={}", sweeps.join(","))]);
    }
    curves.arg("--out").arg(out_dir.join("heldout_curves.png"));
    run_cmd(&mut curves)
}

/// One training run's line of `table1.md`.
#[derive(Debug, Clone)]
struct RunRow {
    name: String,
    steps: u64,
    wall_s: f64,
    state: RunState,
}

/// At least this many independently trained runs per model give a spread worth the name
/// (issue 24).
const MIN_TRAINING_SEEDS: u64 = 3;

/// `table1.md`: the runs with their training wall times, then the evaluator's `table.md`
/// verbatim (one row per model pooled over its `seeds` runs: mean ± std over them; then every
/// episode pooled with 95 % intervals, overall and by goal distance, with the success spread
/// over the runs; the kinds of human collision; the encounters).
fn table1_markdown(rows: &[RunRow], seeds: u64, table_md: &str) -> String {
    let mut md = String::from(
        "# Table 1 runs\n\n| run | steps | training wall time (s) | this invocation |\n|---|---|---|---|\n",
    );
    for r in rows {
        let how = match r.state {
            RunState::Done => "skipped (finished)",
            RunState::Resume => "resumed",
            RunState::Fresh => "trained",
        };
        md.push_str(&format!(
            "| {} | {} | {:.0} | {how} |\n",
            r.name, r.steps, r.wall_s
        ));
    }
    md.push_str(&format!(
        "\nEach model row pools its {seeds} independently trained run{} (seeds 0…{}): \
         \"mean ± std\" is the spread over training seeds, \"[lo, hi]\" the 95 % interval over \
         the pooled episodes, and \"Success per run\" the seed spread within each goal-distance \
         bin.{}\n",
        if seeds == 1 { "" } else { "s" },
        seeds.saturating_sub(1),
        if seeds < MIN_TRAINING_SEEDS {
            format!(
                " Fewer than {MIN_TRAINING_SEEDS} training seeds: the spread over seeds is not \
                 meaningful."
            )
        } else {
            String::new()
        }
    ));
    md.push('\n');
    md.push_str(table_md);
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_state_follows_the_checkpoint_and_the_steps() {
        let status = |latest: Option<&str>, env_steps| RunStatus {
            latest: latest.map(PathBuf::from),
            env_steps,
            time_total_s: 0.0,
        };
        assert_eq!(run_state(&status(None, 500), 100), RunState::Fresh);
        assert_eq!(run_state(&status(Some("c"), 64), 100), RunState::Resume);
        assert_eq!(run_state(&status(Some("c"), 128), 100), RunState::Done);
        let s: RunStatus = serde_json::from_str(
            r#"{"latest":"runs/x/checkpoints/ckpt-000001.safetensors","env_steps":128,"time_total_s":3.5}"#,
        )
        .unwrap();
        assert_eq!(run_state(&s, 128), RunState::Done);
    }

    #[test]
    fn table1_md_keeps_the_evaluators_per_distance_rows_and_names_the_spread() {
        let table = "## Navigation …\n\n## Pooled over episodes, by goal distance (95 % confidence intervals)\n\n\
                     | baseline (3 runs) | ≤ 4 m | 30 | 10.0 [3.5, 25.6] | 10.0 ± 5.0 |\n";
        let rows = [RunRow {
            name: "baseline-quickstart-seed0".into(),
            steps: 80384,
            wall_s: 143.6,
            state: RunState::Fresh,
        }];
        let md = table1_markdown(&rows, 3, table);
        assert!(
            md.contains("| baseline-quickstart-seed0 | 80384 | 144 | trained |"),
            "{md}"
        );
        assert!(md.ends_with(table), "{md}");
        assert!(
            md.contains("pools its 3 independently trained runs (seeds 0…2)"),
            "{md}"
        );
        assert!(!md.contains("Fewer than"), "{md}");
        let md = table1_markdown(&rows, 2, table);
        assert!(md.contains("Fewer than 3 training seeds"), "{md}");
    }

    #[test]
    fn help_names_every_option() {
        let e = Args::try_parse_from(["xtask table1", "--help"]).unwrap_err();
        let help = e.to_string();
        for opt in [
            "--models",
            "--seeds",
            "--preset",
            "--split",
            "--task-preset",
            "--backend",
            "--out",
        ] {
            assert!(help.contains(opt), "{opt} missing from:\n{help}");
        }
    }
}
