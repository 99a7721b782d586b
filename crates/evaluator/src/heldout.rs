//! Held-out learning curves: every checkpoint of a run folder scored on a split
//! (`evaluator --checkpoint RUN_DIR --all-checkpoints`), as habitat-baselines' eval mode does,
//! optionally waiting for new checkpoints while the run trains (`--follow`).
//!
//! Each checkpoint is one ordinary evaluation ([`crate::evaluate`] with that checkpoint as the
//! only agent), so its row equals what `--checkpoint FILE` alone reports. The sweep folder
//! (`out`, by default `RUN_DIR/heldout_<split>`) holds
//! - `ckpt-NNNNNN/`: each checkpoint's full report (index.html, metrics.json, plots);
//! - `heldout.jsonl` and `heldout.csv`: one [`HeldoutRow`] per checkpoint, in update order;
//! - `heldout_curve.png`: success, SPL and human collision (mean ± std over seeds) against
//!   training steps;
//! - a TensorBoard event file: `heldout/success`, `heldout/spl`, … at step `env_steps`, so
//!   `tensorboard --logdir runs/` shows the held-out curve as the run `NAME/heldout_<split>`
//!   beside the training curves of `NAME`.
//!
//! Every file is rewritten after each checkpoint, so the folder is useful while `--follow`
//! waits.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::config::{AgentSpec, EvalConfig};
use crate::error::{EvalError, Result, io_err};
use crate::report::{REPORT_MARKER, check_out_dir};

/// Waiting for new checkpoints while a run trains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Follow {
    /// Seconds between looks at the run's `checkpoints/` folder.
    pub poll_s: f64,
    /// Give up after this many seconds without a new checkpoint (a run stopped early).
    pub idle_timeout_s: f64,
}

/// A held-out sweep over the checkpoints of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldoutConfig {
    /// The run folder (`runs/NAME`).
    pub run_dir: PathBuf,
    /// How each checkpoint is evaluated (split, episodes, seeds, …); its `agents` are ignored
    /// and its `out` is the sweep folder.
    pub eval: EvalConfig,
    /// `Some`: wait for new checkpoints until the run has trained its `total_steps`.
    pub follow: Option<Follow>,
}

/// One checkpoint's held-out numbers (rates in `[0, 1]`; `*_std` over seeds, 0 with one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldoutRow {
    pub update: u64,
    pub env_steps: u64,
    pub checkpoint: String,
    pub episodes: usize,
    pub success: f64,
    pub success_std: f64,
    pub spl: f64,
    pub spl_std: f64,
    pub human_collision: f64,
    pub human_collision_std: f64,
    pub psc: f64,
    pub psc_std: f64,
    pub timeout: f64,
    pub timeout_std: f64,
}

impl HeldoutRow {
    /// The row of an evaluation of one checkpoint (its report's only agent).
    pub fn of(report: &crate::Report, update: u64, env_steps: u64, checkpoint: &Path) -> Self {
        let t = report.agents.first().map(|a| &a.table);
        let ms = |f: fn(&crate::summary::NavTable) -> Option<encounters::MeanStd>| {
            t.and_then(f)
                .map_or((f64::NAN, f64::NAN), |m| (m.mean, m.std))
        };
        let (success, success_std) = ms(|t| t.success);
        let (spl, spl_std) = ms(|t| t.spl);
        let (human_collision, human_collision_std) = ms(|t| t.human_collision);
        let (psc, psc_std) = ms(|t| t.psc);
        let (timeout, timeout_std) = ms(|t| t.timeout);
        Self {
            update,
            env_steps,
            checkpoint: checkpoint.display().to_string(),
            episodes: report.episodes_per_run * report.seeds.len(),
            success,
            success_std,
            spl,
            spl_std,
            human_collision,
            human_collision_std,
            psc,
            psc_std,
            timeout,
            timeout_std,
        }
    }

    /// `(name, value)` of the numeric columns, in CSV order.
    fn columns(&self) -> [(&'static str, f64); 13] {
        [
            ("update", self.update as f64),
            ("env_steps", self.env_steps as f64),
            ("episodes", self.episodes as f64),
            ("success", self.success),
            ("success_std", self.success_std),
            ("spl", self.spl),
            ("spl_std", self.spl_std),
            ("human_collision", self.human_collision),
            ("human_collision_std", self.human_collision_std),
            ("psc", self.psc),
            ("psc_std", self.psc_std),
            ("timeout", self.timeout),
            ("timeout_std", self.timeout_std),
        ]
    }
}

/// What [`evaluate_all_checkpoints`] hands back.
#[derive(Debug, Clone)]
pub struct HeldoutOutcome {
    /// The sweep folder.
    pub out: PathBuf,
    /// One row per checkpoint scored, in update order.
    pub rows: Vec<HeldoutRow>,
}

/// The main checkpoint files of `run_dir/checkpoints` (rank files and files set aside
/// excluded) with their update numbers, in update order.
pub fn run_checkpoints(run_dir: &Path) -> Vec<(u64, PathBuf)> {
    let dir = run_dir.join("checkpoints");
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| {
            let num = n.strip_prefix("ckpt-")?.strip_suffix(".safetensors")?;
            let u = num.parse::<u64>().ok()?;
            Some((u, dir.join(n)))
        })
        .collect();
    v.sort();
    v
}

/// The update `checkpoints/latest` names (files of later updates may still be written).
fn latest_update(run_dir: &Path) -> Option<u64> {
    let stem = std::fs::read_to_string(run_dir.join("checkpoints/latest")).ok()?;
    stem.trim().strip_prefix("ckpt-")?.parse().ok()
}

/// Scores every checkpoint of `cfg.run_dir` (see the module docs); `say` gets one line per
/// checkpoint. A run folder without checkpoints is an error (without `follow`).
pub fn evaluate_all_checkpoints(
    cfg: &HeldoutConfig,
    say: &dyn Fn(String),
) -> Result<HeldoutOutcome> {
    let out = cfg.eval.out.clone();
    let ckpt_dir = cfg.run_dir.join("checkpoints");
    if !cfg.run_dir.is_dir() {
        // not created here: the trainer refuses to start a new run in an existing folder
        return Err(EvalError::Config(format!(
            "--all-checkpoints: run folder {} does not exist{}",
            cfg.run_dir.display(),
            if cfg.follow.is_some() {
                " (with --follow, start the evaluator once the trainer has created it)"
            } else {
                ""
            }
        )));
    }
    if cfg.follow.is_none() && run_checkpoints(&cfg.run_dir).is_empty() {
        return Err(EvalError::Config(format!(
            "--all-checkpoints: {} holds no checkpoint (ckpt-NNNNNN.safetensors)",
            ckpt_dir.display()
        )));
    }
    check_out_dir(&out)?;
    if out.exists() {
        std::fs::remove_dir_all(&out).map_err(io_err(&out))?;
    }
    std::fs::create_dir_all(&out).map_err(io_err(&out))?;
    std::fs::write(out.join(REPORT_MARKER), b"").map_err(io_err(out.join(REPORT_MARKER)))?;
    let mut tb = tblog::EventWriter::create(&out)?;

    let device = candle_core::Device::Cpu;
    let mut rows: Vec<HeldoutRow> = Vec::new();
    let mut last_new = Instant::now();
    loop {
        let limit = match cfg.follow {
            Some(_) => latest_update(&cfg.run_dir),
            None => Some(u64::MAX),
        };
        let todo: Vec<(u64, PathBuf)> = run_checkpoints(&cfg.run_dir)
            .into_iter()
            .filter(|(u, _)| limit.is_some_and(|l| *u <= l))
            .filter(|(u, _)| !rows.iter().any(|r| r.update == *u))
            .collect();
        let mut finished = false;
        for (update, path) in todo {
            if cfg.follow.is_some() && !path.is_file() {
                continue; // pruned by the trainer since it was listed
            }
            let meta = runtime::load_policy(&path, &device)?;
            let sub = out.join(format!("ckpt-{update:06}"));
            let ecfg = EvalConfig {
                agents: vec![AgentSpec::Checkpoint(path.clone())],
                out: sub,
                ..cfg.eval.clone()
            };
            let o = crate::evaluate(&ecfg)?;
            let row = HeldoutRow::of(&o.report, meta.update, meta.env_steps, &path);
            say(format!(
                "checkpoint {} (update {}, {} steps): success {:.3} spl {:.3} human collision {:.3}",
                path.display(),
                row.update,
                row.env_steps,
                row.success,
                row.spl,
                row.human_collision
            ));
            let tags: Vec<(String, f64)> = row
                .columns()
                .iter()
                .filter(|(k, _)| *k != "env_steps")
                .map(|(k, v)| (format!("heldout/{k}"), *v))
                .collect();
            let refs: Vec<(&str, f64)> = tags.iter().map(|(t, v)| (t.as_str(), *v)).collect();
            tb.scalars(row.env_steps as i64, &refs)?;
            finished |= meta.env_steps >= meta.config.total_steps;
            rows.push(row);
            rows.sort_by_key(|r| r.update);
            write_rows(&out, &rows)?;
            last_new = Instant::now();
        }
        let Some(f) = cfg.follow else { break };
        if finished {
            say("the run has trained its total steps; done".into());
            break;
        }
        if last_new.elapsed().as_secs_f64() > f.idle_timeout_s {
            say(format!(
                "no new checkpoint in {} for {:.0} s; done",
                ckpt_dir.display(),
                f.idle_timeout_s
            ));
            break;
        }
        std::thread::sleep(Duration::from_secs_f64(f.poll_s.max(0.1)));
    }
    Ok(HeldoutOutcome { out, rows })
}

/// `heldout.jsonl`, `heldout.csv` and `heldout_curve.png` of `rows`.
fn write_rows(out: &Path, rows: &[HeldoutRow]) -> Result<()> {
    let mut jsonl = String::new();
    let mut csv = String::new();
    if let Some(r) = rows.first() {
        let names: Vec<&str> = r.columns().iter().map(|c| c.0).collect();
        csv.push_str(&names.join(","));
        csv.push_str(",checkpoint\n");
    }
    for r in rows {
        jsonl.push_str(&serde_json::to_string(r)?);
        jsonl.push('\n');
        let vals: Vec<String> = r.columns().iter().map(|c| format!("{}", c.1)).collect();
        csv.push_str(&vals.join(","));
        csv.push(',');
        csv.push_str(&r.checkpoint);
        csv.push('\n');
    }
    for (name, text) in [("heldout.jsonl", jsonl), ("heldout.csv", csv)] {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(io_err(&p))?;
    }
    let series = vec![crate::plot::HeldoutSeries {
        label: "held-out".into(),
        points: rows
            .iter()
            .map(|r| crate::plot::HeldoutPoint {
                env_steps: r.env_steps as f64,
                success: (r.success, r.success_std),
                spl: (r.spl, r.spl_std),
                human_collision: (r.human_collision, r.human_collision_std),
            })
            .collect(),
    }];
    let png = crate::plot::heldout_curve("heldout_curve.png", &series)?;
    let p = out.join("heldout_curve.png");
    std::fs::write(&p, png).map_err(io_err(&p))
}

/// Reads a sweep's `heldout.jsonl` (e.g. for pooling seeds of a model).
pub fn read_rows(path: &Path) -> Result<Vec<HeldoutRow>> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|source| EvalError::JsonLine {
                path: path.to_path_buf(),
                line: i + 1,
                source,
            })
        })
        .collect()
}

/// One model's held-out curve pooled over its seeds: at each update every sweep holds, the
/// mean over seeds of each seed's mean, ± the std over seeds (0 with one seed); NaN means
/// (an undefined metric) are left out of a point's pool.
pub fn pool_seeds(label: &str, sweeps: &[Vec<HeldoutRow>]) -> crate::plot::HeldoutSeries {
    let mut updates: Vec<(u64, u64)> = sweeps
        .first()
        .map(|s| s.iter().map(|r| (r.update, r.env_steps)).collect())
        .unwrap_or_default();
    updates.retain(|(u, _)| sweeps.iter().all(|s| s.iter().any(|r| r.update == *u)));
    let pool = |vals: Vec<f64>| -> (f64, f64) {
        let v: Vec<f64> = vals.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 {
            v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        (m, var.sqrt())
    };
    let points = updates
        .iter()
        .map(|(u, steps)| {
            let rows: Vec<&HeldoutRow> = sweeps
                .iter()
                .filter_map(|s| s.iter().find(|r| r.update == *u))
                .collect();
            crate::plot::HeldoutPoint {
                env_steps: *steps as f64,
                success: pool(rows.iter().map(|r| r.success).collect()),
                spl: pool(rows.iter().map(|r| r.spl).collect()),
                human_collision: pool(rows.iter().map(|r| r.human_collision).collect()),
            }
        })
        .collect();
    crate::plot::HeldoutSeries {
        label: format!(
            "{label} ({} seed{})",
            sweeps.len(),
            if sweeps.len() == 1 { "" } else { "s" }
        ),
        points,
    }
}

/// Draws the held-out curves of several models, each pooled over the sweep folders of its
/// seeds (`(model, [RUN_DIR/heldout_SPLIT, …])`), to `png`.
pub fn write_pooled_curves(models: &[(String, Vec<PathBuf>)], png: &Path) -> Result<()> {
    let mut series = Vec::with_capacity(models.len());
    for (label, dirs) in models {
        let sweeps = dirs
            .iter()
            .map(|d| read_rows(&d.join("heldout.jsonl")))
            .collect::<Result<Vec<_>>>()?;
        series.push(pool_seeds(label, &sweeps));
    }
    let name = png.file_name().map_or_else(
        || "heldout curves".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    let bytes = crate::plot::heldout_curve(&name, &series)?;
    std::fs::write(png, bytes).map_err(io_err(png))
}
