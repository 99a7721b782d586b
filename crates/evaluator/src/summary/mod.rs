//! The numbers of the report: Table-1 navigation metrics and encounter statistics per agent,
//! mean ± std over runs (seeds), as serialised to `metrics.json` and printed in `table.md`;
//! and every run's episodes pooled ([`PooledEpisodes`]): 95 % confidence intervals over
//! episodes (Wilson for rates, Student's t for means), by goal distance, with the authors'
//! end-of-step collision measure beside our swept test and each human collision's kind.

use std::collections::BTreeMap;

use encounters::{
    ClassStats, CollisionClass, CollisionConfig, EncounterClass, EncounterConfig, EncounterReport,
    MeanCi, MeanStd, RateCi,
};
use serde::{Deserialize, Serialize};

use crate::run::RunOutput;

mod markdown;

pub use markdown::markdown_table;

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
    /// Every run's episodes pooled: 95 % intervals over episodes, by goal distance, and the
    /// kinds of human collision (absent from reports written before it: empty).
    #[serde(default)]
    pub pooled: PooledEpisodes,
}

/// Upper edges of the goal-distance bins, metres: `d ≤ 4`, `4 < d ≤ 8`, `8 < d ≤ 12`, `d > 12`
/// (`d` = the episode's geodesic start → goal distance ℓ).
pub const DISTANCE_EDGES_M: [f64; 3] = [4.0, 8.0, 12.0];

/// The goal-distance bin of `d_m` (an index into the bins of [`DISTANCE_EDGES_M`]: the first
/// whose upper edge is at least `d_m`, the last past them all).
pub fn distance_bin(d_m: f64) -> usize {
    DISTANCE_EDGES_M
        .iter()
        .position(|&e| d_m <= e)
        .unwrap_or(DISTANCE_EDGES_M.len())
}

/// `(label, exclusive lower edge, inclusive upper edge)` of bin `i` of [`DISTANCE_EDGES_M`].
fn bin_range(i: usize) -> (String, Option<f64>, Option<f64>) {
    let lo = i.checked_sub(1).map(|j| DISTANCE_EDGES_M[j]);
    let hi = DISTANCE_EDGES_M.get(i).copied();
    let label = match (lo, hi) {
        (None, Some(h)) => format!("≤ {h} m"),
        (Some(l), Some(h)) => format!("{l}–{h} m"),
        (Some(l), None) => format!("> {l} m"),
        (None, None) => "all".into(),
    };
    (label, lo, hi)
}

/// One episode as the pooled tables see it.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    /// Index of its run among the agent's runs.
    pub run: usize,
    /// ℓ, the geodesic start → goal distance, metres (`None` when a log lacks it).
    pub geodesic_m: Option<f64>,
    /// Reached the goal.
    pub success: bool,
    /// SPL (`None` without ℓ).
    pub spl: Option<f64>,
    /// Ended by our (swept) human-collision test.
    pub human_collision: bool,
    /// The authors' measure: a person within `contact_m` at the end of some step.
    pub end_of_step_collision: bool,
    /// PSC.
    pub psc: Option<f64>,
    /// STL (`None` from logs alone).
    pub stl: Option<f64>,
    /// Ended by the step limit (`None` from logs alone).
    pub timeout: Option<bool>,
    /// The kind of its human collision, when it had one.
    pub collision: Option<CollisionClass>,
}

/// The records of run `run`: each log's measures ([`RunOutput::metrics`]) with what the log
/// adds (the end-of-step measure, the collision's kind); STL and the timeout only where the log
/// carries the simulator's facts, SPL only where it carries ℓ.
pub fn episode_records(run: usize, r: &RunOutput, ccfg: &CollisionConfig) -> Vec<EpisodeRecord> {
    r.metrics
        .iter()
        .zip(&r.logs)
        .map(|(m, log)| EpisodeRecord {
            run,
            geodesic_m: log.start_goal_geodesic_m.map(f64::from),
            success: m.success,
            spl: log.start_goal_geodesic_m.map(|_| f64::from(m.spl)),
            human_collision: m.human_collision,
            end_of_step_collision: encounters::end_of_step_contact(log, ccfg.contact_m).is_some(),
            psc: Some(f64::from(m.psc)),
            stl: log.simulator.map(|_| f64::from(m.stl)),
            timeout: log.simulator.map(|f| f.timeout),
            collision: m
                .human_collision
                .then(|| encounters::classify_collision(log, ccfg).map(|e| e.class))
                .flatten(),
        })
        .collect()
}

/// Every run's episodes of an agent pooled.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PooledEpisodes {
    /// Episodes over all runs.
    pub episodes: usize,
    /// All of them.
    pub all: EpisodeBin,
    /// By goal distance: the bins of [`DISTANCE_EDGES_M`] in order (empty ones included), then
    /// `unknown` when some log carries no ℓ.
    pub by_distance: Vec<EpisodeBin>,
    /// The kinds of the human collisions (our swept test's).
    pub collisions: CollisionKinds,
}

/// The pooled episodes of one goal-distance bin (or all of them), every number over episodes
/// with its 95 % interval; `None` where there is nothing to count.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeBin {
    /// `all`, `≤ 4 m`, `4–8 m`, `8–12 m`, `> 12 m` or `unknown`.
    pub label: String,
    /// Exclusive lower edge of ℓ, metres.
    pub min_m: Option<f64>,
    /// Inclusive upper edge of ℓ, metres.
    pub max_m: Option<f64>,
    /// Episodes.
    pub episodes: usize,
    /// Success rate, Wilson interval.
    pub success: Option<RateCi>,
    /// Success rate per run (over the runs with an episode in the bin), mean ± std: the
    /// spread over seeds or over independently trained runs.
    pub success_per_run: Option<MeanStd>,
    /// SPL, t interval.
    pub spl: Option<MeanCi>,
    /// Human-collision rate (our swept test, which ends the episode), Wilson interval.
    pub human_collision: Option<RateCi>,
    /// The authors' collision rate (a person within 0.3 m at the end of a step), Wilson.
    pub end_of_step_collision: Option<RateCi>,
    /// PSC, t interval.
    pub psc: Option<MeanCi>,
    /// STL, t interval (`None` from logs alone).
    pub stl: Option<MeanCi>,
    /// Timeout rate, Wilson interval (`None` from logs alone).
    pub timeout: Option<RateCi>,
}

/// How many human collisions of each kind ([`encounters::classify_collision`]).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CollisionKinds {
    /// The rules' thresholds.
    pub config: CollisionConfig,
    /// Human collisions.
    pub total: usize,
    /// Per kind, every kind present (0 included), in rule order.
    pub counts: BTreeMap<CollisionClass, usize>,
}

impl EpisodeBin {
    fn of(label: String, range: (Option<f64>, Option<f64>), eps: &[&EpisodeRecord]) -> Self {
        let unit = (0.0, 1.0);
        let mut per_run: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
        for e in eps {
            let r = per_run.entry(e.run).or_default();
            r.0 += usize::from(e.success);
            r.1 += 1;
        }
        let all_timed = eps.iter().all(|e| e.timeout.is_some());
        Self {
            label,
            min_m: range.0,
            max_m: range.1,
            episodes: eps.len(),
            success: RateCi::of(eps.iter().map(|e| e.success)),
            success_per_run: MeanStd::of(per_run.values().map(|&(k, n)| k as f64 / n as f64)),
            spl: MeanCi::of(eps.iter().map(|e| e.spl.unwrap_or(f64::NAN)), unit),
            human_collision: RateCi::of(eps.iter().map(|e| e.human_collision)),
            end_of_step_collision: RateCi::of(eps.iter().map(|e| e.end_of_step_collision)),
            psc: MeanCi::of(eps.iter().map(|e| e.psc.unwrap_or(f64::NAN)), unit),
            stl: MeanCi::of(eps.iter().map(|e| e.stl.unwrap_or(f64::NAN)), unit),
            timeout: if all_timed {
                RateCi::of(eps.iter().map(|e| e.timeout == Some(true)))
            } else {
                None
            },
        }
    }
}

impl PooledEpisodes {
    /// Pools `eps` (every run's records of one agent).
    pub fn of(eps: &[EpisodeRecord], ccfg: &CollisionConfig) -> Self {
        let refs: Vec<&EpisodeRecord> = eps.iter().collect();
        let mut by_distance: Vec<EpisodeBin> = (0..=DISTANCE_EDGES_M.len())
            .map(|i| {
                let (label, lo, hi) = bin_range(i);
                let members: Vec<&EpisodeRecord> = eps
                    .iter()
                    .filter(|e| e.geodesic_m.is_some_and(|d| distance_bin(d) == i))
                    .collect();
                EpisodeBin::of(label, (lo, hi), &members)
            })
            .collect();
        let unknown: Vec<&EpisodeRecord> = eps.iter().filter(|e| e.geodesic_m.is_none()).collect();
        if !unknown.is_empty() {
            by_distance.push(EpisodeBin::of("unknown".into(), (None, None), &unknown));
        }
        let mut counts: BTreeMap<CollisionClass, usize> =
            CollisionClass::ALL.iter().map(|&c| (c, 0)).collect();
        for c in eps.iter().filter_map(|e| e.collision) {
            *counts.entry(c).or_default() += 1;
        }
        Self {
            episodes: eps.len(),
            all: EpisodeBin::of("all".into(), (None, None), &refs),
            by_distance,
            collisions: CollisionKinds {
                config: *ccfg,
                total: counts.values().sum(),
                counts,
            },
        }
    }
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

/// One run's summary: the means of its episodes' measures (STL and timeouts NaN, the table's
/// `–`, when its logs lack the simulator's facts: logs of other simulators, version 1).
pub fn summarise_run(run: &RunOutput, cfg: &EncounterConfig) -> RunSummary {
    let m = &run.metrics;
    let b = |x: bool| f64::from(u8::from(x));
    let simulated = run.logs.iter().all(|l| l.simulator.is_some());
    let if_simulated = |v: Option<f64>| v.filter(|_| simulated).unwrap_or(f64::NAN);
    RunSummary {
        seed: run.seed,
        episodes: m.len(),
        success: mean(m.iter().map(|e| b(e.success))).unwrap_or(f64::NAN),
        spl: mean(m.iter().map(|e| f64::from(e.spl))).unwrap_or(f64::NAN),
        human_collision: mean(m.iter().map(|e| b(e.human_collision))).unwrap_or(f64::NAN),
        psc: mean(m.iter().map(|e| f64::from(e.psc))).unwrap_or(f64::NAN),
        stl: if_simulated(mean(m.iter().map(|e| f64::from(e.stl)))),
        min_distance_m: mean(
            m.iter()
                .filter_map(|e| e.min_person_distance_m.map(f64::from)),
        ),
        timeout: if_simulated(mean(m.iter().map(|e| b(e.timeout)))),
        steps: mean(m.iter().map(|e| f64::from(e.steps))).unwrap_or(f64::NAN),
        encounters: encounters::analyse(&run.logs, cfg),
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
    let ccfg = CollisionConfig::default();
    let episodes: Vec<EpisodeRecord> = runs
        .iter()
        .enumerate()
        .flat_map(|(i, r)| episode_records(i, r, &ccfg))
        .collect();
    agent_report(
        info,
        rs,
        PooledEpisodes::of(&episodes, &ccfg),
        runs.iter().flat_map(|r| r.logs.iter()),
        cfg,
    )
}

/// The report entry of one agent from its run summaries, its pooled episodes and all its runs'
/// logs (pooled).
pub fn agent_report<'a>(
    info: AgentInfo,
    rs: Vec<RunSummary>,
    pooled: PooledEpisodes,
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
        pooled,
    }
}
