//! The run folder's files as a stop or a crash leaves them: which checkpoint to resume from
//! (the newest that verifies, setting corrupt ones aside), whether a folder already holds a
//! run, clearing one for `--overwrite`, the checkpoint folder's writability, stray temporary
//! files of interrupted atomic writes.
//!
//! What a checkpoint holds and how it is verified is the run loop's (`run.rs`); this module only
//! walks the files.

use std::path::{Path, PathBuf};

use crate::{Result, TrainError};
use runtime::latest_checkpoint;

/// A checkpoint that loaded and verified: the main file and this rank's file.
pub(crate) struct Resumable<M, R> {
    /// The main checkpoint file.
    pub path: PathBuf,
    pub main: ppo::Checkpoint<M>,
    pub rank: ppo::Checkpoint<R>,
}

/// Suffix given to a checkpoint that failed verification when an older one was resumed instead
/// (kept for inspection; never listed again, never pruned).
pub(crate) const CORRUPT_SUFFIX: &str = ".corrupt";

/// Main checkpoint files of `run_dir` to try, best first: the one `checkpoints/latest` names,
/// then every `ckpt-*.safetensors` (rank files aside) from the newest update down.
pub(crate) fn candidates(run_dir: &Path) -> Vec<PathBuf> {
    let dir = run_dir.join("checkpoints");
    let mut out: Vec<PathBuf> = latest_checkpoint(run_dir).into_iter().collect();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("ckpt-") && n.ends_with(".safetensors") && !n.contains(".rank"))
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

/// The newest checkpoint of `run_dir` that `load` accepts. When the newest fails (corrupt
/// bytes, NaN weights, a lost rank file) each failure is said on stderr, naming the file, and
/// the next older one is tried; once one verifies, the failed newer ones are renamed aside
/// (`NAME.corrupt`, with their rank files) and `checkpoints/latest` names the one resumed.
/// With several ranks there is no fallback (the ranks would have to agree on it): the newest
/// must verify.
pub(crate) fn resumable<M, R>(
    run_dir: &Path,
    world: usize,
    load: &dyn Fn(&Path) -> Result<Resumable<M, R>>,
) -> Result<Resumable<M, R>> {
    let all = candidates(run_dir);
    if all.is_empty() {
        return Err(TrainError::Resume(format!(
            "{}: no checkpoint (checkpoints/ckpt-*.safetensors) to resume from",
            run_dir.display()
        )));
    }
    let mut failed: Vec<(PathBuf, TrainError)> = Vec::new();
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
    Err(TrainError::NoCheckpointVerifies {
        run_dir: run_dir.to_path_buf(),
        tried,
        // it names the newest file
        newest: Box::new(failed.remove(0).1),
    })
}

/// Renames the failed main files and their rank files to `NAME.corrupt` (best effort).
fn set_aside(failed: &[(PathBuf, TrainError)]) {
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

/// Files a run writes in its folder (besides `config.toml` and `checkpoints/`).
const RUN_FILES: [&str; 4] = ["metrics.jsonl", "metrics.csv", "eval.jsonl", "curve.png"];

/// Does `run_dir` hold (part of) a run: a checkpoint or a metrics log?
pub(crate) fn holds_a_run(run_dir: &Path) -> bool {
    !candidates(run_dir).is_empty() || run_dir.join("metrics.jsonl").is_file()
}

/// `--overwrite`: removes the files a run writes (logs, curve, checkpoints and `latest`, stray
/// temporary files), nothing else in the folder.
pub(crate) fn clear_run(run_dir: &Path) -> Result<()> {
    let rm = |p: &Path| match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(TrainError::Io {
            path: p.to_path_buf(),
            doing: "cannot remove it for --overwrite: ",
            source: e,
        }),
        _ => Ok(()),
    };
    for f in RUN_FILES {
        rm(&run_dir.join(f))?;
    }
    let dir = run_dir.join("checkpoints");
    for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name == "latest" || (name.starts_with("ckpt-") && name.contains(".safetensors")) {
            rm(&e.path())?;
        }
    }
    Ok(())
}

/// Fails now, naming the folder, when a file cannot be created in `dir`.
pub(crate) fn check_writable(dir: &Path) -> Result<()> {
    let probe = dir.join(format!(".write-test.tmp{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| TrainError::Io {
        path: dir.to_path_buf(),
        doing: "checkpoint folder is not writable: ",
        source: e,
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Is `name` a temporary file of `ppo::write_atomic` (`FILE.tmpPID`)?
pub(crate) fn is_stray_tmp(name: &str) -> bool {
    name.rsplit_once(".tmp").is_some_and(|(base, pid)| {
        !base.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
    })
}

/// Removes the temporary files interrupted atomic writes left in `dir` (`FILE.tmpPID`), saying
/// which. Called at start, before this process writes any.
pub(crate) fn remove_stray_tmp(dir: &Path, say: &dyn Fn(String)) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if is_stray_tmp(&name) && e.path().is_file() {
            match std::fs::remove_file(e.path()) {
                Ok(()) => say(format!(
                    "removed {}, left by an interrupted write",
                    e.path().display()
                )),
                Err(err) => say(format!(
                    "warning: cannot remove {}: {err}",
                    e.path().display()
                )),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::is_stray_tmp;

    #[test]
    fn stray_tmp_names() {
        for (name, stray) in [
            ("ckpt-000001.safetensors.tmp4242", true),
            ("latest.tmp1", true),
            ("metrics.jsonl.tmp77", true),
            ("ckpt-000001.safetensors", false),
            ("notes.tmp", false),
            (".tmp123", false),
            ("a.tmp12x", false),
            ("latest", false),
        ] {
            assert_eq!(is_stray_tmp(name), stray, "{name}");
        }
    }
}
