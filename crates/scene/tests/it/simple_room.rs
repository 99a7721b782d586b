//! The habitat test scene `simple_room.glb` (+Z up).

use glam::Vec3;
use scene::{LoadConfig, NavMeshConfig, Scene, SceneConfig, UpAxis, load_mesh};

use crate::support::simple_room_path;

fn cfg() -> SceneConfig {
    SceneConfig {
        load: LoadConfig { up_axis: UpAxis::Z },
        navmesh: NavMeshConfig::default(),
    }
}

#[test]
fn dump() {
    let m = load_mesh(simple_room_path(), &cfg().load).unwrap();
    println!("bounds {:?} tris {}", m.bounds(), m.triangle_count());
    // group vertices into boxes by 24-vertex blocks
    let mut i = 0;
    while i < m.positions.len() {
        let blk = &m.positions[i..(i + 24).min(m.positions.len())];
        let lo = blk.iter().fold(Vec3::splat(1e9), |a, b| a.min(*b));
        let hi = blk.iter().fold(Vec3::splat(-1e9), |a, b| a.max(*b));
        println!("{i}: {lo} {hi}");
        i += 24;
    }
    let s = Scene::load(simple_room_path(), &cfg()).unwrap();
    println!("{:?}", s.navmesh);
    for k in 0..s.navmesh.island_count() { println!("island {k} {}", s.navmesh.island_area_m2(k)); }
}
