//! Vectorised environments: `N` [`Env`]s stepped in parallel with rayon, auto-reset from an
//! [`EpisodeSource`], with an optional [`Sensor`] rendering every environment's view in one
//! batch after each step. The one vectorised environment of the workspace: training
//! (rewards, masks, returns, an exact [`VecEnv::restore`] for resuming) and evaluation
//! (deactivation once an environment has run its share, trajectory logs) both step it.
//!
//! Determinism: environment `i`'s episode number `c` is drawn with
//! [`episode_rng`]`(seed, first + i, c)` (`first` from its [`EnvRange`]), environments share
//! nothing mutable, so results are the same on any number of threads.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::Scene;

use crate::env::{Env, Observation, StepOutcome};
use crate::log::EpisodeLog;
use crate::metrics::EpisodeMetrics;
use crate::sensor::{Frame, SceneHandle, Sensor, View};
use crate::source::{EpisodeRequest, EpisodeSource, episode_rng};
use crate::{Result, TaskConfig, TaskError};

/// Where a [`VecEnv`]'s environments sit among all environments of a run: global indices
/// `first .. first + num_envs` out of `total` (DD-PPO ranks, and the overlapped rollout's two
/// groups, take disjoint ranges). Environment `first + i` draws its episodes from
/// `episode_rng(seed, first + i, count)` and asks the source for them with that index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvRange {
    /// Global index of the first environment.
    pub first: usize,
    /// Environments of the whole run.
    pub total: usize,
}

/// What restores one environment exactly: its episode number and the actions of the current
/// episode so far (replayed by [`VecEnv::restore`]; an environment is deterministic given
/// them), and the return so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvState {
    /// Episodes the environment has finished.
    pub episode_count: u64,
    /// Actions of its current episode.
    pub actions: Vec<[f32; 2]>,
    /// Sum of the current episode's rewards.
    pub ret: f32,
    /// Steps the environment has taken in the run, all episodes (0 in checkpoints written
    /// before it was recorded).
    #[serde(default)]
    pub steps: u64,
}

/// An episode that ended in the last step: its measures and its return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinishedEpisode {
    /// The episode's measures.
    pub metrics: EpisodeMetrics,
    /// Sum of the episode's rewards.
    pub ret: f32,
}

/// Seconds spent in the last [`VecEnv::step`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTiming {
    /// Stepping and resetting the environments.
    pub env_s: f64,
    /// The sensor's batched render.
    pub render_s: f64,
}

#[derive(Debug)]
struct Slot {
    env: Env,
    /// Global index (see [`EnvRange`]).
    index: usize,
    rng: ChaCha8Rng,
    episode_count: u64,
    outcome: StepOutcome,
    /// Actions of the current episode (for [`VecEnv::states`]).
    actions: Vec<[f32; 2]>,
    ret: f32,
    /// Steps taken in the run, all episodes.
    steps: u64,
    /// Reward and mask (1 − done) of the last step; 0 and 1 while inactive.
    reward: f32,
    mask: f32,
    active: bool,
    finished: Option<FinishedEpisode>,
    finished_log: Option<EpisodeLog>,
}

/// `N` environments stepped together.
pub struct VecEnv {
    slots: Vec<Slot>,
    source: Arc<dyn EpisodeSource>,
    seed: u64,
    total_envs: usize,
    sensor: Option<Box<dyn Sensor>>,
    /// Scenes registered with the sensor, by `Arc` address (the `Arc` kept alive here).
    handles: HashMap<usize, (Arc<Scene>, SceneHandle)>,
    frames: Vec<Frame>,
}

impl std::fmt::Debug for VecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv")
            .field("num_envs", &self.slots.len())
            .field("seed", &self.seed)
            .field("sensor", &self.sensor.is_some())
            .finish()
    }
}

impl VecEnv {
    /// `num_envs` environments, each reset to its first episode from `source`. With a
    /// sensor, the first frames are rendered too.
    pub fn new(
        cfg: &TaskConfig,
        num_envs: usize,
        source: Arc<dyn EpisodeSource>,
        seed: u64,
        sensor: Option<Box<dyn Sensor>>,
    ) -> Result<Self> {
        let fresh = EnvState {
            episode_count: 0,
            actions: Vec::new(),
            ret: 0.0,
            steps: 0,
        };
        let range = EnvRange {
            first: 0,
            total: num_envs,
        };
        Self::restore(cfg, &vec![fresh; num_envs], source, seed, range, sensor)
    }

    /// Environments at the given states (one per environment, global indices from `range`):
    /// each one's episode `episode_count` drawn from the source and replayed through
    /// `actions`. A replay that ends its episode early is [`TaskError::Replay`].
    pub fn restore(
        cfg: &TaskConfig,
        states: &[EnvState],
        source: Arc<dyn EpisodeSource>,
        seed: u64,
        range: EnvRange,
        sensor: Option<Box<dyn Sensor>>,
    ) -> Result<Self> {
        cfg.validate()?;
        if states.is_empty() {
            return Err(TaskError::Config("num_envs must be > 0".into()));
        }
        let slots = states
            .par_iter()
            .enumerate()
            .map(|(i, st)| {
                let index = range.first + i;
                let mut rng = episode_rng(seed, index, st.episode_count);
                // the episode was drawn before its actions were taken
                let drawn_at = st.steps.saturating_sub(st.actions.len() as u64);
                let req = EpisodeRequest {
                    env_index: index,
                    num_envs: range.total,
                    episode_count: st.episode_count,
                    env_steps: drawn_at * range.total as u64,
                };
                let ep = source.episode(&req, &mut rng)?;
                let mut env = Env::new(cfg.clone(), ep.scene, ep.spec)?;
                for (k, a) in st.actions.iter().enumerate() {
                    if env.step(*a)?.done {
                        return Err(TaskError::Replay {
                            env: i,
                            step: k + 1,
                            actions: st.actions.len(),
                        });
                    }
                }
                Ok(Slot {
                    outcome: *env.last_outcome(),
                    env,
                    index,
                    rng,
                    episode_count: st.episode_count,
                    actions: st.actions.clone(),
                    ret: st.ret,
                    steps: st.steps.max(st.actions.len() as u64),
                    reward: 0.0,
                    mask: 1.0,
                    active: true,
                    finished: None,
                    finished_log: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frames = match &sensor {
            Some(s) => vec![Frame::new(s.camera()); slots.len()],
            None => Vec::new(),
        };
        let mut v = Self {
            slots,
            source,
            seed,
            total_envs: range.total,
            sensor,
            handles: HashMap::new(),
            frames,
        };
        v.render()?;
        Ok(v)
    }

    /// Every environment's state, in order (what [`VecEnv::restore`] takes).
    pub fn states(&self) -> Vec<EnvState> {
        self.slots
            .iter()
            .map(|s| EnvState {
                episode_count: s.episode_count,
                actions: s.actions.clone(),
                ret: s.ret,
                steps: s.steps,
            })
            .collect()
    }

    /// Stops stepping environment `i` (an evaluation: it has run its share of episodes); its
    /// reward reads 0 and its mask 1 from the next step on.
    pub fn deactivate(&mut self, i: usize) {
        self.slots[i].active = false;
    }

    /// Whether environment `i` is still stepped.
    pub fn is_active(&self, i: usize) -> bool {
        self.slots[i].active
    }

    /// Whether any environment is still stepped.
    pub fn any_active(&self) -> bool {
        self.slots.iter().any(|s| s.active)
    }

    /// Steps every active environment with its action (one per environment). An environment
    /// whose episode ends is reset to its next episode at once: its `outcome` is the final
    /// step's, its `observation` (and frame) the new episode's first, and `finished` holds the
    /// ended episode's measures until the next step. Every view is rendered afterwards.
    ///
    /// Runs on the current rayon pool. Called from outside a pool, every step is handed to the
    /// pool and waited for (a wake-up and a blocking wait, ~7% of a 64-env step in
    /// `benches/step.rs`); drive a training loop from inside `pool.install` instead.
    pub fn step(&mut self, actions: &[[f32; 2]]) -> Result<StepTiming> {
        let n = self.slots.len();
        if actions.len() != n {
            return Err(TaskError::ActionCount {
                got: actions.len(),
                expected: n,
            });
        }
        let t0 = Instant::now();
        let source = &*self.source;
        let (seed, total) = (self.seed, self.total_envs);
        self.slots
            .par_iter_mut()
            .zip(actions.par_iter())
            .try_for_each(|(slot, a)| slot.step(total, *a, source, seed))?;
        let t1 = Instant::now();
        self.render()?;
        Ok(StepTiming {
            env_s: (t1 - t0).as_secs_f64(),
            render_s: t1.elapsed().as_secs_f64(),
        })
    }

    /// Writes the last step's rewards and masks (1 − done; an inactive environment reads
    /// reward 0, mask 1), one per environment.
    pub fn rewards_and_masks(&self, rewards: &mut [f32], masks: &mut [f32]) {
        for ((s, r), m) in self.slots.iter().zip(rewards).zip(masks) {
            (*r, *m) = (s.reward, s.mask);
        }
    }

    /// The sensor's camera, when a sensor is set (the frames' size and depth range).
    pub fn camera(&self) -> Option<&crate::sensor::CameraConfig> {
        self.sensor.as_ref().map(|s| s.camera())
    }

    fn render(&mut self) -> Result<()> {
        let Some(sensor) = self.sensor.as_mut() else {
            return Ok(());
        };
        for slot in &self.slots {
            let scene = slot.env.scene();
            let key = Arc::as_ptr(scene) as usize;
            if let std::collections::hash_map::Entry::Vacant(e) = self.handles.entry(key) {
                let h = sensor.add_scene(&scene.mesh)?;
                e.insert((scene.clone(), h));
            }
        }
        let views: Vec<View<'_>> = self
            .slots
            .iter()
            .map(|s| View {
                scene: self.handles[&(Arc::as_ptr(s.env.scene()) as usize)].1,
                agent: s.env.pose(),
                people: s.env.people(),
            })
            .collect();
        sensor.render(&views, &mut self.frames)?;
        drop(views);
        for (slot, frame) in self.slots.iter_mut().zip(&self.frames) {
            slot.env.set_visibility_from_mask(&frame.mask);
        }
        Ok(())
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Environment `i`.
    pub fn env(&self, i: usize) -> &Env {
        &self.slots[i].env
    }

    /// All environments, in order.
    pub fn envs(&self) -> impl ExactSizeIterator<Item = &Env> + '_ {
        self.slots.iter().map(|s| &s.env)
    }

    /// Environment `i`'s current observation.
    pub fn observation(&self, i: usize) -> &Observation {
        self.slots[i].env.observation()
    }

    /// Reward, done and info of environment `i`'s last step.
    pub fn outcome(&self, i: usize) -> &StepOutcome {
        &self.slots[i].outcome
    }

    /// Measures of the episode environment `i` finished in the last step, if any.
    pub fn finished(&self, i: usize) -> Option<&EpisodeMetrics> {
        self.slots[i].finished.as_ref().map(|f| &f.metrics)
    }

    /// The episodes that ended in the last step, with their returns: `(env, episode)`.
    pub fn finished_episodes(&self) -> impl Iterator<Item = (usize, &FinishedEpisode)> + '_ {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.finished.as_ref().map(|f| (i, f)))
    }

    /// Takes the trajectory log of the episode environment `i` finished in the last step
    /// (when `record_log` is on).
    pub fn take_finished_log(&mut self, i: usize) -> Option<EpisodeLog> {
        self.slots[i].finished_log.take()
    }

    /// Episodes environment `i` has finished.
    pub fn episode_count(&self, i: usize) -> u64 {
        self.slots[i].episode_count
    }

    /// The frames of the current observations (one per environment), when a sensor is set.
    pub fn frames(&self) -> Option<&[Frame]> {
        self.sensor.as_ref().map(|_| self.frames.as_slice())
    }

    /// Environment `i`'s RNG (for agents acting in it: deterministic per environment).
    pub fn rng_mut(&mut self, i: usize) -> &mut ChaCha8Rng {
        &mut self.slots[i].rng
    }
}

impl Slot {
    fn step(
        &mut self,
        total: usize,
        action: [f32; 2],
        source: &dyn EpisodeSource,
        seed: u64,
    ) -> Result<()> {
        self.finished = None;
        self.finished_log = None;
        if !self.active {
            (self.reward, self.mask) = (0.0, 1.0);
            return Ok(());
        }
        self.outcome = self.env.step(action)?;
        self.reward = self.outcome.reward;
        self.ret += self.outcome.reward;
        self.actions.push(action);
        self.steps += 1;
        self.mask = if self.outcome.done { 0.0 } else { 1.0 };
        if self.outcome.done {
            self.finished = Some(FinishedEpisode {
                metrics: self.env.metrics(),
                ret: self.ret,
            });
            self.finished_log = self.env.take_log();
            self.episode_count += 1;
            self.actions.clear();
            self.ret = 0.0;
            self.rng = episode_rng(seed, self.index, self.episode_count);
            let req = EpisodeRequest {
                env_index: self.index,
                num_envs: total,
                episode_count: self.episode_count,
                env_steps: self.steps * total as u64,
            };
            let ep = source.episode(&req, &mut self.rng)?;
            self.env.reset_to(ep.scene, ep.spec)?;
        }
        Ok(())
    }
}
