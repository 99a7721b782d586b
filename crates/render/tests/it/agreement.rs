//! The two backends agree: same scene, poses and people → depth within 1 cm on ≥ 99% of
//! pixels, masks on ≥ 99%, small RGB mean error.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use render::{CameraConfig, Frame, RaycastRenderer, Sensor, View};
use scene::{HouseConfig, Pose, SceneMesh, generate_house};

use crate::common::{agreement, simple_room_path, wgpu_or_skip};

fn check_agreement(
    test: &str,
    mesh: &SceneMesh,
    cams: &[Pose],
    people: &[Pose],
    cam: CameraConfig,
) {
    let Some(mut gpu) = wgpu_or_skip(cam, test) else {
        return;
    };
    let mut cpu = RaycastRenderer::new(cam).unwrap();
    let hg = gpu.add_scene(mesh).unwrap();
    let hc = cpu.add_scene(mesh).unwrap();
    let views = |h| -> Vec<View> {
        cams.iter()
            .map(|&agent| View {
                scene: h,
                agent,
                people,
            })
            .collect()
    };
    let mut a = vec![Frame::default(); cams.len()];
    let mut b = vec![Frame::default(); cams.len()];
    gpu.render(&views(hg), &mut a).unwrap();
    cpu.render(&views(hc), &mut b).unwrap();
    let (mut depth, mut mask, mut rgb) = (0.0, 0.0, 0.0);
    let mut masked = 0usize;
    for (i, (fa, fb)) in a.iter().zip(&b).enumerate() {
        let s = agreement(fa, fb);
        assert!(
            s.depth_within_1cm >= 0.97 && s.mask_equal >= 0.97,
            "{test}: view {i} disagrees badly: {s:?}"
        );
        depth += s.depth_within_1cm;
        mask += s.mask_equal;
        rgb += s.rgb_mean_abs;
        masked += fb.mask.iter().filter(|&&m| m > 0).count();
    }
    let n = cams.len() as f64;
    let (depth, mask, rgb) = (depth / n, mask / n, rgb / n);
    eprintln!("{test}: depth within 1 cm {depth:.4}, mask {mask:.4}, rgb mean |err| {rgb:.3}");
    assert!(
        depth >= 0.99,
        "{test}: depth within 1 cm on {depth:.4} of pixels"
    );
    assert!(mask >= 0.99, "{test}: masks agree on {mask:.4} of pixels");
    assert!(rgb <= 2.0, "{test}: rgb mean abs error {rgb:.3} of 255");
    assert!(
        masked > 0,
        "{test}: some person is visible, so the mask check means something"
    );
    // the frames are not trivially empty
    assert!(
        b.iter().any(|f| f.depth_m.iter().any(|&d| d < 3.0)),
        "{test}: empty views"
    );
}

#[test]
fn backends_agree_on_a_procedural_house() {
    let house = generate_house(7, &HouseConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut cams = Vec::new();
    for room in &house.rooms {
        for _ in 0..3 {
            let x = rng.random_range(room.min_xz.x + 0.3..room.max_xz.x - 0.3);
            let z = rng.random_range(room.min_xz.y + 0.3..room.max_xz.y - 0.3);
            let y = room.center().y;
            cams.push(Pose::new(Vec3::new(x, y, z), rng.random_range(-3.1..3.1)));
        }
    }
    // people a little ahead of some cameras, and in the rooms' centres
    let mut people: Vec<Pose> = house
        .rooms
        .iter()
        .map(|r| Pose::new(r.center(), 0.7))
        .collect();
    people.extend(
        cams.iter()
            .take(3)
            .map(|c| Pose::new(c.position + c.forward() * 1.2, 2.0)),
    );
    let cam = CameraConfig::default();
    check_agreement("house", &house.mesh, &cams, &people, cam);
    let cam = CameraConfig {
        width: 128,
        height: 96,
        hfov_deg: 79.0,
        ..CameraConfig::default()
    };
    check_agreement("house-128x96", &house.mesh, &cams[..6], &people, cam);
}

#[test]
fn backends_agree_on_simple_room() {
    let mesh = scene::load_mesh(
        std::path::Path::new(simple_room_path()),
        &scene::LoadConfig {
            up_axis: scene::UpAxis::Z,
        },
    )
    .unwrap();
    let floor = crate::golden::FLOOR_Y;
    // a ring of cameras 3 m around the origin, each turned 30° off looking at it
    let cams: Vec<Pose> = (0..8)
        .map(|i| {
            let a = i as f32 * 0.785;
            let p = Vec3::new(3.0 * a.cos(), floor, 3.0 * a.sin());
            Pose::new(p, scene::yaw_from_direction(-p) + 0.5)
        })
        .collect();
    let people: Vec<Pose> = (0..3)
        .map(|i| {
            let a = i as f32 * 2.1;
            Pose::new(Vec3::new(1.7 * a.cos(), floor, 1.7 * a.sin()), a)
        })
        .collect();
    check_agreement(
        "simple_room",
        &mesh,
        &cams,
        &people,
        CameraConfig::default(),
    );
}

#[test]
fn backends_agree_on_a_textured_wall() {
    let mut mesh = crate::common::box_room();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (tw, th) = (16u32, 12u32);
    let rgba8: Vec<u8> = (0..tw * th)
        .flat_map(|_| {
            [
                rng.random::<u8>(),
                rng.random::<u8>(),
                rng.random::<u8>(),
                255,
            ]
        })
        .collect();
    mesh.textures.push(scene::Texture {
        width: tw,
        height: th,
        rgba8,
    });
    mesh.materials.push(scene::Material {
        base_color: [0.9, 0.8, 1.0, 1.0],
        texture: Some(0),
    });
    let v0 = mesh.positions.len() as u32;
    for (x, y, u, v) in [
        (-3.0, 0.0, 0.0, 3.0),
        (3.0, 0.0, 4.0, 3.0),
        (3.0, 2.5, 4.0, 0.0),
        (-3.0, 2.5, 0.0, 0.0),
    ] {
        mesh.positions.push(Vec3::new(x, y, -2.9));
        mesh.colors.push([1.0, 0.9, 0.8, 1.0]);
        mesh.uvs.push(glam::Vec2::new(u, v));
    }
    for t in [[0, 1, 2], [0, 2, 3]] {
        mesh.indices.push(t.map(|k| v0 + k));
        mesh.tri_material.push(1);
    }
    let cams: Vec<Pose> = (0..6)
        .map(|i| {
            Pose::new(
                Vec3::new(-1.5 + 0.4 * i as f32, 0.0, 1.5),
                -0.4 + 0.15 * i as f32,
            )
        })
        .collect();
    let people = [Pose::new(Vec3::new(-0.5, 0.0, -0.5), 0.0)];
    let cam = CameraConfig {
        width: 96,
        height: 96,
        ..CameraConfig::default()
    };
    check_agreement("textured", &mesh, &cams, &people, cam);
}
