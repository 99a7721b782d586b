//! Navmesh build, geodesic distance, goal field and try_step benches (numbers in docs/bench/scene.md).

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, LoadConfig, NavMesh, NavMeshConfig, UpAxis, generate_house, load_mesh};

fn simple_room() -> scene::SceneMesh {
    let p = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/scenes/simple_room.glb"
    ));
    load_mesh(p, &LoadConfig { up_axis: UpAxis::Z }).expect("simple_room.glb")
}

fn benches(c: &mut Criterion) {
    let cfg = NavMeshConfig::default();
    let room = simple_room();
    let house = generate_house(7, &HouseConfig::default()).mesh;
    let coarse = NavMeshConfig {
        cell_size_m: 0.05,
        ..NavMeshConfig::default()
    };
    c.bench_function("navmesh_build/simple_room", |b| {
        b.iter(|| NavMesh::build(black_box(&room), &cfg).unwrap())
    });
    c.bench_function("navmesh_build/house7", |b| {
        b.iter(|| NavMesh::build(black_box(&house), &cfg).unwrap())
    });
    c.bench_function("navmesh_build/house7_cell0.05", |b| {
        b.iter(|| NavMesh::build(black_box(&house), &coarse).unwrap())
    });

    let nav = NavMesh::build(&house, &cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pairs: Vec<(Vec3, Vec3)> = (0..256)
        .map(|_| {
            (
                nav.sample_navigable(&mut rng, true),
                nav.sample_navigable(&mut rng, true),
            )
        })
        .collect();
    let mut i = 0;
    c.bench_function("geodesic_distance/house7", |b| {
        b.iter(|| {
            i = (i + 1) % pairs.len();
            let (a, z) = pairs[i];
            black_box(nav.geodesic_distance(a, z))
        })
    });
    // the per-goal distance field: built once per goal, then one query per point; the
    // polyanya query above is its baseline
    let goal = pairs[0].1;
    c.bench_function("goal_field_build/house7", |b| {
        b.iter(|| black_box(nav.goal_field(black_box(goal))))
    });
    let field = nav.goal_field(goal);
    c.bench_function("goal_field_query/house7", |b| {
        b.iter(|| {
            i = (i + 1) % pairs.len();
            black_box(field.distance(&nav, black_box(pairs[i].0)))
        })
    });
    c.bench_function("geodesic_distance_to_goal/house7", |b| {
        b.iter(|| {
            i = (i + 1) % pairs.len();
            black_box(nav.geodesic_distance(black_box(pairs[i].0), goal))
        })
    });
    // baseline: the straight-line distance (what a geodesic costs on top of it)
    c.bench_function("euclidean_distance/house7", |b| {
        b.iter(|| {
            i = (i + 1) % pairs.len();
            let (a, z) = pairs[i];
            black_box(a.distance(z))
        })
    });
    // steps of the agent's size (0.25 m) in random directions, many into walls
    let steps: Vec<(Vec3, Vec3)> = (0..256)
        .map(|k| {
            let a = nav.sample_navigable(&mut rng, true);
            let ang = k as f32 * 2.399;
            (a, a + Vec3::new(ang.cos(), 0.0, ang.sin()) * 0.25)
        })
        .collect();
    c.bench_function("try_step/house7", |b| {
        b.iter(|| {
            i = (i + 1) % steps.len();
            let (a, z) = steps[i];
            black_box(nav.try_step(a, z))
        })
    });
    c.bench_function("is_navigable/house7", |b| {
        b.iter(|| {
            i = (i + 1) % steps.len();
            black_box(nav.is_navigable(steps[i].1))
        })
    });
}

criterion_group!(scene_benches, benches);
criterion_main!(scene_benches);
