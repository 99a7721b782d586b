//! JSON-lines reading and writing of [`EpisodeLog`]s: one episode per line.

use crate::error::{EncounterError, Result};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use trajectory::EpisodeLog;

/// Reads every episode of a `.jsonl` trajectory log (blank lines are skipped) and validates
/// it ([`EpisodeLog::validate`]). Errors name the file and the 1-based line.
pub fn read_jsonl(path: impl AsRef<Path>) -> Result<Vec<EpisodeLog>> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|source| EncounterError::Io {
        path: path.to_owned(),
        source,
    })?;
    read_jsonl_from(BufReader::new(file), path)
}

/// As [`read_jsonl`], from any reader; `path` only names the source in errors.
pub fn read_jsonl_from(reader: impl BufRead, path: impl AsRef<Path>) -> Result<Vec<EpisodeLog>> {
    let path = path.as_ref();
    let mut logs = Vec::new();
    for (k, line) in reader.lines().enumerate() {
        let line = line.map_err(|source| EncounterError::Io {
            path: path.to_owned(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        logs.push(parse_line(&line, path, k + 1)?);
    }
    Ok(logs)
}

/// Parses and validates one line (one episode) of a trajectory log.
pub fn parse_line(line: &str, path: &Path, line_no: usize) -> Result<EpisodeLog> {
    let log: EpisodeLog = serde_json::from_str(line).map_err(|source| EncounterError::Parse {
        path: path.to_owned(),
        line: line_no,
        source,
    })?;
    log.validate()
        .map_err(|reason| EncounterError::InvalidLog {
            path: path.to_owned(),
            line: line_no,
            episode_id: log.episode_id.clone(),
            reason,
        })?;
    Ok(log)
}

/// Appends one episode as one line to `w` (for writers that stream episodes as they end).
pub fn write_episode(w: &mut impl Write, log: &EpisodeLog) -> Result<()> {
    serde_json::to_writer(&mut *w, log).map_err(|source| EncounterError::Serialise {
        episode_id: log.episode_id.clone(),
        source,
    })?;
    w.write_all(b"\n")
        .map_err(|source| EncounterError::Serialise {
            episode_id: log.episode_id.clone(),
            source: serde_json::Error::io(source),
        })
}

/// Writes `logs` to `path`, one episode per line, atomically: the data goes to a temporary
/// file beside `path` that is renamed over it, so no partial file is ever left at `path`.
pub fn write_jsonl(path: impl AsRef<Path>, logs: &[EpisodeLog]) -> Result<()> {
    let path = path.as_ref();
    let tmp = tmp_path(path);
    let io_err = |p: &Path| {
        let p = p.to_owned();
        move |source| EncounterError::Io { path: p, source }
    };
    let result = (|| {
        let file = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        let mut w = BufWriter::new(file);
        for log in logs {
            write_episode(&mut w, log)?;
        }
        let file = w.into_inner().map_err(|e| EncounterError::Io {
            path: tmp.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}
