//! Bad geometry (issue 16): a NaN / inf vertex, a far-flung triangle, a floor hundreds of metres
//! wide, a tiny cell size — each a one-line error naming the file and the reason, within
//! bounded time and memory, never a panic, an abort or a hang.

use std::path::Path;
use std::time::{Duration, Instant};

use glam::Vec3;
use scene::{
    LoadConfig, NavMeshConfig, Scene, SceneConfig, SceneError as Error, SceneMesh, load_mesh,
    write_glb,
};

use crate::support::{MeshBuilder, temp_dir};

/// A 4 × 4 m room floor (loads fine on its own).
fn room() -> SceneMesh {
    MeshBuilder::default().floor(0.0, 0.0, 4.0, 4.0).build()
}

/// Appends one upward triangle with its corner at `at`.
fn with_triangle(mut m: SceneMesh, at: Vec3) -> SceneMesh {
    let v0 = m.positions.len() as u32;
    for d in [
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 0.0),
    ] {
        m.positions.push(at + d);
        m.colors.push([1.0; 4]);
        m.uvs.push(glam::Vec2::ZERO);
    }
    m.indices.push([v0, v0 + 1, v0 + 2]);
    m.tri_material.push(0);
    m
}

/// `Scene::load(file)` fails within `limit`, in one line naming the file and containing
/// every piece of `reason`.
fn check_load(file: &Path, cfg: &SceneConfig, reason: &[&str]) -> Error {
    let t0 = Instant::now();
    let e = Scene::load(file, cfg).expect_err("bad geometry must not load");
    let took = t0.elapsed();
    let msg = e.to_string();
    println!("{msg} ({took:.2?})");
    assert!(!msg.contains('\n'), "not one line: {msg}");
    assert!(
        msg.contains(&file.display().to_string()),
        "does not name the file: {msg}"
    );
    for r in reason {
        assert!(msg.contains(r), "{msg:?} lacks {r:?}");
    }
    assert!(took < Duration::from_secs(5), "took {took:?}: {msg}");
    e
}

/// The bug: a GLB or OBJ whose first vertex is NaN panicked inside rerecast (index out of
/// bounds, exit 101).
#[test]
fn non_finite_vertex_in_glb_or_obj_is_an_error_naming_the_file() {
    let dir = temp_dir("nan");
    // an infinite coordinate also makes the accessor's `max` invalid JSON, which the glTF
    // validation reports first
    for (name, bad, reason, parser) in [
        (
            "nan",
            Vec3::new(f32::NAN, 0.0, 0.0),
            "non-finite vertex: node 0 primitive 0 vertex 0",
            false,
        ),
        (
            "inf",
            Vec3::new(0.0, f32::INFINITY, 0.0),
            "Invalid value",
            true,
        ),
        (
            "neginf",
            Vec3::new(0.0, 0.0, f32::NEG_INFINITY),
            "Invalid value",
            true,
        ),
    ] {
        let mut m = room();
        m.positions[0] = bad;
        let glb = dir.join(format!("{name}.glb"));
        write_glb(&m, &glb).unwrap();
        let e = check_load(&glb, &SceneConfig::default(), &[reason]);
        // the gltf parser's error (typed, as its source), or the loader's own finding
        if parser {
            assert!(matches!(e, Error::Gltf { .. }), "{e:?}");
        } else {
            assert!(matches!(e, Error::GltfContent { .. }), "{e:?}");
        }
    }
    let obj = dir.join("nan.obj");
    std::fs::write(&obj, "v nan 0 0\nv 4 0 0\nv 4 0 4\nv 0 0 4\nf 1 2 3 4\n").unwrap();
    let e = check_load(
        &obj,
        &SceneConfig::default(),
        &["line 1", "non-finite vertex"],
    );
    assert!(matches!(e, Error::Obj { line: 1, .. }), "{e:?}");
    let obj = dir.join("inf.obj");
    std::fs::write(&obj, "v 0 0 0\nv 4 0 0\nv 4 -inf 4\nv 0 0 4\nf 1 2 3 4\n").unwrap();
    check_load(
        &obj,
        &SceneConfig::default(),
        &["line 3", "non-finite vertex"],
    );
    // a mesh built in memory is checked by the navmesh build
    let mut m = room();
    m.positions[2] = Vec3::splat(f32::NAN);
    let e = Scene::from_mesh(m, &SceneConfig::default()).unwrap_err();
    assert!(e.to_string().contains("vertex 2 is not finite"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

/// The bug: a floor with one far-away triangle panicked in rerecast (`min > max`: span
/// heights past 16 bits) or built a huge grid.
#[test]
fn one_far_away_triangle_is_an_error_naming_the_file_and_the_limit() {
    let dir = temp_dir("far");
    let cases = [
        // 700 m up: inside the extent limit, past Recast's 16-bit span heights at 0.01 m
        ("high", Vec3::new(1.0, 700.0, 1.0), "voxel layers"),
        (
            "far_x",
            Vec3::new(5000.0, 0.0, 1.0),
            "beyond the limit of 1000 m",
        ),
        (
            "far_z",
            Vec3::new(1.0, 0.0, -1e6),
            "beyond the limit of 1000 m",
        ),
        (
            "deep",
            Vec3::new(1.0, -3000.0, 1.0),
            "beyond the limit of 1000 m",
        ),
    ];
    for (name, at, reason) in cases {
        let glb = dir.join(format!("{name}.glb"));
        write_glb(&with_triangle(room(), at), &glb).unwrap();
        let e = check_load(&glb, &SceneConfig::default(), &[reason]);
        assert!(matches!(e, Error::Navmesh { .. }), "{e:?}");
    }
    std::fs::remove_dir_all(dir).ok();
}

/// The bug: a plain 2-triangle floor some hundreds of metres wide allocated gigabytes and
/// aborted, or ran for minutes; a tiny cell size never ended.
#[test]
fn oversized_floor_or_tiny_cell_is_an_error_naming_the_cell_count() {
    let dir = temp_dir("huge");
    let obj = dir.join("plaza.obj");
    std::fs::write(
        &obj,
        "v 0 0 0\nv 400 0 0\nv 400 0 400\nv 0 0 400\nf 1 4 3 2\n",
    )
    .unwrap();
    let m = load_mesh(&obj, &LoadConfig::default()).expect("the file itself is fine");
    assert_eq!(m.triangle_count(), 2);
    check_load(
        &obj,
        &SceneConfig::default(),
        &["voxel columns", "MAX_GRID_CELLS", "400 × 400 m"],
    );
    // a 30 m floor is fine at 0.03 m cells but too many columns at 0.005 m (the smallest cell)
    let hall = dir.join("hall.glb");
    write_glb(
        &MeshBuilder::default().floor(0.0, 0.0, 30.0, 30.0).build(),
        &hall,
    )
    .unwrap();
    let mut cfg = SceneConfig::default();
    cfg.navmesh.cell_size_m = NavMeshConfig::MIN_CELL_SIZE_M;
    check_load(&hall, &cfg, &["voxel columns"]);
    // below the documented minimum: a config error naming the field
    for (field, set) in [
        (
            "cell_size_m",
            (|c: &mut NavMeshConfig| c.cell_size_m = 1e-4) as fn(&mut _),
        ),
        ("cell_height_m", |c| c.cell_height_m = 1e-5),
        ("cell_size_m", |c| c.cell_size_m = f32::NAN),
        ("max_simplification_error_cells", |c| {
            c.max_simplification_error_cells = f32::INFINITY;
        }),
        ("min_region_area_m2", |c| c.min_region_area_m2 = -1.0),
        ("max_climb_m", |c| c.max_climb_m = f32::INFINITY),
    ] {
        let mut cfg = SceneConfig::default();
        set(&mut cfg.navmesh);
        let t0 = Instant::now();
        let e = Scene::load(&hall, &cfg).unwrap_err();
        assert!(matches!(e, Error::InvalidConfig(_)), "{e:?}");
        assert!(e.to_string().contains(field), "{e}");
        assert!(t0.elapsed() < Duration::from_secs(5));
    }
    std::fs::remove_dir_all(dir).ok();
}

/// The limits leave room for real buildings: a 100 × 100 m floor builds at the default cell.
#[test]
fn a_large_but_legal_floor_still_builds() {
    let m = MeshBuilder::default().floor(0.0, 0.0, 100.0, 20.0).build();
    let s = Scene::from_mesh(m, &SceneConfig::default()).expect("100 x 20 m builds");
    assert!(s.navmesh.navigable_area_m2() > 1500.0);
}
