//! GLB writing and reading: materials, textures, vertex colours survive; hashes are golden.

use glam::{Vec2, Vec3};
use scene::{
    HouseConfig, LoadConfig, Material, Scene, SceneMesh, Texture, generate_house, load_mesh,
    mesh_hash, write_glb,
};

use crate::support::temp_dir;

#[test]
fn textured_two_material_mesh_round_trips_losslessly() {
    let mut m = SceneMesh::default();
    for (i, p) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
        .iter()
        .enumerate()
    {
        m.positions.push(Vec3::new(p.0, 0.0, p.1));
        m.colors.push([0.2 * i as f32, 0.5, 0.7, 1.0]);
        m.uvs.push(Vec2::new(p.0, p.1));
    }
    m.indices = vec![[0, 2, 1], [0, 3, 2]];
    m.tri_material = vec![0, 1];
    m.textures.push(Texture {
        width: 2,
        height: 2,
        rgba8: vec![255, 0, 0, 255, 0, 255, 0, 255, 0, 0, 255, 255, 9, 9, 9, 128],
    });
    m.materials.push(Material {
        base_color: [1.0, 0.5, 0.25, 1.0],
        texture: Some(0),
    });
    m.materials.push(Material {
        base_color: [0.1, 0.2, 0.3, 1.0],
        texture: None,
    });
    let dir = temp_dir("roundtrip");
    let p = dir.join("quad.glb");
    write_glb(&m, &p).unwrap();
    let back = load_mesh(&p, &LoadConfig::default()).unwrap();
    assert_eq!(back, m);
    assert_eq!(mesh_hash(&back), mesh_hash(&m));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn procedural_house_hashes_are_golden() {
    // regenerate with care: a change here means every dataset built on procedural houses changes
    let h = |seed| mesh_hash(&generate_house(seed, &HouseConfig::default()).mesh);
    let got = [h(0), h(1), h(42)];
    println!("golden hashes {got:#x?}");
    assert_eq!(got, GOLDEN);
}

const GOLDEN: [u64; 3] = [
    0x4f67_0a13_3220_2630,
    0xd49d_6408_d1c8_1750,
    0xa7c9_2beb_b999_3a4d,
];

#[test]
fn scene_and_navmesh_are_shareable_across_threads() {
    fn check<T: Send + Sync + Clone>() {}
    check::<Scene>();
    check::<scene::NavMesh>();
}
