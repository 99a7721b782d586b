//! Frames per second of both backends on a procedural house with 3 people and on a large
//! (≥ 500 000-triangle) subdivided house.
//!
//! `cargo bench -p render --bench render -- --warm-up-time 1 --measurement-time 3`
//! Throughput is in frames (cameras), so criterion's "elem/s" is frames/s.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::{Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use render::{CameraConfig, Frame, RaycastRenderer, Sensor, View, WgpuRenderer};
use scene::{HouseConfig, Pose, SceneMesh, generate_house};

struct Setup {
    mesh: SceneMesh,
    cams: Vec<Pose>,
    people: Vec<Pose>,
}

fn house_setup() -> Setup {
    let house = generate_house(3, &HouseConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let cams: Vec<Pose> = (0..64)
        .map(|i| {
            let r = &house.rooms[i % house.rooms.len()];
            let x = rng.random_range(r.min_xz.x + 0.3..r.max_xz.x - 0.3);
            let z = rng.random_range(r.min_xz.y + 0.3..r.max_xz.y - 0.3);
            Pose::new(Vec3::new(x, r.center().y, z), rng.random_range(-3.1..3.1))
        })
        .collect();
    // three people, each 1.5 m ahead of one of the first cameras
    let people = cams[..3]
        .iter()
        .map(|c| Pose::new(c.position + c.forward() * 1.5, 1.0))
        .collect();
    Setup {
        mesh: house.mesh,
        cams,
        people,
    }
}

/// Splits every triangle into four at its edge midpoints until the mesh has ≥ `min` triangles.
fn subdivide(mesh: &SceneMesh, min: usize) -> SceneMesh {
    let mut m = mesh.clone();
    while m.indices.len() < min {
        let mut out = SceneMesh {
            materials: m.materials.clone(),
            textures: m.textures.clone(),
            ..SceneMesh::default()
        };
        for (t, tri) in m.indices.iter().enumerate() {
            let p = tri.map(|i| m.positions[i as usize]);
            let c = tri.map(|i| m.colors.get(i as usize).copied().unwrap_or([1.0; 4]));
            let uv = tri.map(|i| m.uvs.get(i as usize).copied().unwrap_or(Vec2::ZERO));
            let mid = |a: usize, b: usize| {
                (
                    (p[a] + p[b]) * 0.5,
                    std::array::from_fn::<f32, 4, _>(|k| (c[a][k] + c[b][k]) * 0.5),
                    (uv[a] + uv[b]) * 0.5,
                )
            };
            let corners = [
                (p[0], c[0], uv[0]),
                (p[1], c[1], uv[1]),
                (p[2], c[2], uv[2]),
                mid(0, 1),
                mid(1, 2),
                mid(2, 0),
            ];
            let v0 = out.positions.len() as u32;
            for (pp, cc, uu) in corners {
                out.positions.push(pp);
                out.colors.push(cc);
                out.uvs.push(uu);
            }
            let mat = m.tri_material.get(t).copied().unwrap_or(0);
            for k in [[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]] {
                out.indices.push(k.map(|i| v0 + i));
                out.tri_material.push(mat);
            }
        }
        m = out;
    }
    m
}

fn bench_batch(
    c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: BenchmarkId,
    sensor: &mut dyn Sensor,
    setup: &Setup,
    handle: render::SceneHandle,
    batch: usize,
) {
    let views: Vec<View> = setup.cams[..batch]
        .iter()
        .map(|&agent| View {
            scene: handle,
            agent,
            people: &setup.people,
        })
        .collect();
    let mut out = vec![Frame::new(sensor.camera()); batch];
    c.throughput(Throughput::Elements(batch as u64));
    c.bench_function(id, |b| b.iter(|| sensor.render(&views, &mut out).unwrap()));
}

fn cam(size: u32) -> CameraConfig {
    CameraConfig {
        width: size,
        height: size,
        ..CameraConfig::default()
    }
}

/// Issue 4: the rasteriser on the house, 3 sizes × 3 batches.
fn wgpu_house(c: &mut Criterion) {
    let setup = house_setup();
    let mut g = c.benchmark_group("wgpu_house");
    for size in [64, 128, 224] {
        let Ok(mut r) = WgpuRenderer::new(cam(size)) else {
            eprintln!("no vulkan adapter: wgpu benches skipped");
            return;
        };
        let h = r.add_scene(&setup.mesh).unwrap();
        if size == 64 {
            let views: Vec<View> = setup.cams[..16]
                .iter()
                .map(|&agent| View {
                    scene: h,
                    agent,
                    people: &setup.people,
                })
                .collect();
            let mut out = vec![Frame::default(); 16];
            r.render(&views, &mut out).unwrap();
            eprintln!(
                "house: {} triangles, {:.0} submitted per view after culling ({})",
                setup.mesh.triangle_count(),
                r.last_submitted_triangles() as f64 / 16.0,
                r.adapter_info().name
            );
        }
        for batch in [1, 16, 64] {
            let id = BenchmarkId::new(format!("{size}x{size}"), format!("batch{batch}"));
            bench_batch(&mut g, id, &mut r, &setup, h, batch);
        }
    }
    g.finish();
}

/// Issue 9: both backends side by side, house and large mesh, 2 sizes × 2 batches.
fn side_by_side(c: &mut Criterion) {
    let house = house_setup();
    let large = Setup {
        mesh: subdivide(&house.mesh, 500_000),
        cams: house.cams.clone(),
        people: house.people.clone(),
    };
    eprintln!(
        "house {} triangles, large {} triangles",
        house.mesh.triangle_count(),
        large.mesh.triangle_count()
    );
    for (name, setup) in [("house", &house), ("large", &large)] {
        let mut g = c.benchmark_group(format!("side_by_side_{name}"));
        if name == "large" {
            g.sample_size(10);
        }
        for size in [64, 128] {
            let mut rc = RaycastRenderer::new(cam(size)).unwrap();
            let hc = rc.add_scene(&setup.mesh).unwrap();
            let mut gpu = WgpuRenderer::new(cam(size)).ok();
            let hg = gpu.as_mut().map(|r| r.add_scene(&setup.mesh).unwrap());
            for batch in [1, 16] {
                let label = format!("{size}x{size}/batch{batch}");
                bench_batch(
                    &mut g,
                    BenchmarkId::new("raycast", &label),
                    &mut rc,
                    setup,
                    hc,
                    batch,
                );
                if let (Some(r), Some(h)) = (gpu.as_mut(), hg) {
                    bench_batch(&mut g, BenchmarkId::new("wgpu", &label), r, setup, h, batch);
                }
            }
        }
        g.finish();
    }
}

criterion_group!(benches, wgpu_house, side_by_side);
criterion_main!(benches);
