//! Procedural houses over many seeds: connectivity, sizes, determinism, GLB round trip.

use glam::Vec3;
use scene::{
    HouseConfig, NavMesh, NavMeshConfig, Scene, SceneConfig, generate_house, load_mesh, mesh_hash,
    write_glb,
};

/// Points on a 0.15 m grid inside a room rectangle that lie on the given island.
fn room_reachable(nav: &NavMesh, room: &scene::Room, island: usize) -> bool {
    let step = 0.15;
    let mut z = room.min_xz.y + 0.05;
    while z < room.max_xz.y {
        let mut x = room.min_xz.x + 0.05;
        while x < room.max_xz.x {
            if nav.island_of(Vec3::new(x, 0.0, z)) == Some(island) {
                return true;
            }
            x += step;
        }
        z += step;
    }
    false
}

#[test]
fn hundred_seeds_connected_sized_and_deterministic() {
    // keep every floor island (sofa and bed tops, pockets) so that the share is measured
    let cfg = SceneConfig {
        navmesh: NavMeshConfig {
            keep_all_floor_islands: true,
            ..NavMeshConfig::default()
        },
        ..SceneConfig::default()
    };
    let house_cfg = HouseConfig::default();
    let mut hashes = std::collections::HashSet::new();
    let mut worst_share = 1.0f32;
    for seed in 0..100u64 {
        let scene = Scene::procedural(seed, &house_cfg, &cfg).unwrap();
        let nav = &scene.navmesh;
        let rooms = &scene.rooms;
        assert_eq!(rooms[0].name, "corridor");
        let n = rooms.len() - 1;
        assert!((3..=8).contains(&n), "seed {seed}: {n} rooms");
        for r in &rooms[1..] {
            let size = r.max_xz - r.min_xz;
            // 3–6 m rooms, inner size = outer − wall thickness
            assert!(
                size.min_element() >= 2.85 && size.max_element() <= 6.0,
                "seed {seed}: {} {size}",
                r.name
            );
        }
        let largest = nav.largest_island();
        let share = nav.island_area_m2(largest) / nav.navigable_area_m2();
        worst_share = worst_share.min(share);
        assert!(
            share >= 0.9,
            "seed {seed}: largest island holds {:.1}%",
            100.0 * share
        );
        for r in rooms {
            assert!(
                room_reachable(nav, r, largest),
                "seed {seed}: {} unreachable",
                r.name
            );
        }
        let house = generate_house(seed, &house_cfg);
        for d in &house.doorways {
            assert!(
                (0.8 - 1e-4..=1.2 + 1e-4).contains(&d.width_m),
                "seed {seed}: door {}",
                d.width_m
            );
            assert_eq!(
                nav.island_of(d.center),
                Some(largest),
                "seed {seed}: doorway at {} blocked",
                d.center
            );
        }
        // same seed, same mesh; the mesh in the scene is the generated one
        assert_eq!(
            mesh_hash(&house.mesh),
            mesh_hash(&generate_house(seed, &house_cfg).mesh)
        );
        assert_eq!(mesh_hash(&house.mesh), mesh_hash(&scene.mesh));
        hashes.insert(mesh_hash(&house.mesh));
    }
    assert_eq!(hashes.len(), 100, "different seeds give different houses");
    println!(
        "worst largest-island share over 100 seeds: {:.2}%",
        100.0 * worst_share
    );
}

#[test]
fn house_is_furnished_walled_and_coloured() {
    let house = generate_house(5, &HouseConfig::default());
    let (lo, hi) = house.mesh.bounds().unwrap();
    assert!(
        lo.y.abs() < 1e-6 && (hi.y - 2.5).abs() < 1e-6,
        "floor at 0, walls 2.5 m: {lo} {hi}"
    );
    let mut colours: Vec<[u32; 3]> = house
        .mesh
        .colors
        .iter()
        .map(|c| [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()])
        .collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(colours.len() >= 6, "per-surface colours: {}", colours.len());
    // furniture: some triangles top out below the wall height and above the floor
    let furniture = (0..house.mesh.triangle_count())
        .filter(|&t| {
            let tri = house.mesh.triangle(t);
            tri.iter().all(|p| p.y > 0.3 && p.y < 2.1)
        })
        .count();
    assert!(furniture > 0);
    // a blind corner: a doorway in the corridor's side wall (crossed at 90° to the corridor)
    assert!(house.doorways.iter().any(|d| d.along_x));
}

#[test]
fn house_survives_a_glb_round_trip() {
    let house = generate_house(11, &HouseConfig::default());
    let dir = crate::support::temp_dir("glb");
    let path = dir.join("house11.glb");
    write_glb(&house.mesh, &path).unwrap();
    let back = load_mesh(&path, &scene::LoadConfig::default()).unwrap();
    assert_eq!(back.triangle_count(), house.mesh.triangle_count());
    assert_eq!(mesh_hash(&back), mesh_hash(&house.mesh), "lossless");
    // and builds the same navmesh as the in-memory house
    let a = NavMesh::build(&house.mesh, &NavMeshConfig::default()).unwrap();
    let b = Scene::load(&path, &SceneConfig::default()).unwrap();
    assert_eq!(a.navigable_area_m2(), b.navmesh.navigable_area_m2());
    assert!(
        !dir.read_dir()
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp"))
    );
    std::fs::remove_dir_all(dir).ok();
}
