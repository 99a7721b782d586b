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

/// An episode of 5 segments of 100 steps; in each the agent walks straight (0.1 m/step, a
/// random heading) and person 0 plays one scripted situation in the agent's frame — head-on,
/// 90° crossing, crossing from behind a wall (hidden, geodesic 1 m longer), following, or
/// far away — with jitter; person 1 wanders far off, person 2 follows in some segments.
/// Visibility is a 79° field of view (and the wall).
fn episode(id: usize, rng: &mut Lcg) -> EpisodeLog {
    let mut steps = Vec::with_capacity(STEPS);
    let mut a0 = [0.0f32, 0.0];
    for seg in 0..STEPS / 100 {
        let h = rng.next() * std::f32::consts::TAU;
        let (f, r) = ([-h.sin(), -h.cos()], [h.cos(), -h.sin()]);
        let kind = (rng.next() * 5.0) as usize;
        let follow2 = rng.next() < 0.3;
        let jit = 0.3 * (rng.next() - 0.5);
        for k in 0..100 {
            let t = (seg * 100 + k) as u32;
            let kf = k as f32;
            let lin = 0.4 + 0.1 * (rng.next() - 0.5);
            let a = [a0[0] + 0.1 * kf * f[0], a0[1] + 0.1 * kf * f[1]];
            let at =
                |df: f32, dr: f32| [a0[0] + df * f[0] + dr * r[0], a0[1] + df * f[1] + dr * r[1]];
            // (position in the agent's start frame, hidden behind a wall)
            let (p0, hidden) = match kind {
                0 => (at(6.0 - 0.1 * kf, 0.5 + jit), false),
                1 => (at(4.0 + jit, -1.5 + 0.05 * kf), false),
                2 => (at(4.0 + jit, -2.0 + 0.04 * kf), -2.0 + 0.04 * kf < -0.9),
                3 => (at(1.5 + 0.1 * kf, 0.2 + jit), false),
                _ => (at(0.1 * kf, 10.0), false),
            };
            let p1 = at(0.05 * kf, -12.0 + jit);
            let p2 = if follow2 {
                at(2.2 + 0.1 * kf, -0.4)
            } else {
                at(-8.0, 8.0)
            };
            let people = [(p0, hidden), (p1, false), (p2, false)]
                .iter()
                .map(|&(q, hid)| {
                    let (dx, dz) = (q[0] - a[0], q[1] - a[1]);
                    let e = (dx * dx + dz * dz).sqrt();
                    let ahead = f[0] * dx + f[1] * dz;
                    PersonRecord {
                        position: [q[0], 0.0, q[1]],
                        yaw_rad: h,
                        visible: !hid && ahead > e * 0.77,
                        geodesic_m: if hid { e + 1.0 } else { e },
                        euclidean_m: e,
                        collision: false,
                    }
                })
                .collect();
            steps.push(TrajectoryStep {
                t,
                agent: PoseRecord {
                    position: [a[0], 0.0, a[1]],
                    yaw_rad: h,
                },
                action: [lin, 0.0],
                lin_vel_norm: lin,
                people,
                human_collision: false,
                hit_navmesh: false,
            });
        }
        a0 = [a0[0] + 10.0 * f[0], a0[1] + 10.0 * f[1]];
    }
    EpisodeLog {
        steps,
        ..EpisodeLog::new(id.to_string(), "bench")
    }
}

fn bench(c: &mut Criterion) {
    let mut rng = Lcg(7);
    let logs: Vec<EpisodeLog> = (0..EPISODES).map(|i| episode(i, &mut rng)).collect();
    let total: usize = logs.iter().map(|l| l.steps.len()).sum();
    let cfg = EncounterConfig::default();
    let mut scratch = Vec::new();
    let mut acc = EncounterAccumulator::new(&cfg);
    for l in &logs {
        acc.add_log(l, &mut scratch);
    }
    let report = acc.finish();
    let per_class: Vec<String> = report
        .classes
        .iter()
        .map(|(c, s)| format!("{c} {}", s.count))
        .collect();
    eprintln!(
        "log: {EPISODES} episodes, {total} steps, {PEOPLE} people, {} encounters ({})",
        report.all.count,
        per_class.join(", ")
    );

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
