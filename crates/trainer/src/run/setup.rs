//! [`Run::setup`], everything before the first update, in its steps: the run folder (resume,
//! overwrite), the training split, the learner (policy, optimizer, random streams), the
//! rollout storage and the rollout groups' environments, restored exactly on resume.

use std::sync::Arc;
use std::time::Instant;

use candle_core::Device;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ppo::{Adam, AdamConfig, Communicator, RolloutStorage, StorageSpec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use runtime::checkpoint::{Resumable, rank_file};
use runtime::{Batch, SampledEpisodes, TrainConfig, build_policy, load_dataset};
use task::{EnvRange, VecEnv};

use super::{Run, TrainOptions, say_on};
use crate::metrics::{MetricsLog, Window};
use crate::model::PolicyAdapter;
use crate::rollout::{Collector, group_ranges};
use crate::{Result, TrainError};

impl<'a> Run<'a> {
    /// Everything before the first update: the run folder (resume, overwrite), data, sensors,
    /// policy, optimizer, rollout storage and environments, restored exactly on resume.
    pub(super) fn setup<C: Communicator>(
        cfg: &'a TrainConfig,
        opts: &'a TrainOptions,
        comm: &mut C,
    ) -> Result<Self> {
        cfg.validate()?;
        let (rank, world) = (comm.rank(), comm.world_size());
        let root = comm.is_root();
        let pb = progress_bar(cfg, opts, root);
        let say = |s: String| say_on(&pb, root && !opts.quiet, s);
        // a data-parallel run gives candle one thread (runtime::set_compute_threads), so rayon's
        // default pool size, read from the same variable, would be 1: size it here
        let pool = match cfg.threads {
            0 if cfg.ppo.data_parallel > 1 => {
                std::thread::available_parallelism().map_or(1, usize::from)
            }
            n => n,
        };
        if pool > 0 {
            // fails harmlessly when the global pool already exists (second run in one process)
            let _ = rayon::ThreadPoolBuilder::new()
                .num_threads(pool)
                .build_global();
        }
        let resume = open_run_folder(cfg, opts, (rank, world, root), &say)?;
        let resume_from = resume.as_ref().map(|r| r.path.clone());
        let data = training_split(cfg, root && !opts.quiet, &say)?;
        let mut learner = Learner::new(cfg, rank, comm, &say)?;
        let n = cfg.num_envs;
        let (nb, hs) = (learner.adapter.policy.num_beliefs(), cfg.policy.hidden);
        let mut storage = rollout_storage(cfg, nb, hs)?;
        let envs = RolloutEnvs {
            cfg,
            source: Arc::new(data),
            // one environment pool (and sensor) per rollout group (rollout.rs: two groups
            // overlap stepping and rendering with inference)
            ranges: group_ranges(n, cfg.overlap_rollout),
            rank,
            world,
        };
        let sensors = rollout_sensors(cfg, &envs.ranges, &say)?;
        let (mut collector, start) = match resume {
            Some(r) => {
                let (states, start) = learner.restore(r, rank, n, &mut storage, &say)?;
                let collector =
                    Collector::new(envs.batches(&states, sensors)?, cfg.overlap_rollout, nb, hs)?;
                (collector, start)
            }
            None => {
                let fresh = task::EnvState {
                    episode_count: 0,
                    actions: Vec::new(),
                    ret: 0.0,
                    steps: 0,
                };
                let pools = envs.batches(&vec![fresh; n], sensors)?;
                let mut collector = Collector::new(pools, cfg.overlap_rollout, nb, hs)?;
                let (o, a) = collector.first_rows();
                storage.set_first(&o, &a, &vec![0.0; nb * n * hs])?;
                (collector, Start::fresh(cfg))
            }
        };
        collector.set_timeout_bootstrap(cfg.ppo.bootstrap_timeouts.then_some(cfg.ppo.gamma));
        let log = if root {
            Some(MetricsLog::open(
                &opts.run_dir,
                resume_from.as_ref().map(|_| start.update),
            )?)
        } else {
            None
        };
        Ok(Self {
            cfg,
            opts,
            rank,
            world,
            root,
            pb,
            ckpt_dir: opts.run_dir.join("checkpoints"),
            dev: learner.dev,
            adapter: learner.adapter,
            opt: learner.opt,
            storage,
            collector,
            rng_act: learner.rng_act,
            rng_update: learner.rng_update,
            window: start.window,
            log,
            n,
            update: start.update,
            env_steps: start.env_steps,
            wall_before: start.wall_before,
            t_loop: Instant::now(),
            last_ckpt: resume_from.clone(),
            resume_from,
        })
    }
}

/// The progress bar (drawn on rank 0 when asked and not quiet; hidden otherwise).
fn progress_bar(cfg: &TrainConfig, opts: &TrainOptions, root: bool) -> ProgressBar {
    let pb = if root && opts.progress && !opts.quiet {
        ProgressBar::with_draw_target(Some(cfg.total_steps), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    let template =
        "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} steps {per_sec} eta {eta} {msg}";
    pb.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb
}

/// The run folder before anything is trained: on resume the newest checkpoint that verifies
/// (after checking the resumed config may change what it changes, before anything is written),
/// else the folder refused when it holds a run (unless `--overwrite`, which clears it); then
/// (rank 0) the checkpoint folder created and probed, stray temporary files removed and
/// `config.toml` written.
fn open_run_folder(
    cfg: &TrainConfig,
    opts: &TrainOptions,
    (rank, world, root): (usize, usize, bool),
    say: &dyn Fn(String),
) -> Result<Option<runtime::checkpoint::Resumable<Window>>> {
    let run_dir = &opts.run_dir;
    let ckpt_dir = run_dir.join("checkpoints");
    let resume = if opts.resume {
        // before anything is written or renamed: a refused resume leaves the run as it was
        let stored = run_dir.join("config.toml");
        if stored.is_file() {
            runtime::check_resume_config(&stored, cfg)?;
        }
        Some(runtime::checkpoint::newest_verified(
            run_dir,
            rank,
            world,
            &runtime::compute_device(),
        )?)
    } else {
        if root && !opts.overwrite && crate::run_files::holds_a_run(run_dir) {
            return Err(TrainError::Resume(format!(
                "{} already holds a run; pass --resume to continue it, --overwrite to start it \
             again or --run-name for a new one",
                run_dir.display()
            )));
        }
        if root && opts.overwrite {
            crate::run_files::clear_run(run_dir)?;
        }
        None
    };
    if root {
        std::fs::create_dir_all(&ckpt_dir).map_err(TrainError::io(&ckpt_dir, ""))?;
        // found now, not at the first save (after the whole run with checkpoint_interval 0)
        crate::run_files::check_writable(&ckpt_dir)?;
        crate::run_files::remove_stray_tmp(&ckpt_dir, say);
        crate::run_files::remove_stray_tmp(run_dir, say);
        let path = run_dir.join("config.toml");
        ppo::write_atomic(&path, cfg.to_toml()?.as_bytes())?;
    }
    Ok(resume)
}

/// The training split, said (its rejected episodes listed when `list_rejected`).
fn training_split(
    cfg: &TrainConfig,
    list_rejected: bool,
    say: &dyn Fn(String),
) -> Result<SampledEpisodes> {
    let data = Arc::new(load_dataset(&cfg.dataset, &cfg.dataset.split, &cfg.task)?);
    say(format!(
        "dataset: {} split {}: {} episodes over {} scenes ({} rejected by validation)",
        cfg.dataset.root.display(),
        cfg.dataset.split,
        data.episodes.len(),
        data.scenes.len(),
        data.rejected
    ));
    if list_rejected {
        runtime::dataset::report_rejections(&cfg.dataset.split, &data);
    }
    let total = data.episodes.len();
    let source = SampledEpisodes::staged(data, &cfg.dataset.curriculum)?;
    let stages = source.stage_sizes();
    if !stages.is_empty() {
        let parts: Vec<String> = cfg
            .dataset
            .curriculum
            .iter()
            .zip(&stages)
            .map(|(st, (until, n))| {
                format!(
                    "<= {} m until {until} steps ({n} episodes)",
                    st.max_geodesic_m
                )
            })
            .collect();
        say(format!(
            "curriculum: {}, then all {total} episodes",
            parts.join(", ")
        ));
    }
    Ok(source)
}

/// The policy (the same on every rank), its optimizer and this rank's random streams.
struct Learner {
    dev: Device,
    adapter: PolicyAdapter,
    opt: Adam,
    rng_act: ChaCha8Rng,
    rng_update: ChaCha8Rng,
}

/// Where the update loop starts: the counts, the recent-episode window and the training time
/// before this call.
struct Start {
    update: u64,
    env_steps: u64,
    wall_before: f64,
    window: Window,
}

impl Start {
    fn fresh(cfg: &TrainConfig) -> Self {
        Self {
            update: 0,
            env_steps: 0,
            wall_before: 0.0,
            window: Window::new(cfg.metrics_window),
        }
    }
}

impl Learner {
    /// The policy built from the run's seed (rank 0's parameters broadcast), Adam over its
    /// variables, and the action, minibatch and auxiliary streams of rank `rank`.
    fn new<C: Communicator>(
        cfg: &TrainConfig,
        rank: usize,
        comm: &mut C,
        say: &dyn Fn(String),
    ) -> Result<Self> {
        let dev = runtime::compute_device();
        let (varmap, policy) = build_policy(&cfg.policy, cfg.seed, &dev)?;
        let n_params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
        say(format!(
            "policy: {} ({n_params} parameters in {} tensors)",
            cfg.model,
            varmap.all_vars().len()
        ));
        let stream = |s: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(cfg.seed);
            r.set_stream(s + rank as u64);
            r
        };
        let (rng_act, rng_update, rng_aux) = (stream(1), stream(1_000_001), stream(2_000_001));
        let adapter =
            PolicyAdapter::new(policy, varmap, rng_aux).imitating(cfg.imitation.enabled());
        let vars = ppo::ActorCritic::named_vars(&adapter);
        ppo::broadcast_vars(comm, &vars)?;
        let opt = Adam::new(vars, AdamConfig::from(&cfg.ppo))?;
        Ok(Self {
            dev,
            adapter,
            opt,
            rng_act,
            rng_update,
        })
    }

    /// Takes the state of checkpoint `r` (parameters, optimizer moments, the rank's random
    /// streams and rollout carry); gives back the `n` environments' saved states and where the
    /// loop starts.
    fn restore(
        &mut self,
        r: Resumable<Window>,
        rank: usize,
        n: usize,
        storage: &mut RolloutStorage,
        say: &dyn Fn(String),
    ) -> Result<(Vec<task::EnvState>, Start)> {
        let Resumable {
            path: main_path,
            main,
            rank: rk,
        } = r;
        let vars = ppo::ActorCritic::named_vars(&self.adapter);
        ppo::assign_vars(&vars, &main.tensors)?;
        let st = main.optimizer.ok_or_else(|| {
            TrainError::Resume(format!("{}: no optimizer state", main_path.display()))
        })?;
        self.opt.load_state(&st)?;
        let rp = rank_file(&main_path, rank);
        storage.load_carry(&rk.tensors)?;
        self.rng_act = rk.meta.rng_act.restore()?;
        self.rng_update = rk.meta.rng_update.restore()?;
        self.adapter.set_rng(rk.meta.rng_aux.restore()?);
        let start = Start {
            update: main.meta.update,
            env_steps: main.meta.env_steps,
            wall_before: main.meta.wall_s,
            window: rk.meta.window,
        };
        if rk.meta.envs.len() != n {
            return Err(TrainError::Resume(format!(
                "{}: {} environments saved, config has {n}",
                rp.display(),
                rk.meta.envs.len()
            )));
        }
        say(format!(
            "resume: {} (update {}, {} steps)",
            main_path.display(),
            start.update,
            start.env_steps
        ));
        Ok((rk.meta.envs, start))
    }
}

/// The rollout storage of `cfg`'s observation and auxiliary buffers (and the teacher's
/// actions of an imitation run), `nb` beliefs of `hs` each.
fn rollout_storage(cfg: &TrainConfig, nb: usize, hs: usize) -> Result<RolloutStorage> {
    let specs: Vec<ppo::BufferSpec> = runtime::obs_fields(&cfg.policy)
        .into_iter()
        .map(|(_, s)| s)
        .collect();
    let mut aspecs: Vec<ppo::BufferSpec> = runtime::aux_fields(cfg.task.proximity.compass_sectors)
        .into_iter()
        .map(|(_, s)| s)
        .collect();
    if cfg.imitation.enabled() {
        aspecs.push(runtime::expert_action_spec());
    }
    Ok(RolloutStorage::new(StorageSpec {
        num_envs: cfg.num_envs,
        num_steps: cfg.ppo.num_steps,
        obs: specs,
        aux: aspecs,
        action_dim: policy::ACTION_DIM,
        num_beliefs: nb,
        hidden_size: hs,
    })?)
}

/// The rollout groups' environments of one rank.
struct RolloutEnvs<'a> {
    cfg: &'a TrainConfig,
    source: Arc<SampledEpisodes>,
    /// `(first, count)` of each group among the rank's environments.
    ranges: Vec<(usize, usize)>,
    rank: usize,
    world: usize,
}

impl RolloutEnvs<'_> {
    /// The groups' batches, each environment at its state in `states` (saved, or fresh), one
    /// sensor a group.
    fn batches(
        &self,
        states: &[task::EnvState],
        sensors: Vec<Box<dyn task::sensor::Sensor>>,
    ) -> Result<Vec<Batch>> {
        let cfg = self.cfg;
        let n = cfg.num_envs;
        self.ranges
            .iter()
            .zip(sensors)
            .map(|(&(off, len), sensor)| -> Result<Batch> {
                let venv = VecEnv::restore(
                    &cfg.task,
                    &states[off..off + len],
                    self.source.clone(),
                    cfg.seed,
                    EnvRange {
                        first: self.rank * n + off,
                        total: self.world * n,
                    },
                    Some(sensor),
                )?;
                let b = Batch::new(venv, &cfg.policy, cfg.task.proximity.compass_sectors)?;
                Ok(if cfg.imitation.enabled() {
                    b.with_teacher(&cfg.imitation.teacher, cfg.imitation.oracle)?
                } else {
                    b
                })
            })
            .collect()
    }
}

/// One sensor per rollout group (rollout.rs: two groups overlap stepping and rendering with
/// inference); the first one's backend is said.
fn rollout_sensors(
    cfg: &TrainConfig,
    ranges: &[(usize, usize)],
    say: &dyn Fn(String),
) -> Result<Vec<Box<dyn task::sensor::Sensor>>> {
    let mut sensors = Vec::with_capacity(ranges.len());
    for _ in ranges {
        let (sensor, choice) =
            render::create_sensor(cfg.backend, cfg.camera).map_err(runtime::RuntimeError::from)?;
        if sensors.is_empty() {
            // `auto` has logged its choice and why (render::create_sensor): one line, not two
            let why = if cfg.backend == render::Backend::Auto {
                String::new()
            } else {
                format!(" ({})", choice.reason)
            };
            say(format!(
                "render: {:?}{why}{}",
                choice.backend,
                if ranges.len() > 1 {
                    format!(
                        "; rollout overlapped in {} groups of {:?} environments",
                        ranges.len(),
                        ranges.iter().map(|r| r.1).collect::<Vec<_>>()
                    )
                } else {
                    String::new()
                }
            ));
        }
        sensors.push(sensor);
    }
    Ok(sensors)
}
