//! The headless-Chromium check of a report: load `index.html`, dump the DOM after the load
//! event, and fail on any console message (the report logs nothing when it is sound; its
//! inline script logs an error when an image fails to decode) or when the page's own image
//! check did not report `data-images="ok"`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::error::{EvalError, Result};

/// What the browser reported.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckOutcome {
    /// The browser binary used.
    pub browser: PathBuf,
    /// Console messages (each a failure).
    pub console: Vec<String>,
    /// The page's image self-check passed (`data-images="ok"` on `<body>`: every image
    /// decoded and every episode video has more than one frame).
    pub images_ok: bool,
    /// Frames of each episode video, counted by the page in the browser
    /// (`data-video-frames`), in report order.
    pub video_frames: Vec<usize>,
    /// Bytes of the dumped DOM.
    pub dom_bytes: usize,
}

impl CheckOutcome {
    /// No console message and every image decoded.
    pub fn passed(&self) -> bool {
        self.console.is_empty() && self.images_ok
    }
}

/// Loads `html` in headless Chromium (`browser`, default `/usr/bin/chromium`, or `$CHROMIUM`)
/// and reports what happened; an error when the browser cannot run or times out.
pub fn check_report(
    html: &Path,
    browser: Option<&Path>,
    timeout: Duration,
) -> Result<CheckOutcome> {
    let fail = |reason: String| EvalError::Check {
        path: html.to_path_buf(),
        reason,
    };
    let abs = std::fs::canonicalize(html).map_err(crate::error::io_err(html))?;
    let browser = browser
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("CHROMIUM").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    let profile = std::env::temp_dir().join(format!(
        "socnav-check-report-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    std::fs::create_dir_all(&profile).map_err(crate::error::io_err(&profile))?;
    let url = format!("file://{}", abs.display());
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(&url)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| EvalError::Browser {
            browser: browser.clone(),
            source,
        })?;
    // Drain both pipes on threads so a chatty browser cannot block on a full pipe.
    let mut so = child.stdout.take();
    let mut se = child.stderr.take();
    let out_t = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(p) = so.as_mut() {
            let _ = p.read_to_string(&mut s);
        }
        s
    });
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(p) = se.as_mut() {
            let _ = p.read_to_string(&mut s);
        }
        s
    });
    let start = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(st)) => break st,
            Ok(None) if start.elapsed() > timeout => {
                let _ = child.kill();
                let _ = child.wait();
                let _ = std::fs::remove_dir_all(&profile);
                return Err(fail(format!(
                    "{} did not finish within {timeout:?}",
                    browser.display()
                )));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(source) => return Err(EvalError::BrowserWait { browser, source }),
        }
    };
    let dom = out_t.join().unwrap_or_default();
    let log = err_t.join().unwrap_or_default();
    let _ = std::fs::remove_dir_all(&profile);
    if !status.success() {
        let last = log.lines().last().unwrap_or_default().to_string();
        return Err(fail(format!(
            "{} exited with {status}: {last}",
            browser.display()
        )));
    }
    if dom.trim().is_empty() {
        return Err(fail("the browser dumped an empty DOM".into()));
    }
    let console = log
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(|l| l.split_once("] ").map_or(l, |(_, m)| m).to_string())
        .collect();
    let video_frames = dom
        .split_once("data-video-frames=\"")
        .and_then(|(_, rest)| rest.split_once('"'))
        .map(|(list, _)| {
            list.split(',')
                .filter_map(|k| k.trim().parse().ok())
                .collect()
        })
        .unwrap_or_default();
    Ok(CheckOutcome {
        browser,
        console,
        images_ok: dom.contains("data-images=\"ok\""),
        video_frames,
        dom_bytes: dom.len(),
    })
}
