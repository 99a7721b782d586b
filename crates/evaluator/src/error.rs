//! The evaluator's error type.

use std::path::PathBuf;

/// Everything that can stop an evaluation; messages are one line naming the file or value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A configuration value is unusable.
    #[error("config: {0}")]
    Config(String),
    /// Configuration, dataset, environments, the policy's input or a checkpoint (`runtime`).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
    /// The simulator refused an episode or a step.
    #[error(transparent)]
    Task(#[from] task::TaskError),
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    /// The renderer could not be created.
    #[error("render: {0}")]
    Render(#[from] render::RenderError),
    /// An episode finished without the trajectory log the evaluator asked for.
    #[error("episode {0}: no trajectory log")]
    NoLog(String),
    /// A plot could not be drawn (`plotting`; the message names the plot).
    #[error(transparent)]
    Plot(#[from] plotting::PlotError),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The report folder (`--out`) cannot be used: it exists and is not a report.
    #[error("--out {}: {reason}", path.display())]
    Out {
        /// The folder.
        path: PathBuf,
        /// Why it is refused.
        reason: String,
    },
    /// A trajectory log could not be read, checked or written (`encounters`).
    #[error(transparent)]
    Log(#[from] encounters::EncounterError),
    /// The held-out sweep's TensorBoard event file could not be written.
    #[error(transparent)]
    TensorBoard(#[from] tblog::TblogError),
    /// Serialising the report or the held-out rows failed.
    #[error("report: {0}")]
    Json(#[from] serde_json::Error),
    /// The logs given to `evaluator score` cannot make a report.
    #[error("report: {0}")]
    Report(String),
    /// A line of a JSON-lines file is not the record it should be.
    #[error("{}:{line}: {source}", path.display())]
    JsonLine {
        /// The file.
        path: PathBuf,
        /// The line (from 1).
        line: usize,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// The headless browser could not be started.
    #[error(
        "cannot start {} ({source}); install it with `apt-get install -y chromium` or set $CHROMIUM",
        browser.display()
    )]
    Browser {
        /// The browser binary tried.
        browser: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Waiting for the headless browser failed.
    #[error("waiting for {}: {source}", browser.display())]
    BrowserWait {
        /// The browser binary.
        browser: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The headless-browser check of a report failed.
    #[error("report check {}: {reason}", path.display())]
    Check {
        /// The HTML file.
        path: PathBuf,
        /// What went wrong (console errors, browser missing, …).
        reason: String,
    },
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, EvalError>;

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> EvalError {
    let path = path.into();
    move |source| EvalError::Io { path, source }
}
