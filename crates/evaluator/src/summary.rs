//! The numbers of the report: Table-1 navigation metrics and encounter statistics per agent,
//! mean ± std over runs (seeds), as serialised to `metrics.json` and printed in `table.md`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use encounters::{ClassStats, EncounterClass, EncounterConfig, EncounterReport, MeanStd};
use serde::{Deserialize, Serialize};

use crate::run::RunOutput;

/// The `split` of a report made from trajectory logs (`evaluator score`) rather than a split.
pub const SCORED_LOGS: &str = "scored trajectory logs";

/// Schema tag of `metrics.json`.
pub const REPORT_SCHEMA: &str = "socnav-evaluator-report-1";

/// The whole of `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// [`REPORT_SCHEMA`].
    pub schema: String,
    /// Dataset root.
    pub dataset: String,
    /// Split evaluated.
    pub split: String,
    /// Episodes per run.
    pub episodes_per_run: usize,
    /// Episodes of the split dropped by validation on our navmesh.
    pub rejected_episodes: usize,
    /// Seeds (one run each) per agent.
    pub seeds: Vec<u64>,
    /// People redrawn per (seed, episode) instead of the stored ones.
    pub resample_people: bool,
    /// PSC threshold, metres.
    pub psc_threshold_m: f32,
    /// Encounter thresholds.
    pub encounter_config: EncounterConfig,
    /// One entry per agent, in evaluation order.
    pub agents: Vec<AgentReport>,
}

/// Everything about one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentReport {
    /// Display name (`oracle`, or the checkpoint's model and update).
    pub name: String,
    /// `scripted` or `checkpoint`.
    pub kind: String,
    /// Checkpoint file, for `checkpoint` agents.
    pub checkpoint: Option<String>,
    /// Table-1 model row of the checkpoint's run.
    pub model: Option<String>,
    /// Where per-step visibility came from: `mask` (rendered person mask) or
    /// `line_of_sight_fov` (analytic).
    pub visibility: String,
    /// Table-1 metrics, mean ± std over runs.
    pub table: NavTable,
    /// Per-run values.
    pub runs: Vec<RunSummary>,
    /// Encounter statistics.
    pub encounters: AgentEncounters,
}

/// Table-1 metrics (rates in `[0, 1]`), each mean ± std over runs; `None` when undefined.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavTable {
    /// Success rate.
    pub success: Option<MeanStd>,
    /// SPL.
    pub spl: Option<MeanStd>,
    /// Human-collision rate (episodes ended by hitting a person).
    pub human_collision: Option<MeanStd>,
    /// Personal-space compliance.
    pub psc: Option<MeanStd>,
    /// STL.
    pub stl: Option<MeanStd>,
    /// Mean over episodes of the minimum agent–person distance, metres.
    pub min_distance_m: Option<MeanStd>,
    /// Timeout rate.
    pub timeout: Option<MeanStd>,
    /// Mean episode length, steps.
    pub steps: Option<MeanStd>,
}

/// One run's means over its episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Seed.
    pub seed: u64,
    /// Episodes.
    pub episodes: usize,
    /// Success rate.
    pub success: f64,
    /// SPL.
    pub spl: f64,
    /// Human-collision rate.
    pub human_collision: f64,
    /// PSC.
    pub psc: f64,
    /// STL.
    pub stl: f64,
    /// Mean minimum distance to people (episodes with people), metres.
    pub min_distance_m: Option<f64>,
    /// Timeout rate.
    pub timeout: f64,
    /// Mean steps.
    pub steps: f64,
    /// Encounter statistics of this run.
    pub encounters: EncounterReport,
}

/// Encounter statistics of an agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentEncounters {
    /// Per class, mean ± std over runs of the per-run values.
    pub per_class: BTreeMap<EncounterClass, ClassSummary>,
    /// All runs' episodes pooled (counts summed; ESR/ALV/AD and the AD/ALV vs completion
    /// curves over every encounter).
    pub pooled: EncounterReport,
}

/// One class over runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassSummary {
    /// Encounters per run.
    pub count: Option<MeanStd>,
    /// Encounters over all runs.
    pub total: usize,
    /// ESR over the runs that had encounters of this class.
    pub esr: Option<MeanStd>,
    /// ALV likewise.
    pub alv: Option<MeanStd>,
    /// AD likewise, metres.
    pub ad_m: Option<MeanStd>,
}

fn mean(v: impl IntoIterator<Item = f64>) -> Option<f64> {
    MeanStd::of(v).map(|m| m.mean)
}

/// One run's summary.
pub fn summarise_run(run: &RunOutput, cfg: &EncounterConfig) -> RunSummary {
    let m = &run.metrics;
    let b = |x: bool| f64::from(u8::from(x));
    RunSummary {
        seed: run.seed,
        episodes: m.len(),
        success: mean(m.iter().map(|e| b(e.success))).unwrap_or(f64::NAN),
        spl: mean(m.iter().map(|e| f64::from(e.spl))).unwrap_or(f64::NAN),
        human_collision: mean(m.iter().map(|e| b(e.human_collision))).unwrap_or(f64::NAN),
        psc: mean(m.iter().map(|e| f64::from(e.psc))).unwrap_or(f64::NAN),
        stl: mean(m.iter().map(|e| f64::from(e.stl))).unwrap_or(f64::NAN),
        min_distance_m: mean(
            m.iter()
                .filter_map(|e| e.min_person_distance_m.map(f64::from)),
        ),
        timeout: mean(m.iter().map(|e| b(e.timeout))).unwrap_or(f64::NAN),
        steps: mean(m.iter().map(|e| f64::from(e.steps))).unwrap_or(f64::NAN),
        encounters: encounters::analyse(&run.logs, cfg),
    }
}

/// One run's summary from its trajectory logs alone (`evaluator score`: logs of any
/// simulator): success, SPL, human collision, PSC and minimum distance as
/// [`encounters::episode_metrics`] computes them; STL and timeouts need the simulator and are
/// NaN (the table prints `–`).
pub fn summarise_logged_run(
    seed: u64,
    logs: &[encounters::EpisodeLog],
    psc_threshold_m: f32,
    cfg: &EncounterConfig,
) -> RunSummary {
    let mcfg = encounters::LogMetricsConfig { psc_threshold_m };
    let m: Vec<encounters::LogMetrics> = logs
        .iter()
        .map(|l| encounters::episode_metrics(l, &mcfg))
        .collect();
    let b = |x: bool| f64::from(u8::from(x));
    RunSummary {
        seed,
        episodes: m.len(),
        success: mean(m.iter().map(|e| b(e.success))).unwrap_or(f64::NAN),
        spl: mean(m.iter().map(|e| e.spl.unwrap_or(f64::NAN))).unwrap_or(f64::NAN),
        human_collision: mean(m.iter().map(|e| b(e.human_collision))).unwrap_or(f64::NAN),
        psc: mean(m.iter().map(|e| e.psc.unwrap_or(f64::NAN))).unwrap_or(f64::NAN),
        stl: f64::NAN,
        min_distance_m: mean(m.iter().filter_map(|e| e.min_person_distance_m)),
        timeout: f64::NAN,
        steps: mean(m.iter().map(|e| e.steps as f64)).unwrap_or(f64::NAN),
        encounters: encounters::analyse(logs, cfg),
    }
}

/// Who an agent entry is about (the report's `name`, `kind`, `checkpoint`, `model`,
/// `visibility`).
#[derive(Debug, Clone)]
pub struct AgentInfo {
    pub name: String,
    pub kind: String,
    pub checkpoint: Option<String>,
    pub model: Option<String>,
    pub visibility: String,
}

/// The report entry of one agent from its runs.
pub fn summarise_agent(
    name: String,
    kind: &str,
    checkpoint: Option<String>,
    model: Option<String>,
    visibility: &str,
    runs: &[RunOutput],
    cfg: &EncounterConfig,
) -> AgentReport {
    let rs: Vec<RunSummary> = runs.iter().map(|r| summarise_run(r, cfg)).collect();
    let info = AgentInfo {
        name,
        kind: kind.into(),
        checkpoint,
        model,
        visibility: visibility.into(),
    };
    agent_report(info, rs, runs.iter().flat_map(|r| r.logs.iter()), cfg)
}

/// The report entry of one agent from its run summaries and all its runs' logs (pooled).
pub fn agent_report<'a>(
    info: AgentInfo,
    rs: Vec<RunSummary>,
    logs: impl Iterator<Item = &'a encounters::EpisodeLog>,
    cfg: &EncounterConfig,
) -> AgentReport {
    let over = |f: &dyn Fn(&RunSummary) -> Option<f64>| MeanStd::of(rs.iter().filter_map(f));
    let table = NavTable {
        success: over(&|r| Some(r.success)),
        spl: over(&|r| Some(r.spl)),
        human_collision: over(&|r| Some(r.human_collision)),
        psc: over(&|r| Some(r.psc)),
        stl: over(&|r| Some(r.stl)),
        min_distance_m: over(&|r| r.min_distance_m),
        timeout: over(&|r| Some(r.timeout)),
        steps: over(&|r| Some(r.steps)),
    };
    let mut acc = encounters::EncounterAccumulator::new(cfg);
    let mut scratch = Vec::new();
    for log in logs {
        acc.add_log(log, &mut scratch);
    }
    let per_class = EncounterClass::ALL
        .iter()
        .map(|&c| {
            let st: Vec<&ClassStats> = rs.iter().map(|r| r.encounters.class(c)).collect();
            let of = |f: &dyn Fn(&ClassStats) -> Option<f64>| {
                MeanStd::of(st.iter().filter_map(|s| f(s)))
            };
            (
                c,
                ClassSummary {
                    count: of(&|s| Some(s.count as f64)),
                    total: st.iter().map(|s| s.count).sum(),
                    esr: of(&|s| s.esr),
                    alv: of(&|s| s.alv),
                    ad_m: of(&|s| s.ad_m),
                },
            )
        })
        .collect();
    AgentReport {
        name: info.name,
        kind: info.kind,
        checkpoint: info.checkpoint,
        model: info.model,
        visibility: info.visibility,
        table,
        runs: rs,
        encounters: AgentEncounters {
            per_class,
            pooled: acc.finish(),
        },
    }
}

/// `mean ± std` with `scale` and `p` decimals; no spread when it comes from one run, and the
/// run count in brackets when it differs from the table's `runs` (a class seen in only some
/// runs), so a cell never shows a "± 0.0" that no spread was measured for.
fn cell(m: &Option<MeanStd>, scale: f64, p: usize, runs: usize) -> String {
    let Some(m) = m else {
        return "–".into();
    };
    let mut out = if m.n > 1 {
        format!("{:.p$} ± {:.p$}", scale * m.mean, scale * m.std)
    } else {
        format!("{:.p$}", scale * m.mean)
    };
    if m.n != runs {
        let _ = write!(out, " ({} run{})", m.n, if m.n == 1 { "" } else { "s" });
    }
    out
}

fn pct(m: &Option<MeanStd>, runs: usize) -> String {
    cell(m, 100.0, 1, runs)
}

fn num(m: &Option<MeanStd>, p: usize, runs: usize) -> String {
    cell(m, 1.0, p, runs)
}

/// A pooled share as a percentage (`–` when there is nothing to pool).
fn pooled_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1}", 100.0 * v))
}

/// `table.md`: the Table-1 rows and the encounter table, mean ± std over runs.
pub fn markdown_table(r: &Report) -> String {
    let mut s = String::new();
    let runs = r.seeds.len();
    // with --pool-by-model a row pools several checkpoints' runs (seeds × checkpoints)
    let most = r.agents.iter().map(|a| a.runs.len()).max().unwrap_or(runs);
    let spread = if most > runs {
        format!("mean ± std over each row's runs, up to {most}")
    } else if runs == 1 {
        "one run, no spread".to_string()
    } else {
        format!("mean ± std over the {runs} seeds")
    };
    let source = if r.split == SCORED_LOGS {
        SCORED_LOGS.to_string()
    } else {
        format!("{} split", r.split)
    };
    let _ = writeln!(
        s,
        "## Navigation ({source}, {} episodes × {runs} seed{}, {spread})\n",
        r.episodes_per_run,
        if runs == 1 { "" } else { "s" }
    );
    s.push_str(
        "| Agent | Success ↑ (%) | SPL ↑ (%) | H-Collision ↓ (%) | PSC ↑ (%) | STL ↑ (%) | Min dist (m) | Timeout (%) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for a in &r.agents {
        let t = &a.table;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            a.name,
            pct(&t.success, runs),
            pct(&t.spl, runs),
            pct(&t.human_collision, runs),
            pct(&t.psc, runs),
            pct(&t.stl, runs),
            num(&t.min_distance_m, 2, runs),
            pct(&t.timeout, runs)
        );
    }
    let _ = writeln!(
        s,
        "\nPSC threshold {} m. Visibility for the encounter protocol: {}.\n",
        r.psc_threshold_m,
        r.agents
            .iter()
            .map(|a| format!("{} → {}", a.name, a.visibility))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "## Encounters (Total and ESR pooled over all runs' encounters, as the ESR plot; \
         per-run columns: {spread}, over the runs that met the class)\n"
    );
    s.push_str(
        "| Agent | Class | Count / run | Total | ESR pooled ↑ (%) | ESR per run (%) | ALV per run | AD per run (m) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for a in &r.agents {
        for (c, cs) in &a.encounters.per_class {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                a.name,
                c.label(),
                num(&cs.count, 1, runs),
                cs.total,
                pooled_pct(a.encounters.pooled.class(*c).esr),
                pct(&cs.esr, runs),
                num(&cs.alv, 3, runs),
                num(&cs.ad_m, 2, runs)
            );
        }
    }
    s
}
