//! Env step throughput without images: one env with 3 people (target ≥ 500 000 steps/s per
//! core), and a `VecEnv` of 64 envs on 2 threads.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scene::HouseConfig;
use task::{Env, EpisodeList, ProceduralConfig, TaskConfig, VecEnv, procedural_episodes};

fn setup() -> task::ProceduralEpisodes {
    procedural_episodes(7, 64, &HouseConfig::default(), &ProceduralConfig::default()).unwrap()
}

/// Random actions, precomputed so the RNG is not measured.
fn actions(n: usize) -> Vec<[f32; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| [rng.random_range(-0.2..1.0), rng.random_range(-1.0..1.0)])
        .collect()
}

fn bench(c: &mut Criterion) {
    let set = setup();
    // Episodes do not end on collision or timeout here, so every iteration is a real step.
    let cfg = TaskConfig {
        human_collision_distance_m: 0.0,
        max_steps: u32::MAX,
        ..TaskConfig::paper()
    };
    let acts = actions(4096);

    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(1));
    let e = set.episodes[0].clone();
    let scene = set
        .scenes
        .iter()
        .find(|s| s.name == e.scene_id)
        .unwrap()
        .clone();
    let mut env = Env::new(cfg.clone(), scene, e).unwrap();
    let mut k = 0usize;
    g.bench_function("one_env_3_people", |b| {
        b.iter(|| {
            if env.is_done() {
                env.reset();
            }
            k = (k + 1) % acts.len();
            black_box(env.step(black_box(acts[k])).unwrap());
        })
    });
    // What one step is made of, on the same episode: the goal distance (one per moving step:
    // the goal field's query, and polyanya's geodesic as the baseline it replaced; the field
    // is built once per episode), the sliding move, and the people.
    let nav = &env.scene().navmesh;
    let goal = env.goal();
    let pts: Vec<_> = {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        (0..256)
            .map(|_| nav.sample_navigable(&mut rng, true))
            .collect()
    };
    let mut k = 0usize;
    g.bench_function("part_geodesic_to_goal", |b| {
        b.iter(|| {
            k = (k + 1) % pts.len();
            black_box(nav.geodesic_distance(black_box(pts[k]), goal))
        })
    });
    let field = nav.goal_field(goal);
    g.bench_function("part_goal_field_query", |b| {
        b.iter(|| {
            k = (k + 1) % pts.len();
            black_box(field.distance(nav, black_box(pts[k])))
        })
    });
    g.bench_function("part_goal_field_build", |b| {
        b.iter(|| black_box(nav.goal_field(black_box(goal))))
    });
    g.bench_function("part_try_step", |b| {
        b.iter(|| {
            k = (k + 1) % pts.len();
            let p = pts[k];
            black_box(nav.try_step(black_box(p), p + glam::Vec3::new(0.18, 0.0, -0.18)))
        })
    });
    let mut crowd = env.crowd().clone();
    g.bench_function("part_people_3", |b| b.iter(|| crowd.step(nav, None)));
    g.finish();

    let mut g = c.benchmark_group("vec_env_step");
    g.throughput(Throughput::Elements(64));
    let list = Arc::new(EpisodeList::new(set.scene_map(), set.episodes.clone(), &cfg).unwrap());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut v = VecEnv::new(&cfg, 64, list, 3, None).unwrap();
    let mut batch = vec![[0.0f32; 2]; 64];
    let mut k = 0usize;
    // `install` per step, as a caller outside the pool pays it: a wake-up of the pool's
    // threads and a blocking wait for every step
    g.bench_function("64_envs_2_threads_install_per_step", |b| {
        b.iter(|| {
            for a in &mut batch {
                k = (k + 1) % acts.len();
                *a = acts[k];
            }
            pool.install(|| v.step(&batch).unwrap());
        })
    });
    // the loop itself runs on a pool thread (how a trainer should drive it): no hand-off
    g.bench_function("64_envs_2_threads", |b| {
        pool.install(|| {
            b.iter(|| {
                for a in &mut batch {
                    k = (k + 1) % acts.len();
                    *a = acts[k];
                }
                v.step(&batch).unwrap();
            })
        })
    });
    // the same vector on one thread: what the 2-thread number is measured against
    let pool1 = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    g.bench_function("64_envs_1_thread", |b| {
        pool1.install(|| {
            b.iter(|| {
                for a in &mut batch {
                    k = (k + 1) % acts.len();
                    *a = acts[k];
                }
                v.step(&batch).unwrap();
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
