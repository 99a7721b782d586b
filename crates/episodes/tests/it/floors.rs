//! Multi-floor scenes (issue 17 part 3): with every floor kept, episodes start and end on one
//! floor (|Δy| ≤ 0.5 m, habitat's rule), both floors get episodes, and people are spawned on
//! the agent's floor.

use glam::{Vec2, Vec3};
use scene::{Material, NavMesh, NavMeshConfig, SceneMesh};

use episodes::{GeneratorConfig, check_episode, generate_scene_episodes};

/// Adds the closed box `lo..hi` (outward faces, counter-clockwise seen from outside).
fn cuboid(m: &mut SceneMesh, lo: Vec3, hi: Vec3) {
    let c = |i: u32| {
        Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    };
    let b = m.positions.len() as u32;
    for i in 0..8 {
        m.positions.push(c(i));
        m.colors.push([1.0; 4]);
        m.uvs.push(Vec2::ZERO);
    }
    // faces as corner quads (a, b, c, d) counter-clockwise seen from outside
    for [p, q, r, s] in [
        [2, 6, 7, 3], // +y
        [0, 1, 5, 4], // -y
        [1, 3, 7, 5], // +x
        [0, 4, 6, 2], // -x
        [4, 5, 7, 6], // +z
        [0, 2, 3, 1], // -z
    ] {
        m.indices.push([b + p, b + q, b + r]);
        m.indices.push([b + p, b + r, b + s]);
        m.tri_material.extend([0, 0]);
    }
}

/// A 12 × 8 m ground floor (a 0.1 m slab under y = 0), an upper floor over x ∈ [6.8, 12] at
/// y = 2.5, and a staircase of 16 steps along +x over x ∈ [2, 6.8], z ∈ [0, 1.2].
fn two_floor_building() -> NavMesh {
    let mut m = SceneMesh::default();
    cuboid(&mut m, Vec3::new(0.0, -0.1, 0.0), Vec3::new(12.0, 0.0, 8.0));
    cuboid(&mut m, Vec3::new(6.8, 2.4, 0.0), Vec3::new(12.0, 2.5, 8.0));
    for k in 0..16 {
        let x0 = 2.0 + 0.3 * k as f32;
        let top = 2.5 / 16.0 * (k + 1) as f32;
        cuboid(
            &mut m,
            Vec3::new(x0, 0.0, 0.0),
            Vec3::new(x0 + 0.3, top, 1.2),
        );
    }
    m.materials.push(Material::default());
    let cfg = NavMeshConfig {
        all_floors: true,
        ..NavMeshConfig::default()
    };
    NavMesh::build(&m, &cfg).unwrap()
}

#[test]
fn multi_floor_episodes_stay_on_one_floor_with_people_on_the_agents_floor() {
    let nav = two_floor_building();
    let mut cfg = GeneratorConfig::default();
    cfg.rules.largest_island_only = false;
    let eps = generate_scene_episodes(&nav, "two_floors.glb", 60, &cfg, 17).unwrap();
    assert_eq!(eps.len(), 60);
    let mut upper = 0;
    for e in &eps {
        check_episode(&nav, e, &cfg).unwrap();
        let (s, g) = (e.start_position, e.goal_position().unwrap());
        assert!(
            (s[1] - g.y).abs() <= 0.5,
            "episode {}: start {s:?} goal {g}",
            e.episode_id
        );
        for p in &e.info.people {
            for q in [p.start, p.end] {
                assert!(
                    (q[1] - s[1]).abs() < cfg.people.max_dy_m,
                    "episode {}: person at {q:?}, agent at {s:?}",
                    e.episode_id
                );
            }
        }
        upper += usize::from(s[1] > 2.0);
    }
    assert!(
        upper > 0 && upper < eps.len(),
        "{upper} of {} on the upper floor",
        eps.len()
    );
}
