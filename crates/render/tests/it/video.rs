//! Episode videos from a hand-made track in the box room: frame count and size, the captions'
//! collision colour, the map's path growing, what the camera sees.

use std::collections::HashMap;
use std::sync::Arc;

use glam::Vec3;
use image::{AnimationDecoder, RgbaImage};
use render::video::{
    CAPTION_PX, EpisodeTrack, TrackPerson, TrackStep, VideoConfig, episode_videos, frame_steps,
};
use render::{CameraConfig, RaycastRenderer};
use scene::{Pose, Scene, SceneConfig};

use crate::common::box_room;

#[test]
fn long_episodes_show_every_kth_step_and_the_last() {
    assert_eq!(frame_steps(5, 120), vec![0, 1, 2, 3, 4]);
    assert_eq!(frame_steps(10, 4), vec![0, 3, 6, 9]);
    assert_eq!(frame_steps(11, 4), vec![0, 3, 6, 9, 10]);
    assert_eq!(frame_steps(501, 120).len(), 101);
    assert!(frame_steps(0, 10).is_empty());
}

/// The agent walks 7 steps along −x at z = −2 (clear of the partition) facing −x (yaw +π/2); a person stands at
/// (−2, 0, −2), hit at step 6 (the last step of the track).
fn track() -> EpisodeTrack {
    let steps = (0..7)
        .map(|t| TrackStep {
            agent: Pose::new(
                Vec3::new(3.0 - 0.4 * t as f32, 0.0, -2.0),
                std::f32::consts::FRAC_PI_2,
            ),
            people: vec![TrackPerson {
                pose: Pose::new(Vec3::new(-2.0, 0.0, -2.0), 0.0),
                collision: t == 6,
            }],
            human_collision: t == 6,
        })
        .collect();
    EpisodeTrack {
        scene_id: "box".into(),
        episode_id: "7".into(),
        goal: Some(Vec3::new(-3.0, 0.0, -2.0)),
        success: false,
        human_collision: true,
        steps,
    }
}

fn frames(gif: &[u8]) -> Vec<RgbaImage> {
    image::codecs::gif::GifDecoder::new(std::io::Cursor::new(gif))
        .expect("a GIF")
        .into_frames()
        .collect_frames()
        .expect("the GIF decodes")
        .into_iter()
        .map(image::Frame::into_buffer)
        .collect()
}

/// Pixels of `img` in the box `[x0, x1) × [y0, y1)` that are reddish (the collision caption).
fn red(img: &RgbaImage, (x0, x1): (u32, u32), (y0, y1): (u32, u32)) -> usize {
    (x0..x1)
        .flat_map(|x| (y0..y1).map(move |y| (x, y)))
        .filter(|&(x, y)| {
            let [r, g, b, _] = img.get_pixel(x, y).0;
            r > 150 && g < 90 && b < 90
        })
        .count()
}

#[test]
fn a_track_becomes_an_animated_gif_with_its_collision_captioned() {
    let scene = Arc::new(Scene::from_mesh(box_room(), &SceneConfig::default()).unwrap());
    let scenes = HashMap::from([("box".to_string(), scene)]);
    let cfg = VideoConfig {
        camera: CameraConfig {
            width: 64,
            height: 48,
            ..CameraConfig::default()
        },
        // no enlargement: the panels at the camera's own size
        panel_px: 48,
        max_frames: 4,
        frame_ms: 100,
    };
    let mut sensor = RaycastRenderer::new(cfg.camera).unwrap();
    let mut other = track();
    other.scene_id = "not loaded".into();
    let tracks = [other, track(), track()];
    // the track of an unknown scene is skipped; at most `count` videos
    let out = episode_videos(&mut sensor, &scenes, &tracks, 1, &cfg).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].0, 1, "the first track whose scene is known");
    let f = frames(&out[0].1);
    // 7 steps, at most 4 frames: steps 0, 2, 4 and the last, 6
    assert_eq!(f.len(), frame_steps(7, 4).len());
    assert_eq!(f.len(), 4);
    for img in &f {
        assert_eq!(img.dimensions(), (3 * 64, 48 + CAPTION_PX));
    }
    // the caption strip turns red on the collision step only
    let caption = ((0, 3 * 64), (48, 48 + CAPTION_PX));
    assert_eq!(red(&f[0], caption.0, caption.1), 0);
    assert!(
        red(&f[3], caption.0, caption.1) > 20,
        "HUMAN COLLISION in red"
    );
    // the map changes as the agent walks (its path and pose), the RGB panel too: the person
    // (and the far wall) come closer
    let map = |img: &RgbaImage| -> Vec<u8> {
        (0..48)
            .flat_map(|y| (128..192).map(move |x| (x, y)))
            .flat_map(|(x, y)| img.get_pixel(x, y).0)
            .collect()
    };
    assert_ne!(map(&f[0]), map(&f[1]));
    let rgb = |img: &RgbaImage| -> Vec<u8> {
        (0..48)
            .flat_map(|y| (0..64).map(move |x| (x, y)))
            .flat_map(|(x, y)| img.get_pixel(x, y).0)
            .collect()
    };
    assert_ne!(rgb(&f[0]), rgb(&f[3]));
    // the depth panel: the wall straight ahead is nearer at the end (brighter centre)
    let centre = |img: &RgbaImage| img.get_pixel(64 + 32, 24).0[0];
    assert!(
        centre(&f[3]) > centre(&f[0]),
        "depth centre {} -> {}",
        centre(&f[0]),
        centre(&f[3])
    );
}

#[test]
fn a_track_without_steps_gets_no_video() {
    let scene = Arc::new(Scene::from_mesh(box_room(), &SceneConfig::default()).unwrap());
    let scenes = HashMap::from([("box".to_string(), scene)]);
    let cfg = VideoConfig::default();
    let mut sensor = RaycastRenderer::new(cfg.camera).unwrap();
    let mut t = track();
    t.steps.clear();
    let out = episode_videos(&mut sensor, &scenes, &[t, track()], 1, &cfg).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(
        out[0].0, 1,
        "the empty track is skipped, not drawn as a GIF of no frames"
    );
    assert!(frames(&out[0].1).len() > 1);
}

#[test]
fn default_videos_show_the_agents_camera_enlarged_in_whole_blocks() {
    let scene = Arc::new(Scene::from_mesh(box_room(), &SceneConfig::default()).unwrap());
    let scenes = HashMap::from([("box".to_string(), scene)]);
    let cfg = VideoConfig {
        max_frames: 2,
        ..VideoConfig::default()
    };
    // the agents' 64 × 64 camera, each pixel a 4 × 4 block: panels of 256 × 256
    assert_eq!((cfg.camera.width, cfg.camera.height), (64, 64));
    assert_eq!(cfg.scale(), 4);
    assert_eq!(cfg.frame_size(), (3 * 256, 256 + CAPTION_PX));
    let mut sensor = RaycastRenderer::new(cfg.camera).unwrap();
    let out = episode_videos(&mut sensor, &scenes, &[track()], 1, &cfg).unwrap();
    let f = frames(&out[0].1);
    assert_eq!(f[0].dimensions(), cfg.frame_size());
    // depth panel (no text below row 20): every 4 × 4 block is one value
    for by in 8..64 {
        for bx in 0..64 {
            let v = f[0].get_pixel(256 + 4 * bx, 4 * by).0;
            for (dx, dy) in [(1, 0), (3, 3), (0, 2)] {
                assert_eq!(f[0].get_pixel(256 + 4 * bx + dx, 4 * by + dy).0, v);
            }
        }
    }
}
