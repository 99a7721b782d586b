//! Metrics: the window of recently finished episodes, `metrics.jsonl` + `metrics.csv` and a
//! TensorBoard event file (`events.out.tfevents.*`, crate `tblog`) per update, and the
//! learning-curve PNG.
//!
//! Every column of a metrics row is also a TensorBoard scalar at step `env_steps`, its tag
//! grouped by [`tb_tag`]: `train/` the window of recent training episodes (success, spl,
//! human_collision, …), `ppo/` the update (losses, entropy, lr, grad norm, …), `time/` the
//! throughput and time split, `progress/update`; the evaluations before and after training
//! are `eval/…` ([`MetricsLog::write_eval`]). `tensorboard --logdir runs/` overlays runs.

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};
use task::{EpisodeMetrics, FinishedEpisode as Finished};
use trajectory::MeanStd;

/// Means over a set of finished episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeans {
    pub episodes: usize,
    pub success: f64,
    pub spl: f64,
    pub human_collision: f64,
    pub timeout: f64,
    pub psc: f64,
    pub ret: f64,
    pub steps: f64,
}

impl EpisodeMeans {
    /// The means over finished training episodes.
    pub fn of<'a>(eps: impl IntoIterator<Item = &'a Finished>) -> Self {
        Self::of_measures(eps.into_iter().map(|f| (&f.metrics, f.ret)))
    }

    /// The means over episodes given as their measures and returns, in that order.
    pub fn of_measures<'a>(eps: impl IntoIterator<Item = (&'a EpisodeMetrics, f32)>) -> Self {
        let eps: Vec<(&EpisodeMetrics, f32)> = eps.into_iter().collect();
        // trajectory's one aggregation; 0 for no episode
        let mean = |f: &dyn Fn(&EpisodeMetrics, f32) -> f64| {
            MeanStd::of(eps.iter().map(|(m, r)| f(m, *r))).map_or(0.0, |m| m.mean)
        };
        let rate = |b: bool| f64::from(u8::from(b));
        Self {
            episodes: eps.len(),
            success: mean(&|m, _| rate(m.success)),
            spl: mean(&|m, _| f64::from(m.spl)),
            human_collision: mean(&|m, _| rate(m.human_collision)),
            timeout: mean(&|m, _| rate(m.timeout)),
            psc: mean(&|m, _| f64::from(m.psc)),
            ret: mean(&|_, r| f64::from(r)),
            steps: mean(&|m, _| f64::from(m.steps)),
        }
    }
}

/// The last `cap` finished episodes.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Window {
    cap: usize,
    eps: VecDeque<Finished>,
}

impl Window {
    pub fn new(cap: usize) -> Self {
        Self {
            cap,
            eps: VecDeque::with_capacity(cap),
        }
    }

    pub fn push(&mut self, f: Finished) {
        if self.eps.len() == self.cap {
            self.eps.pop_front();
        }
        self.eps.push_back(f);
    }

    pub fn stats(&self) -> EpisodeMeans {
        EpisodeMeans::of(&self.eps)
    }
}

/// One row of the metrics log: ordered `(name, value)` pairs.
pub type Row = Vec<(String, f64)>;

/// The TensorBoard tag of a metrics-row column (see the module docs); `None` for `env_steps`,
/// which is every scalar's step.
pub fn tb_tag(name: &str) -> Option<String> {
    const EPISODES: &[&str] = &[
        "episodes",
        "success",
        "spl",
        "human_collision",
        "timeout",
        "psc",
        "reward",
        "episode_steps",
    ];
    Some(match name {
        "env_steps" => return None,
        "update" => "progress/update".into(),
        "steps_per_s" | "wall_s" => format!("time/{name}"),
        n if n.starts_with("time_") => format!("time/{n}"),
        n if EPISODES.contains(&n) => format!("train/{n}"),
        n => format!("ppo/{n}"),
    })
}

/// Appends rows to `metrics.jsonl` and `metrics.csv` (header from the first row), and their
/// scalars to the run folder's TensorBoard event file.
#[derive(Debug)]
pub struct MetricsLog {
    jsonl: PathBuf,
    csv: PathBuf,
    header: Option<Vec<String>>,
    tb: tblog::EventWriter,
}

/// Removes the TensorBoard event files directly in `dir` (a fresh run's metrics start empty).
fn remove_event_files(dir: &Path) -> Result<()> {
    let files = match tblog::event_files(dir) {
        Ok(f) => f,
        Err(_) => return Ok(()), // no folder yet: nothing to remove
    };
    for f in files {
        std::fs::remove_file(&f).map_err(TrainError::io(&f, "cannot remove it: "))?;
    }
    Ok(())
}

impl MetricsLog {
    /// Opens the logs in `dir`. With `keep_through = Some(u)` (resume), rows of updates after
    /// `u` — written after the checkpoint being resumed — are dropped first, the files rewritten
    /// atomically (a stop leaves the old or the new file, never a truncated one); with `None` the
    /// files start empty.
    pub fn open(dir: &Path, keep_through: Option<u64>) -> Result<Self> {
        let jsonl = dir.join("metrics.jsonl");
        let csv = dir.join("metrics.csv");
        let mut header = None;
        // a resumed run's first step after the checkpoint (TensorBoard drops its earlier
        // files' points from there on)
        let mut restart_step = None;
        match keep_through {
            None => {
                std::fs::write(&jsonl, b"").map_err(TrainError::io(&jsonl, ""))?;
                std::fs::write(&csv, b"").map_err(TrainError::io(&csv, ""))?;
                remove_event_files(dir)?;
            }
            Some(u) => {
                let keep = |line: &str| -> bool {
                    serde_json::from_str::<serde_json::Value>(line)
                        .ok()
                        .and_then(|v| v.get("update").and_then(serde_json::Value::as_f64))
                        .is_some_and(|x| x <= u as f64)
                };
                let text = std::fs::read_to_string(&jsonl).unwrap_or_default();
                let kept: String = text
                    .lines()
                    .filter(|l| keep(l))
                    .map(|l| format!("{l}\n"))
                    .collect();
                // atomically (temporary file + rename): a kill here once left metrics.jsonl
                // empty and the resumed run went on without its history
                ppo::write_atomic(&jsonl, kept.as_bytes())?;
                restart_step = Some(
                    kept.lines()
                        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
                        .filter_map(|v| v.get("env_steps").and_then(serde_json::Value::as_f64))
                        .fold(0.0f64, f64::max) as i64
                        + 1,
                );
                let text = std::fs::read_to_string(&csv).unwrap_or_default();
                let mut lines = text.lines();
                let mut out = String::new();
                if let Some(h) = lines.next() {
                    header = Some(h.split(',').map(str::to_string).collect::<Vec<_>>());
                    out.push_str(h);
                    out.push('\n');
                    for l in lines {
                        let upd = l.split(',').next().and_then(|x| x.parse::<f64>().ok());
                        if upd.is_some_and(|x| x <= u as f64) {
                            out.push_str(l);
                            out.push('\n');
                        }
                    }
                }
                ppo::write_atomic(&csv, out.as_bytes())?;
            }
        }
        let mut tb = tblog::EventWriter::create(dir)?;
        if let Some(step) = restart_step {
            tb.session_start(step)?;
        }
        Ok(Self {
            jsonl,
            csv,
            header,
            tb,
        })
    }

    /// The TensorBoard event file this log writes.
    pub fn event_file(&self) -> &Path {
        self.tb.path()
    }

    /// The scalars of an evaluation (`eval/success`, …) at step `env_steps`.
    pub fn write_eval(&mut self, env_steps: u64, s: &EpisodeMeans) -> Result<()> {
        let vals = [
            ("eval/success", s.success),
            ("eval/spl", s.spl),
            ("eval/human_collision", s.human_collision),
            ("eval/timeout", s.timeout),
            ("eval/psc", s.psc),
            ("eval/reward", s.ret),
            ("eval/episode_steps", s.steps),
            ("eval/episodes", s.episodes as f64),
        ];
        self.tb.scalars(env_steps as i64, &vals)?;
        Ok(())
    }

    /// Appends one row (its first entry should be `update`).
    pub fn write(&mut self, row: &Row) -> Result<()> {
        let mut obj = serde_json::Map::new();
        for (k, v) in row {
            let val = serde_json::Number::from_f64(*v)
                .map_or(serde_json::Value::Null, serde_json::Value::Number);
            obj.insert(k.clone(), val);
        }
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.jsonl)
            .map_err(TrainError::io(&self.jsonl, ""))?;
        writeln!(f, "{}", serde_json::Value::Object(obj))
            .map_err(TrainError::io(&self.jsonl, ""))?;
        let mut c = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.csv)
            .map_err(TrainError::io(&self.csv, ""))?;
        let header = match &self.header {
            Some(h) => h.clone(),
            None => {
                let h: Vec<String> = row.iter().map(|(k, _)| k.clone()).collect();
                writeln!(c, "{}", h.join(",")).map_err(TrainError::io(&self.csv, ""))?;
                self.header = Some(h.clone());
                h
            }
        };
        let vals: Vec<String> = header
            .iter()
            .map(|k| {
                row.iter()
                    .find(|(n, _)| n == k)
                    .map(|(_, v)| format!("{v}"))
                    .unwrap_or_default()
            })
            .collect();
        writeln!(c, "{}", vals.join(",")).map_err(TrainError::io(&self.csv, ""))?;
        let step = row
            .iter()
            .find(|(k, _)| k == "env_steps")
            .map_or(0, |(_, v)| *v as i64);
        let tags: Vec<(String, f64)> = row
            .iter()
            .filter_map(|(k, v)| tb_tag(k).map(|t| (t, *v)))
            .collect();
        let refs: Vec<(&str, f64)> = tags.iter().map(|(t, v)| (t.as_str(), *v)).collect();
        self.tb.scalars(step, &refs)?;
        Ok(())
    }
}

/// The learning curve's `(env_steps, value)` series of a `metrics.jsonl`: success, SPL, human
/// collision and return (rows that do not parse, e.g. a line cut by a crash, are skipped).
fn curve_series(jsonl: &Path) -> Result<[Vec<(f64, f64)>; 4]> {
    let text = std::fs::read_to_string(jsonl).map_err(TrainError::io(jsonl, ""))?;
    let mut out: [Vec<(f64, f64)>; 4] = Default::default();
    for (_, row) in crate::run_files::metrics_records(&text) {
        let Ok(r) = row else { continue };
        let Some(x) = r.env_steps else { continue };
        for (y, s) in [r.success, r.spl, r.human_collision, r.reward]
            .into_iter()
            .zip(out.iter_mut())
        {
            if let Some(y) = y {
                s.push((x, y));
            }
        }
    }
    Ok(out)
}

fn fmt_num(v: f64) -> String {
    if v.abs() >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if v.abs() >= 1e3 {
        format!("{:.0}k", v / 1e3)
    } else if v.abs() >= 10.0 || v == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// A named, coloured `(x, y)` series of a panel.
type Series<'a> = (&'a [(f64, f64)], RGBColor, &'a str);

/// One panel: series with their colours and names, dashed baselines, title.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[Series<'_>],
    baselines: &[(f64, RGBColor)],
) -> std::result::Result<(), plotting::PlotError>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE)?;
    let (w, h) = area.dim_in_pixel();
    let (l, r, t, b) = (70i32, 20i32, 40i32, 40i32);
    let x_max = series
        .iter()
        .flat_map(|(s, _, _)| s.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let mut y_min = series
        .iter()
        .flat_map(|(s, _, _)| s.iter().map(|p| p.1))
        .chain(baselines.iter().map(|b| b.0))
        .fold(f64::INFINITY, f64::min);
    let mut y_max = series
        .iter()
        .flat_map(|(s, _, _)| s.iter().map(|p| p.1))
        .chain(baselines.iter().map(|b| b.0))
        .fold(f64::NEG_INFINITY, f64::max);
    if !y_min.is_finite() {
        (y_min, y_max) = (0.0, 1.0);
    }
    if y_max - y_min < 1e-9 {
        y_max = y_min + 1.0;
    }
    let pad = 0.05 * (y_max - y_min);
    let (y_lo, y_hi) = (y_min - pad, y_max + pad);
    let (pw, ph) = (w as i32 - l - r, h as i32 - t - b);
    let px = |x: f64| l + ((x / x_max) * f64::from(pw)) as i32;
    let py = |y: f64| t + ph - (((y - y_lo) / (y_hi - y_lo)) * f64::from(ph)) as i32;
    let grey = RGBColor(200, 200, 200);
    area.draw(&Rectangle::new(
        [(l, t), (l + pw, t + ph)],
        BLACK.stroke_width(1),
    ))?;
    for i in 0..=4 {
        let y = y_lo + (y_hi - y_lo) * f64::from(i) / 4.0;
        area.draw(&PathElement::new(vec![(l, py(y)), (l + pw, py(y))], grey))?;
        let s = fmt_num(y);
        plotting::caption(area, &s, (l - 8 - 8 * s.len() as i32, py(y) - 4), 1, &BLACK);
        let x = x_max * f64::from(i) / 4.0;
        let s = fmt_num(x);
        plotting::caption(
            area,
            &s,
            (px(x) - 4 * s.len() as i32, t + ph + 8),
            1,
            &BLACK,
        );
    }
    plotting::caption(area, "env steps", (l + pw / 2 - 36, t + ph + 24), 1, &BLACK);
    plotting::caption(area, title, (l, 12), 2, &BLACK);
    for (y, c) in baselines {
        let mut x = l;
        while x < l + pw {
            area.draw(&PathElement::new(
                vec![(x, py(*y)), ((x + 6).min(l + pw), py(*y))],
                c.stroke_width(2),
            ))?;
            x += 12;
        }
    }
    let mut lx = l + pw - 10;
    for (s, c, name) in series.iter().rev() {
        if s.is_empty() {
            continue;
        }
        let pts: Vec<(i32, i32)> = s.iter().map(|&(x, y)| (px(x), py(y))).collect();
        area.draw(&PathElement::new(pts, c.stroke_width(2)))?;
        lx -= 8 * name.len() as i32 + 24;
        area.draw(&Rectangle::new(
            [(lx, t + 8), (lx + 12, t + 14)],
            c.filled(),
        ))?;
        plotting::caption(area, name, (lx + 16, t + 7), 1, c);
    }
    Ok(())
}

/// Draws the learning curve of a run (`metrics.jsonl`) to `png`: success, SPL and human
/// collision over recent episodes, and the mean episode return; dashed lines mark the
/// untrained policy's evaluation (`before`: success, human collision) when given.
pub fn plot_curve(jsonl: &Path, png: &Path, before: Option<(f64, f64)>) -> Result<()> {
    let s = curve_series(jsonl)?;
    plotting::write_png(png, (900, 700), |root| {
        let (top, bottom) = root.split_vertically(400);
        let base: Vec<(f64, RGBColor)> = match before {
            Some((succ, coll)) => {
                vec![(succ, RGBColor(30, 120, 30)), (coll, RGBColor(200, 40, 40))]
            }
            None => Vec::new(),
        };
        panel(
            &top,
            "recent episodes (dashed: untrained eval)",
            &[
                (&s[0], RGBColor(30, 120, 30), "success"),
                (&s[1], RGBColor(40, 80, 200), "spl"),
                (&s[2], RGBColor(200, 40, 40), "human coll."),
            ],
            &base,
        )?;
        panel(
            &bottom,
            "mean episode return",
            &[(&s[3], RGBColor(120, 60, 160), "return")],
            &[],
        )?;
        Ok(())
    })?;
    Ok(())
}
