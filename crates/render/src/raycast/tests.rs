use super::*;
use crate::prep::Vertex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, Pose, generate_house};

fn textures() -> TextureSet {
    TextureSet {
        size: 1,
        layers: 1,
        rgba8: vec![255; 4],
    }
}

#[test]
fn barycentrics_weight_the_corners_as_assumed() {
    let v = |p: [f32; 3], c: f32| Vertex {
        pos: p,
        color: [c; 3],
        uv: [0.0; 2],
        layer: -1,
    };
    let mesh = PreparedMesh {
        vertices: vec![
            v([0.0, 0.0, -2.0], 0.0),
            v([1.0, 0.0, -2.0], 1.0),
            v([0.0, 1.0, -2.0], 0.5),
        ],
        chunks: vec![],
        textures: textures(),
    };
    let m = RtMesh::build(&mesh).unwrap();
    let cam = LocalCam {
        eye: Vec3A::ZERO,
        f: Vec3A::NEG_Z,
        r: Vec3A::X,
        u: Vec3A::Y,
    };
    // lane 0 aims at the point with weights (0.2 v0, 0.5 v1, 0.3 v2); the others are off
    let mut rays = TileRays {
        a: [Vec4::ZERO; QUADS],
        b: [Vec4::ZERO; QUADS],
    };
    (rays.a[0].x, rays.b[0].x) = (0.25, 0.15);
    let mut h = TileHits::new(100.0, |i| i == 0);
    let everywhere = Plane {
        n: Vec3A::ZERO,
        d: 1.0,
    };
    let mut stack = Vec::new();
    let target = TileTarget {
        mesh: &m,
        cam: &cam,
        planes: &[everywhere; 4],
        inst: SCENE,
    };
    trace_tile(&target, &rays, &mut h, &mut stack);
    let (t, u, v, prim, inst) = h.get(0);
    assert_eq!(inst, SCENE);
    assert!((t - 2.0).abs() < 1e-5, "{t}");
    assert!((u - 0.5).abs() < 1e-5 && (v - 0.3).abs() < 1e-5);
    let c = m.shade[prim as usize].color(u, v);
    assert!((c.x - (0.5 + 0.3 * 0.5)).abs() < 1e-5, "{c:?}");
    assert!((1..LANES).all(|i| h.get(i).4 == NO_HIT));
}

/// Closest `t` in `(NEAR_M, far)` of a ray against every triangle, Möller–Trumbore.
fn brute_force(tris: &[[Vec3; 3]], eye: Vec3, d: Vec3, far: f32) -> Option<(f32, usize)> {
    let mut best: Option<(f32, usize)> = None;
    for (k, t) in tris.iter().enumerate() {
        let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
        let p = d.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-12 {
            continue;
        }
        let s = eye - t[0];
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let tt = e2.dot(q) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && tt > NEAR_M && tt < best.map_or(far, |b| b.0) {
            best = Some((tt, k));
        }
    }
    best
}

/// Regression guard for the packet traversal: every pixel's depth and mask match a
/// per-pixel loop over all triangles, on a house with people, at a size that is not a
/// multiple of the tile.
#[test]
fn tiles_match_brute_force_rays() {
    let house = generate_house(3, &HouseConfig::default());
    let cam = CameraConfig {
        width: 37,
        height: 29,
        ..CameraConfig::default()
    };
    let mut r = RaycastRenderer::new(cam).unwrap();
    let h = task::sensor::Sensor::add_scene(&mut r, &house.mesh).unwrap();
    let prepared = prep::prepare(&house.mesh, prep::default_chunk_size(&house.mesh)).unwrap();
    let scene_tris: Vec<[Vec3; 3]> = prepared
        .vertices
        .chunks_exact(3)
        .map(|c| [0, 1, 2].map(|k| Vec3::from(c[k].pos)))
        .collect();
    let human = prep::prepare(&humanoid::humanoid_mesh(), 10.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut pixels = 0usize;
    let (mut depth_ok, mut mask_ok, mut person_px) = (0usize, 0usize, 0usize);
    for i in 0..6 {
        let room = &house.rooms[i % house.rooms.len()];
        let x = rng.random_range(room.min_xz.x + 0.3..room.max_xz.x - 0.3);
        let z = rng.random_range(room.min_xz.y + 0.3..room.max_xz.y - 0.3);
        let agent = Pose::new(
            Vec3::new(x, room.center().y, z),
            rng.random_range(-3.1..3.1),
        );
        let people = [
            Pose::new(agent.position + agent.forward() * 1.5, 1.0),
            Pose::new(agent.position + agent.forward() * 3.0 + Vec3::X * 0.4, -2.0),
        ];
        let mut out = vec![Frame::default()];
        let view = View {
            scene: h,
            agent,
            people: &people,
        };
        r.render_batch(&[view], &mut out).unwrap();
        let rig = CameraRig::new(&cam, &agent);
        let mut all = scene_tris.clone();
        let mut owner = vec![0u8; all.len()];
        for (k, p) in people.iter().enumerate() {
            let (c, s) = (p.yaw_rad.cos(), p.yaw_rad.sin());
            for t in human.vertices.chunks_exact(3) {
                all.push([0, 1, 2].map(|j| {
                    let l = Vec3::from(t[j].pos);
                    Vec3::new(c * l.x + s * l.z, l.y, -s * l.x + c * l.z) + p.position
                }));
                owner.push(person_mask(k));
            }
        }
        for py in 0..cam.height {
            for px in 0..cam.width {
                let d = rig.pixel_dir(px, py, cam.width, cam.height);
                let (t, m) = brute_force(&all, rig.eye, d, rig.far_m)
                    .map_or((rig.far_m, 0), |(t, k)| (t, owner[k]));
                let o = (py * cam.width + px) as usize;
                pixels += 1;
                depth_ok += usize::from((out[0].depth_m[o] - t).abs() <= 1e-3);
                mask_ok += usize::from(out[0].mask[o] == m);
                person_px += usize::from(m > 0);
            }
        }
    }
    let (d, m) = (
        depth_ok as f64 / pixels as f64,
        mask_ok as f64 / pixels as f64,
    );
    assert!(person_px > 100, "people cover {person_px} pixels");
    assert!(d >= 0.999 && m >= 0.999, "depth {d}, mask {m}");
}
