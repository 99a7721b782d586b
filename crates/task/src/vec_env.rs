//! Vectorised environments: `N` [`Env`]s stepped in parallel with rayon, auto-reset from an
//! [`EpisodeSource`], with an optional [`Sensor`] rendering every environment's view in one
//! batch after each step.
//!
//! Determinism: environment `i`'s episode number `c` is drawn with
//! [`episode_rng`]`(seed, i, c)`, environments share nothing mutable, so results are the
//! same on any number of threads.

use std::collections::HashMap;
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::Scene;

use crate::env::{Env, Observation, StepOutcome};
use crate::log::EpisodeLog;
use crate::metrics::EpisodeMetrics;
use crate::sensor::{Frame, SceneHandle, Sensor, View};
use crate::source::{EpisodeRequest, EpisodeSource, episode_rng};
use crate::{Result, TaskConfig, TaskError};

#[derive(Debug)]
struct Slot {
    env: Env,
    rng: ChaCha8Rng,
    episode_count: u64,
    outcome: StepOutcome,
    finished: Option<EpisodeMetrics>,
    finished_log: Option<EpisodeLog>,
}

/// `N` environments stepped together.
pub struct VecEnv {
    slots: Vec<Slot>,
    source: Arc<dyn EpisodeSource>,
    seed: u64,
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
        cfg.validate()?;
        if num_envs == 0 {
            return Err(TaskError::Config("num_envs must be > 0".into()));
        }
        let slots = (0..num_envs)
            .into_par_iter()
            .map(|i| {
                let mut rng = episode_rng(seed, i, 0);
                let req = EpisodeRequest {
                    env_index: i,
                    num_envs,
                    episode_count: 0,
                };
                let ep = source.episode(&req, &mut rng)?;
                let env = Env::new(cfg.clone(), ep.scene, ep.spec)?;
                Ok(Slot {
                    outcome: *env.last_outcome(),
                    env,
                    rng,
                    episode_count: 0,
                    finished: None,
                    finished_log: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frames = match &sensor {
            Some(s) => vec![Frame::new(s.camera()); num_envs],
            None => Vec::new(),
        };
        let mut v = Self {
            slots,
            source,
            seed,
            sensor,
            handles: HashMap::new(),
            frames,
        };
        v.render()?;
        Ok(v)
    }

    /// Steps every environment with its action (one per environment). An environment whose
    /// episode ends is reset to its next episode at once: its `outcome` is the final step's,
    /// its `observation` (and frame) the new episode's first, and `finished` holds the ended
    /// episode's measures until the next step.
    ///
    /// Runs on the current rayon pool. Called from outside a pool, every step is handed to the
    /// pool and waited for (a wake-up and a blocking wait, ~7% of a 64-env step in
    /// `benches/step.rs`); drive a training loop from inside `pool.install` instead.
    pub fn step(&mut self, actions: &[[f32; 2]]) -> Result<()> {
        let n = self.slots.len();
        if actions.len() != n {
            return Err(TaskError::ActionCount {
                got: actions.len(),
                expected: n,
            });
        }
        let source = &*self.source;
        let seed = self.seed;
        self.slots
            .par_iter_mut()
            .zip(actions.par_iter())
            .enumerate()
            .try_for_each(|(i, (slot, a))| slot.step(i, n, *a, source, seed))?;
        self.render()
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
        self.slots[i].finished.as_ref()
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
        i: usize,
        num_envs: usize,
        action: [f32; 2],
        source: &dyn EpisodeSource,
        seed: u64,
    ) -> Result<()> {
        self.finished = None;
        self.finished_log = None;
        self.outcome = self.env.step(action)?;
        if self.outcome.done {
            self.finished = Some(self.env.metrics());
            self.finished_log = self.env.take_log();
            self.episode_count += 1;
            self.rng = episode_rng(seed, i, self.episode_count);
            let req = EpisodeRequest {
                env_index: i,
                num_envs,
                episode_count: self.episode_count,
            };
            let ep = source.episode(&req, &mut self.rng)?;
            self.env.reset_to(ep.scene, ep.spec)?;
        }
        Ok(())
    }
}
