//! 10 000 episodes for one procedural house (SPEC §9 target: ≤ 2 s on one core), against the
//! bare cost of the navmesh queries the sampler cannot avoid.

use criterion::{Criterion, criterion_group, criterion_main};
use episodes::{GeneratorConfig, generate_scene_episodes};
use rand::SeedableRng;

fn bench(c: &mut Criterion) {
    let scene = scene::Scene::procedural(
        0,
        &scene::HouseConfig::default(),
        &scene::SceneConfig::default(),
    )
    .expect("house");
    let cfg = GeneratorConfig::default();
    let mut g = c.benchmark_group("episodes");
    g.sample_size(10);
    g.bench_function("generate_10000_episodes_one_house", |b| {
        b.iter(|| {
            generate_scene_episodes(&scene.navmesh, "procedural/house_0000.glb", 10_000, &cfg, 1)
                .unwrap()
        })
    });
    // baseline: 10 000 × (one start-goal geodesic + three person geodesics) between random points
    g.bench_function("baseline_40000_geodesics", |b| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<_> = (0..80_000)
            .map(|_| scene.navmesh.sample_navigable(&mut rng, true))
            .collect();
        b.iter(|| {
            let mut s = 0.0f32;
            for p in pts.chunks_exact(2) {
                s += scene.navmesh.geodesic_distance(p[0], p[1]).min(100.0);
            }
            s
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
