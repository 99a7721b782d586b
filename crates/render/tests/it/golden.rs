//! Golden image of `simple_room.glb` (+Z up): `[rgb | false-colour depth | mask]` compared with
//! the committed PNG under a mean-error tolerance, for both backends.
//! `UPDATE_GOLDEN=1` rewrites the PNG from the wgpu backend.

use glam::Vec3;
use render::{CameraConfig, RaycastRenderer, Sensor, viz};
use scene::{Pose, SceneMesh};

use crate::common::{render_one, simple_room_path, wgpu_or_skip};

const GOLDEN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/it/golden/simple_room.png"
);
/// Mean absolute error per channel (of 255) a render may differ from the golden image by.
const TOLERANCE: f64 = 3.0;

/// Top of `simple_room.glb`'s floor slab (shared/data/README.md), metres, +Y up.
pub const FLOOR_Y: f32 = 0.15;

fn room() -> SceneMesh {
    scene::load_mesh(
        std::path::Path::new(simple_room_path()),
        &scene::LoadConfig {
            up_axis: scene::UpAxis::Z,
        },
    )
    .unwrap()
}

fn shot(s: &mut dyn Sensor, mesh: &SceneMesh) -> image::RgbImage {
    let h = s.add_scene(mesh).unwrap();
    // looking at the table (a person half behind it) and the box
    let agent = Pose::new(Vec3::new(-1.0, FLOOR_Y, -1.0), 225f32.to_radians());
    let person = Pose::new(Vec3::new(0.6, FLOOR_Y, 0.9), 90f32.to_radians());
    let f = render_one(s, h, agent, &[person]);
    assert!(f.mask.contains(&1), "the person is in view");
    viz::frame_panel(&f, s.camera().max_depth_m)
}

fn mean_abs(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    a.as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / a.as_raw().len() as f64
}

#[test]
fn simple_room_matches_the_golden_image() {
    let cam = CameraConfig {
        width: 128,
        height: 128,
        ..CameraConfig::default()
    };
    let mesh = room();
    let mut rendered = Vec::new();
    if let Some(mut w) = wgpu_or_skip(cam, "golden") {
        let img = shot(&mut w, &mesh);
        if std::env::var("UPDATE_GOLDEN").is_ok_and(|v| v == "1") {
            img.save(GOLDEN).unwrap();
        }
        rendered.push(("wgpu", img));
    }
    let mut r = RaycastRenderer::new(cam).unwrap();
    rendered.push(("raycast", shot(&mut r, &mesh)));
    let golden = image::open(GOLDEN)
        .unwrap_or_else(|e| {
            panic!("{GOLDEN}: {e} (UPDATE_GOLDEN=1 with a vulkan adapter writes it)")
        })
        .to_rgb8();
    for (name, img) in &rendered {
        let err = mean_abs(img, &golden);
        eprintln!("golden: {name} mean abs error {err:.3}");
        if err > TOLERANCE {
            let path = std::env::temp_dir().join(format!("simple_room_{name}.png"));
            img.save(&path).unwrap();
            panic!(
                "{name}: mean abs error {err:.3} > {TOLERANCE}; got {}",
                path.display()
            );
        }
    }
    // the golden image is not blank: the test could fail
    let (w, h) = golden.dimensions();
    let blank = image::RgbImage::new(w, h);
    assert!(mean_abs(&golden, &blank) > 20.0);
}
