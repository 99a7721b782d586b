//! The depth and mask checks, for both backends.

use glam::Vec3;
use render::CameraConfig;
use scene::Pose;

use crate::common::{backends, box_room, render_one, wall_at_minus_2};

fn at(x: f32, z: f32, yaw: f32) -> Pose {
    Pose::new(Vec3::new(x, 0.0, z), yaw)
}

#[test]
fn wall_two_metres_ahead_reads_two_metres_at_centre_and_off_centre() {
    let cam = CameraConfig::default();
    for (name, mut s) in backends(cam, "wall_depth") {
        let h = s.add_scene(&wall_at_minus_2()).unwrap();
        let f = render_one(s.as_mut(), h, at(0.0, 0.0, 0.0), &[]);
        let w = cam.width as usize;
        let centre = f.depth_m[32 * w + 32];
        assert!((centre - 2.0).abs() <= 0.01, "{name}: centre {centre}");
        // off-centre pixels on the same wall: z-depth, not ray length (which would be ~2.5)
        for (px, py) in [(8, 20), (56, 40), (5, 5)] {
            let d = f.depth_m[py * w + px];
            assert!((d - 2.0).abs() <= 0.01, "{name}: pixel ({px},{py}) {d}");
        }
        assert!(f.mask.iter().all(|&m| m == 0), "{name}: no people, no mask");
        // the same wall seen from 1.2 m further back, turned: the wall is still a plane of
        // constant z only when facing it, so check the centre only
        let f = render_one(s.as_mut(), h, at(0.0, 1.2, 0.0), &[]);
        let centre = f.depth_m[32 * w + 32];
        assert!(
            (centre - 3.2).abs() <= 0.01,
            "{name}: centre at 3.2 m: {centre}"
        );
        // facing away: nothing within 10 m, everything reads max depth and black
        let f = render_one(s.as_mut(), h, at(0.0, 0.0, std::f32::consts::PI), &[]);
        assert!(
            f.depth_m.iter().all(|&d| d == cam.max_depth_m),
            "{name}: empty view"
        );
        assert!(f.rgb.iter().all(|&c| c == 0), "{name}: empty view is black");
    }
}

#[test]
fn depth_is_clipped_to_max_depth() {
    let cam = CameraConfig {
        max_depth_m: 1.5,
        ..CameraConfig::default()
    };
    for (name, mut s) in backends(cam, "depth_clip") {
        let h = s.add_scene(&wall_at_minus_2()).unwrap();
        let f = render_one(s.as_mut(), h, at(0.0, 0.0, 0.0), &[]);
        assert!(
            f.depth_m.iter().all(|&d| (0.0..=1.5).contains(&d)),
            "{name}: depth outside [0, 1.5]"
        );
        assert_eq!(f.depth_m[32 * 64 + 32], 1.5, "{name}");
    }
}

#[test]
fn person_ahead_is_masked_behind_wall_and_behind_camera_are_not() {
    let cam = CameraConfig::default();
    for (name, mut s) in backends(cam, "mask") {
        let h = s.add_scene(&wall_at_minus_2()).unwrap();
        let ahead = at(0.3, -1.0, 0.4);
        let behind_wall = at(0.0, -3.5, 0.0);
        let behind_camera = at(0.0, 1.5, 0.0);
        let f = render_one(
            s.as_mut(),
            h,
            at(0.0, 0.0, 0.0),
            &[ahead, behind_wall, behind_camera],
        );
        let count = |v: u8| f.mask.iter().filter(|&&m| m == v).count();
        assert!(
            count(1) > 50,
            "{name}: person ahead covers {} pixels",
            count(1)
        );
        assert_eq!(count(2), 0, "{name}: person behind the wall is hidden");
        assert_eq!(count(3), 0, "{name}: person behind the camera is not seen");
        // masked pixels are in front of the wall, at the person's distance
        for (i, &m) in f.mask.iter().enumerate() {
            if m == 1 {
                let d = f.depth_m[i];
                assert!((0.6..1.4).contains(&d), "{name}: person pixel at {d} m");
            }
        }
        // alone, the hidden people leave an empty mask
        let f = render_one(
            s.as_mut(),
            h,
            at(0.0, 0.0, 0.0),
            &[behind_wall, behind_camera],
        );
        assert!(
            f.mask.iter().all(|&m| m == 0),
            "{name}: hidden people not masked"
        );
    }
}

#[test]
fn people_get_their_own_index_and_colour() {
    let cam = CameraConfig {
        width: 96,
        height: 64,
        ..CameraConfig::default()
    };
    for (name, mut s) in backends(cam, "mask_ids") {
        let h = s.add_scene(&box_room()).unwrap();
        let people = [at(-1.0, -2.0, 0.0), at(0.0, -2.5, 1.0), at(10.0, 10.0, 0.0)];
        let f = render_one(s.as_mut(), h, at(0.0, 1.5, 0.0), &people);
        let (mut c1, mut c2) = (Vec::new(), Vec::new());
        for (i, &m) in f.mask.iter().enumerate() {
            let px = [f.rgb[i * 3], f.rgb[i * 3 + 1], f.rgb[i * 3 + 2]];
            match m {
                1 => c1.push(px),
                2 => c2.push(px),
                0 => {}
                other => panic!("{name}: unexpected mask value {other}"),
            }
        }
        assert!(
            c1.len() > 30 && c2.len() > 30,
            "{name}: {} {}",
            c1.len(),
            c2.len()
        );
        // person 0 is red-dominant, person 1 blue-dominant
        assert!(c1.iter().all(|p| p[0] > p[2]), "{name}: person 0 colour");
        assert!(c2.iter().all(|p| p[2] > p[0]), "{name}: person 1 colour");
    }
}
