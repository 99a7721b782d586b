//! The headless-Chromium check; runs only with `SOCNAV_CHROMIUM_TESTS=1` (needs the Debian
//! `chromium` package), as `.ci/run` does.

use std::time::Duration;

use crate::scratch;

fn enabled() -> bool {
    std::env::var_os("SOCNAV_CHROMIUM_TESTS").is_some_and(|v| v == "1")
}

#[test]
fn chromium_flags_console_errors_and_broken_images() {
    if !enabled() {
        eprintln!("skipped: set SOCNAV_CHROMIUM_TESTS=1 to run");
        return;
    }
    let dir = scratch("chromium_bad");
    let bad = dir.join("bad.html");
    std::fs::write(
        &bad,
        "<!DOCTYPE html><html><body><script>console.error('boom');</script></body></html>",
    )
    .unwrap();
    let out = evaluator::check_report(&bad, None, Duration::from_secs(60)).expect("browser runs");
    assert!(!out.passed());
    assert!(
        out.console.iter().any(|l| l.contains("boom")),
        "{:?}",
        out.console
    );
}

#[test]
fn chromium_loads_a_real_report_cleanly() {
    if !enabled() {
        eprintln!("skipped: set SOCNAV_CHROMIUM_TESTS=1 to run");
        return;
    }
    let dir = scratch("chromium_report");
    let cfg = evaluator::EvalConfig {
        agents: vec![evaluator::AgentSpec::Scripted("random".into())],
        dataset: crate::dataset(),
        episodes: Some(3),
        seeds: 1,
        out: dir.join("report"),
        ..evaluator::EvalConfig::default()
    };
    evaluator::evaluate(&cfg).unwrap();
    let out = evaluator::check_report(
        &dir.join("report/index.html"),
        None,
        Duration::from_secs(60),
    )
    .unwrap();
    assert!(out.passed(), "{out:?}");
}
