//! The run folder's files as a stop or a crash leaves them: whether a folder already holds a
//! run, clearing one for `--overwrite`, the checkpoint folder's writability, stray temporary
//! files of interrupted atomic writes. (Which checkpoint to resume from, setting corrupt ones
//! aside, is `runtime::checkpoint::newest_verified`.)
//!
//! What a checkpoint holds and how it is verified is the run loop's (`run.rs`); this module only
//! walks the files, and is the one reader of a run folder for the tools around it
//! ([`RunFolder`]: the checkpoint `latest` names, the metrics rows as typed
//! [`MetricsRecord`]s; `trainer --run-status` prints it for `xtask table1`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

/// One `metrics.jsonl` row as its readers see it: the step count and the columns they read
/// (`None` where a row has no such column); the writer's other columns are not read.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
pub struct MetricsRecord {
    /// Environment steps at the row (all ranks).
    pub env_steps: Option<f64>,
    /// Seconds of the update.
    pub time_total_s: Option<f64>,
    /// Success over the recent training episodes.
    pub success: Option<f64>,
    /// SPL over the recent training episodes.
    pub spl: Option<f64>,
    /// Human-collision rate over the recent training episodes.
    pub human_collision: Option<f64>,
    /// Mean return over the recent training episodes.
    pub reward: Option<f64>,
}

/// The rows of the `metrics.jsonl` text `text` (blank lines skipped), each with its 1-based
/// line number.
pub(crate) fn metrics_records(
    text: &str,
) -> impl Iterator<Item = (usize, serde_json::Result<MetricsRecord>)> + '_ {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(k, l)| (k + 1, serde_json::from_str(l)))
}

/// What a run folder holds for the tools around the trainer: `trainer --run-status DIR` prints
/// it as JSON (`xtask table1` reads it to skip, resume or start a run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFolder {
    /// The checkpoint `checkpoints/latest` names, when it exists
    /// (`runtime::latest_checkpoint`).
    pub latest: Option<PathBuf>,
    /// Environment steps of the last metrics row that has them (0 without rows).
    pub env_steps: u64,
    /// The rows' `time_total_s` summed: the training wall time, seconds.
    pub time_total_s: f64,
}

impl RunFolder {
    /// Reads `run_dir` (a folder without a metrics log has no steps); a metrics row that is
    /// not JSON is an error naming the file and line.
    pub fn read(run_dir: &Path) -> Result<Self> {
        let path = run_dir.join("metrics.jsonl");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(TrainError::io(&path, "cannot read it: ")(e)),
        };
        let mut out = Self {
            latest: runtime::latest_checkpoint(run_dir),
            env_steps: 0,
            time_total_s: 0.0,
        };
        for (line, row) in metrics_records(&text) {
            let row = row.map_err(|source| TrainError::MetricsRow {
                path: path.clone(),
                line,
                source,
            })?;
            if let Some(v) = row.env_steps.filter(|v| v.is_finite() && *v >= 0.0) {
                out.env_steps = v as u64;
            }
            out.time_total_s += row.time_total_s.unwrap_or(0.0);
        }
        Ok(out)
    }
}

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
    use super::{RunFolder, is_stray_tmp};

    /// The one reader of a run folder: the checkpoint `latest` names (its stem, or a full file
    /// name), the last step count and the summed update time of the metrics rows; a row that
    /// is not JSON is an error naming the file and line.
    #[test]
    fn a_run_folder_reads_as_its_checkpoint_steps_and_time() {
        let dir = std::env::temp_dir().join(format!("trainer-run-folder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
        let read = || RunFolder::read(&dir);
        let none = read().unwrap();
        assert_eq!(
            (none.latest, none.env_steps, none.time_total_s),
            (None, 0, 0.0)
        );
        let ck = dir.join("checkpoints/ckpt-000001.safetensors");
        std::fs::write(&ck, b"x").unwrap();
        std::fs::write(dir.join("checkpoints/latest"), "ckpt-000001\n").unwrap();
        std::fs::write(
            dir.join("metrics.jsonl"),
            "{\"env_steps\": 64.0, \"time_total_s\": 1.5}\n\n{\"env_steps\": 128.0, \"time_total_s\": 2.0, \"success\": null}\n",
        )
        .unwrap();
        let f = read().unwrap();
        assert_eq!(
            (f.latest.as_deref(), f.env_steps, f.time_total_s),
            (Some(ck.as_path()), 128, 3.5)
        );
        std::fs::write(dir.join("checkpoints/latest"), "ckpt-000001.safetensors").unwrap();
        assert_eq!(read().unwrap().latest.as_deref(), Some(ck.as_path()));
        std::fs::write(dir.join("metrics.jsonl"), "{\"env_steps\": 1}\nnot json\n").unwrap();
        let e = read().unwrap_err().to_string();
        assert!(
            e.contains("metrics.jsonl:2") && e.contains("not a metrics row"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
