//! Evaluation loop throughput with the oracle, no images: episodes/s of
//! - `bare`: the task alone (`task::run_episode`, no trajectory log) — the baseline;
//! - `logged`: the evaluator's scripted loop (`run_scripted`: log recorded and converted);
//! - `scored`: `logged` plus per-episode metrics and the encounter protocol (`summarise_run`).
//!
//! All on the first 8 episodes of the shipped test split, one thread (rayon pool of 1), so
//! the ratios show the evaluator's overhead over the simulator itself.

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use encounters::EncounterConfig;
use evaluator::run::{load_episodes, run_episodes, run_scripted};
use indicatif::ProgressBar;

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("rayon pool");
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/hm3ds"));
    let task = task::TaskConfig::paper();
    let data = load_episodes(root, None, false, "test", &task).expect("shipped test split");
    let n = 8.min(data.episodes.len());
    let eps = run_episodes(&data, n, 0, false, &task).expect("episodes");
    let steps: u64 = {
        let pb = ProgressBar::hidden();
        let r = pool
            .install(|| run_scripted("oracle", &task, &data, &eps, 0, &pb))
            .expect("run");
        r.logs.iter().map(|l| l.steps.len() as u64 - 1).sum()
    };
    eprintln!("{n} episodes, {steps} steps per iteration");
    let mut g = c.benchmark_group("eval_loop_oracle");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("bare", |b| {
        b.iter(|| {
            for (j, spec) in eps.iter().enumerate() {
                let scene = data.scenes[&spec.scene_id].clone();
                let mut env = task::Env::new(task.clone(), scene, spec.clone()).expect("env");
                let mut agent = task::Oracle::new(task::OracleConfig::default());
                let mut rng = task::episode_rng(0, j, 0);
                std::hint::black_box(
                    task::run_episode(&mut env, &mut agent, &mut rng).expect("episode"),
                );
            }
        });
    });
    g.bench_function("logged", |b| {
        let pb = ProgressBar::hidden();
        b.iter(|| {
            pool.install(|| run_scripted("oracle", &task, &data, &eps, 0, &pb))
                .expect("run")
        });
    });
    g.bench_function("scored", |b| {
        let pb = ProgressBar::hidden();
        let enc = EncounterConfig::default();
        b.iter(|| {
            let r = pool
                .install(|| run_scripted("oracle", &task, &data, &eps, 0, &pb))
                .expect("run");
            std::hint::black_box(evaluator::summary::summarise_run(&r, &enc))
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
