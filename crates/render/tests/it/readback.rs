//! The wgpu backend reads a batch back once, whatever its size (issue 19): every view is drawn
//! into one atlas in one pass, colour and depth are copied into one buffer, and that buffer is
//! mapped once. (That each view of a batch is the view rendered alone is
//! `sensor_api::a_batch_renders_each_view_as_if_alone`.)

use glam::Vec3;
use render::{CameraConfig, Frame, Sensor, View};
use scene::Pose;

use crate::common::{box_room, wgpu_or_skip};

#[test]
fn a_batch_is_read_back_once_whatever_its_size() {
    let cam = CameraConfig {
        width: 32,
        height: 24,
        ..CameraConfig::default()
    };
    let Some(mut gpu) = wgpu_or_skip(cam, "a_batch_is_read_back_once_whatever_its_size") else {
        return;
    };
    let info = gpu.adapter_info();
    eprintln!(
        "adapter: {} ({:?}, {:?})",
        info.name, info.backend, info.device_type
    );
    let scene = gpu.add_scene(&box_room()).unwrap();
    let people = [Pose::new(Vec3::new(1.0, 0.0, -1.5), 0.3)];
    let agents: Vec<Pose> = (0..33)
        .map(|i| Pose::new(Vec3::new(-2.0 + 0.1 * i as f32, 0.0, 1.0), 0.2 * i as f32))
        .collect();
    let views: Vec<View> = agents
        .iter()
        .map(|&agent| View {
            scene,
            agent,
            people: &people,
        })
        .collect();
    for n in [1, 2, 9, 33] {
        let before = gpu.readbacks();
        let mut out = vec![Frame::new(&cam); n];
        gpu.render(&views[..n], &mut out).unwrap();
        assert_eq!(gpu.readbacks() - before, 1, "a batch of {n} views");
        assert!(
            out.iter().all(|f| f.depth_m.iter().any(|&d| d > 0.0)),
            "every frame of the batch of {n} was written"
        );
    }
    let before = gpu.readbacks();
    gpu.render(&[], &mut []).unwrap();
    assert_eq!(gpu.readbacks(), before, "an empty batch reads nothing back");
}
