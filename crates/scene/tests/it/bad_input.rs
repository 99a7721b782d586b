//! Bad input: each a clear error naming the file and the reason, never a panic.

use scene::{LoadConfig, Scene, SceneConfig, SceneError as Error, SceneMesh, load_mesh, write_glb};

use crate::support::{MeshBuilder, simple_room_path, temp_dir};

#[test]
fn missing_file_names_the_file() {
    let p = std::path::Path::new("/nonexistent/dir/room.glb");
    let e = load_mesh(p, &LoadConfig::default()).unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("/nonexistent/dir/room.glb") && msg.contains("No such file"),
        "{msg}"
    );
    let e = Scene::load(p, &SceneConfig::default()).unwrap_err();
    assert!(e.to_string().contains("room.glb"));
}

#[test]
fn truncated_glb_is_a_gltf_error() {
    let dir = temp_dir("truncated");
    let bytes = std::fs::read(simple_room_path()).unwrap();
    for cut in [bytes.len() / 2, 30, 5, 0] {
        let p = dir.join(format!("cut{cut}.glb"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = load_mesh(&p, &LoadConfig::default()).unwrap_err();
        let msg = e.to_string();
        // an empty file is the crate's own finding, the rest the gltf parser's
        if cut == 0 {
            assert!(matches!(e, Error::GltfContent { .. }), "{cut}: {e:?}");
        } else {
            assert!(matches!(e, Error::Gltf { .. }), "{cut}: {e:?}");
        }
        assert!(
            msg.contains(&format!("cut{cut}.glb")) && msg.starts_with("invalid gltf file"),
            "{msg}"
        );
        println!("{msg}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn glb_without_triangles_is_rejected() {
    let dir = temp_dir("empty");
    let p = dir.join("empty.glb");
    write_glb(&SceneMesh::default(), &p).unwrap();
    let e = load_mesh(&p, &LoadConfig::default()).unwrap_err();
    assert!(matches!(e, Error::NoTriangles { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!("scene {} has no triangles", p.display())
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn scene_without_walkable_floor_is_rejected() {
    let dir = temp_dir("nofloor");
    // walls only
    let walls = MeshBuilder::default()
        .wall(0.0, 0.0, 4.0, 0.1)
        .wall(0.0, 2.0, 4.0, 2.1)
        .build();
    // a ceiling (faces down) and a 45° ramp
    let mut ramp = MeshBuilder::default().build();
    ramp.positions = vec![
        glam::Vec3::new(0.0, 0.0, 0.0),
        glam::Vec3::new(0.0, 3.0, 3.0),
        glam::Vec3::new(3.0, 3.0, 3.0),
        glam::Vec3::new(3.0, 0.0, 0.0),
    ];
    ramp.colors = vec![[1.0; 4]; 4];
    ramp.uvs = vec![glam::Vec2::ZERO; 4];
    ramp.indices = vec![[0, 1, 2], [0, 2, 3]];
    ramp.tri_material = vec![0, 0];
    // a floor too small for the agent after erosion (0.3 × 0.3 m)
    let tiny = MeshBuilder::default().floor(0.0, 0.0, 0.3, 0.3).build();
    for (name, mesh) in [("walls", walls), ("ramp", ramp), ("tiny", tiny)] {
        let p = dir.join(format!("{name}.glb"));
        write_glb(&mesh, &p).unwrap();
        let e = Scene::load(&p, &SceneConfig::default()).unwrap_err();
        assert!(matches!(e, Error::NoWalkableFloor { .. }), "{name}: {e:?}");
        let msg = e.to_string();
        assert!(
            msg.starts_with("no walkable floor in ") && msg.contains(&format!("{name}.glb")),
            "{msg}"
        );
        println!("{msg}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn malformed_obj_and_unknown_extension() {
    let dir = temp_dir("obj");
    let p = dir.join("bad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
    let e = load_mesh(&p, &LoadConfig::default()).unwrap_err();
    assert!(matches!(e, Error::Obj { line: 3, .. }), "{e:?}");
    assert!(e.to_string().contains("bad.obj"));
    let p = dir.join("room.fbx");
    std::fs::write(&p, "x").unwrap();
    assert!(matches!(
        load_mesh(&p, &LoadConfig::default()),
        Err(Error::UnsupportedFormat { .. })
    ));
    // a good obj loads, with +Z up converted
    let p = dir.join("quad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
    let m = load_mesh(
        &p,
        &LoadConfig {
            up_axis: scene::UpAxis::Z,
        },
    )
    .unwrap();
    assert_eq!(m.triangle_count(), 2);
    assert!(
        m.positions.iter().all(|v| v.y.abs() < 1e-6),
        "z-up quad lies in y = 0"
    );
    std::fs::remove_dir_all(dir).ok();
}
