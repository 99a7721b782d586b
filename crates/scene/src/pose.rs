//! Planar poses shared by every crate above `scene`.

use glam::Vec3;

/// A pose on the floor: world position (metres, +Y up) and yaw about +Y.
///
/// Habitat convention: at `yaw_rad = 0` the forward direction is −Z; positive yaw turns
/// counter-clockwise seen from above (+Y), so forward is `(-sin yaw, 0, -cos yaw)`.
/// The agent's `ang_vel > 0` (clockwise) therefore *decreases* yaw.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Position in world metres (on the navmesh for agents and people).
    pub position: Vec3,
    /// Heading about +Y in radians, counter-clockwise from −Z.
    pub yaw_rad: f32,
}

impl Pose {
    /// A pose at `position` with heading `yaw_rad`.
    pub fn new(position: Vec3, yaw_rad: f32) -> Self {
        Self { position, yaw_rad }
    }

    /// Unit forward vector in the xz plane.
    pub fn forward(&self) -> Vec3 {
        forward_from_yaw(self.yaw_rad)
    }

    /// Quaternion `[x, y, z, w]` of the yaw rotation about +Y (habitat's `start_rotation`).
    pub fn rotation_xyzw(&self) -> [f32; 4] {
        let h = 0.5 * self.yaw_rad;
        [0.0, h.sin(), 0.0, h.cos()]
    }

    /// Yaw of a quaternion `[x, y, z, w]` that rotates about +Y.
    pub fn yaw_from_xyzw(q: [f32; 4]) -> f32 {
        2.0 * q[1].atan2(q[3])
    }
}

/// Unit forward vector `(-sin yaw, 0, -cos yaw)` for a yaw about +Y.
pub fn forward_from_yaw(yaw_rad: f32) -> Vec3 {
    Vec3::new(-yaw_rad.sin(), 0.0, -yaw_rad.cos())
}

/// Yaw whose forward vector points along `dir` (xz components; y ignored).
pub fn yaw_from_direction(dir: Vec3) -> f32 {
    (-dir.x).atan2(-dir.z)
}

/// Wraps an angle to `(-π, π]`.
pub fn wrap_angle(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a <= -std::f32::consts::PI {
        a += std::f32::consts::TAU;
    } else if a > std::f32::consts::PI {
        a -= std::f32::consts::TAU;
    }
    a
}
