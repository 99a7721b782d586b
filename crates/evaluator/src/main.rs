//! `cargo run --release -p evaluator -- [--checkpoint FILE | --agent NAME]…`: evaluates and
//! writes the report folder (see the library's docs); `evaluator score LOGS…` writes the same
//! report from trajectory logs.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use evaluator::{AgentSpec, EvalConfig, ScoreConfig, VideoSelect};

/// Evaluate checkpoints or scripted agents on a split: Table-1 metrics, encounter statistics,
/// plots and a self-contained HTML report.
///
/// With no agent given: the newest checkpoint under --runs-dir, or, when there is none, the
/// scripted agents oracle, oracle_yield and random.
#[derive(Debug, Parser)]
#[command(name = "evaluator", args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Trainer checkpoint to evaluate (repeatable): a `ckpt-NNNNNN.safetensors` file, or a run
    /// folder (`runs/NAME`: the checkpoint its `checkpoints/latest` names).
    #[arg(long, value_name = "FILE|RUN_DIR")]
    checkpoint: Vec<PathBuf>,
    /// Scripted agent to evaluate (repeatable): oracle, oracle_yield, planner (the privileged
    /// planner: sees the people's routes, plans around them) or random.
    #[arg(long, value_name = "NAME")]
    agent: Vec<String>,
    /// Evaluate the first N episodes of the split (default: all).
    #[arg(long, value_name = "N")]
    episodes: Option<usize>,
    /// Seeds (runs) per agent; tables report mean ± std over them.
    #[arg(long, value_name = "K", default_value_t = 3)]
    seeds: usize,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Split to evaluate on.
    #[arg(long, default_value = "test")]
    split: String,
    /// Dataset root (relative: to the workspace root).
    #[arg(long, value_name = "DIR", default_value = "data/hm3ds")]
    dataset: PathBuf,
    /// Folder the episodes' scene ids resolve against (default: the dataset root).
    #[arg(long, value_name = "DIR")]
    scenes_dir: Option<PathBuf>,
    /// Build navmeshes on every floor, for a dataset generated with `gen-hm3ds --all-floors`.
    #[arg(long)]
    all_floors: bool,
    /// Folder of training runs searched when no agent is given.
    #[arg(long, value_name = "DIR", default_value = "runs")]
    runs_dir: PathBuf,
    /// Draw fresh people per (seed, episode) instead of the stored ones (needed for more
    /// episodes than the split holds).
    #[arg(long)]
    resample_people: bool,
    /// Renderer for checkpoints that see images: auto, wgpu or raycast.
    #[arg(long, default_value = "auto")]
    backend: render::Backend,
    /// Task preset: paper or reference. Scripted agents run it (default paper); checkpoints
    /// run their training task unless it is given, then this one (e.g. `--task-preset paper`
    /// scores a quickstart checkpoint under the paper's 500-step timeout).
    #[arg(long, value_name = "NAME")]
    task_preset: Option<String>,
    /// One table row per model: checkpoints of the same model are pooled, mean ± std over
    /// all their runs (independently trained checkpoints × seeds), as the paper's Table 1.
    #[arg(long)]
    pool_by_model: bool,
    /// PSC personal-space threshold, metres.
    #[arg(long, value_name = "M", default_value_t = 0.5)]
    psc_threshold: f32,
    /// Environments batched through the policy.
    #[arg(long, default_value_t = 8)]
    num_envs: usize,
    /// Sample policy actions instead of acting with the Gaussian mean.
    #[arg(long)]
    sample: bool,
    /// Encounter maps per class.
    #[arg(long, default_value_t = 1)]
    maps_per_class: usize,
    /// Episode videos per agent (animated GIF of RGB, depth and a top-down map), embedded in
    /// the report.
    #[arg(long, value_name = "N", default_value_t = 0)]
    videos: usize,
    /// Which episodes become the --videos: first (split order), failures, collisions, or
    /// encounters (N per encounter class: blind corner, intersection, frontal, following).
    #[arg(long, value_name = "WHICH", default_value = "first")]
    videos_of: VideoSelect,
    /// Report folder (default `report`; with --all-checkpoints `RUN_DIR/heldout_SPLIT`); an
    /// existing one is replaced only when it is empty or an earlier report (it carries the
    /// `.socnav-report` marker), anything else is refused.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Score every checkpoint of the one run folder given with --checkpoint RUN_DIR (a
    /// held-out learning curve): one row per checkpoint in `heldout.jsonl` / `.csv`, each
    /// checkpoint's report, `heldout_curve.png` and TensorBoard scalars `heldout/*`.
    #[arg(long)]
    all_checkpoints: bool,
    /// With --all-checkpoints: wait for new checkpoints while the run trains, until one has
    /// trained the run's total steps (or none came for --follow-idle-s).
    #[arg(long, requires = "all_checkpoints")]
    follow: bool,
    /// With --follow: seconds between looks for a new checkpoint.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    follow_poll_s: f64,
    /// With --follow: give up after this many seconds without a new checkpoint.
    #[arg(long, value_name = "S", default_value_t = 3600.0)]
    follow_idle_s: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Draw held-out curves of several models, each pooled over its seeds' sweeps (the
    /// `heldout_SPLIT` folders `--all-checkpoints` writes): mean ± std over seeds.
    HeldoutCurves {
        /// One model's sweeps (repeatable): `NAME=DIR[,DIR…]`.
        #[arg(long = "model", value_name = "NAME=DIR,…", required = true)]
        models: Vec<String>,
        /// The PNG to write.
        #[arg(long, value_name = "PNG")]
        out: PathBuf,
    },
    /// Score trajectory logs (docs/TRAJECTORY_SCHEMA.md; any simulator's) into the same report
    /// as an evaluation run: agents by the logs' `agent` field, runs by `seed`.
    Score {
        /// Trajectory log files (JSON lines).
        #[arg(value_name = "LOGS", required = true)]
        logs: Vec<PathBuf>,
        /// Report folder (same replacement rules as the evaluation's).
        #[arg(long, value_name = "DIR", default_value = "report")]
        out: PathBuf,
        /// PSC personal-space threshold, metres.
        #[arg(long, value_name = "M", default_value_t = 0.5)]
        psc_threshold: f32,
        /// Encounter maps per class.
        #[arg(long, default_value_t = 1)]
        maps_per_class: usize,
        /// Where the logs' scenes are (for a procedural dataset its root, e.g. data/hm3ds;
        /// habitat's scene-id rule): walls on the maps, and videos.
        #[arg(long, value_name = "DIR")]
        scenes_dir: Option<PathBuf>,
        /// Episode videos per agent (needs --scenes-dir).
        #[arg(long, value_name = "N", default_value_t = 0)]
        videos: usize,
        /// Which episodes become the videos (as the evaluation's --videos-of).
        #[arg(long, value_name = "WHICH", default_value = "first")]
        videos_of: VideoSelect,
        /// Renderer of the videos: auto, wgpu or raycast.
        #[arg(long, value_name = "NAME", default_value = "auto")]
        backend: render::Backend,
    },
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if let Some(Command::HeldoutCurves { models, out }) = &a.command {
        let mut parsed = Vec::with_capacity(models.len());
        for m in models {
            let (name, dirs) = m
                .split_once('=')
                .with_context(|| format!("--model {m:?}: expected NAME=DIR[,DIR…]"))?;
            parsed.push((
                name.to_string(),
                dirs.split(',').map(PathBuf::from).collect(),
            ));
        }
        evaluator::heldout::write_pooled_curves(&parsed, out)?;
        println!("held-out curves: {}", out.display());
        return Ok(());
    }
    if let Some(Command::Score {
        logs,
        out,
        psc_threshold,
        maps_per_class,
        scenes_dir,
        videos,
        videos_of,
        backend,
    }) = a.command
    {
        let out = evaluator::score_logs(&ScoreConfig {
            logs,
            out,
            psc_threshold_m: psc_threshold,
            maps_per_class,
            scenes_dir,
            videos,
            videos_of,
            backend,
            ..ScoreConfig::default()
        })?;
        println!("{}", out.table_md);
        println!(
            "report: {} ({} episodes scored); open {}/index.html",
            out.out.display(),
            out.episodes,
            out.out.display()
        );
        return Ok(());
    }
    let mut agents: Vec<AgentSpec> = a
        .checkpoint
        .into_iter()
        .map(AgentSpec::Checkpoint)
        .collect();
    agents.extend(a.agent.into_iter().map(AgentSpec::Scripted));
    let out_given = a.out.is_some();
    let cfg = EvalConfig {
        agents,
        runs_dir: a.runs_dir,
        dataset: a.dataset,
        scenes_dir: a.scenes_dir,
        all_floors: a.all_floors,
        split: a.split,
        episodes: a.episodes,
        seeds: a.seeds,
        first_seed: a.first_seed,
        resample_people: a.resample_people,
        backend: a.backend,
        task_preset: a.task_preset,
        pool_by_model: a.pool_by_model,
        psc_threshold_m: a.psc_threshold,
        num_envs: a.num_envs,
        deterministic: !a.sample,
        out: a.out.unwrap_or_else(|| PathBuf::from("report")),
        progress: !a.quiet,
        maps_per_class: a.maps_per_class,
        videos: a.videos,
        videos_of: a.videos_of,
        ..EvalConfig::default()
    };
    if a.all_checkpoints {
        return heldout(
            cfg,
            out_given,
            a.follow.then_some(evaluator::heldout::Follow {
                poll_s: a.follow_poll_s,
                idle_timeout_s: a.follow_idle_s,
            }),
        );
    }
    let out = evaluator::evaluate(&cfg)?;
    println!("{}", out.table_md);
    println!(
        "report: {} ({} episodes in {:.1} s); open {}/index.html",
        out.out.display(),
        out.episodes,
        out.wall_s,
        out.out.display()
    );
    Ok(())
}

/// `--all-checkpoints`: the held-out sweep of the one run folder of `cfg.agents`.
fn heldout(
    mut cfg: EvalConfig,
    out_given: bool,
    follow: Option<evaluator::heldout::Follow>,
) -> anyhow::Result<()> {
    let run_dir = match cfg.agents.as_slice() {
        [AgentSpec::Checkpoint(p)] if p.is_dir() => p.clone(),
        _ => anyhow::bail!(
            "--all-checkpoints needs exactly one --checkpoint RUN_DIR (a run folder) and no --agent"
        ),
    };
    if !out_given {
        cfg.out = run_dir.join(format!("heldout_{}", cfg.split));
    }
    let out = evaluator::heldout::evaluate_all_checkpoints(
        &evaluator::heldout::HeldoutConfig {
            run_dir,
            eval: EvalConfig {
                progress: false,
                ..cfg
            },
            follow,
        },
        &|line| eprintln!("{line}"),
    )?;
    println!(
        "held-out curve: {} checkpoints; {}/heldout.csv, {}/heldout_curve.png",
        out.rows.len(),
        out.out.display(),
        out.out.display()
    );
    Ok(())
}
