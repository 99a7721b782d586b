//! The generated humanoid drawn for every person: legs, torso, arms, neck and head, ≈1.7 m tall
//! and ≈0.3 m in radius, feet at the origin, facing −Z (a person's forward at yaw 0).

use glam::{Vec2, Vec3};
use scene::{Material, SceneMesh};

/// Height of the top of the head above the feet, metres.
pub const HEIGHT_M: f32 = 1.70;
/// Radius of the vertical cylinder that bounds the mesh (arms included), metres.
pub const RADIUS_M: f32 = 0.30;

/// Linear RGB colours given to people `0, 1, 2, …` (cycled); distinct and saturated so that
/// people stand out from walls.
pub const PALETTE: [[f32; 3]; 8] = [
    [0.80, 0.10, 0.08],
    [0.08, 0.35, 0.85],
    [0.10, 0.65, 0.12],
    [0.85, 0.60, 0.05],
    [0.55, 0.10, 0.70],
    [0.05, 0.65, 0.65],
    [0.85, 0.30, 0.55],
    [0.35, 0.22, 0.10],
];

/// Colour of person `i` (linear RGB).
pub fn person_color(i: usize) -> [f32; 3] {
    PALETTE[i % PALETTE.len()]
}

/// Mask value of person `i`: `i + 1`, saturating at 255.
pub fn person_mask(i: usize) -> u8 {
    u8::try_from(i + 1).unwrap_or(u8::MAX)
}

/// The humanoid mesh in its local frame (white; the person's colour multiplies it).
pub fn humanoid_mesh() -> SceneMesh {
    let mut m = SceneMesh {
        materials: vec![Material::default()],
        ..SceneMesh::default()
    };
    // legs
    for x in [-0.1, 0.1] {
        prism(&mut m, Vec3::new(x, 0.0, 0.0), 0.075, 0.075, 0.85, 8);
    }
    // torso (elliptic), arms, neck
    prism(&mut m, Vec3::new(0.0, 0.85, 0.0), 0.19, 0.12, 0.60, 10);
    for x in [-0.25, 0.25] {
        prism(&mut m, Vec3::new(x, 0.80, 0.0), 0.05, 0.05, 0.62, 6);
    }
    prism(&mut m, Vec3::new(0.0, 1.45, 0.0), 0.05, 0.05, 0.05, 6);
    sphere(&mut m, Vec3::new(0.0, 1.59, 0.0), 0.11, 6, 10);
    m
}

fn push_vertex(m: &mut SceneMesh, p: Vec3) -> u32 {
    m.positions.push(p);
    m.colors.push([1.0; 4]);
    m.uvs.push(Vec2::ZERO);
    (m.positions.len() - 1) as u32
}

fn push_tri(m: &mut SceneMesh, t: [u32; 3]) {
    m.indices.push(t);
    m.tri_material.push(0);
}

/// A vertical prism with elliptic cross-section, closed at both ends.
fn prism(m: &mut SceneMesh, base: Vec3, rx: f32, rz: f32, h: f32, sides: u32) {
    let ring = |m: &mut SceneMesh, y: f32| -> u32 {
        let first = m.positions.len() as u32;
        for k in 0..sides {
            let a = std::f32::consts::TAU * k as f32 / sides as f32;
            push_vertex(m, base + Vec3::new(rx * a.cos(), y, -rz * a.sin()));
        }
        first
    };
    let lo = ring(m, 0.0);
    let hi = ring(m, h);
    let c_lo = push_vertex(m, base);
    let c_hi = push_vertex(m, base + Vec3::Y * h);
    for k in 0..sides {
        let k1 = (k + 1) % sides;
        push_tri(m, [lo + k, lo + k1, hi + k1]);
        push_tri(m, [lo + k, hi + k1, hi + k]);
        push_tri(m, [c_lo, lo + k1, lo + k]);
        push_tri(m, [c_hi, hi + k, hi + k1]);
    }
}

/// A latitude–longitude sphere.
fn sphere(m: &mut SceneMesh, c: Vec3, r: f32, lat: u32, lon: u32) {
    let first = m.positions.len() as u32;
    for i in 0..=lat {
        let th = std::f32::consts::PI * i as f32 / lat as f32;
        for j in 0..lon {
            let ph = std::f32::consts::TAU * j as f32 / lon as f32;
            push_vertex(
                m,
                c + r * Vec3::new(th.sin() * ph.cos(), th.cos(), -th.sin() * ph.sin()),
            );
        }
    }
    for i in 0..lat {
        for j in 0..lon {
            let j1 = (j + 1) % lon;
            let a = first + i * lon + j;
            let b = first + i * lon + j1;
            let cc = first + (i + 1) * lon + j;
            let d = first + (i + 1) * lon + j1;
            if i > 0 {
                push_tri(m, [a, cc, b]);
            }
            if i + 1 < lat {
                push_tri(m, [b, cc, d]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn humanoid_has_the_documented_size() {
        let m = humanoid_mesh();
        let (lo, hi) = m.bounds().unwrap();
        assert!(lo.y.abs() < 1e-6, "feet at the origin");
        assert!((hi.y - HEIGHT_M).abs() < 0.01, "top of the head {}", hi.y);
        let r = m
            .positions
            .iter()
            .map(|p| Vec2::new(p.x, p.z).length())
            .fold(0.0, f32::max);
        assert!(r <= RADIUS_M + 1e-4 && r > 0.25, "radius {r}");
        assert!(
            m.indices
                .iter()
                .flatten()
                .all(|&i| (i as usize) < m.positions.len())
        );
        assert!(m.triangle_count() > 100 && m.triangle_count() < 1000);
    }

    #[test]
    fn masks_are_one_based_and_saturate() {
        assert_eq!(person_mask(0), 1);
        assert_eq!(person_mask(2), 3);
        assert_eq!(person_mask(400), 255);
    }
}
