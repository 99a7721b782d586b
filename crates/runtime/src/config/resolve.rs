//! How a TOML file and `--set key=value` overrides are laid over a preset, and what a resumed
//! run may change.

use std::path::{Path, PathBuf};

use task::TaskConfig;

use super::{Preset, TrainConfig, preset_config};
use crate::{Result, RuntimeError};

/// Parses `key=value`; the value is TOML (`3`, `1e-4`, `true`, `[64, 64]`, `"x"`) or, when it
/// does not parse as TOML, a bare string.
pub fn parse_override(s: &str) -> Result<(String, toml::Value)> {
    let (key, value) = s
        .split_once('=')
        .ok_or_else(|| RuntimeError::Config(format!("override `{s}` is not key=value")))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(RuntimeError::Config(format!(
            "override `{s}` has an empty key"
        )));
    }
    let value = value.trim();
    let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    Ok((key.to_string(), parsed))
}

/// Reads a TOML config file as a value tree; errors name the file.
pub fn read_config_file(path: &Path) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path).map_err(|source| RuntimeError::ConfigRead {
        path: path.to_path_buf(),
        source,
    })?;
    text.parse::<toml::Table>()
        .map_err(|source| RuntimeError::ConfigToml {
            path: path.to_path_buf(),
            source: Box::new(source),
        })
}

/// An error's message on one line (the TOML parser's spans several).
pub(crate) fn one_line(e: &impl std::fmt::Display) -> String {
    e.to_string()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

/// Lays `over` onto `base`: every key of `over` must exist in `base` (`origin` names where the
/// key came from in the error). Tables merge; anything else replaces.
fn merge(base: &mut toml::Table, over: &toml::Table, prefix: &str, origin: &str) -> Result<()> {
    for (k, v) in over {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let Some(slot) = base.get_mut(k) else {
            return Err(RuntimeError::UnknownKey {
                key,
                origin: origin.to_string(),
            });
        };
        match (slot, v) {
            (toml::Value::Table(b), toml::Value::Table(o)) => merge(b, o, &key, origin)?,
            (slot, v) => *slot = v.clone(),
        }
    }
    Ok(())
}

fn set_path(base: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let unknown = || RuntimeError::UnknownKey {
        key: key.to_string(),
        origin: "--set".into(),
    };
    let mut parts = key.split('.').peekable();
    let mut table = base;
    while let Some(p) = parts.next() {
        if parts.peek().is_none() {
            let slot = table.get_mut(p).ok_or_else(unknown)?;
            *slot = value;
            return Ok(());
        }
        table = match table.get_mut(p) {
            Some(toml::Value::Table(t)) => t,
            _ => return Err(unknown()),
        };
    }
    Err(unknown())
}

/// What the command line asks for, before resolution.
#[derive(Debug, Clone, Default)]
pub struct ConfigSources {
    pub preset: Option<Preset>,
    pub file: Option<PathBuf>,
    pub model: Option<String>,
    /// A task preset (`paper` or `reference`, [`TaskConfig::preset`]) that replaces the
    /// preset's whole `task` before the file and `--set` apply.
    pub task_preset: Option<String>,
    pub sets: Vec<String>,
}

/// Resolves preset → `--task-preset` → file → `--model` → `--set` into a validated
/// [`TrainConfig`].
pub fn resolve_config(src: &ConfigSources) -> Result<TrainConfig> {
    let file = match &src.file {
        Some(p) => Some((p.clone(), read_config_file(p)?)),
        None => None,
    };
    let sets = src
        .sets
        .iter()
        .map(|s| parse_override(s))
        .collect::<Result<Vec<_>>>()?;
    // why a value is not the string it must be (the caller says where it came from)
    let str_of = |v: &toml::Value, what: &str| -> std::result::Result<String, String> {
        v.as_str()
            .map(str::to_string)
            .ok_or_else(|| format!("{what} must be a string, got {v}"))
    };
    // the preset and the model decide the base tree, so read them first
    let mut preset = src.preset;
    let mut model = src.model.clone();
    for (k, v) in sets.iter().rev() {
        if k == "model" && model.is_none() {
            model = Some(str_of(v, "model").map_err(RuntimeError::Config)?);
        }
        if k == "preset" && preset.is_none() {
            preset = Some(
                str_of(v, "preset")
                    .and_then(|s| s.parse())
                    .map_err(RuntimeError::Config)?,
            );
        }
    }
    if let Some((path, t)) = &file {
        let fe = |reason: String| RuntimeError::ConfigFile {
            path: path.clone(),
            reason,
        };
        if model.is_none()
            && let Some(v) = t.get("model")
        {
            model = Some(str_of(v, "model").map_err(fe)?);
        }
        if preset.is_none()
            && let Some(v) = t.get("preset")
        {
            preset = Some(str_of(v, "preset").and_then(|s| s.parse()).map_err(fe)?);
        }
    }
    let preset = preset.unwrap_or_default();
    let model = model.unwrap_or_else(|| "proximity_aux".to_string());
    let mut base = preset_config(preset, &model)?;
    if let Some(name) = &src.task_preset {
        base.task = TaskConfig::preset(name).map_err(RuntimeError::TaskPreset)?;
    }
    let mut tree = toml::Table::try_from(&base).map_err(|source| RuntimeError::ConfigWrite {
        what: "the preset",
        source,
    })?;
    if let Some((path, t)) = &file {
        merge(&mut tree, t, "", &path.display().to_string()).map_err(|e| match e {
            RuntimeError::UnknownKey { key, .. } => RuntimeError::ConfigFile {
                path: path.clone(),
                reason: format!("unknown key `{key}`"),
            },
            other => other,
        })?;
    }
    for (k, v) in sets {
        set_path(&mut tree, &k, v)?;
    }
    tree.insert("model".into(), toml::Value::String(model));
    tree.insert(
        "preset".into(),
        toml::Value::try_from(preset).map_err(|source| RuntimeError::ConfigWrite {
            what: "the preset's name",
            source,
        })?,
    );
    let origin = match &src.file {
        Some(p) => p.display().to_string(),
        None => "the command line".into(),
    };
    let cfg: TrainConfig =
        toml::Value::Table(tree)
            .try_into()
            .map_err(|source: toml::de::Error| RuntimeError::ConfigValue {
                origin,
                source: Box::new(source),
            })?;
    cfg.validate()?;
    Ok(cfg)
}

/// The workspace root: the nearest ancestor of the executable, then of the current folder,
/// holding a `Cargo.toml` with a `[workspace]` table; else the current folder.
pub fn workspace_root() -> PathBuf {
    let is_root = |d: &Path| {
        std::fs::read_to_string(d.join("Cargo.toml"))
            .map(|t| t.contains("[workspace]"))
            .unwrap_or(false)
    };
    let starts = [
        std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf)),
        std::env::current_dir().ok(),
    ];
    for start in starts.into_iter().flatten() {
        if let Some(d) = start.ancestors().find(|d| is_root(d)) {
            return d.to_path_buf();
        }
    }
    PathBuf::from(".")
}

/// `p` itself when absolute, else under the workspace root.
pub fn resolve_data_path(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        workspace_root().join(p)
    }
}

/// The keys a resume may change (`eval` stands for every `eval.*` key): how long the run goes
/// on, how often it logs and saves, how many checkpoints it keeps, how it runs (threads, render
/// backend) and how it is evaluated. Everything else shapes the saved state (environments,
/// network, optimizer, episodes) or labels the run, so changing it on resume is refused.
/// `metrics_window` is not here: the window is restored from the checkpoint with its size.
pub const RESUME_MAY_CHANGE: &[&str] = &[
    "total_steps",
    "log_interval",
    "checkpoint_interval",
    "keep_checkpoints",
    "threads",
    "backend",
    "eval",
];

fn resume_may_change(key: &str) -> bool {
    RESUME_MAY_CHANGE.iter().any(|k| {
        key == *k
            || key
                .strip_prefix(k)
                .is_some_and(|rest| rest.starts_with('.'))
    })
}

/// Dotted keys whose values differ between `a` and `b` (a key missing on one side differs).
fn changed_keys(a: &toml::Table, b: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(ta)), Some(toml::Value::Table(tb))) => {
                changed_keys(ta, tb, &key, out);
            }
            (va, vb) if va == vb => {}
            _ => out.push(key),
        }
    }
}

/// On resume: `cfg` may differ from the run's stored config (`stored_file`, its
/// `config.toml`) only in [`RESUME_MAY_CHANGE`]; any other changed key is a one-line error
/// naming the key and the file. Reads only, so a refused resume leaves the run as it was.
pub fn check_resume_config(stored_file: &Path, cfg: &TrainConfig) -> Result<()> {
    let stored = resolve_config(&ConfigSources {
        file: Some(stored_file.to_path_buf()),
        ..ConfigSources::default()
    })?;
    let table = |c: &TrainConfig| {
        toml::Table::try_from(c).map_err(|source| RuntimeError::ConfigWrite {
            what: "the config",
            source,
        })
    };
    let (stored_tree, new_tree) = (table(&stored)?, table(cfg)?);
    let mut changed = Vec::new();
    changed_keys(&stored_tree, &new_tree, "", &mut changed);
    let refused: Vec<String> = changed
        .into_iter()
        .filter(|k| !resume_may_change(k))
        .collect();
    if refused.is_empty() {
        return Ok(());
    }
    let value_at = |t: &toml::Table, key: &str| -> String {
        let mut v: Option<&toml::Value> = None;
        let mut table = Some(t);
        for p in key.split('.') {
            v = table.and_then(|t| t.get(p));
            table = v.and_then(toml::Value::as_table);
        }
        v.map_or_else(|| "(absent)".to_string(), ToString::to_string)
    };
    let changed = refused
        .iter()
        .map(|k| {
            format!(
                "`{k}` ({} -> {})",
                value_at(&stored_tree, k),
                value_at(&new_tree, k)
            )
        })
        .collect();
    Err(RuntimeError::ResumeChanges {
        path: stored_file.to_path_buf(),
        changed,
    })
}
