//! The ray-cast sensor in the loop: a `task::VecEnv` renders every environment after each
//! step; frames have the camera's size, depth stays in `[0, max_depth]`, and a person standing
//! in front of the agent shows in the instance mask as person 1.

use std::sync::Arc;

use glam::Vec3;
use render::{Backend, CameraConfig, create_sensor};
use task::{EpisodeList, PersonSpec, TaskConfig, VecEnv};

use crate::{FACING_PLUS_X, floor_episode, floor_scene};

const W: u32 = 32;
const H: u32 = 32;

fn mask_pixels(mask: &[u8], id: u8) -> usize {
    mask.iter().filter(|m| **m == id).count()
}

#[test]
fn raycast_frames_in_a_vec_env_show_the_person_in_front() {
    // A 12 m x 2 m floor along +x, no walls and no ceiling.
    let scene = floor_scene(0.0, 0.0, 12.0, 2.0);
    // Env 0: a person 1.5 m straight ahead, walking away. Env 1: a person behind the agent.
    let ahead = floor_episode(
        "ahead",
        Vec3::new(2.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(11.0, 0.0, 1.0),
        vec![PersonSpec {
            start: Vec3::new(3.5, 0.0, 1.0),
            end: Vec3::new(10.0, 0.0, 1.0),
            speed_mps: 0.45,
        }],
    );
    let behind = floor_episode(
        "behind",
        Vec3::new(6.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(11.0, 0.0, 1.0),
        vec![PersonSpec {
            start: Vec3::new(3.0, 0.0, 1.0),
            end: Vec3::new(1.0, 0.0, 1.0),
            speed_mps: 0.45,
        }],
    );
    let cfg = TaskConfig {
        record_log: true,
        ..TaskConfig::paper()
    };
    let source =
        EpisodeList::new([("floor".to_string(), scene)], vec![ahead, behind], &cfg).unwrap();
    let camera = CameraConfig {
        width: W,
        height: H,
        ..CameraConfig::default()
    };
    let (sensor, choice) = create_sensor(Backend::Raycast, camera).unwrap();
    assert_eq!(choice.backend, Backend::Raycast);
    let mut venv = VecEnv::new(&cfg, 2, Arc::new(source), 3, Some(sensor)).unwrap();
    assert_eq!(venv.env(0).episode().episode_id, "ahead");
    assert_eq!(venv.env(1).episode().episode_id, "behind");

    let n = (W * H) as usize;
    let mut person_pixels = Vec::new();
    for step in 0..4 {
        if step > 0 {
            venv.step(&[[0.0, 0.0]; 2]).unwrap();
            assert!(
                !venv.outcome(0).done && !venv.outcome(1).done,
                "step {step}"
            );
        }
        let frames = venv.frames().expect("a sensor is set");
        assert_eq!(frames.len(), 2);
        for f in frames {
            assert_eq!((f.width, f.height), (W, H));
            assert_eq!(f.rgb.len(), n * 3);
            assert_eq!(f.depth_m.len(), n);
            assert_eq!(f.mask.len(), n);
            for d in &f.depth_m {
                assert!(
                    (0.0..=camera.max_depth_m).contains(d),
                    "step {step}: depth {d}"
                );
            }
        }
        let (a, b) = (&frames[0], &frames[1]);

        // Env 0: person 1 (index 0) in view, nearer than the floor behind it.
        let px = mask_pixels(&a.mask, 1);
        assert!(px > 0, "step {step}: person 1 is not in the mask");
        assert_eq!(
            px + mask_pixels(&a.mask, 0),
            n,
            "only person 1 and background"
        );
        let dist = venv.env(0).people()[0].position.x - venv.env(0).pose().position.x;
        for (d, m) in a.depth_m.iter().zip(&a.mask) {
            if *m == 1 {
                assert!(
                    *d > dist - 0.5 && *d < dist + 0.3,
                    "step {step}: person pixel depth {d} m, person {dist} m ahead"
                );
            }
        }
        person_pixels.push(px);
        let log0 = venv.env(0).log().unwrap();
        assert!(
            log0.steps.last().unwrap().people[0].visible,
            "mask → log visibility"
        );

        // Env 1: nobody in view; the floor below the horizon, nothing above it.
        assert_eq!(
            mask_pixels(&b.mask, 0),
            n,
            "step {step}: the person behind shows"
        );
        assert!(!venv.env(1).log().unwrap().steps.last().unwrap().people[0].visible);
        let at = |row: u32, col: u32| b.depth_m[(row * W + col) as usize];
        // Bottom row centre: the floor 1.25 / tan(atan(31/32)) m ahead along the axis.
        let expected = camera.height_m / (((H - 1) as f32) / H as f32);
        for col in [W / 2 - 1, W / 2] {
            assert!(
                (at(H - 1, col) - expected).abs() < 0.05,
                "floor depth {}",
                at(H - 1, col)
            );
            assert_eq!(at(0, col), camera.max_depth_m, "sky reads max depth");
        }
        let rgb_floor = &b.rgb[(((H - 1) * W + W / 2) * 3) as usize..][..3];
        assert!(rgb_floor.iter().any(|c| *c > 0), "the floor is lit");
    }
    // The person walks away: fewer pixels, farther away.
    assert!(
        person_pixels.last() < person_pixels.first(),
        "person pixels over steps {person_pixels:?}"
    );
}
