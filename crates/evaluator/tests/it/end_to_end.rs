use evaluator::{AgentSpec, EvalConfig, Report, evaluate};

use crate::{dataset, scratch};

fn small(out: std::path::PathBuf) -> EvalConfig {
    EvalConfig {
        agents: vec![AgentSpec::Scripted("oracle".into())],
        dataset: dataset(),
        episodes: Some(4),
        seeds: 2,
        out,
        ..EvalConfig::default()
    }
}

#[test]
fn oracle_on_a_small_split_writes_a_plausible_report() {
    let dir = scratch("oracle");
    let out = dir.join("report");
    let got = evaluate(&small(out.clone())).expect("evaluation runs");
    assert_eq!(got.episodes, 8);
    for f in [
        "metrics.json",
        "table.md",
        "trajectories.jsonl",
        "index.html",
        "encounter_counts.png",
        "encounter_esr.png",
        "curves_blind_corner.png",
    ] {
        let p = out.join(f);
        assert!(
            p.is_file() && std::fs::metadata(&p).unwrap().len() > 0,
            "{f} missing"
        );
    }
    // no temporary folder left beside the report
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let r: Report = serde_json::from_str(&text).expect("metrics.json parses");
    assert_eq!(r.schema, "socnav-evaluator-report-1");
    assert_eq!(
        (r.episodes_per_run, r.seeds.as_slice()),
        (4, &[0u64, 1][..])
    );
    let a = &r.agents[0];
    assert_eq!((a.name.as_str(), a.runs.len()), ("oracle", 2));
    let t = &a.table;
    let success = t.success.unwrap();
    let spl = t.spl.unwrap();
    let coll = t.human_collision.unwrap();
    assert!((0.0..=1.0).contains(&success.mean));
    assert!(spl.mean <= success.mean + 1e-9 && spl.mean >= 0.0);
    assert!(success.mean + coll.mean <= 1.0 + 1e-9);
    assert!((0.0..=1.0).contains(&t.psc.unwrap().mean));
    assert!(t.min_distance_m.unwrap().mean >= 0.0);
    // the oracle is deterministic and the people are stored: seeds agree exactly
    assert_eq!(success.std, 0.0);
    assert_eq!(a.runs[0].success, a.runs[1].success);
    // every encounter class is listed, counts agree with the pooled report
    assert_eq!(a.encounters.per_class.len(), 5);
    let pooled: usize = a.encounters.pooled.classes.values().map(|c| c.count).sum();
    assert_eq!(pooled, a.encounters.pooled.all.count);
    let totals: usize = a.encounters.per_class.values().map(|c| c.total).sum();
    assert_eq!(totals, pooled);

    // the logs are valid trajectory logs of the documented schema
    let logs = encounters::read_jsonl(out.join("trajectories.jsonl")).expect("logs parse");
    assert_eq!(logs.len(), 8);
    assert!(logs.iter().all(|l| l.agent.as_deref() == Some("oracle")));
    let steps: usize = a.runs.iter().map(|r| r.encounters.steps).sum();
    assert_eq!(steps, logs.iter().map(|l| l.steps.len()).sum::<usize>());
    // the log agrees with the simulator's own success flag
    let succ = logs.iter().filter(|l| l.success).count() as f64 / logs.len() as f64;
    assert!((succ - success.mean).abs() < 1e-9);

    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("data:image/png;base64,"));
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"));
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("| oracle |"));
}

#[test]
fn more_episodes_than_the_split_needs_resampled_people() {
    let dir = scratch("too_many");
    let mut cfg = small(dir.join("report"));
    cfg.episodes = Some(10_000);
    let e = evaluate(&cfg).unwrap_err().to_string();
    assert!(e.contains("--resample-people"), "{e}");
    assert!(!dir.join("report").exists());
}

#[test]
fn resampled_people_differ_between_seeds_and_repeat_with_the_seed() {
    let data =
        evaluator::load_episodes(&dataset(), None, "test", &task::TaskConfig::paper()).unwrap();
    let cfg = task::TaskConfig::paper();
    let a = evaluator::run::run_episodes(&data, 3, 1, true, &cfg).unwrap();
    let b = evaluator::run::run_episodes(&data, 3, 1, true, &cfg).unwrap();
    let c = evaluator::run::run_episodes(&data, 3, 2, true, &cfg).unwrap();
    let stored = evaluator::run::run_episodes(&data, 3, 1, false, &cfg).unwrap();
    assert_eq!(a, b);
    assert_ne!(a[0].people, c[0].people);
    assert_ne!(a[0].people, stored[0].people);
    assert_eq!(stored[0], data.episodes[0]);
    // cycling names the pass
    let n = data.episodes.len();
    let cyc = evaluator::run::run_episodes(&data, n + 1, 1, true, &cfg).unwrap();
    assert_eq!(
        cyc[n].episode_id,
        format!("{}~1", data.episodes[0].episode_id)
    );
}

#[test]
fn base64_matches_rfc4648_vectors() {
    use evaluator::report::base64;
    for (i, o) in [
        ("", ""),
        ("f", "Zg=="),
        ("fo", "Zm8="),
        ("foo", "Zm9v"),
        ("foobar", "Zm9vYmFy"),
    ] {
        assert_eq!(base64(i.as_bytes()), o);
    }
}
