//! Library half of the `evaluator` binary: runs trainer checkpoints or the scripted agents
//! (`oracle`, `oracle_yield`, `planner`, `random`) on a dataset split, scores every episode
//! (Table-1 metrics: success, SPL, human collision, PSC, STL, minimum distance; mean ± std
//! over seeds) and every encounter (the paper's protocol, through `encounters`), and writes
//! the report folder: `metrics.json`, `table.md`, `trajectories.jsonl`, PNG plots and a
//! self-contained `index.html`.
//!
//! - [`EvalConfig`] / [`AgentSpec`]: what to evaluate; [`evaluate`]: the whole run;
//! - checkpoints: `runtime::load_policy` / `runtime::newest_checkpoint`, rebuilt from the
//!   configuration the trainer stores in them;
//! - [`run`]: the evaluation loops ([`run::run_scripted`], [`run::run_policy`]);
//! - [`summary`]: the numbers ([`Report`]); [`plot`]: the PNGs; [`report`]: the files;
//! - [`check_report`]: loads an `index.html` in headless Chromium and fails on console errors;
//! - [`score_logs`]: the same report from trajectory logs of any simulator (`evaluator score`).
//!
//! Visibility per step: from the renderer's person mask when the policy sees images, otherwise
//! the task's line-of-sight + field-of-view test (scripted agents never render).
//!
//! Must not know: the command line (only `main` parses it), the network's internals (only
//! `policy::Policy::act`), how encounters are classified (only `encounters`).

pub mod chrome;
pub mod config;
pub mod error;
mod figures;
pub mod heldout;
pub mod plot;
pub mod report;
pub mod run;
pub mod score;
pub mod summary;

use std::path::PathBuf;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use runtime::{LoadedPolicy, load_policy, newest_checkpoint};

pub use chrome::{CheckOutcome, check_report};
pub use config::{AgentSpec, EvalConfig, VideoSelect};
pub use error::{EvalError, Result};
pub use figures::{Figures, make_plots, make_videos, write_drawn_report};
pub use report::{Plot, REPORT_MARKER, check_out_dir};
pub use run::{EvalEpisodes, RunOutput, load_episodes};
pub use score::{ScoreConfig, score_logs};
pub use summary::{AgentReport, Report};

/// What [`evaluate`] hands back.
#[derive(Debug, Clone)]
pub struct EvalOutcome {
    /// The report folder written.
    pub out: PathBuf,
    /// The numbers (also in `metrics.json`).
    pub report: Report,
    /// `table.md`'s text.
    pub table_md: String,
    /// Episodes simulated in total.
    pub episodes: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
}

enum Agent {
    Scripted(String),
    Policy(Box<LoadedPolicy>),
}

/// Runs the whole evaluation of `cfg` and writes the report to `cfg.out` (atomically: on any
/// error nothing is left there). Checkpoints are loaded before anything else runs, so a bad
/// one fails fast with a one-line error naming the file.
pub fn evaluate(cfg: &EvalConfig) -> Result<EvalOutcome> {
    let t0 = Instant::now();
    check_numbers(cfg)?;
    // before any work: a long evaluation must not end in "refusing to replace DIR"
    report::check_out_dir(&cfg.out)?;
    let agents = load_agents(cfg)?;
    let mut scripted_task =
        task::TaskConfig::preset(cfg.task_preset.as_deref().unwrap_or("paper"))?;
    scripted_task.psc_distance_m = cfg.psc_threshold_m;
    let data = load_episodes(
        &cfg.dataset,
        cfg.scenes_dir.as_deref(),
        cfg.all_floors,
        &cfg.split,
        &scripted_task,
    )?;
    let count = episode_count(cfg, &data)?;
    let seeds: Vec<u64> = (0..cfg.seeds as u64).map(|k| cfg.first_seed + k).collect();
    let total = (agents.len() * seeds.len() * count) as u64;
    let plan = Plan {
        cfg,
        data: &data,
        count,
        seeds: &seeds,
        scripted_task: &scripted_task,
        pb: progress_bar(cfg.progress, total),
    };
    // people redrawn for some agent: asked for, or its task resamples at every reset
    let mut resampled = cfg.resample_people;
    let mut rows: Vec<Row> = Vec::with_capacity(agents.len());
    for agent in &agents {
        let (row, resamples) = match agent {
            Agent::Scripted(n) => plan.scripted_row(n)?,
            Agent::Policy(lp) => plan.policy_row(lp)?,
        };
        resampled |= resamples;
        rows.push(row);
    }
    plan.pb.finish_and_clear();
    if cfg.pool_by_model {
        rows = pool_rows(rows);
    }
    let mut reports = Vec::with_capacity(rows.len());
    let mut all_runs: Vec<Vec<RunOutput>> = Vec::with_capacity(rows.len());
    for r in rows {
        reports.push(summary::summarise_agent(
            r.name,
            r.kind,
            r.ckpt,
            r.model,
            r.visibility,
            &r.runs,
            &cfg.encounter,
        ));
        all_runs.push(r.runs);
    }
    let report = Report {
        schema: summary::REPORT_SCHEMA.into(),
        dataset: data.root.display().to_string(),
        split: cfg.split.clone(),
        episodes_per_run: count,
        rejected_episodes: data.rejected,
        seeds: seeds.clone(),
        resample_people: resampled,
        psc_threshold_m: cfg.psc_threshold_m,
        encounter_config: cfg.encounter,
        agents: reports,
    };
    let fig = Figures {
        encounter: &cfg.encounter,
        maps_per_class: cfg.maps_per_class,
        videos: cfg.videos,
        backend: cfg.backend,
        videos_of: cfg.videos_of,
    };
    conclude(
        &cfg.out,
        report,
        (&all_runs, &data),
        &fig,
        total as usize,
        t0,
    )
}

/// Writes the report folder of `report` (its figures drawn from `runs` over `data`) and
/// returns the outcome: the one ending of `evaluate` and `evaluator score`.
pub(crate) fn conclude(
    out: &std::path::Path,
    report: Report,
    (runs, data): (&[Vec<RunOutput>], &EvalEpisodes),
    fig: &Figures<'_>,
    episodes: usize,
    t0: Instant,
) -> Result<EvalOutcome> {
    write_drawn_report(out, &report, runs, data, fig)?;
    Ok(EvalOutcome {
        out: out.to_path_buf(),
        table_md: summary::markdown_table(&report),
        report,
        episodes,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The numbers of `cfg` that must be sensible before anything runs.
fn check_numbers(cfg: &EvalConfig) -> Result<()> {
    if cfg.seeds == 0 {
        return Err(EvalError::Config("seeds must be at least 1".into()));
    }
    check_psc_threshold(cfg.psc_threshold_m)
}

/// A PSC threshold must be a non-negative number of metres.
pub(crate) fn check_psc_threshold(m: f32) -> Result<()> {
    if m.is_finite() && m >= 0.0 {
        Ok(())
    } else {
        Err(EvalError::Config(format!(
            "psc threshold {m} m is not a non-negative number"
        )))
    }
}

/// The agents of `cfg` (the newest checkpoint under `runs_dir`, else every scripted agent,
/// when it names none), checkpoints loaded.
fn load_agents(cfg: &EvalConfig) -> Result<Vec<Agent>> {
    let specs = if cfg.agents.is_empty() {
        match newest_checkpoint(&cfg.runs_dir) {
            Some(p) => vec![AgentSpec::Checkpoint(p)],
            None => AgentSpec::scripted_all(),
        }
    } else {
        cfg.agents.clone()
    };
    // a checkpoint runs on the GPU when built with `cuda` and one is visible
    let device = runtime::compute_device();
    specs
        .iter()
        .map(|s| match s {
            AgentSpec::Scripted(name) => {
                if task::scripted_agent(name, task::OracleConfig::default()).is_err() {
                    return Err(EvalError::Config(format!(
                        "unknown scripted agent {name:?} (expected one of {})",
                        task::SCRIPTED_AGENTS.join(", ")
                    )));
                }
                Ok(Agent::Scripted(name.clone()))
            }
            AgentSpec::Checkpoint(p) => Ok(Agent::Policy(Box::new(load_policy(p, &device)?))),
        })
        .collect()
}

/// Episodes per run: `cfg.episodes`, or the whole split; more than the split only with
/// `resample_people`.
fn episode_count(cfg: &EvalConfig, data: &EvalEpisodes) -> Result<usize> {
    let available = data.episodes.len();
    let count = cfg.episodes.unwrap_or(available);
    if count == 0 {
        return Err(EvalError::Config("--episodes must be at least 1".into()));
    }
    if count > available && !cfg.resample_people {
        return Err(EvalError::Config(format!(
            "split {} of {} has {available} usable episodes, {count} asked: pass \
             --resample-people to cycle it with fresh people",
            cfg.split,
            data.root.display()
        )));
    }
    Ok(count)
}

/// The episode progress bar (hidden unless `progress`).
fn progress_bar(progress: bool, total: u64) -> ProgressBar {
    let pb = if progress {
        ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    pb.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} episodes {per_sec} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb
}

/// What every agent of one evaluation plays: the episodes, seeds and scripted task.
struct Plan<'a> {
    cfg: &'a EvalConfig,
    data: &'a EvalEpisodes,
    count: usize,
    seeds: &'a [u64],
    scripted_task: &'a task::TaskConfig,
    pb: ProgressBar,
}

impl Plan<'_> {
    /// Scripted agent `name`'s runs, one per seed, and whether its people were redrawn at
    /// every reset.
    fn scripted_row(&self, name: &str) -> Result<(Row, bool)> {
        self.pb.set_message(name.to_string());
        let task = self.scripted_task;
        let mut runs = Vec::with_capacity(self.seeds.len());
        for &seed in self.seeds {
            let eps =
                run::run_episodes(self.data, self.count, seed, self.cfg.resample_people, task)?;
            runs.push(run::run_scripted(
                name, task, self.data, &eps, seed, &self.pb,
            )?);
        }
        let row = Row {
            name: name.to_string(),
            kind: "scripted",
            ckpt: None,
            model: None,
            visibility: "line_of_sight_fov",
            runs,
        };
        Ok((row, task.resample_people_at_reset))
    }

    /// A checkpoint's runs, one per seed (its own task unless `task_preset` names one), and
    /// whether its people were redrawn at every reset.
    fn policy_row(&self, lp: &LoadedPolicy) -> Result<(Row, bool)> {
        let cfg = self.cfg;
        let mut tcfg = match &cfg.task_preset {
            Some(p) => task::TaskConfig::preset(p)?,
            None => lp.config.task.clone(),
        };
        tcfg.psc_distance_m = cfg.psc_threshold_m;
        let pc = lp.policy.config();
        let needs_images = pc.rgb || pc.depth;
        let label = format!("{} @ update {}", lp.config.model, lp.update);
        self.pb.set_message(label.clone());
        let mut runs = Vec::with_capacity(self.seeds.len());
        for &seed in self.seeds {
            let eps = run::run_episodes(self.data, self.count, seed, cfg.resample_people, &tcfg)?;
            let sensor = if needs_images {
                Some(render::create_sensor(cfg.backend, lp.config.camera)?.0)
            } else {
                None
            };
            let play = run::PolicyPlay {
                seed,
                num_envs: cfg.num_envs,
                deterministic: cfg.deterministic,
            };
            runs.push(run::run_policy(
                lp, &tcfg, self.data, &eps, &play, sensor, &self.pb,
            )?);
        }
        let row = Row {
            name: label,
            kind: "checkpoint",
            ckpt: Some(lp.path.display().to_string()),
            model: Some(lp.config.model.clone()),
            visibility: if needs_images {
                "mask"
            } else {
                "line_of_sight_fov"
            },
            runs,
        };
        Ok((row, tcfg.resample_people_at_reset))
    }
}

/// One agent's runs before they are summarised (a table row).
struct Row {
    name: String,
    kind: &'static str,
    ckpt: Option<String>,
    model: Option<String>,
    visibility: &'static str,
    runs: Vec<RunOutput>,
}

/// Merges the checkpoint rows of one model into one row (in order of first appearance):
/// named `MODEL (K runs)`, its runs every run of those checkpoints, its checkpoint field the
/// files joined by `, `. Scripted agents stay as they are.
fn pool_rows(rows: Vec<Row>) -> Vec<Row> {
    let mut out: Vec<Row> = Vec::with_capacity(rows.len());
    let mut members: Vec<usize> = Vec::with_capacity(rows.len());
    for r in rows {
        let target = match (&r.model, r.kind) {
            (Some(m), "checkpoint") => out
                .iter()
                .position(|o| o.kind == "checkpoint" && o.model.as_ref() == Some(m)),
            _ => None,
        };
        match target {
            Some(i) => {
                let o = &mut out[i];
                o.runs.extend(r.runs);
                if let (Some(a), Some(b)) = (&mut o.ckpt, r.ckpt) {
                    a.push_str(", ");
                    a.push_str(&b);
                }
                if o.visibility != r.visibility {
                    o.visibility = "mixed";
                }
                members[i] += 1;
            }
            None => {
                out.push(r);
                members.push(1);
            }
        }
    }
    for (o, k) in out.iter_mut().zip(members) {
        if o.kind == "checkpoint"
            && let Some(m) = &o.model
        {
            o.name = format!("{m} ({k} run{})", if k == 1 { "" } else { "s" });
        }
    }
    out
}
