//! The one policy evaluation: a policy on a split's episodes through a [`VecEnv`], a [`Batch`]
//! and [`play_episodes`], every episode recorded as its trajectory log (the one record its
//! measures come from, `trajectory::episode_metrics`). The trainer's evaluations (before and
//! after training) and the evaluator's checkpoint runs both call [`evaluate_policy`].

use std::sync::Arc;

use policy::Policy;
use rand_chacha::ChaCha8Rng;
use task::sensor::Sensor;
use task::{EpisodeLog, EpisodeSource, TaskConfig, VecEnv};

use crate::{Batch, Result, play_episodes, split_quotas};

/// What one evaluation plays and how.
pub struct PolicyEvaluation<'a> {
    /// The task (its trajectory logs are switched on here).
    pub task: &'a TaskConfig,
    /// Where the episodes come from, in order: environment `i` of `num_envs` plays episodes
    /// `i, i + n, …` of it.
    pub source: Arc<dyn EpisodeSource>,
    /// Episodes to play.
    pub episodes: usize,
    /// Environments stepped together (at most `episodes`).
    pub num_envs: usize,
    /// Act with the Gaussian mean instead of sampling.
    pub deterministic: bool,
    /// The environments' seed (`VecEnv::new`).
    pub seed: u64,
    /// The actions' random stream (sampling, when not `deterministic`).
    pub rng: ChaCha8Rng,
    /// The renderer, for a policy that sees images (it also gives the logs' visibility from
    /// the person mask).
    pub sensor: Option<Box<dyn Sensor>>,
}

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluatedEpisode {
    /// Its place in the episode order ([`PolicyEvaluation::source`]'s `i + k · n`).
    pub index: usize,
    /// The sum of its rewards.
    pub ret: f32,
    /// Its trajectory log.
    pub log: EpisodeLog,
}

/// Plays `ev` with `policy`; the episodes in the order they finished (sort by
/// [`EvaluatedEpisode::index`] for the episode order); `on_episode` is called after each.
pub fn evaluate_policy(
    policy: &Policy,
    ev: PolicyEvaluation<'_>,
    on_episode: &mut dyn FnMut(),
) -> Result<Vec<EvaluatedEpisode>> {
    if ev.episodes == 0 {
        return Ok(Vec::new());
    }
    let task = TaskConfig {
        record_log: true,
        ..ev.task.clone()
    };
    let n = ev.num_envs.clamp(1, ev.episodes);
    let venv = VecEnv::new(&task, n, ev.source, ev.seed, ev.sensor)?;
    let mut batch = Batch::new(venv, policy.config(), task.proximity.compass_sectors)?;
    let device = policy.initial_hidden(1)?.device().clone();
    let quotas = split_quotas(ev.episodes, n);
    let mut played = vec![0usize; n];
    let mut out = Vec::with_capacity(ev.episodes);
    let mut rng = ev.rng;
    play_episodes(
        &mut batch,
        policy,
        &quotas,
        ev.deterministic,
        &mut rng,
        &device,
        |venv: &mut VecEnv, i, f: task::FinishedEpisode| -> Result<()> {
            let log = venv
                .take_finished_log(i)
                .expect("record_log is on: every finished episode has its log");
            out.push(EvaluatedEpisode {
                index: i + played[i] * n,
                ret: f.ret,
                log,
            });
            played[i] += 1;
            on_episode();
            Ok(())
        },
    )?;
    Ok(out)
}
