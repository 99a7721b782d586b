//! The sensor boundary: batching, backend choice, errors, culling.

use glam::Vec3;
use render::{
    Backend, CameraConfig, Frame, RaycastRenderer, SceneHandle, Sensor, View, create_sensor,
};
use scene::Pose;

use crate::common::{add_box, backends, box_room, empty_mesh, render_one, wgpu_or_skip};

#[test]
fn a_batch_renders_each_view_as_if_alone() {
    let cam = CameraConfig::default();
    for (name, mut s) in backends(cam, "batch") {
        let room = s.add_scene(&box_room()).unwrap();
        let wall = s.add_scene(&crate::common::wall_at_minus_2()).unwrap();
        let people = [Pose::new(Vec3::new(0.0, 0.0, -1.5), 0.3)];
        let poses: Vec<(SceneHandle, Pose)> = (0..7)
            .map(|i| {
                let scene = if i % 3 == 2 { wall } else { room };
                (
                    scene,
                    Pose::new(Vec3::new(-1.0 + 0.3 * i as f32, 0.0, 1.0), 0.5 * i as f32),
                )
            })
            .collect();
        let views: Vec<View> = poses
            .iter()
            .map(|&(scene, agent)| View {
                scene,
                agent,
                people: &people,
            })
            .collect();
        let mut out = vec![Frame::default(); views.len()];
        s.render(&views, &mut out).unwrap();
        for (i, (v, f)) in views.iter().zip(&out).enumerate() {
            let single = render_one(s.as_mut(), v.scene, v.agent, &people);
            let a = crate::common::agreement(f, &single);
            assert!(
                a.depth_within_1cm == 1.0 && a.mask_equal == 1.0 && a.rgb_mean_abs == 0.0,
                "{name}: view {i} differs from its single render: {a:?}"
            );
        }
        // the views really differ (the atlas tiles are not all the same image)
        assert!(
            out[0].rgb != out[1].rgb,
            "{name}: views 0 and 1 are the same image"
        );
    }
}

#[test]
fn bad_batches_are_errors_not_panics() {
    let cam = CameraConfig::default();
    for (name, mut s) in backends(cam, "bad_batch") {
        let h = s.add_scene(&box_room()).unwrap();
        let view = View {
            scene: h,
            agent: Pose::default(),
            people: &[],
        };
        let mut two = vec![Frame::default(); 2];
        let e = s.render(&[view], &mut two).unwrap_err().to_string();
        assert!(e.contains("1 views but 2 output frames"), "{name}: {e}");
        let stranger = View {
            scene: SceneHandle(7),
            ..view
        };
        let e = s
            .render(&[stranger], &mut two[..1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("names scene 7"), "{name}: {e}");
        let mut bad = box_room();
        bad.indices.push([0, 1, 10_000]);
        bad.tri_material.push(0);
        let e = s.add_scene(&bad).unwrap_err().to_string();
        assert!(e.contains("vertex 10000"), "{name}: {e}");
        // an empty scene renders as empty
        let e0 = s.add_scene(&empty_mesh()).unwrap();
        let f = render_one(s.as_mut(), e0, Pose::default(), &[]);
        assert!(f.depth_m.iter().all(|&d| d == cam.max_depth_m), "{name}");
    }
    let e = RaycastRenderer::new(CameraConfig { width: 0, ..cam })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("size 0x64"), "{e}");
}

#[test]
fn backend_names_parse_and_serialise() {
    for (s, b) in [
        ("auto", Backend::Auto),
        ("wgpu", Backend::Wgpu),
        ("raycast", Backend::Raycast),
    ] {
        assert_eq!(s.parse::<Backend>().unwrap(), b);
    }
    assert!(
        "vulkan"
            .parse::<Backend>()
            .unwrap_err()
            .contains("auto, wgpu or raycast")
    );
    let (_, choice) = create_sensor(Backend::Raycast, CameraConfig::default()).unwrap();
    assert_eq!(choice.backend, Backend::Raycast);
}

#[test]
fn auto_takes_wgpu_when_an_adapter_exists() {
    let cam = CameraConfig::default();
    if wgpu_or_skip(cam, "auto").is_none() {
        let (_, choice) = create_sensor(Backend::Auto, cam).unwrap();
        assert_eq!(choice.backend, Backend::Raycast);
        assert!(
            choice.reason.contains("mesa-vulkan-drivers"),
            "{}",
            choice.reason
        );
        return;
    }
    let (_, choice) = create_sensor(Backend::Auto, cam).unwrap();
    assert_eq!(choice.backend, Backend::Wgpu, "{}", choice.reason);
}

/// Runs this test binary again with the Vulkan loader pointed at no driver.
#[test]
fn without_an_adapter_wgpu_is_one_clear_error_and_auto_falls_back() {
    if std::env::var_os("SOCNAV_RENDER_NO_ADAPTER_CHILD").is_some() {
        let cam = CameraConfig::default();
        let e = create_sensor(Backend::Wgpu, cam)
            .err()
            .expect("no adapter")
            .to_string();
        assert!(
            e.contains("mesa-vulkan-drivers") && e.contains("gpu driver"),
            "{e}"
        );
        let (_, choice) = create_sensor(Backend::Auto, cam).unwrap();
        assert_eq!(choice.backend, Backend::Raycast);
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args([
            "--exact",
            "sensor_api::without_an_adapter_wgpu_is_one_clear_error_and_auto_falls_back",
            "--nocapture",
        ])
        .env("SOCNAV_RENDER_NO_ADAPTER_CHILD", "1")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed:\n{text}");
    assert!(text.contains("1 passed"), "child ran the test:\n{text}");
    assert!(
        text.contains("backend auto -> Raycast"),
        "auto logs its choice:\n{text}"
    );
}

#[test]
fn wgpu_culls_chunks_outside_the_view() {
    let cam = CameraConfig::default();
    let Some(mut r) = wgpu_or_skip(cam, "culling") else {
        return;
    };
    // a 40 m row of pillars along -z; the camera at one end looks along +x
    let mut m = empty_mesh();
    for i in 0..40 {
        let z = -(i as f32);
        add_box(
            &mut m,
            Vec3::new(-0.2, 0.0, z - 0.2),
            Vec3::new(0.2, 2.0, z + 0.2),
            [1.0; 4],
        );
    }
    let total = m.triangle_count() as u64;
    let h = r.add_scene(&m).unwrap();
    let facing_row = render_one(&mut r, h, Pose::new(Vec3::new(0.0, 0.0, 1.0), 0.0), &[]);
    let along = r.last_submitted_triangles();
    let _ = render_one(
        &mut r,
        h,
        Pose::new(Vec3::new(0.0, 0.0, 1.0), std::f32::consts::PI),
        &[],
    );
    let away = r.last_submitted_triangles();
    assert!(
        along < total / 2,
        "only pillars within 10 m: {along} of {total}"
    );
    assert!(along > 0 && away == 0, "facing away draws nothing: {away}");
    assert!(facing_row.depth_m.iter().any(|&d| d < 2.0));
}
