//! Safetensors checkpoints with stable names, strict loading, and a parameter summary.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use candle_nn::VarMap;

use crate::{PolicyError, Result};

/// Writes every variable of `varmap` to `path` (safetensors), atomically: a temporary file in
/// the same folder is renamed over `path`, so no partial file is ever left.
pub fn save_safetensors(varmap: &VarMap, path: &Path) -> Result<()> {
    let err = |reason: String| PolicyError::Checkpoint {
        path: path.display().to_string(),
        reason,
    };
    let name = path
        .file_name()
        .ok_or_else(|| err("not a file path".into()))?
        .to_string_lossy()
        .into_owned();
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let tensors: std::collections::HashMap<String, candle_core::Tensor> = {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| err("variable map lock poisoned".into()))?;
        data.iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect()
    };
    if let Err(e) = candle_core::safetensors::save(&tensors, &tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(format!("cannot write: {e}")));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(format!("cannot rename temporary file: {e}"))
    })
}

/// Loads `path` into the variables of `varmap`. Fails, changing nothing, on the first tensor
/// (in name order) that is missing, unexpected, or of another shape or dtype, naming it.
pub fn load_checkpoint(varmap: &VarMap, path: &Path) -> Result<()> {
    let p = path.display().to_string();
    let data = varmap.data().lock().map_err(|_| PolicyError::Checkpoint {
        path: p.clone(),
        reason: "variable map lock poisoned".into(),
    })?;
    let device = match data.values().next() {
        Some(v) => v.device().clone(),
        None => candle_core::Device::Cpu,
    };
    let file =
        candle_core::safetensors::load(path, &device).map_err(|e| PolicyError::Checkpoint {
            path: p.clone(),
            reason: format!("cannot read safetensors: {e}"),
        })?;
    let names: BTreeSet<&String> = data.keys().chain(file.keys()).collect();
    for name in names {
        match (data.get(name), file.get(name)) {
            (Some(var), Some(t)) => {
                if var.dims() != t.dims() {
                    return Err(PolicyError::ShapeMismatch {
                        path: p,
                        name: name.clone(),
                        expected: var.dims().to_vec(),
                        found: t.dims().to_vec(),
                    });
                }
                if var.dtype() != t.dtype() {
                    return Err(PolicyError::Checkpoint {
                        path: p,
                        reason: format!(
                            "tensor `{name}` has dtype {:?}, expected {:?}",
                            t.dtype(),
                            var.dtype()
                        ),
                    });
                }
            }
            (Some(_), None) => {
                return Err(PolicyError::MissingTensor {
                    path: p,
                    name: name.clone(),
                });
            }
            (None, Some(_)) => {
                return Err(PolicyError::UnexpectedTensor {
                    path: p,
                    name: name.clone(),
                });
            }
            (None, None) => unreachable!("name comes from one of the maps"),
        }
    }
    for (name, var) in data.iter() {
        var.set(&file[name])?;
    }
    Ok(())
}

/// Module of a tensor name: the first component, or the first two for `aux.*`, `visual.*`,
/// `state_attention.*` and `action.*`.
fn module_of(name: &str) -> String {
    let mut it = name.split('.');
    let first = it.next().unwrap_or(name);
    match (first, it.next()) {
        ("aux" | "state_attention" | "action", Some(second)) => format!("{first}.{second}"),
        ("visual", Some(second)) => match it.next() {
            Some(third) if second == "backbone" => format!("visual.backbone.{third}"),
            _ => format!("visual.{second}"),
        },
        _ => first.to_string(),
    }
}

/// A table of parameter counts per module, then the total.
pub fn summary(varmap: &VarMap) -> String {
    let Ok(data) = varmap.data().lock() else {
        return "variable map lock poisoned\n".to_string();
    };
    let mut per: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (name, v) in data.iter() {
        let e = per.entry(module_of(name)).or_default();
        e.0 += v.elem_count();
        e.1 += 1;
    }
    let total: usize = per.values().map(|v| v.0).sum();
    let width = per.keys().map(String::len).max().unwrap_or(6).max(6);
    let mut s = format!(
        "{:<width$} {:>12} {:>8}\n",
        "module", "parameters", "tensors"
    );
    for (m, (count, tensors)) in &per {
        s += &format!("{m:<width$} {count:>12} {tensors:>8}\n");
    }
    s += &format!("{:<width$} {total:>12} {:>8}\n", "total", data.len());
    s
}
