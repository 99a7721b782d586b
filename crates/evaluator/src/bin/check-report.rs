//! `check-report REPORT/index.html`: loads a report in headless Chromium; exits non-zero on any
//! console message or an image that failed to decode.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::bail;
use clap::Parser;

/// Check that an evaluator report loads in headless Chromium without console errors.
#[derive(Debug, Parser)]
#[command(name = "check-report")]
struct Args {
    /// The report's index.html.
    #[arg(default_value = "report/index.html")]
    html: PathBuf,
    /// Browser binary (default: $CHROMIUM or /usr/bin/chromium).
    #[arg(long)]
    browser: Option<PathBuf>,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 120)]
    timeout_s: u64,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let out = evaluator::check_report(
        &a.html,
        a.browser.as_deref(),
        Duration::from_secs(a.timeout_s),
    )?;
    for line in &out.console {
        eprintln!("console: {line}");
    }
    if !out.passed() {
        bail!(
            "{}: {} console message(s){}",
            a.html.display(),
            out.console.len(),
            if out.images_ok {
                ""
            } else {
                ", images not all decoded (data-images != ok)"
            }
        );
    }
    println!(
        "{}: loaded in {} without console messages, all images decoded ({} bytes of DOM)",
        a.html.display(),
        out.browser.display(),
        out.dom_bytes
    );
    Ok(())
}
