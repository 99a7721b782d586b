//! JSON-lines reading and writing, and the documented schema.

use crate::{Scenario, build, line};
use encounters::{EncounterError, EpisodeLog, read_jsonl, read_jsonl_from, write_jsonl};
use std::path::PathBuf;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("encounters-it-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sample() -> EpisodeLog {
    let mut log = build(&Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), 5),
        vec![
            line((1.0, -3.0), (0.0, 0.1), 5),
            line((4.0, 0.0), (0.0, 0.0), 5),
        ],
    ));
    log.steps[2].people[1].geodesic_m = f32::INFINITY; // no path
    log.steps[3].people[0].collision = true;
    log.steps[3].human_collision = true;
    log.start_goal_geodesic_m = Some(4.5);
    log.agent = Some("oracle".into());
    log
}

#[test]
fn roundtrip_keeps_everything_including_no_path() {
    let dir = tmp_dir("roundtrip");
    let path = dir.join("traj.jsonl");
    let mut b = sample();
    b.episode_id = "second".into();
    write_jsonl(&path, &[sample(), b.clone()]).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.lines().count(), 2, "one episode per line");
    assert!(
        text.contains("\"geodesic_m\":null"),
        "no path is written as null"
    );
    let back = read_jsonl(&path).unwrap();
    assert_eq!(back, vec![sample(), b]);
    assert!(back[0].steps[2].people[1].geodesic_m.is_infinite());
    assert!(
        !dir.read_dir()
            .unwrap()
            .any(|e| { e.unwrap().file_name().to_string_lossy().contains(".tmp") }),
        "no temporary file left"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn errors_name_the_file_and_line() {
    let good = serde_json::to_string(&sample()).unwrap();
    let text = format!("{good}\n\n{{\"episode_id\": 3}}\n");
    let err = read_jsonl_from(text.as_bytes(), "runs/x.jsonl").unwrap_err();
    assert!(
        matches!(err, EncounterError::Parse { line: 3, .. }),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with("runs/x.jsonl:3: not a trajectory log episode"),
        "{msg}"
    );

    let missing = std::env::temp_dir().join("encounters-no-such-file.jsonl");
    let msg = read_jsonl(&missing).unwrap_err().to_string();
    assert!(msg.contains("encounters-no-such-file.jsonl"), "{msg}");
}

#[test]
fn invalid_episodes_are_rejected_with_the_reason() {
    let check = |edit: &dyn Fn(&mut EpisodeLog), reason: &str| {
        let mut log = sample();
        edit(&mut log);
        let text = format!("\n{}\n", serde_json::to_string(&log).unwrap());
        let err = read_jsonl_from(text.as_bytes(), "a.jsonl").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("a.jsonl:2: episode \"test\": ") && msg.contains(reason),
            "{msg}"
        );
    };
    check(&|l| l.steps[3].t = 7, "t must be consecutive");
    check(
        &|l| l.steps[4].people.pop().map(drop).unwrap_or(()),
        "has 1 people",
    );
    check(&|l| l.steps[1].people[0].euclidean_m = -1.0, "person 0");
    check(&|l| l.schema_version = 99, "schema version 99");
}

#[test]
fn the_documented_example_parses() {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/TRAJECTORY_SCHEMA.md"
    ))
    .expect("docs/TRAJECTORY_SCHEMA.md exists");
    let start = doc.find("```json\n").expect("a ```json example") + "```json\n".len();
    let end = start + doc[start..].find("```").unwrap();
    let example: String = doc[start..end]
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    let logs = read_jsonl_from(example.as_bytes(), "TRAJECTORY_SCHEMA.md").unwrap();
    assert_eq!(logs.len(), 1);
    let log = &logs[0];
    assert_eq!(log.steps.len(), 2);
    assert_eq!(log.people_count(), 2);
    assert!(log.steps[1].people[1].geodesic_m.is_infinite());
}
