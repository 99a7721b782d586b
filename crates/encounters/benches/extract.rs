//! Encounter extraction over a 1 000 000-step trajectory log (target ≥ 5 M steps/s), against
//! parsing the same kind of log from JSON lines (the step every evaluation pays first).
//!
//! `cargo bench -p encounters --bench extract -- --warm-up-time 1 --measurement-time 3`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use encounters::{
    EncounterAccumulator, EncounterConfig, EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep,
    extract_encounters_into, read_jsonl_from, write_episode,
};
use std::hint::black_box;

const EPISODES: usize = 2_000;
const STEPS: usize = 500;
const PEOPLE: usize = 3;

/// Deterministic generator (no RNG crate): a 64-bit LCG.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// An episode in an 8 × 8 m room: the agent wanders at up to 0.25 m/step, people walk
/// straight at 0.5 m/step and bounce off the walls; visibility = 79° field of view, and a
/// "wall" on x = 0 adds 1.5 m to geodesics across it and hides people behind it.
fn episode(id: usize, rng: &mut Lcg) -> EpisodeLog {
    let mut a = [rng.next() * 8.0, rng.next() * 8.0];
    let mut yaw = rng.next() * std::f32::consts::TAU;
    let mut p: Vec<[f32; 4]> = (0..PEOPLE)
        .map(|_| {
            let h = rng.next() * std::f32::consts::TAU;
            [
                rng.next() * 8.0,
                rng.next() * 8.0,
                0.5 * h.cos(),
                0.5 * h.sin(),
            ]
        })
        .collect();
    let mut steps = Vec::with_capacity(STEPS);
    for t in 0..STEPS {
        let lin = rng.next() * 1.2 - 0.2;
        yaw += (rng.next() - 0.5) * 0.35;
        a[0] = (a[0] - 0.25 * lin * yaw.sin()).clamp(0.0, 8.0);
        a[1] = (a[1] - 0.25 * lin * yaw.cos()).clamp(0.0, 8.0);
        let people = p
            .iter_mut()
            .map(|q| {
                for k in 0..2 {
                    q[k] += q[k + 2];
                    if !(0.0..=8.0).contains(&q[k]) {
                        q[k + 2] = -q[k + 2];
                        q[k] = q[k].clamp(0.0, 8.0);
                    }
                }
                let (dx, dz) = (q[0] - a[0], q[1] - a[1]);
                let e = (dx * dx + dz * dz).sqrt();
                let across = (q[0] < 4.0) != (a[0] < 4.0);
                let ahead = -yaw.sin() * dx - yaw.cos() * dz;
                PersonRecord {
                    position: [q[0], 0.0, q[1]],
                    yaw_rad: (-q[2]).atan2(-q[3]),
                    visible: !across && ahead > e * 0.77,
                    geodesic_m: if across { e + 1.5 } else { e },
                    euclidean_m: e,
                    collision: false,
                }
            })
            .collect();
        steps.push(TrajectoryStep {
            t: t as u32,
            agent: PoseRecord {
                position: [a[0], 0.0, a[1]],
                yaw_rad: yaw,
            },
            action: [lin, 0.0],
            lin_vel_norm: lin,
            people,
            human_collision: false,
            hit_navmesh: false,
        });
    }
    EpisodeLog {
        schema_version: encounters::SCHEMA_VERSION,
        episode_id: id.to_string(),
        scene_id: "bench".into(),
        agent: None,
        seed: None,
        goal_position: None,
        start_goal_geodesic_m: None,
        success: false,
        human_collision: false,
        steps,
    }
}

fn bench(c: &mut Criterion) {
    let mut rng = Lcg(7);
    let logs: Vec<EpisodeLog> = (0..EPISODES).map(|i| episode(i, &mut rng)).collect();
    let total: usize = logs.iter().map(|l| l.steps.len()).sum();
    let cfg = EncounterConfig::default();
    let mut scratch = Vec::new();
    let found: usize = logs
        .iter()
        .map(|l| {
            scratch.clear();
            extract_encounters_into(l, &cfg, &mut scratch);
            scratch.len()
        })
        .sum();
    eprintln!("log: {EPISODES} episodes, {total} steps, {PEOPLE} people, {found} encounters");

    let mut g = c.benchmark_group("encounters_1M_steps");
    g.throughput(Throughput::Elements(total as u64));
    g.sample_size(10);
    g.bench_function("extract", |b| {
        b.iter(|| {
            let mut n = 0;
            for l in &logs {
                scratch.clear();
                extract_encounters_into(black_box(l), &cfg, &mut scratch);
                n += scratch.len();
            }
            n
        })
    });
    g.bench_function("extract_and_aggregate", |b| {
        b.iter(|| {
            let mut acc = EncounterAccumulator::new(&cfg);
            for l in &logs {
                acc.add_log(black_box(l), &mut scratch);
            }
            acc.finish()
        })
    });
    g.finish();

    // Baseline: parsing 100 000 steps of the same log from JSON lines.
    let sub = &logs[..EPISODES / 10];
    let mut text = Vec::new();
    for l in sub {
        write_episode(&mut text, l).unwrap();
    }
    let sub_steps: usize = sub.iter().map(|l| l.steps.len()).sum();
    let mut g = c.benchmark_group("baseline_100k_steps");
    g.throughput(Throughput::Elements(sub_steps as u64));
    g.sample_size(10);
    g.bench_function("serde_json_parse", |b| {
        b.iter(|| {
            read_jsonl_from(black_box(&text[..]), "bench")
                .unwrap()
                .len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
