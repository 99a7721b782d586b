//! The command line of `trainer` (a module of the binary only: the library knows no clap).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::Parser;

use runtime::{ConfigSources, Preset, TrainConfig, resolve_config};
use trainer::{TrainOptions, train};

/// Train a SocialNav policy with PPO (+ the Proximity-Aware auxiliary tasks).
///
/// With no arguments: the `quickstart` preset (CPU-sized) on the shipped dataset.
#[derive(Debug, Clone, Parser)]
#[command(name = "trainer", version)]
pub(crate) struct Cli {
    /// TOML config file laid over the preset (any subset of the keys of a run's config.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one key by its dotted path, e.g. `--set ppo.lr=1e-4 --set num_envs=4`
    /// (repeatable; applied after --config, in order).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Table-1 model row: baseline, baseline_rgb, aux, risk, compass, aux_risk, aux_compass,
    /// proximity, proximity_aux.
    #[arg(long, value_name = "NAME")]
    pub model: Option<String>,
    /// Starting point: quickstart (CPU, default), cpu (the quickstart for 500 k steps, the CPU
    /// Table-1 run), paper (the paper's sizes, for a GPU) or reference (the authors' code end
    /// to end: task, policy and PPO, docs/PRESETS.md).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<Preset>,
    /// Task rules: paper or reference (end-of-step human collision, success wins a same-step
    /// collision, people resampled at every reset, no reversing). Replaces the preset's whole
    /// task (its timeout included) before --config and --set apply.
    #[arg(long, value_name = "NAME")]
    pub task_preset: Option<String>,
    /// Render backend: auto, wgpu or raycast.
    #[arg(long, value_name = "NAME")]
    pub backend: Option<render::Backend>,
    /// Continue a run from its newest checkpoint that verifies: RUN_DIR (its config.toml is
    /// used), or, given with no value, the run the other flags name.
    // `Option<Option<_>>`: `--resume` alone is `Some(None)`. (An empty `default_missing_value`
    // was rejected by clap's path parser: "a value is required".)
    #[arg(long, value_name = "RUN_DIR", num_args = 0..=1)]
    pub resume: Option<Option<PathBuf>>,
    /// Start again over an existing run folder (its metrics, evaluation log, curve and
    /// checkpoints are removed); without it a new run refuses a folder that holds one.
    #[arg(long, conflicts_with = "resume")]
    pub overwrite: bool,
    /// Run folder name under runs_dir (default `{model}-{preset}-seed{seed}`).
    #[arg(long, value_name = "NAME")]
    pub run_name: Option<String>,
    /// Episode videos of the final evaluation (`eval.videos`): RUN_DIR/eval_end/video_K.gif
    /// for its first N episodes, with every episode's log in eval_end/trajectories.jsonl;
    /// 0 = none.
    #[arg(long, value_name = "N")]
    pub videos: Option<usize>,
    /// Total environment steps (also extends a resumed run).
    #[arg(long, value_name = "N")]
    pub total_steps: Option<u64>,
    /// Stop after N updates in this invocation (a checkpoint is written).
    #[arg(long, value_name = "N")]
    pub updates: Option<u64>,
    /// DD-PPO check: after every update, verify that all ranks hold bit-identical parameters
    /// (fails otherwise). With --updates 3 under `mpirun -np 2` this is the CI sync test.
    #[arg(long)]
    pub check_ddppo_sync: bool,
    /// Print the resolved config and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Print what RUN_DIR holds (the checkpoint `latest` names, the metrics' last step count
    /// and summed update time) as one JSON line and exit (`xtask table1` reads it).
    #[arg(long, value_name = "RUN_DIR")]
    pub run_status: Option<PathBuf>,
    /// Redraw the learning curve (RUN_DIR/curve.png) from RUN_DIR/metrics.jsonl and exit.
    #[arg(long, value_name = "RUN_DIR")]
    pub plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

fn config_of(cli: &Cli) -> anyhow::Result<(TrainConfig, PathBuf, bool)> {
    let mut sets = cli.sets.clone();
    if let Some(b) = cli.backend {
        sets.push(format!("backend={}", toml::Value::try_from(b)?));
    }
    if let Some(n) = cli.videos {
        sets.push(format!("eval.videos={n}"));
    }
    if let Some(n) = &cli.run_name {
        sets.push(format!("run_name={}", toml::Value::String(n.clone())));
    }
    match &cli.resume {
        Some(Some(dir)) => {
            let file = dir.join("config.toml");
            if !file.is_file() {
                anyhow::bail!(
                    "resume: {} has no config.toml (not a run folder)",
                    dir.display()
                );
            }
            if cli.task_preset.is_some() {
                anyhow::bail!(
                    "--task-preset with --resume {}: a run keeps the task it started with",
                    dir.display()
                );
            }
            let mut cfg = resolve_config(&ConfigSources {
                preset: None,
                file: Some(file),
                model: None,
                task_preset: None,
                sets,
            })?;
            if let Some(t) = cli.total_steps {
                cfg.total_steps = t;
            }
            Ok((cfg, dir.clone(), true))
        }
        resume => {
            let mut cfg = resolve_config(&ConfigSources {
                preset: cli.preset,
                file: cli.config.clone(),
                model: cli.model.clone(),
                task_preset: cli.task_preset.clone(),
                sets,
            })?;
            if let Some(t) = cli.total_steps {
                cfg.total_steps = t;
            }
            let dir = cfg.runs_dir.join(cfg.resolved_run_name());
            Ok((cfg, dir, resume.is_some()))
        }
    }
}

/// Runs the command line: resolve the config, install the Ctrl-C / SIGTERM handler, train.
pub(crate) fn run_cli(cli: Cli) -> anyhow::Result<()> {
    if let Some(dir) = &cli.run_status {
        let status = trainer::RunFolder::read(dir)?;
        println!("{}", serde_json::to_string(&status)?);
        return Ok(());
    }
    if let Some(dir) = &cli.plot {
        let png = dir.join("curve.png");
        trainer::plot_curve(&dir.join("metrics.jsonl"), &png, None)?;
        println!("{}", png.display());
        return Ok(());
    }
    let (cfg, run_dir, resume) = config_of(&cli)?;
    if cli.print_config {
        print!("{}", cfg.to_toml()?);
        return Ok(());
    }
    // SAFETY: nothing has started a thread yet (the Ctrl-C handler's comes next)
    #[allow(unsafe_code)]
    unsafe {
        runtime::set_compute_threads(cfg.threads, cfg.ppo.data_parallel)
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // with ctrlc's `termination` feature this also catches SIGTERM (kill, timeout, Slurm,
        // docker stop) and SIGHUP: every polite stop keeps the run
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                eprintln!("second stop signal: exiting without a checkpoint");
                std::process::exit(130);
            }
            eprintln!(
                "stop signal (Ctrl-C or SIGTERM): finishing the current update, then saving a \
                 checkpoint (signal again to abort)"
            );
        })
        .context("cannot install the Ctrl-C / SIGTERM handler")?;
    }
    let opts = TrainOptions {
        run_dir,
        resume,
        overwrite: cli.overwrite,
        max_updates: cli.updates,
        progress: !cli.no_progress,
        stop,
        check_sync: cli.check_ddppo_sync,
        quiet: false,
    };
    let summary = train(&cfg, &opts)?;
    if cli.check_ddppo_sync && summary.world_size < 2 {
        anyhow::bail!(
            "--check-ddppo-sync ran on a single process (world size 1): launch it with mpirun -np 2 and the distributed feature"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Cli` parses the way README and docs/TRAINING.md use it.
    #[test]
    fn command_line_parses_resume_with_and_without_a_value() {
        let parse = |args: &[&str]| {
            Cli::try_parse_from(std::iter::once("trainer").chain(args.iter().copied()))
        };
        let c = parse(&["--resume"]).expect("--resume alone");
        assert_eq!(c.resume, Some(None));
        let c = parse(&["--resume", "--updates", "3"]).expect("--resume then a flag");
        assert_eq!((c.resume, c.updates), (Some(None), Some(3)));
        let c = parse(&["--resume", "runs/x"]).expect("--resume DIR");
        assert_eq!(c.resume, Some(Some(PathBuf::from("runs/x"))));
        let c = parse(&["--model", "aux", "--resume"]).expect("--resume last");
        assert_eq!(c.resume, Some(None));
        let c = parse(&[]).unwrap();
        assert_eq!((c.resume, c.overwrite), (None, false));
        assert!(parse(&["--overwrite"]).unwrap().overwrite);
        let e = parse(&["--overwrite", "--resume"]).expect_err("contradictory");
        assert!(e.to_string().contains("--overwrite"), "{e}");
        assert!(
            parse(&["--resume", "a", "b"]).is_err(),
            "one run folder at most"
        );
    }
}
