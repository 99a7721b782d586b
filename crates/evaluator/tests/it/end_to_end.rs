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

    // The table against numbers recomputed here from the trajectory logs alone, with the
    // definitions of SPEC §8 (SPL = S·ℓ / max(p, ℓ), p summed over 3D steps; rates per run,
    // then mean over runs), not read back from the evaluator's own accumulators.
    let logs = encounters::read_jsonl(out.join("trajectories.jsonl")).expect("logs parse");
    assert_eq!(logs.len(), 8);
    assert!(logs.iter().all(|l| l.agent.as_deref() == Some("oracle")));
    let per_run = |seed: u64, f: &dyn Fn(&encounters::EpisodeLog) -> f64| -> f64 {
        let run: Vec<_> = logs.iter().filter(|l| l.seed == Some(seed)).collect();
        assert_eq!(run.len(), 4, "seed {seed}");
        run.iter().map(|l| f(l)).sum::<f64>() / run.len() as f64
    };
    let over_runs =
        |f: &dyn Fn(&encounters::EpisodeLog) -> f64| (per_run(0, f) + per_run(1, f)) / 2.0;
    let spl_of = |l: &encounters::EpisodeLog| -> f64 {
        let ell = f64::from(l.start_goal_geodesic_m.expect("ℓ is logged"));
        let p: f64 = l
            .steps
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0].agent.position, w[1].agent.position);
                let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                f64::from((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            })
            .sum();
        if l.success { ell / p.max(ell) } else { 0.0 }
    };
    let t = &a.table;
    let close = |name: &str, got: f64, want: f64| {
        assert!(
            (got - want).abs() < 1e-4,
            "{name}: table {got}, from the logs {want}"
        );
    };
    close(
        "success",
        t.success.unwrap().mean,
        over_runs(&|l| f64::from(u8::from(l.success))),
    );
    close(
        "human collision",
        t.human_collision.unwrap().mean,
        over_runs(&|l| f64::from(u8::from(l.human_collision))),
    );
    close("spl", t.spl.unwrap().mean, over_runs(&spl_of));
    // (the oracle's paths are no longer than ℓ, so its SPL equals its success here; SPL below
    // success is worked by hand in task's `spl_of_a_detour_is_ell_over_the_path` and in
    // `score`'s converted logs)
    // the oracle is deterministic and the people are stored: seeds agree exactly
    assert_eq!(t.success.unwrap().std, 0.0);
    assert_eq!(a.runs[0].success, a.runs[1].success);

    // encounter counts per class: tallied here from each log's encounters
    let ecfg = encounters::EncounterConfig::default();
    let mut tally = std::collections::BTreeMap::new();
    for l in &logs {
        for e in encounters::extract_encounters(l, &ecfg) {
            *tally.entry(e.class).or_insert(0usize) += 1;
        }
    }
    assert_eq!(a.encounters.per_class.len(), 5);
    for (class, stats) in &a.encounters.pooled.classes {
        assert_eq!(
            stats.count,
            tally.get(class).copied().unwrap_or(0),
            "{class:?}"
        );
        assert_eq!(
            a.encounters.per_class[class].total, stats.count,
            "{class:?}"
        );
    }
    assert_eq!(a.encounters.pooled.all.count, tally.values().sum::<usize>());
    let steps: usize = a.runs.iter().map(|r| r.encounters.steps).sum();
    assert_eq!(steps, logs.iter().map(|l| l.steps.len()).sum::<usize>());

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
        evaluator::load_episodes(&dataset(), None, false, "test", &task::TaskConfig::paper())
            .unwrap();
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
