//! `--out DIR` never deletes a folder that is not a report (issue 16, part 1): a report folder
//! carries `REPORT_MARKER`; anything else non-empty is a one-line error naming DIR.

use std::path::Path;

use evaluator::{AgentSpec, EvalConfig, REPORT_MARKER, check_out_dir, evaluate};

use crate::{dataset, scratch};

fn oracle(out: &Path) -> EvalConfig {
    EvalConfig {
        agents: vec![AgentSpec::Scripted("oracle".into())],
        dataset: dataset(),
        episodes: Some(1),
        seeds: 1,
        out: out.to_path_buf(),
        progress: false,
        ..EvalConfig::default()
    }
}

/// `check_out_dir(out)` is `Ok` (`None`) or an error containing `expected`; it is one line and
/// names the folder.
fn check(out: &Path, expected: Option<&str>) {
    let got = check_out_dir(out).err().map(|e| e.to_string());
    match (got.as_deref(), expected) {
        (None, None) => {}
        (Some(e), Some(want)) => {
            assert!(!e.contains('\n'), "not one line: {e}");
            assert!(
                e.contains(&format!("--out {}", out.display())),
                "does not name the folder: {e}"
            );
            assert!(e.contains(want), "{e:?} lacks {want:?}");
        }
        (got, want) => panic!("{}: got {got:?}, expected {want:?}", out.display()),
    }
}

#[test]
fn out_dir_check_allows_only_missing_empty_or_marked_folders() {
    let dir = scratch("out_check");
    check(&dir.join("missing"), None);
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    check(&empty, None);
    let marked = dir.join("marked");
    std::fs::create_dir_all(&marked).unwrap();
    std::fs::write(marked.join(REPORT_MARKER), b"").unwrap();
    std::fs::write(marked.join("metrics.json"), b"{}").unwrap();
    check(&marked, None);
    let precious = dir.join("precious");
    std::fs::create_dir_all(precious.join("sub")).unwrap();
    std::fs::write(precious.join("notes.txt"), b"keep me").unwrap();
    check(&precious, Some("is not an evaluator report"));
    // an old-style report (no marker) is refused too: the user removes it once
    let unmarked = dir.join("unmarked");
    std::fs::create_dir_all(&unmarked).unwrap();
    std::fs::write(unmarked.join("metrics.json"), b"{}").unwrap();
    check(&unmarked, Some("no .socnav-report marker"));
    let file = dir.join("file.txt");
    std::fs::write(&file, b"x").unwrap();
    check(&file, Some("is not a folder"));
    #[cfg(unix)]
    {
        let link = dir.join("link");
        std::os::unix::fs::symlink(&empty, &link).unwrap();
        check(&link, Some("symbolic link"));
    }
}

/// The bug: `--out scratch/precious` removed `notes.txt` and `sub/data.bin` with exit 0.
#[test]
fn out_over_a_folder_that_is_not_a_report_is_refused_and_left_intact() {
    let dir = scratch("out_precious");
    let precious = dir.join("precious");
    std::fs::create_dir_all(precious.join("sub")).unwrap();
    std::fs::write(precious.join("notes.txt"), b"keep me").unwrap();
    std::fs::write(precious.join("sub/data.bin"), [1u8, 2, 3]).unwrap();
    let e = evaluate(&oracle(&precious)).unwrap_err().to_string();
    assert!(!e.contains('\n'), "not one line: {e}");
    assert!(e.contains(&precious.display().to_string()), "{e}");
    assert!(e.contains("refusing to replace it"), "{e}");
    assert_eq!(
        std::fs::read(precious.join("notes.txt")).unwrap(),
        b"keep me"
    );
    assert_eq!(
        std::fs::read(precious.join("sub/data.bin")).unwrap(),
        [1, 2, 3]
    );
    // nothing was left beside it (no temporary or backup folder)
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
}

#[test]
fn a_report_carries_the_marker_and_may_be_replaced_by_the_next() {
    let dir = scratch("out_replace");
    let out = dir.join("report");
    std::fs::create_dir_all(&out).unwrap(); // empty: allowed
    evaluate(&oracle(&out)).expect("evaluates into an empty folder");
    assert!(out.join(REPORT_MARKER).is_file());
    std::fs::write(out.join("stale.txt"), b"from the old report").unwrap();
    evaluate(&oracle(&out)).expect("replaces its own report");
    assert!(out.join(REPORT_MARKER).is_file());
    assert!(out.join("metrics.json").is_file());
    assert!(
        !out.join("stale.txt").exists(),
        "the old report was replaced"
    );
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
}
