//! Checkpoints: named tensors (weights, carried rollout state), the optimizer state and JSON
//! metadata (step counters, RNG states, config) in one safetensors file, written atomically.
//!
//! Layout: user tensors under their own names (so weights load in PyTorch tooling as they
//! are), `optimizer.exp_avg.NAME` / `optimizer.exp_avg_sq.NAME` for Adam's moments, and in the
//! safetensors `__metadata__`: `format` = `socnav-ppo-checkpoint-1`, `optimizer.step`, and
//! `meta` = the caller's metadata as JSON.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{Adam, AdamState, Error, Result};

const FORMAT: &str = "socnav-ppo-checkpoint-1";
const OPT_M: &str = "optimizer.exp_avg.";
const OPT_V: &str = "optimizer.exp_avg_sq.";

/// The full state of a `ChaCha8Rng` (seed, stream, position), for exact resumption.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte seed, hex.
    pub seed: String,
    pub stream: u64,
    /// Position in 32-bit words, decimal (a u128 does not fit a JSON number).
    pub word_pos: String,
}

impl RngState {
    pub fn capture(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    pub fn restore(&self) -> Result<ChaCha8Rng> {
        use rand::SeedableRng;
        let bad = |reason: String| Error::invalid("rng state", reason);
        if self.seed.len() != 64 {
            return Err(bad(format!("seed {:?} is not 64 hex digits", self.seed)));
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&self.seed[2 * i..2 * i + 2], 16)
                .map_err(|_| bad(format!("seed {:?} is not hex", self.seed)))?;
        }
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|_| bad(format!("word_pos {:?} is not an integer", self.word_pos)))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// What [`load_checkpoint`] returns.
#[derive(Debug, Clone)]
pub struct Checkpoint<M> {
    /// The tensors saved by the caller, by name (optimizer entries removed).
    pub tensors: BTreeMap<String, Tensor>,
    /// The optimizer state, when one was saved.
    pub optimizer: Option<AdamState>,
    pub meta: M,
}

/// Current values of named variables, for [`save_checkpoint`].
pub fn var_tensors(vars: &[(String, Var)]) -> Vec<(String, Tensor)> {
    vars.iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect()
}

/// Sets every variable from the tensor of the same name (shapes must match exactly).
pub fn assign_vars(vars: &[(String, Var)], tensors: &BTreeMap<String, Tensor>) -> Result<()> {
    let mut values = Vec::with_capacity(vars.len());
    for (name, var) in vars {
        let t = tensors.get(name).ok_or_else(|| {
            Error::invalid(
                "checkpoint weights",
                format!("no tensor for variable {name:?}"),
            )
        })?;
        if t.dims() != var.dims() {
            return Err(Error::shape(
                format!("weights of {name:?}"),
                format!("{:?}", var.dims()),
                format!("{:?}", t.dims()),
            ));
        }
        values.push(t.to_dtype(var.dtype())?.to_device(var.device())?);
    }
    for ((_, var), t) in vars.iter().zip(&values) {
        var.set(t)?;
    }
    Ok(())
}

/// All variables' values concatenated in name order (for comparisons and hashes).
pub fn flat_params(vars: &[(String, Var)]) -> Result<Vec<f32>> {
    let mut sorted: Vec<&(String, Var)> = vars.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let mut out = Vec::new();
    for (_, v) in sorted {
        out.extend(
            v.as_tensor()
                .flatten_all()?
                .to_dtype(DType::F32)?
                .to_vec1::<f32>()?,
        );
    }
    Ok(out)
}

/// A tensor as safetensors wants it: dtype, shape, little-endian bytes.
type Raw = (Dtype, Vec<usize>, Vec<u8>);

fn to_bytes(t: &Tensor) -> Result<Raw> {
    let shape = t.dims().to_vec();
    let flat = t.flatten_all()?;
    Ok(match t.dtype() {
        DType::F32 => (
            Dtype::F32,
            shape,
            flat.to_vec1::<f32>()?
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        DType::F64 => (
            Dtype::F64,
            shape,
            flat.to_vec1::<f64>()?
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        DType::U32 => (
            Dtype::U32,
            shape,
            flat.to_vec1::<u32>()?
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        DType::I64 => (
            Dtype::I64,
            shape,
            flat.to_vec1::<i64>()?
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        other => {
            return Err(Error::invalid(
                "checkpoint tensor",
                format!("dtype {other:?} is not supported (f32, f64, u32, i64)"),
            ));
        }
    })
}

/// A file's tensor on `device`; `Ok(None)` for a dtype a checkpoint cannot hold.
fn from_view(view: &TensorView<'_>, device: &Device) -> candle_core::Result<Option<Tensor>> {
    let shape = view.shape().to_vec();
    let d = view.data();
    macro_rules! read {
        ($t:ty, $n:expr) => {{
            let v: Vec<$t> = d
                .chunks_exact($n)
                .map(|c| <$t>::from_le_bytes(c.try_into().expect("chunk size")))
                .collect();
            Tensor::from_vec(v, shape, device).map(Some)
        }};
    }
    match view.dtype() {
        Dtype::F32 => read!(f32, 4),
        Dtype::F64 => read!(f64, 8),
        Dtype::U32 => read!(u32, 4),
        Dtype::I64 => read!(i64, 8),
        _ => Ok(None),
    }
}

fn safetensors_err<'a>(
    path: &'a Path,
    context: &'static str,
) -> impl FnOnce(safetensors::SafeTensorError) -> Error + 'a {
    move |source| Error::Safetensors {
        path: path.to_path_buf(),
        context,
        source,
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed to
/// disk, then renamed over `path`. A crash leaves either the old file or the new one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let file_name = path.file_name().ok_or_else(|| {
        Error::invalid(
            "checkpoint path",
            format!("{} has no file name", path.display()),
        )
    })?;
    let mut tmp_name = file_name.to_os_string();
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    // make the rename itself durable (best effort: not every platform can open a folder)
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Saves `tensors`, the optimizer state (when given) and `meta` (any serde value) to `path`
/// atomically. Names starting with `optimizer.` are reserved.
pub fn save_checkpoint<M: Serialize>(
    path: &Path,
    tensors: &[(String, Tensor)],
    opt: Option<&Adam>,
    meta: &M,
) -> Result<()> {
    let mut entries: Vec<(String, Raw)> = Vec::with_capacity(tensors.len());
    let mut seen = std::collections::BTreeSet::new();
    for (name, t) in tensors {
        if name.starts_with("optimizer.") {
            return Err(Error::invalid(
                "checkpoint tensor name",
                format!("{name:?} uses the reserved prefix \"optimizer.\""),
            ));
        }
        if !seen.insert(name.as_str()) {
            return Err(Error::invalid(
                "checkpoint tensor name",
                format!("{name:?} given twice"),
            ));
        }
        entries.push((name.clone(), to_bytes(t)?));
    }
    let mut info = HashMap::new();
    info.insert("format".to_string(), FORMAT.to_string());
    if let Some(opt) = opt {
        let st = opt.state();
        for (name, t) in &st.exp_avg {
            entries.push((format!("{OPT_M}{name}"), to_bytes(t)?));
        }
        for (name, t) in &st.exp_avg_sq {
            entries.push((format!("{OPT_V}{name}"), to_bytes(t)?));
        }
        info.insert("optimizer.step".to_string(), st.step.to_string());
    }
    let json = serde_json::to_string(meta).map_err(|source| Error::CheckpointMeta {
        path: path.to_path_buf(),
        source,
    })?;
    info.insert("meta".to_string(), json);
    let views = entries
        .iter()
        .map(|(n, (dt, shape, bytes))| {
            TensorView::new(*dt, shape.clone(), bytes).map(|v| (n.as_str(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(safetensors_err(path, "tensor views"))?;
    let bytes = safetensors::tensor::serialize(views, Some(info))
        .map_err(safetensors_err(path, "serialising"))?;
    write_atomic(path, &bytes)
}

/// Reads a checkpoint written by [`save_checkpoint`]; tensors are placed on `device`.
pub fn load_checkpoint<M: DeserializeOwned>(path: &Path, device: &Device) -> Result<Checkpoint<M>> {
    let bad = |reason: String| Error::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(io(path))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(safetensors_err(path, "not a safetensors file"))?;
    let info = header.metadata().clone().unwrap_or_default();
    match info.get("format") {
        Some(f) if f == FORMAT => {}
        Some(f) => return Err(bad(format!("format {f:?}, expected {FORMAT:?}"))),
        None => {
            return Err(bad(
                "no format entry in the metadata: not a socnav checkpoint".into(),
            ));
        }
    }
    let meta_json = info
        .get("meta")
        .ok_or_else(|| bad("no meta entry".into()))?;
    let meta: M = serde_json::from_str(meta_json).map_err(|source| Error::CheckpointMeta {
        path: path.to_path_buf(),
        source,
    })?;
    let st = SafeTensors::deserialize(&bytes).map_err(safetensors_err(path, "tensors"))?;
    let mut tensors = BTreeMap::new();
    let mut m = Vec::new();
    let mut v = Vec::new();
    for (name, view) in st.tensors() {
        let t = from_view(&view, device)
            .map_err(|source| Error::CheckpointTensor {
                path: path.to_path_buf(),
                name: name.clone(),
                source: Box::new(source),
            })?
            .ok_or_else(|| {
                bad(format!(
                    "tensor {name:?}: dtype {:?} is not supported",
                    view.dtype()
                ))
            })?;
        if let Some(var) = name.strip_prefix(OPT_M) {
            m.push((var.to_string(), t));
        } else if let Some(var) = name.strip_prefix(OPT_V) {
            v.push((var.to_string(), t));
        } else {
            tensors.insert(name, t);
        }
    }
    let optimizer = match info.get("optimizer.step") {
        Some(s) => {
            let step = s
                .parse()
                .map_err(|_| bad(format!("optimizer.step {s:?} is not an integer")))?;
            m.sort_by(|a, b| a.0.cmp(&b.0));
            v.sort_by(|a, b| a.0.cmp(&b.0));
            Some(AdamState {
                step,
                exp_avg: m,
                exp_avg_sq: v,
            })
        }
        None => None,
    };
    Ok(Checkpoint {
        tensors,
        optimizer,
        meta,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngCore, SeedableRng};

    #[test]
    fn rng_state_round_trips_mid_stream() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        rng.set_stream(3);
        for _ in 0..37 {
            rng.next_u32();
        }
        let st = RngState::capture(&rng);
        let json = serde_json::to_string(&st).unwrap();
        let mut back = serde_json::from_str::<RngState>(&json)
            .unwrap()
            .restore()
            .unwrap();
        for _ in 0..100 {
            assert_eq!(rng.next_u64(), back.next_u64());
        }
    }
}
