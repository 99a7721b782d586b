//! Integration tests of the proximity targets (one test binary per crate).

mod compass;
mod risk;
mod targets;

use glam::Vec3;

/// Position of a person `dist_m` from `agent` at `cw_deg` degrees clockwise (seen from above)
/// of the heading `yaw_rad` (habitat: forward = (-sin, 0, -cos), right = (cos, 0, -sin)).
pub fn at(agent: Vec3, yaw_rad: f32, cw_deg: f64, dist_m: f64) -> Vec3 {
    let (s, c) = f64::from(yaw_rad).sin_cos();
    let fwd = (-s, -c);
    let right = (c, -s);
    let (ts, tc) = cw_deg.to_radians().sin_cos();
    let dx = dist_m * (fwd.0 * tc + right.0 * ts);
    let dz = dist_m * (fwd.1 * tc + right.1 * ts);
    Vec3::new(
        (f64::from(agent.x) + dx) as f32,
        agent.y,
        (f64::from(agent.z) + dz) as f32,
    )
}

pub fn approx(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}
