//! The run folder's files as a stop or a crash leaves them: whether a folder already holds a
//! run, clearing one for `--overwrite`, the checkpoint folder's writability, stray temporary
//! files of interrupted atomic writes. (Which checkpoint to resume from, setting corrupt ones
//! aside, is `runtime::checkpoint::newest_verified`.)
//!
//! What a checkpoint holds and how it is verified is the run loop's (`run.rs`); this module only
//! walks the files.

use std::path::Path;

use crate::{Result, TrainError};

/// Files a run writes in its folder (besides `config.toml` and `checkpoints/`).
const RUN_FILES: [&str; 4] = ["metrics.jsonl", "metrics.csv", "eval.jsonl", "curve.png"];

/// Does `run_dir` hold (part of) a run: a checkpoint or a metrics log?
pub(crate) fn holds_a_run(run_dir: &Path) -> bool {
    !runtime::checkpoint::resume_candidates(run_dir).is_empty()
        || run_dir.join("metrics.jsonl").is_file()
}

/// `--overwrite`: removes the files a run writes (logs, curve, checkpoints and `latest`, stray
/// temporary files, the final evaluation's `eval_end/`), nothing else in the folder.
pub(crate) fn clear_run(run_dir: &Path) -> Result<()> {
    // removed, or already absent
    let gone = |p: &Path, removed: std::io::Result<()>| match removed {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(TrainError::io(p, "cannot remove it for --overwrite: ")(e))
        }
        _ => Ok(()),
    };
    let rm = |p: &Path| gone(p, std::fs::remove_file(p));
    for f in RUN_FILES {
        rm(&run_dir.join(f))?;
    }
    // the final evaluation's logs and videos: a folder only the run writes
    let end = run_dir.join("eval_end");
    gone(&end, std::fs::remove_dir_all(&end))?;
    let dir = run_dir.join("checkpoints");
    for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name == "latest" || runtime::checkpoint::is_checkpoint_file(&name) {
            rm(&e.path())?;
        }
    }
    Ok(())
}

/// Fails now, naming the folder, when a file cannot be created in `dir`.
pub(crate) fn check_writable(dir: &Path) -> Result<()> {
    let probe = dir.join(format!(".write-test.tmp{}", std::process::id()));
    std::fs::write(&probe, b"")
        .map_err(TrainError::io(dir, "checkpoint folder is not writable: "))?;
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
