//! The one checkpoint module of a training run: the format tag, the metadata of the main file
//! (weights + optimizer) and of each rank's file (RNGs, environment states, carried rollout
//! state), where they live (`checkpoints/ckpt-NNNNNN[.rankR].safetensors`, the `latest`
//! pointer), saving and loading them with every check (format, finite values, the weights'
//! `params_hash`), and rebuilding a run's policy from its main file.
//!
//! The file format underneath (safetensors + JSON metadata, atomic writes) is `ppo`'s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::{Policy, PolicyConfig};
use ppo::{Adam, AdamState, RngState};
use serde::{Deserialize, Serialize};
use task::EnvState;

use crate::config::TrainConfig;
use crate::{Result, RuntimeError};

/// Format tag of a run's main and rank checkpoint files.
pub const CHECKPOINT_FORMAT: &str = "socnav-trainer-checkpoint-1";

/// Metadata of a run's main checkpoint file (the weights and the optimizer).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunMeta {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// PPO updates done.
    pub update: u64,
    /// Environment steps done (all ranks).
    pub env_steps: u64,
    /// Training wall time so far, seconds.
    pub wall_s: f64,
    /// DD-PPO ranks.
    pub world_size: usize,
    /// [`params_hash`] of the weights.
    pub params_hash: u64,
    /// The run's resolved [`TrainConfig`] as TOML.
    pub config: String,
}

/// Metadata of one rank's checkpoint file: everything that rank needs to continue exactly.
/// `W` is the trainer's window of recent episodes (kept opaque here).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RankMeta<W> {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// PPO updates done (the main file's).
    pub update: u64,
    /// The rank.
    pub rank: usize,
    /// The action-noise RNG.
    pub rng_act: RngState,
    /// The minibatch-order RNG.
    pub rng_update: RngState,
    /// The auxiliary-loss RNG.
    pub rng_aux: RngState,
    /// Every environment of the rank ([`task::VecEnv::restore`]).
    pub envs: Vec<EnvState>,
    /// Recent finished episodes.
    pub window: W,
}

/// The checkpoint `run_dir/checkpoints/latest` names, if it exists: the one reader of
/// `latest` (the trainer writes the checkpoint's stem, `ckpt-000157`; a full file name is
/// accepted too).
pub fn latest_checkpoint(run_dir: &Path) -> Option<PathBuf> {
    let dir = run_dir.join("checkpoints");
    let name = std::fs::read_to_string(dir.join("latest")).ok()?;
    let name = name.trim();
    let p = if name.ends_with(".safetensors") {
        dir.join(name)
    } else {
        dir.join(format!("{name}.safetensors"))
    };
    p.is_file().then_some(p)
}

/// The newest checkpoint under `runs_dir`: of every `runs_dir/*/checkpoints/latest` pointer
/// that names an existing file, the most recently modified file. `None` when there is none.
pub fn newest_checkpoint(runs_dir: &Path) -> Option<PathBuf> {
    let entries = std::fs::read_dir(runs_dir).ok()?;
    let mut best: Option<(SystemTime, PathBuf)> = None;
    for entry in entries.flatten() {
        let run = entry.path();
        if !run.is_dir() {
            continue;
        }
        let Some(ck) = latest_checkpoint(&run) else {
            continue;
        };
        let t = std::fs::metadata(&ck)
            .and_then(|m| m.modified())
            .unwrap_or(SystemTime::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(bt, bp)| (t, &ck) > (*bt, bp)) {
            best = Some((t, ck));
        }
    }
    best.map(|(_, p)| p)
}

/// The main file of update `update` in `ckpt_dir`, and its stem (what `latest` holds).
pub fn main_file(ckpt_dir: &Path, update: u64) -> (PathBuf, String) {
    let stem = format!("ckpt-{update:06}");
    (ckpt_dir.join(format!("{stem}.safetensors")), stem)
}

/// Rank `rank`'s file beside the main file `main`.
pub fn rank_file(main: &Path, rank: usize) -> PathBuf {
    let stem = main
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    main.with_file_name(format!("{stem}.rank{rank}.safetensors"))
}

/// Writes a main file: the variables' values, the optimizer's state and `meta`.
pub fn save_main(path: &Path, vars: &[(String, Var)], opt: &Adam, meta: &RunMeta) -> Result<()> {
    ppo::save_checkpoint(path, &ppo::var_tensors(vars), Some(opt), meta)?;
    Ok(())
}

/// Writes a rank file: the carried rollout tensors and `meta`.
pub fn save_rank<W: Serialize>(
    path: &Path,
    carry: &[(String, Tensor)],
    meta: &RankMeta<W>,
) -> Result<()> {
    ppo::save_checkpoint(path, carry, None, meta)?;
    Ok(())
}

/// Points `ckpt_dir/latest` at `stem` (atomically).
pub fn write_latest(ckpt_dir: &Path, stem: &str) -> Result<()> {
    ppo::write_atomic(&ckpt_dir.join("latest"), stem.as_bytes())?;
    Ok(())
}

/// Removes all but the `keep` newest checkpoints of `dir` (and their rank files).
pub fn prune(dir: &Path, keep: usize) -> Result<()> {
    let io = |e| crate::error::io_err(dir)(e);
    let mut stems: Vec<String> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter_map(|n| {
            n.strip_suffix(".safetensors")
                .filter(|s| s.starts_with("ckpt-") && !s.contains(".rank"))
                .map(str::to_string)
        })
        .collect();
    stems.sort();
    if stems.len() <= keep {
        return Ok(());
    }
    for stem in &stems[..stems.len() - keep] {
        for e in std::fs::read_dir(dir).map_err(io)?.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            if name == format!("{stem}.safetensors")
                || (name.starts_with(&format!("{stem}.rank")) && name.ends_with(".safetensors"))
            {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// [`RuntimeError::Weights`] of the file `path`.
fn weights_err(path: &Path) -> impl FnOnce(WeightsError) -> RuntimeError + '_ {
    move |source| RuntimeError::Weights {
        path: path.to_path_buf(),
        source: Box::new(source),
    }
}

/// Loads a main file and checks it: the format tag, every value finite (weights and, when
/// `with_optimizer`, the optimizer's moments) and the weights' [`params_hash`]. A failure is
/// [`RuntimeError::Checkpoint`] naming the file (or `ppo`'s error, which names it too).
pub fn load_main(path: &Path, device: &Device) -> Result<ppo::Checkpoint<RunMeta>> {
    let ck: ppo::Checkpoint<RunMeta> = ppo::load_checkpoint(path, device)?;
    let bad = |reason: String| RuntimeError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    if ck.meta.format != CHECKPOINT_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {CHECKPOINT_FORMAT:?}",
            ck.meta.format
        )));
    }
    verify_weights(&ck.tensors, ck.optimizer.as_ref(), ck.meta.params_hash)
        .map_err(weights_err(path))?;
    Ok(ck)
}

/// Loads rank `rank`'s file of the main file `main` at update `update` and checks it (format,
/// rank, update, finite values).
pub fn load_rank<W: serde::de::DeserializeOwned>(
    main: &Path,
    rank: usize,
    update: u64,
    device: &Device,
) -> Result<ppo::Checkpoint<RankMeta<W>>> {
    let rp = rank_file(main, rank);
    let rk: ppo::Checkpoint<RankMeta<W>> = ppo::load_checkpoint(&rp, device)?;
    let bad = |reason: String| RuntimeError::Checkpoint {
        path: rp.clone(),
        reason,
    };
    if rk.meta.format != CHECKPOINT_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {CHECKPOINT_FORMAT:?}",
            rk.meta.format
        )));
    }
    if rk.meta.update != update || rk.meta.rank != rank {
        return Err(bad(format!(
            "rank {} update {} does not match {}",
            rk.meta.rank,
            rk.meta.update,
            main.display()
        )));
    }
    check_finite(&rk.tensors).map_err(weights_err(&rp))?;
    Ok(rk)
}

/// Whether `name` is a checkpoint file of a run (main or rank file, or one set aside).
pub fn is_checkpoint_file(name: &str) -> bool {
    name.starts_with("ckpt-") && name.contains(".safetensors")
}

/// A checkpoint that loaded and verified: the main file and this rank's file.
pub struct Resumable<W> {
    /// The main checkpoint file.
    pub path: PathBuf,
    /// The main file (weights, optimizer, [`RunMeta`]).
    pub main: ppo::Checkpoint<RunMeta>,
    /// This rank's file.
    pub rank: ppo::Checkpoint<RankMeta<W>>,
}

/// Suffix given to a checkpoint that failed verification when an older one was resumed instead
/// (kept for inspection; never listed again, never pruned).
pub const CORRUPT_SUFFIX: &str = ".corrupt";

/// Main checkpoint files of `run_dir` to try, best first: the one `checkpoints/latest` names,
/// then every `ckpt-*.safetensors` (rank files aside) from the newest update down.
pub fn resume_candidates(run_dir: &Path) -> Vec<PathBuf> {
    let dir = run_dir.join("checkpoints");
    let mut out: Vec<PathBuf> = latest_checkpoint(run_dir).into_iter().collect();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| is_checkpoint_file(n) && n.ends_with(".safetensors") && !n.contains(".rank"))
        .collect();
    names.sort_unstable_by(|a, b| b.cmp(a));
    for n in names {
        let p = dir.join(n);
        if !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

/// The newest checkpoint of `run_dir` that verifies ([`load_main`], the world size, this
/// rank's file: [`load_rank`]). When the newest fails (corrupt
/// bytes, NaN weights, a lost rank file) each failure is said on stderr, naming the file, and
/// the next older one is tried; once one verifies, the failed newer ones are renamed aside
/// (`NAME.corrupt`, with their rank files) and `checkpoints/latest` names the one resumed.
/// With several ranks there is no fallback (the ranks would have to agree on it): the newest
/// must verify.
pub fn newest_verified<W: serde::de::DeserializeOwned>(
    run_dir: &Path,
    rank: usize,
    world: usize,
    device: &Device,
) -> Result<Resumable<W>> {
    let load = |main_path: &Path| -> Result<Resumable<W>> {
        let main = load_main(main_path, device)?;
        if main.meta.world_size != world {
            return Err(RuntimeError::Checkpoint {
                path: main_path.to_path_buf(),
                reason: format!(
                    "saved by {} ranks, resumed with {world}",
                    main.meta.world_size
                ),
            });
        }
        let rank = load_rank(main_path, rank, main.meta.update, device)?;
        Ok(Resumable {
            path: main_path.to_path_buf(),
            main,
            rank,
        })
    };
    let all = resume_candidates(run_dir);
    if all.is_empty() {
        return Err(RuntimeError::NoCheckpoint {
            run_dir: run_dir.to_path_buf(),
        });
    }
    let mut failed: Vec<(PathBuf, RuntimeError)> = Vec::new();
    for path in all {
        match load(&path) {
            Ok(found) => {
                if !failed.is_empty() {
                    set_aside(&failed);
                    let stem = path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    ppo::write_atomic(&run_dir.join("checkpoints/latest"), stem.as_bytes())?;
                    eprintln!(
                        "resume: falling back to {}, the newest checkpoint that verifies \
                         ({} newer one(s) renamed *{CORRUPT_SUFFIX})",
                        path.display(),
                        failed.len()
                    );
                }
                return Ok(found);
            }
            Err(e) => {
                let msg = e.to_string();
                if world > 1 {
                    return Err(e);
                }
                eprintln!("resume: {msg}; trying an older checkpoint");
                failed.push((path, e));
            }
        }
    }
    if failed.len() == 1 {
        return Err(failed.remove(0).1);
    }
    let tried = failed.len();
    Err(RuntimeError::NoCheckpointVerifies {
        run_dir: run_dir.to_path_buf(),
        tried,
        // it names the newest file
        newest: Box::new(failed.remove(0).1),
    })
}

/// Renames the failed main files and their rank files to `NAME.corrupt` (best effort).
fn set_aside(failed: &[(PathBuf, RuntimeError)]) {
    for (main, _) in failed {
        let stem = main
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some(dir) = main.parent() else { continue };
        let own = |name: &str| {
            name == format!("{stem}.safetensors")
                || (name.starts_with(&format!("{stem}.rank")) && name.ends_with(".safetensors"))
        };
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if own(&name) {
                let to = dir.join(format!("{name}{CORRUPT_SUFFIX}"));
                if let Err(err) = std::fs::rename(e.path(), &to) {
                    eprintln!("resume: cannot rename {}: {err}", e.path().display());
                }
            }
        }
    }
}

/// A policy rebuilt from a run's main checkpoint, with the configuration it was trained under.
pub struct LoadedPolicy {
    /// The checkpoint file.
    pub path: PathBuf,
    /// The network with the checkpoint's weights.
    pub policy: Policy,
    /// The training run's configuration (task, camera, backend, model).
    pub config: TrainConfig,
    /// PPO update the checkpoint was written at.
    pub update: u64,
    /// Environment steps trained.
    pub env_steps: u64,
}

impl std::fmt::Debug for LoadedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedPolicy")
            .field("path", &self.path)
            .field("model", &self.config.model)
            .field("update", &self.update)
            .finish_non_exhaustive()
    }
}

/// Loads `path` (a run's main checkpoint, `ckpt-NNNNNN.safetensors`, or a run folder: the
/// checkpoint its `checkpoints/latest` names; a rank file is refused), rebuilds the network of
/// its stored configuration and assigns the weights, after [`load_main`]'s checks. Every
/// failure names the file (or the folder).
pub fn load_policy(path: &Path, device: &Device) -> Result<LoadedPolicy> {
    if path.is_dir() {
        let file = latest_checkpoint(path).ok_or_else(|| RuntimeError::Checkpoint {
            path: path.to_path_buf(),
            reason: "a folder without checkpoints/latest naming a checkpoint (not a run folder)"
                .into(),
        })?;
        return load_policy(&file, device);
    }
    let bad = |reason: String| RuntimeError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    if !path.is_file() {
        return Err(bad("no such file".into()));
    }
    let ck = load_main(path, device)?;
    let config: TrainConfig =
        toml::from_str(&ck.meta.config).map_err(|source| RuntimeError::StoredConfig {
            path: path.to_path_buf(),
            source: Box::new(source),
        })?;
    let (varmap, policy) = build_policy(&config.policy, config.seed, device)?;
    ppo::assign_vars(&named_vars(&varmap), &ck.tensors)?;
    Ok(LoadedPolicy {
        path: path.to_path_buf(),
        policy,
        config,
        update: ck.meta.update,
        env_steps: ck.meta.env_steps,
    })
}

/// Builds the policy with weights drawn from `seed` (same seed → same weights, any machine):
/// [`policy::build_seeded`].
pub fn build_policy(cfg: &PolicyConfig, seed: u64, device: &Device) -> Result<(VarMap, Policy)> {
    Ok(policy::build_seeded(cfg, seed, device)?)
}

/// Every variable of `map`, by name, sorted.
pub fn named_vars(map: &VarMap) -> Vec<(String, Var)> {
    let data = map.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// A hash of the parameters' bits (sorted by name): equal hashes ⇔ (almost surely) equal
/// parameters. Used by the DD-PPO sync check, and written into every checkpoint's metadata
/// (`params_hash`), where [`verify_weights`] checks it on load.
pub fn params_hash(vars: &[(String, Var)]) -> Result<u64> {
    let mut sorted: Vec<(&str, &Tensor)> = vars
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_tensor()))
        .collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = Fnv::default();
    for (name, t) in sorted {
        h.named(name, &t.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(h.0)
}

/// FNV-1a over names and f32 bits.
struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn named(&mut self, name: &str, values: &[f32]) {
        let mut eat = |b: u8| {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        };
        name.bytes().for_each(&mut eat);
        for x in values {
            x.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
        }
    }
}

/// Why a checkpoint's tensors are refused (inside [`RuntimeError::Weights`], which names the
/// file).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// A tensor's values could not be read as f32.
    #[error("tensor {name:?}: {source}")]
    Read {
        /// The tensor.
        name: String,
        /// candle's error.
        source: candle_core::Error,
    },
    /// A tensor holds NaN or infinite values.
    #[error("tensor {name:?} holds {bad} non-finite value(s) of {total}")]
    NonFinite {
        /// The tensor.
        name: String,
        /// How many values are not finite.
        bad: usize,
        /// How many values it holds.
        total: usize,
    },
    /// The weights do not hash to the metadata's `params_hash`.
    #[error(
        "weights do not match their params_hash (computed {computed:016x}, stored {stored:016x}): \
         the file is corrupt"
    )]
    Hash {
        /// The hash of the weights as loaded.
        computed: u64,
        /// The hash the metadata stores.
        stored: u64,
    },
}

/// Checks a checkpoint's weights as loaded (`tensors`, by name, and the optimizer's moments
/// when given): every value finite, and the weights' [`params_hash`] equal to `expected` (the
/// metadata's `params_hash`); e.g. flipped data bytes or NaN weights are refused. The caller
/// names the file.
pub fn verify_weights(
    tensors: &BTreeMap<String, Tensor>,
    optimizer: Option<&AdamState>,
    expected: u64,
) -> std::result::Result<(), WeightsError> {
    let mut h = Fnv::default();
    for (name, t) in tensors {
        let v = finite_values(name, t)?;
        h.named(name, &v);
    }
    if let Some(st) = optimizer {
        for (kind, moments) in [("exp_avg", &st.exp_avg), ("exp_avg_sq", &st.exp_avg_sq)] {
            for (name, t) in moments {
                finite_values(&format!("optimizer.{kind}.{name}"), t)?;
            }
        }
    }
    if h.0 != expected {
        return Err(WeightsError::Hash {
            computed: h.0,
            stored: expected,
        });
    }
    Ok(())
}

/// Every value of every tensor is finite (the tensor that is not, otherwise).
pub fn check_finite(tensors: &BTreeMap<String, Tensor>) -> std::result::Result<(), WeightsError> {
    for (name, t) in tensors {
        finite_values(name, t)?;
    }
    Ok(())
}

/// `t`'s values as f32, when all are finite.
fn finite_values(name: &str, t: &Tensor) -> std::result::Result<Vec<f32>, WeightsError> {
    let v = t
        .flatten_all()
        .and_then(|t| t.to_dtype(DType::F32))
        .and_then(|t| t.to_vec1::<f32>())
        .map_err(|source| WeightsError::Read {
            name: name.to_string(),
            source,
        })?;
    match v.iter().filter(|x| !x.is_finite()).count() {
        0 => Ok(v),
        bad => Err(WeightsError::NonFinite {
            name: name.to_string(),
            bad,
            total: v.len(),
        }),
    }
}
