//! Test scenes built by hand and helpers shared by the test modules.

use glam::{Vec2, Vec3};
use render::{CameraConfig, Frame, RaycastRenderer, Sensor, View, WgpuRenderer};
use scene::{Material, Pose, SceneMesh};

/// The wgpu renderer, or `None` (with a printed note) where no adapter exists and the
/// environment does not require one.
pub fn wgpu_or_skip(camera: CameraConfig, test: &str) -> Option<WgpuRenderer> {
    match WgpuRenderer::new(camera) {
        Ok(r) => Some(r),
        Err(e) => {
            if std::env::var("SOCNAV_REQUIRE_GPU_ADAPTER").is_ok_and(|v| v == "1") {
                panic!("{test}: SOCNAV_REQUIRE_GPU_ADAPTER=1 but {e}");
            }
            eprintln!("note: {test}: wgpu test skipped: {e}");
            None
        }
    }
}

/// Both backends as sensors (the ray caster always, wgpu where available), with names.
pub fn backends(camera: CameraConfig, test: &str) -> Vec<(&'static str, Box<dyn Sensor>)> {
    let mut v: Vec<(&'static str, Box<dyn Sensor>)> =
        vec![("raycast", Box::new(RaycastRenderer::new(camera).unwrap()))];
    if let Some(w) = wgpu_or_skip(camera, test) {
        v.push(("wgpu", Box::new(w)));
    }
    v
}

/// Appends an axis-aligned box (12 triangles) of one colour.
pub fn add_box(m: &mut SceneMesh, lo: Vec3, hi: Vec3, color: [f32; 4]) {
    let v0 = m.positions.len() as u32;
    for i in 0..8u32 {
        m.positions.push(Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        ));
        m.colors.push(color);
        m.uvs.push(Vec2::new((i & 1) as f32, ((i >> 1) & 1) as f32));
    }
    let faces = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    for f in faces {
        for t in [[f[0], f[1], f[2]], [f[0], f[2], f[3]]] {
            m.indices.push(t.map(|k| v0 + k));
            m.tri_material.push(0);
        }
    }
}

/// An empty mesh with one white material.
pub fn empty_mesh() -> SceneMesh {
    SceneMesh {
        materials: vec![Material::default()],
        ..SceneMesh::default()
    }
}

/// A thick wall whose near face is the plane `z = -2`, 10 m wide and 3 m tall.
pub fn wall_at_minus_2() -> SceneMesh {
    let mut m = empty_mesh();
    add_box(
        &mut m,
        Vec3::new(-5.0, 0.0, -2.2),
        Vec3::new(5.0, 3.0, -2.0),
        [0.7, 0.7, 0.7, 1.0],
    );
    m
}

/// A closed 8 × 6 m box room with a floor, ceiling, four walls and a partition wall.
pub fn box_room() -> SceneMesh {
    let mut m = empty_mesh();
    let c = |r, g, b| [r, g, b, 1.0];
    add_box(
        &mut m,
        Vec3::new(-4.0, -0.1, -3.0),
        Vec3::new(4.0, 0.0, 3.0),
        c(0.5, 0.4, 0.3),
    );
    add_box(
        &mut m,
        Vec3::new(-4.0, 2.6, -3.0),
        Vec3::new(4.0, 2.7, 3.0),
        c(0.9, 0.9, 0.9),
    );
    add_box(
        &mut m,
        Vec3::new(-4.1, 0.0, -3.0),
        Vec3::new(-4.0, 2.6, 3.0),
        c(0.8, 0.3, 0.3),
    );
    add_box(
        &mut m,
        Vec3::new(4.0, 0.0, -3.0),
        Vec3::new(4.1, 2.6, 3.0),
        c(0.3, 0.8, 0.3),
    );
    add_box(
        &mut m,
        Vec3::new(-4.0, 0.0, -3.1),
        Vec3::new(4.0, 2.6, -3.0),
        c(0.3, 0.3, 0.8),
    );
    add_box(
        &mut m,
        Vec3::new(-4.0, 0.0, 3.0),
        Vec3::new(4.0, 2.6, 3.1),
        c(0.8, 0.8, 0.3),
    );
    add_box(
        &mut m,
        Vec3::new(0.5, 0.0, -1.0),
        Vec3::new(0.6, 2.6, 3.0),
        c(0.6, 0.6, 0.6),
    );
    add_box(
        &mut m,
        Vec3::new(-2.0, 0.0, 1.0),
        Vec3::new(-1.2, 0.8, 1.6),
        c(0.2, 0.5, 0.6),
    );
    m
}

/// Renders one view with a sensor.
pub fn render_one(
    s: &mut dyn Sensor,
    scene: render::SceneHandle,
    agent: Pose,
    people: &[Pose],
) -> Frame {
    let mut out = vec![Frame::new(s.camera())];
    s.render(
        &[View {
            scene,
            agent,
            people,
        }],
        &mut out,
    )
    .unwrap();
    out.pop().unwrap()
}

/// Agreement statistics of two frames.
#[derive(Debug)]
pub struct Agreement {
    pub depth_within_1cm: f64,
    pub mask_equal: f64,
    pub rgb_mean_abs: f64,
}

pub fn agreement(a: &Frame, b: &Frame) -> Agreement {
    let n = a.depth_m.len() as f64;
    let d = a
        .depth_m
        .iter()
        .zip(&b.depth_m)
        .filter(|(x, y)| (*x - *y).abs() <= 0.01)
        .count() as f64;
    let m = a.mask.iter().zip(&b.mask).filter(|(x, y)| x == y).count() as f64;
    let c: f64 = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / a.rgb.len() as f64;
    Agreement {
        depth_within_1cm: d / n,
        mask_equal: m / n,
        rgb_mean_abs: c,
    }
}

pub fn simple_room_path() -> &'static str {
    concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/scenes/simple_room.glb"
    )
}
