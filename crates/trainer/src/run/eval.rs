//! The trainer's evaluations (before and after training): the evaluation split, the one
//! policy evaluation (`runtime::evaluate_policy`, the evaluator's road too), `eval.jsonl`, and
//! the final evaluation's logs and videos ([`crate::final_eval`]).

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use policy::Policy;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use runtime::{
    Dataset, OrderedEpisodes, PolicyEvaluation, TrainConfig, evaluate_policy, has_split,
    load_dataset,
};

use super::Run;
use crate::metrics::{EpisodeMeans, Row};
use crate::{Result, TrainError};

/// Loads the evaluation split (falling back to the training split when absent).
/// The evaluation split; its rejected episodes are listed on stderr unless `quiet` (the
/// callers run on the root rank only).
fn eval_dataset(cfg: &TrainConfig, say: &dyn Fn(String), quiet: bool) -> Result<Arc<Dataset>> {
    let split = if has_split(&cfg.dataset.root, &cfg.eval.split) {
        cfg.eval.split.clone()
    } else {
        say(format!(
            "eval: split {} not found under {}; evaluating on {}",
            cfg.eval.split,
            cfg.dataset.root.display(),
            cfg.dataset.split
        ));
        cfg.dataset.split.clone()
    };
    let dcfg = runtime::DatasetSource {
        max_geodesic_m: cfg.eval.max_geodesic_m,
        people: cfg.eval.people,
        curriculum: Vec::new(),
        ..cfg.dataset.clone()
    };
    let data = load_dataset(&dcfg, &split, &cfg.task)?;
    if data.rejected > 0 {
        say(format!(
            "eval: split {split}: {} episodes rejected by validation",
            data.rejected
        ));
        if !quiet {
            runtime::dataset::report_rejections(&split, &data);
        }
    }
    Ok(Arc::new(data))
}

/// What one trainer evaluation plays: the first `episodes` episodes of its split (split
/// order; all of them when there are fewer), with the Gaussian mean when `deterministic`,
/// environments and actions seeded from `seed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalPlan {
    /// Episodes to play.
    pub episodes: usize,
    /// Act with the Gaussian mean instead of sampling.
    pub deterministic: bool,
    /// The environments' and the actions' seed.
    pub seed: u64,
}

/// Evaluates `policy` on `data` as `plan` says; `cfg` gives the task, camera, backend and env
/// count.
pub fn evaluate(
    policy: &Policy,
    cfg: &TrainConfig,
    data: Arc<Dataset>,
    plan: EvalPlan,
) -> Result<EpisodeMeans> {
    Ok(evaluate_logged(policy, cfg, data, plan)?.0)
}

/// [`evaluate`] (through `runtime::evaluate_policy`, the evaluator's road), and the episodes'
/// trajectory logs in split order: the numbers are the logs' measures
/// (`trajectory::episode_metrics`).
pub fn evaluate_logged(
    policy: &Policy,
    cfg: &TrainConfig,
    data: Arc<Dataset>,
    plan: EvalPlan,
) -> Result<(EpisodeMeans, Vec<task::EpisodeLog>)> {
    let EvalPlan {
        episodes,
        deterministic,
        seed,
    } = plan;
    let episodes = episodes.min(data.episodes.len());
    if episodes == 0 {
        return Ok((EpisodeMeans::default(), Vec::new()));
    }
    let (sensor, _) =
        render::create_sensor(cfg.backend, cfg.camera).map_err(runtime::RuntimeError::from)?;
    let mut played = evaluate_policy(
        policy,
        PolicyEvaluation {
            task: &cfg.task,
            source: Arc::new(OrderedEpisodes(data)),
            episodes,
            num_envs: cfg.num_envs,
            deterministic,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            sensor: Some(sensor),
        },
        &mut || {},
    )?;
    // the means over the episodes in the order they finished, as the trainer always took them
    let psc_m = cfg.task.psc_distance_m;
    let measured: Vec<(task::EpisodeMetrics, f32)> = played
        .iter()
        .map(|e| (trajectory::episode_metrics(&e.log, psc_m), e.ret))
        .collect();
    let means = EpisodeMeans::of_measures(measured.iter().map(|(m, r)| (m, *r)));
    played.sort_by_key(|e| e.index);
    Ok((means, played.into_iter().map(|e| e.log).collect()))
}

pub(super) fn stats_row(prefix: &str, s: &EpisodeMeans) -> Row {
    vec![
        (format!("{prefix}episodes"), s.episodes as f64),
        (format!("{prefix}success"), s.success),
        (format!("{prefix}spl"), s.spl),
        (format!("{prefix}human_collision"), s.human_collision),
        (format!("{prefix}timeout"), s.timeout),
        (format!("{prefix}psc"), s.psc),
        (format!("{prefix}reward"), s.ret),
        (format!("{prefix}episode_steps"), s.steps),
    ]
}

fn write_eval(
    run_dir: &Path,
    when: &str,
    update: u64,
    env_steps: u64,
    s: &EpisodeMeans,
) -> Result<()> {
    use std::io::Write;
    let path = run_dir.join("eval.jsonl");
    let mut obj = serde_json::json!({ "when": when, "update": update, "env_steps": env_steps });
    if let (Some(o), Ok(serde_json::Value::Object(m))) =
        (obj.as_object_mut(), serde_json::to_value(s))
    {
        o.extend(m);
    }
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(&path)
        .map_err(TrainError::io(&path, ""))?;
    writeln!(f, "{obj}").map_err(TrainError::io(&path, ""))
}

pub(super) fn read_before(run_dir: &Path) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(run_dir.join("eval.jsonl")).ok()?;
    text.lines()
        .filter_map(|l| serde_json::from_str::<EvalLine>(l).ok())
        .find(|v| v.when == "start")
        .map(|v| (v.means.success, v.means.human_collision))
}

/// One line of `eval.jsonl` as read back: when, and the evaluation's means.
#[derive(Debug, serde::Deserialize)]
struct EvalLine {
    /// `start` or `end`.
    when: String,
    #[serde(flatten)]
    means: EpisodeMeans,
}

impl Run<'_> {
    /// Evaluates the current policy (root rank; `when` = `start` or `end` in `eval.jsonl`).
    /// The final evaluation (`end`) with `eval.videos` > 0 also writes its trajectory log and
    /// videos to `eval_end/` ([`crate::final_eval`]).
    pub(super) fn evaluate_now(&self, when: &str, label: &str) -> Result<EpisodeMeans> {
        let cfg = self.cfg;
        let t = Instant::now();
        let ed = eval_dataset(cfg, &|s| self.say(s), self.opts.quiet)?;
        let seed = cfg.seed ^ 0xe7a1;
        let videos = if when == "end" { cfg.eval.videos } else { 0 };
        let plan = EvalPlan {
            episodes: cfg.eval.episodes,
            deterministic: cfg.eval.deterministic,
            seed,
        };
        let (s, logs) = evaluate_logged(&self.adapter.policy, cfg, ed.clone(), plan)?;
        self.say(format!(
            "eval ({label}, {} episodes, {:.0} s): success {:.3} spl {:.3} human collision {:.3} timeout {:.3}",
            s.episodes,
            t.elapsed().as_secs_f64(),
            s.success,
            s.spl,
            s.human_collision,
            s.timeout
        ));
        // the numbers are saved before the videos are drawn, and a video that cannot be
        // written is a warning (as the curve): the finished run and its numbers stand
        write_eval(&self.opts.run_dir, when, self.update, self.env_steps, &s)?;
        if videos > 0 {
            let agent = format!("trainer run {}", self.opts.run_dir.display());
            if let Err(e) = crate::final_eval::write(
                &self.opts.run_dir.join("eval_end"),
                logs,
                &ed.scenes,
                cfg.backend,
                videos,
                (&agent, seed),
                &|m| self.say(m),
            ) {
                self.say(format!("warning: final evaluation's logs and videos: {e}"));
            }
        }
        Ok(s)
    }

    /// An evaluation's numbers in the TensorBoard log (`eval/…` at the current step).
    pub(super) fn log_eval(&mut self, s: Option<&EpisodeMeans>) -> Result<()> {
        match (self.log.as_mut(), s) {
            (Some(log), Some(s)) => log.write_eval(self.env_steps, s),
            _ => Ok(()),
        }
    }
}
