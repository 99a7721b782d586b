//! The run loop: rollouts, PPO updates, metrics, checkpoints, resume; its setup
//! ([`setup`]) and its evaluations ([`eval`]) in their own modules.

mod eval;
mod setup;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use candle_core::Device;
use indicatif::ProgressBar;
use ppo::{Adam, Communicator, RngState, RolloutStorage, SingleProcess, UpdateStats};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use runtime::checkpoint::{RankMeta, RunMeta, rank_file};
use runtime::{CHECKPOINT_FORMAT, TrainConfig, params_hash};

pub use eval::{EvalPlan, evaluate, evaluate_logged};
use eval::{read_before, stats_row};

use crate::metrics::{EpisodeMeans, MetricsLog, Row, Window, plot_curve};
use crate::model::PolicyAdapter;
use crate::rollout::{Acting, Collector, Preemption, RolloutTiming};
use crate::{Result, TrainError};

/// How to run [`train`] (everything that is not the experiment itself).
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The run folder (`runs/NAME`).
    pub run_dir: PathBuf,
    /// Continue from the run folder's newest checkpoint that verifies.
    pub resume: bool,
    /// Start again over an existing run folder (without `resume`): its metrics, evaluation log,
    /// curve and checkpoints are removed first. Without it such a folder is refused.
    pub overwrite: bool,
    /// Stop after this many updates in this call (a checkpoint is written), e.g. for tests.
    pub max_updates: Option<u64>,
    /// Draw the progress bar (rank 0, when stderr is a terminal).
    pub progress: bool,
    /// Set (by the Ctrl-C / SIGTERM handler) to stop after the update in progress with a
    /// checkpoint.
    pub stop: Arc<AtomicBool>,
    /// DD-PPO: after every update, check that all ranks hold bit-identical parameters.
    pub check_sync: bool,
    /// Print nothing but errors.
    pub quiet: bool,
}

impl TrainOptions {
    pub fn new(run_dir: impl Into<PathBuf>) -> Self {
        Self {
            run_dir: run_dir.into(),
            resume: false,
            overwrite: false,
            max_updates: None,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            check_sync: false,
            quiet: false,
        }
    }
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    pub run_dir: PathBuf,
    pub updates: u64,
    pub env_steps: u64,
    /// Wall time of this call, seconds.
    pub wall_s: f64,
    /// Environment steps per second over this call (all ranks).
    pub steps_per_s: f64,
    pub last_checkpoint: Option<PathBuf>,
    pub stopped_by_signal: bool,
    /// Hash of the final parameters' bits.
    pub params_hash: u64,
    pub eval_start: Option<EpisodeMeans>,
    pub eval_end: Option<EpisodeMeans>,
    pub world_size: usize,
}

/// Trains with `cfg` in `opts.run_dir`. Under `mpirun` with the `distributed` feature each
/// rank runs this with its own environments; rank 0 writes logs and checkpoints.
pub fn train(cfg: &TrainConfig, opts: &TrainOptions) -> Result<TrainSummary> {
    #[cfg(feature = "distributed")]
    {
        let launched = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"]
            .iter()
            .any(|v| std::env::var_os(v).is_some());
        if launched {
            let mut comm = ppo::MpiCommunicator::init()?;
            return train_with(cfg, opts, &mut comm);
        }
    }
    train_with(cfg, opts, &mut SingleProcess)
}

/// Every rank's parameters equal rank 0's, bit for bit (collective).
fn check_in_sync(comm: &mut impl Communicator, adapter: &PolicyAdapter) -> Result<u64> {
    let vars = ppo::ActorCritic::named_vars(adapter);
    let mine = ppo::flat_params(&vars)?;
    let mut root = mine.clone();
    comm.broadcast_f32(&mut root, 0)?;
    let differ = mine
        .iter()
        .zip(&root)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    let mut flag = [differ as f64];
    comm.allreduce_sum_f64(&mut flag)?;
    if flag[0] > 0.0 {
        return Err(TrainError::Distributed(format!(
            "parameters differ between ranks ({} values differ on rank {})",
            differ,
            comm.rank()
        )));
    }
    Ok(params_hash(&vars)?)
}

/// One training run in progress: everything that lives from one update to the next. Built
/// by [`Run::setup`]; [`Run::update_once`] collects a rollout and updates the policy,
/// [`Run::metrics_row`] turns what it measured into a `metrics.jsonl` row, [`Run::save`]
/// writes a checkpoint.
struct Run<'a> {
    cfg: &'a TrainConfig,
    opts: &'a TrainOptions,
    rank: usize,
    world: usize,
    root: bool,
    pb: ProgressBar,
    ckpt_dir: PathBuf,
    dev: Device,
    adapter: PolicyAdapter,
    opt: Adam,
    storage: RolloutStorage,
    collector: Collector,
    rng_act: ChaCha8Rng,
    rng_update: ChaCha8Rng,
    window: Window,
    log: Option<MetricsLog>,
    /// Environments of this rank.
    n: usize,
    update: u64,
    env_steps: u64,
    /// Training wall time before this call (a resumed run's), seconds.
    wall_before: f64,
    /// Start of this call's update loop.
    t_loop: Instant,
    resume_from: Option<PathBuf>,
    last_ckpt: Option<PathBuf>,
}

/// What one [`Run::update_once`] measured.
struct UpdateReport {
    lr: f64,
    stats: UpdateStats,
    timing: RolloutTiming,
    /// Seconds of the PPO update.
    time_update_s: f64,
    /// Seconds of the whole update (rollout included).
    time_total_s: f64,
    /// Environment steps of this update, all ranks.
    steps: f64,
    /// Some rank was asked to stop.
    stop: bool,
    /// The parameters' hash when the DD-PPO sync check ran.
    sync_hash: Option<u64>,
}

/// Prints `s` when `loud`, beside the progress bar (a hidden bar, stderr not a terminal, e.g.
/// under nohup, drops `println`).
fn say_on(pb: &ProgressBar, loud: bool, s: String) {
    if loud {
        if pb.is_hidden() {
            println!("{s}");
        } else {
            pb.println(s);
        }
    }
}

impl<'a> Run<'a> {
    fn say(&self, s: String) {
        say_on(&self.pb, self.root && !self.opts.quiet, s);
    }

    /// Training wall time so far (this call's loop and the resumed run's), seconds.
    fn wall_s(&self) -> f64 {
        self.wall_before + self.t_loop.elapsed().as_secs_f64()
    }

    fn last_good(&self) -> String {
        self.last_ckpt.as_ref().map_or_else(
            || "none (no checkpoint written yet)".to_string(),
            |p| p.display().to_string(),
        )
    }

    /// One update: a rollout (rollout.rs), the bootstrap values, returns, the PPO update, the
    /// finiteness checks and the step count over all ranks.
    fn update_once<C: Communicator>(&mut self, comm: &mut C) -> Result<UpdateReport> {
        let t_upd = Instant::now();
        // imitation's warm-up: the teacher drives this rollout and the update clones it
        let cloning = self.cfg.imitation.teacher_drives(self.env_steps);
        let (next_value, tm) = self.collect_rollout(comm, cloning)?;
        let t0 = Instant::now();
        let (lr, stats) = self.learn(comm, &next_value, cloning)?;
        self.check_parameters()?;
        let samples_local = self.storage.step() * self.n;
        self.storage.after_update();
        let time_update_s = t0.elapsed().as_secs_f64();
        let mut sums = [
            samples_local as f64,
            f64::from(u8::from(self.opts.stop.load(Ordering::SeqCst))),
        ];
        comm.allreduce_sum_f64(&mut sums)?;
        self.env_steps += sums[0] as u64;
        self.update += 1;
        let sync_hash = if self.opts.check_sync {
            Some(check_in_sync(comm, &self.adapter)?)
        } else {
            None
        };
        Ok(UpdateReport {
            lr,
            stats,
            timing: tm,
            time_update_s,
            time_total_s: t_upd.elapsed().as_secs_f64(),
            steps: sums[0],
            stop: sums[1] > 0.0,
            sync_hash,
        })
    }

    /// One rollout into the storage (the teacher drives it when `cloning`): the bootstrap
    /// values and the rollout's timing.
    fn collect_rollout<C: Communicator>(
        &mut self,
        comm: &mut C,
        cloning: bool,
    ) -> Result<(Vec<f32>, RolloutTiming)> {
        let cfg = self.cfg;
        self.collector
            .set_teacher_drives(cloning.then_some(cfg.imitation.warmup_noise_std));
        let out = self.collector.collect(
            Acting {
                policy: &self.adapter.policy,
                dev: &self.dev,
            },
            &mut self.storage,
            &mut self.rng_act,
            Preemption {
                comm,
                cfg: &cfg.ppo,
            },
            &mut self.window,
        )?;
        comm.finish_rollout()?;
        Ok(out)
    }

    /// The returns from `next_value`, then the update of this step of the schedule (behaviour
    /// cloning when `cloning`, else PPO): its learning rate and statistics.
    fn learn<C: Communicator>(
        &mut self,
        comm: &mut C,
        next_value: &[f32],
        cloning: bool,
    ) -> Result<(f64, UpdateStats)> {
        let cfg = self.cfg;
        self.storage.compute_returns(next_value, &cfg.ppo)?;
        let progress = self.env_steps as f64 / cfg.total_steps as f64;
        let (lr, clip) = cfg.ppo.schedule(progress);
        self.adapter
            .set_imitation_coef(cfg.imitation.coef_at(self.env_steps));
        let mut pcfg = ppo::PpoConfig {
            clip_param: clip,
            ..cfg.ppo.clone()
        };
        let im = &cfg.imitation;
        if cloning && im.warmup_num_mini_batch > 0 {
            // at most one minibatch per environment (the quickstart's 8 on fewer environments)
            pcfg.num_mini_batch = im.warmup_num_mini_batch.min(cfg.num_envs);
        }
        self.opt.set_lr(if cloning && im.warmup_lr > 0.0 {
            im.warmup_lr
        } else {
            lr
        });
        let objective = if cloning {
            ppo::Objective::Imitation
        } else {
            ppo::Objective::Ppo
        };
        let result = if self.world == 1 {
            // On one process the update runs on a rayon worker: the fused ops' parallel loops
            // and the GEMMs then start on the calling worker instead of waking two sleeping
            // ones from outside the pool (quickstart PPO pass 173–204 ms vs 187–218 ms, 2
            // threads, docs/bench/policy.md). With one rank the allreduce is the identity, so
            // `SingleProcess` stands in for `comm` (whose MPI handle must stay on this thread).
            let (adapter, opt, storage, rng) = (
                &self.adapter,
                &mut self.opt,
                &self.storage,
                &mut self.rng_update,
            );
            rayon::scope(|_| {
                ppo::update_with(
                    adapter,
                    opt,
                    storage,
                    &pcfg,
                    &mut SingleProcess,
                    rng,
                    objective,
                )
            })
        } else {
            ppo::update_with(
                &self.adapter,
                &mut self.opt,
                &self.storage,
                &pcfg,
                comm,
                &mut self.rng_update,
                objective,
            )
        };
        match result {
            Ok(s) => Ok((lr, s)),
            Err(ppo::PpoError::NonFinite { what }) => {
                self.pb.abandon();
                Err(TrainError::NonFinite {
                    what,
                    update: self.update + 1,
                    last_good: self.last_good(),
                })
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Every parameter is finite after the update (else the run stops, naming the last good
    /// checkpoint).
    fn check_parameters(&self) -> Result<()> {
        for (name, v) in &self.opt.vars().to_vec() {
            let s = v.as_tensor().sqr()?.sum_all()?.to_scalar::<f32>()?;
            if !s.is_finite() {
                self.pb.abandon();
                return Err(TrainError::NonFinite {
                    what: format!("parameter {name}"),
                    update: self.update + 1,
                    last_good: self.last_good(),
                });
            }
        }
        Ok(())
    }

    /// The `metrics.jsonl` / `metrics.csv` row of an update (rank 0's episodes).
    fn metrics_row(&self, r: &UpdateReport) -> Row {
        let (stats, tm) = (&r.stats, &r.timing);
        let mut row: Row = vec![
            ("update".into(), self.update as f64),
            ("env_steps".into(), self.env_steps as f64),
            ("steps_per_s".into(), r.steps / r.time_total_s),
            ("wall_s".into(), self.wall_s()),
            ("lr".into(), r.lr),
        ];
        row.extend(stats_row("", &self.window.stats()));
        row.extend([
            ("total_loss".into(), f64::from(stats.total_loss)),
            ("value_loss".into(), f64::from(stats.value_loss)),
            ("action_loss".into(), f64::from(stats.action_loss)),
            ("entropy".into(), f64::from(stats.entropy)),
            ("aux_loss".into(), f64::from(stats.aux_loss)),
        ]);
        row.extend(
            stats
                .aux_terms
                .iter()
                .map(|(k, v)| (format!("aux_{k}"), f64::from(*v))),
        );
        row.extend([
            ("grad_norm".into(), f64::from(stats.grad_norm)),
            ("clip_frac".into(), f64::from(stats.clip_frac)),
            ("approx_kl".into(), f64::from(stats.approx_kl)),
            ("time_render_s".into(), tm.render),
            ("time_env_s".into(), tm.env),
            ("time_inference_s".into(), tm.inference),
            ("time_update_s".into(), r.time_update_s),
            ("time_rollout_s".into(), tm.wall),
            ("time_total_s".into(), r.time_total_s),
        ]);
        row
    }

    /// The progress bar's message and, every `log_interval` updates, the console line.
    fn report(&self, r: &UpdateReport) {
        let ws = self.window.stats();
        let (update, env_steps) = (self.update, self.env_steps);
        self.pb.set_position(env_steps.min(self.cfg.total_steps));
        self.pb.set_message(format!(
            "succ {:.2} coll {:.2} ({} eps) upd {update}",
            ws.success, ws.human_collision, ws.episodes
        ));
        if update.is_multiple_of(self.cfg.log_interval) || self.opts.check_sync {
            let (stats, tm) = (&r.stats, &r.timing);
            let tot = tm.wall + r.time_update_s;
            let pc = |x: f64| 100.0 * x / tot.max(1e-9);
            self.say(format!(
                "update {update} | {env_steps}/{} steps | {:.0} steps/s | success {:.3} spl {:.3} coll {:.3} ret {:.2} ({} eps) | v {:.3} pi {:.4} ent {:.3} aux {:.4} | rollout {:.0}% (render {:.0}% env {:.0}% inf {:.0}%) upd {:.0}%{}",
                self.cfg.total_steps,
                r.steps / r.time_total_s,
                ws.success,
                ws.spl,
                ws.human_collision,
                ws.ret,
                ws.episodes,
                stats.value_loss,
                stats.action_loss,
                stats.entropy,
                stats.aux_loss,
                pc(tm.wall),
                pc(tm.render),
                pc(tm.env),
                pc(tm.inference),
                pc(r.time_update_s),
                r.sync_hash.map_or(String::new(), |h| format!(
                    " | params in sync on {} ranks, hash {h:016x}",
                    self.world
                )),
            ));
        }
    }

    /// Writes the checkpoint of the current update: every rank its rank file, then (after a
    /// barrier) rank 0 the main file, the `latest` pointer, and prunes old ones.
    fn save<C: Communicator>(&mut self, comm: &mut C) -> Result<()> {
        let cfg = self.cfg;
        let (main_path, stem) = runtime::checkpoint::main_file(&self.ckpt_dir, self.update);
        let rmeta = RankMeta {
            format: CHECKPOINT_FORMAT.into(),
            update: self.update,
            rank: self.rank,
            rng_act: RngState::capture(&self.rng_act),
            rng_update: RngState::capture(&self.rng_update),
            rng_aux: self.adapter.rng_state(),
            envs: self.collector.states(),
            window: self.window.clone(),
        };
        std::fs::create_dir_all(&self.ckpt_dir).map_err(TrainError::io(&self.ckpt_dir, ""))?;
        runtime::checkpoint::save_rank(
            &rank_file(&main_path, self.rank),
            &self.storage.carry_tensors(&Device::Cpu)?,
            &rmeta,
        )?;
        let mut barrier = [0.0f64];
        comm.allreduce_sum_f64(&mut barrier)?;
        if self.root {
            let vars = ppo::ActorCritic::named_vars(&self.adapter);
            let meta = RunMeta {
                format: CHECKPOINT_FORMAT.into(),
                update: self.update,
                env_steps: self.env_steps,
                wall_s: self.wall_s(),
                world_size: self.world,
                params_hash: params_hash(&vars)?,
                config: cfg.to_toml()?,
            };
            runtime::checkpoint::save_main(&main_path, &vars, &self.opt, &meta)?;
            runtime::checkpoint::write_latest(&self.ckpt_dir, &stem)?;
            if cfg.keep_checkpoints > 0 {
                runtime::checkpoint::prune(&self.ckpt_dir, cfg.keep_checkpoints)?;
            }
        }
        self.last_ckpt = Some(main_path);
        Ok(())
    }
}

/// The run: [`Run::setup`], the evaluation of the untrained policy, updates until the step
/// budget (or `max_updates`, or a stop signal) with metrics and checkpoints, a last
/// checkpoint, the evaluation of the trained policy, the learning curve.
fn train_with<C: Communicator>(
    cfg: &TrainConfig,
    opts: &TrainOptions,
    comm: &mut C,
) -> Result<TrainSummary> {
    let t_start = Instant::now();
    let mut run = Run::setup(cfg, opts, comm)?;
    let run_dir = &opts.run_dir;
    let eval_start =
        if run.root && cfg.eval.episodes > 0 && cfg.eval.at_start && run.resume_from.is_none() {
            Some(run.evaluate_now("start", "untrained")?)
        } else {
            None
        };
    run.log_eval(eval_start.as_ref())?;

    run.t_loop = Instant::now();
    let steps_at_start = run.env_steps;
    run.pb.set_position(run.env_steps.min(cfg.total_steps));
    let mut updates_here = 0u64;
    let mut stopped = false;
    let mut saved_at = run.resume_from.as_ref().map(|_| run.update);
    while run.env_steps < cfg.total_steps && opts.max_updates.is_none_or(|m| updates_here < m) {
        let r = run.update_once(comm)?;
        updates_here += 1;
        if run.log.is_some() {
            let row = run.metrics_row(&r);
            if let Some(log) = run.log.as_mut() {
                log.write(&row)?;
            }
        }
        run.report(&r);
        stopped = r.stop;
        let due = cfg.checkpoint_interval > 0 && run.update.is_multiple_of(cfg.checkpoint_interval);
        if due || stopped {
            run.save(comm)?;
            saved_at = Some(run.update);
        }
        if stopped {
            run.say(format!(
                "stopped by Ctrl-C or SIGTERM after update {}; checkpoint written",
                run.update
            ));
            break;
        }
    }
    if saved_at != Some(run.update) {
        run.save(comm)?;
    }
    run.pb.finish_and_clear();
    let loop_s = run.t_loop.elapsed().as_secs_f64();
    let steps_per_s = (run.env_steps - steps_at_start) as f64 / loop_s.max(1e-9);
    let hash = params_hash(&ppo::ActorCritic::named_vars(&run.adapter))?;
    let finished = run.env_steps >= cfg.total_steps;
    let eval_end = if run.root && finished && !stopped && cfg.eval.episodes > 0 && cfg.eval.at_end {
        Some(run.evaluate_now("end", "trained")?)
    } else {
        None
    };
    run.log_eval(eval_end.as_ref())?;
    if run.root {
        let png = run_dir.join("curve.png");
        if let Err(e) = plot_curve(&run_dir.join("metrics.jsonl"), &png, read_before(run_dir)) {
            run.say(format!("warning: {e}"));
        }
        run.say(format!(
            "done: {updates_here} updates, {} steps in {:.0} s ({steps_per_s:.0} steps/s); run folder {}",
            run.env_steps - steps_at_start,
            loop_s,
            run_dir.display()
        ));
    }
    Ok(TrainSummary {
        run_dir: run_dir.clone(),
        updates: run.update,
        env_steps: run.env_steps,
        wall_s: t_start.elapsed().as_secs_f64(),
        steps_per_s,
        last_checkpoint: run.last_ckpt,
        stopped_by_signal: stopped,
        params_hash: hash,
        eval_start,
        eval_end,
        world_size: run.world,
    })
}
