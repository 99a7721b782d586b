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
        videos: 1,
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
    // the video decoded in the browser and animates: the page counted its frames
    assert_eq!(out.video_frames.len(), 1, "{out:?}");
    assert!(out.video_frames[0] > 1, "{out:?}");
}

/// A "video" of one frame is flagged by the page: the check can fail on a still image.
#[test]
fn chromium_flags_a_video_that_does_not_animate() {
    if !enabled() {
        eprintln!("skipped: set SOCNAV_CHROMIUM_TESTS=1 to run");
        return;
    }
    let dir = scratch("chromium_still");
    let mut gif = Vec::new();
    {
        let mut enc = image::codecs::gif::GifEncoder::new(&mut gif);
        let frame = image::Frame::new(image::RgbaImage::from_pixel(
            8,
            8,
            image::Rgba([9, 9, 9, 255]),
        ));
        enc.encode_frame(frame).unwrap();
    }
    let report = evaluator::Report {
        schema: "socnav-evaluator-report-1".into(),
        dataset: "none".into(),
        split: "test".into(),
        episodes_per_run: 0,
        rejected_episodes: 0,
        seeds: vec![0],
        resample_people: false,
        psc_threshold_m: 0.5,
        encounter_config: encounters::EncounterConfig::default(),
        agents: vec![],
    };
    let still = evaluator::Plot {
        file: "video_0.gif".into(),
        title: "still".into(),
        caption: "one frame".into(),
        bytes: gif,
    };
    let html = dir.join("index.html");
    std::fs::write(&html, evaluator::report::index_html(&report, "", &[still])).unwrap();
    let out = evaluator::check_report(&html, None, Duration::from_secs(60)).unwrap();
    assert_eq!(out.video_frames, vec![1], "{out:?}");
    assert!(!out.passed(), "{out:?}");
}
