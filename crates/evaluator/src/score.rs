//! `evaluator score LOGS…`: the report of an evaluation run from trajectory logs alone, written
//! by this simulator or any other that follows docs/TRAJECTORY_SCHEMA.md.
//!
//! Logs are grouped into agents by their `agent` field (the file stem when it is absent) and
//! into runs by `seed` (0 when absent); per-episode numbers come from the log
//! ([`trajectory::episode_metrics`], as for [`crate::evaluate`]), encounters from
//! `encounters`, plots and files from the same code as [`crate::evaluate`]. Logs without the
//! simulator's facts (version 1, other simulators) have no STL and no timeout flag (`–` in the
//! table), and the maps have no walls unless the scenes are loaded
//! (`scenes_dir`), which also makes episode videos possible (`videos`).

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::time::Instant;

use encounters::{EncounterConfig, EpisodeLog};

use crate::error::{EvalError, Result};
use crate::run::{EvalEpisodes, RunOutput};
use crate::summary::{self, Report};
use crate::{EvalOutcome, Figures, report};

/// What to score and where the report goes.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreConfig {
    /// Trajectory log files (JSON lines, one episode a line).
    pub logs: Vec<PathBuf>,
    /// Report folder (same rules as [`crate::EvalConfig::out`]).
    pub out: PathBuf,
    /// PSC threshold, metres.
    pub psc_threshold_m: f32,
    /// Encounter-protocol thresholds.
    pub encounter: EncounterConfig,
    /// Top-down maps of sample encounters: at most this many per class.
    pub maps_per_class: usize,
    /// Where the logs' scenes are (habitat's rule, `episodes::resolve_scene_path`; for a
    /// procedural dataset its root, e.g. `data/hm3ds`): every scene a log names is loaded, for
    /// walls on the maps and for `videos`. `None`: no scene, no walls, no videos.
    pub scenes_dir: Option<PathBuf>,
    /// Episode videos per agent (needs `scenes_dir`), as [`crate::EvalConfig::videos`].
    pub videos: usize,
    /// Renderer of the videos.
    pub backend: render::Backend,
    /// Which episodes become the videos.
    pub videos_of: crate::config::VideoSelect,
}

impl Default for ScoreConfig {
    fn default() -> Self {
        Self {
            logs: Vec::new(),
            out: PathBuf::from("report"),
            psc_threshold_m: 0.5,
            encounter: EncounterConfig::default(),
            maps_per_class: 1,
            scenes_dir: None,
            videos: 0,
            backend: render::Backend::Auto,
            videos_of: crate::config::VideoSelect::First,
        }
    }
}

/// Reads, checks and scores `cfg.logs`, and writes the report to `cfg.out` (atomically).
/// A missing or malformed file, or a log that breaks the schema, is an error naming the file
/// (and the episode); nothing is written then.
pub fn score_logs(cfg: &ScoreConfig) -> Result<EvalOutcome> {
    let t0 = Instant::now();
    check_score_config(cfg)?;
    report::check_out_dir(&cfg.out)?;
    let agents = read_agents(cfg)?;
    let mut reports = Vec::with_capacity(agents.len());
    let mut all_runs: Vec<Vec<RunOutput>> = Vec::with_capacity(agents.len());
    let mut seeds: Vec<u64> = Vec::new();
    let mut per_run = 0;
    for (name, runs) in agents {
        for r in &runs {
            per_run = per_run.max(r.logs.len());
            if !seeds.contains(&r.seed) {
                seeds.push(r.seed);
            }
        }
        reports.push(summary::summarise_agent(
            name,
            "logs",
            None,
            None,
            "the log's visible flags",
            &runs,
            &cfg.encounter,
        ));
        all_runs.push(runs);
    }
    seeds.sort_unstable();
    let files: Vec<String> = cfg.logs.iter().map(|p| p.display().to_string()).collect();
    let report = Report {
        schema: summary::REPORT_SCHEMA.into(),
        dataset: files.join(", "),
        split: summary::SCORED_LOGS.into(),
        episodes_per_run: per_run,
        rejected_episodes: 0,
        seeds,
        resample_people: false,
        psc_threshold_m: cfg.psc_threshold_m,
        encounter_config: cfg.encounter,
        agents: reports,
    };
    let data = EvalEpisodes {
        scenes: scored_scenes(cfg, &all_runs)?,
        episodes: Vec::new(),
        rejected: 0,
        root: PathBuf::new(),
        people_at_reset: Default::default(),
    };
    let fig = Figures {
        encounter: &cfg.encounter,
        maps_per_class: cfg.maps_per_class,
        videos: cfg.videos,
        backend: cfg.backend,
        videos_of: cfg.videos_of,
    };
    let episodes = all_runs.iter().flatten().map(|r| r.logs.len()).sum();
    crate::conclude(&cfg.out, report, (&all_runs, &data), &fig, episodes, t0)
}

/// What `cfg` must hold before anything is read: some logs, a sensible PSC threshold, the
/// scenes when videos are asked for.
fn check_score_config(cfg: &ScoreConfig) -> Result<()> {
    if cfg.logs.is_empty() {
        return Err(EvalError::Config(
            "score: no trajectory log given (evaluator score FILE.jsonl…)".into(),
        ));
    }
    crate::check_psc_threshold(cfg.psc_threshold_m)?;
    if cfg.videos > 0 && cfg.scenes_dir.is_none() {
        return Err(EvalError::Config(
            "score: --videos needs --scenes-dir (the folder the logs' scene ids resolve against)"
                .into(),
        ));
    }
    Ok(())
}

/// Every log of `cfg.logs` (each file read and checked against the schema by `read_jsonl`),
/// grouped into agents (the `agent` field, else the file stem; in order of first appearance)
/// and their runs (by `seed`, 0 without one; in seed order).
fn read_agents(cfg: &ScoreConfig) -> Result<Vec<(String, Vec<RunOutput>)>> {
    let mut order: Vec<String> = Vec::new();
    let mut agents: HashMap<String, BTreeMap<u64, Vec<EpisodeLog>>> = HashMap::new();
    for path in &cfg.logs {
        let logs = encounters::read_jsonl(path)?;
        if logs.is_empty() {
            return Err(EvalError::Report(format!(
                "{}: holds no episode",
                path.display()
            )));
        }
        let stem = path
            .file_stem()
            .map_or_else(|| "logs".into(), |s| s.to_string_lossy().into_owned());
        for log in logs {
            let name = log.agent.clone().unwrap_or_else(|| stem.clone());
            if !agents.contains_key(&name) {
                order.push(name.clone());
            }
            agents
                .entry(name)
                .or_default()
                .entry(log.seed.unwrap_or(0))
                .or_default()
                .push(log);
        }
    }
    Ok(order
        .into_iter()
        .map(|name| {
            let runs = agents
                .remove(&name)
                .unwrap_or_default()
                .into_iter()
                .map(|(seed, logs)| RunOutput::of_logs(seed, logs, cfg.psc_threshold_m))
                .collect();
            (name, runs)
        })
        .collect())
}

/// The scenes the logs name, loaded from `cfg.scenes_dir` (none without it: maps without
/// walls, no videos).
fn scored_scenes(
    cfg: &ScoreConfig,
    runs: &[Vec<RunOutput>],
) -> Result<HashMap<String, std::sync::Arc<scene::Scene>>> {
    Ok(match &cfg.scenes_dir {
        Some(dir) => runtime::dataset::load_scenes(
            &runtime::resolve_data_path(dir),
            runs.iter()
                .flatten()
                .flat_map(|r| r.logs.iter().map(|l| l.scene_id.as_str())),
            false,
        )?,
        None => HashMap::new(),
    })
}
