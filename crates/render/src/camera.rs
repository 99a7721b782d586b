//! The pinhole camera model both backends share: eye, basis, projection, per-pixel rays and
//! frustum planes for culling.

use glam::{Mat4, Vec3, Vec4};
use scene::Pose;
use task::sensor::CameraConfig;

/// Near plane of both backends, metres: nothing closer than this is drawn.
pub const NEAR_M: f32 = 0.05;

/// A camera placed in the world: eye position, orthonormal basis and the tangents of the half
/// fields of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRig {
    /// Eye position, world metres (agent floor position + `height_m` up).
    pub eye: Vec3,
    /// Optical axis `(-sin yaw, 0, -cos yaw)`.
    pub forward: Vec3,
    /// Image right.
    pub right: Vec3,
    /// Image up (+Y).
    pub up: Vec3,
    /// `tan(hfov / 2)`.
    pub tan_half_h: f32,
    /// `tan(vfov / 2)` for square pixels: `tan_half_h * height / width`.
    pub tan_half_v: f32,
    /// Far plane, metres (the camera's `max_depth_m`).
    pub far_m: f32,
}

impl CameraRig {
    /// The rig of a camera mounted `height_m` above an agent's floor pose.
    pub fn new(camera: &CameraConfig, agent: &Pose) -> Self {
        let forward = agent.forward();
        let up = Vec3::Y;
        let right = forward.cross(up).normalize();
        let tan_half_h = (camera.hfov_deg.to_radians() * 0.5).tan();
        let tan_half_v = tan_half_h * camera.height as f32 / camera.width as f32;
        Self {
            eye: agent.position + Vec3::Y * camera.height_m,
            forward,
            right,
            up,
            tan_half_h,
            tan_half_v,
            far_m: camera.max_depth_m,
        }
    }

    /// World direction through the centre of pixel `(px, py)` (top row 0), scaled so that its
    /// component along `forward` is exactly 1: the ray parameter `t` is then the z-depth.
    #[inline]
    pub fn pixel_dir(&self, px: u32, py: u32, width: u32, height: u32) -> Vec3 {
        let x = (2.0 * (px as f32 + 0.5) / width as f32 - 1.0) * self.tan_half_h;
        let y = (1.0 - 2.0 * (py as f32 + 0.5) / height as f32) * self.tan_half_v;
        self.forward + self.right * x + self.up * y
    }

    /// World → view matrix (right-handed, looking down −Z of view space).
    pub fn view(&self) -> Mat4 {
        glam::camera::rh::view::look_to_mat4(self.eye, self.forward, self.up)
    }

    /// View → clip matrix, depth range `[0, 1]` from `NEAR_M` to `far_m`.
    pub fn projection(&self) -> Mat4 {
        let vfov = 2.0 * self.tan_half_v.atan();
        glam::camera::rh::proj::directx::perspective(
            vfov,
            self.tan_half_h / self.tan_half_v,
            NEAR_M,
            self.far_m,
        )
    }

    /// World → clip matrix.
    pub fn view_proj(&self) -> Mat4 {
        self.projection() * self.view()
    }

    /// The six frustum planes `(n, d)` with `n·p + d ≥ 0` inside, `n` pointing inwards.
    pub fn frustum_planes(&self) -> [Vec4; 6] {
        let e = self.eye;
        let plane = |n: Vec3, p: Vec3| n.extend(-n.dot(p));
        let f = self.forward;
        [
            plane(f, e + f * NEAR_M),
            plane(-f, e + f * self.far_m),
            // side planes through the eye, each containing one image edge direction
            plane((self.right + f * self.tan_half_h).normalize(), e),
            plane((-self.right + f * self.tan_half_h).normalize(), e),
            plane((self.up + f * self.tan_half_v).normalize(), e),
            plane((-self.up + f * self.tan_half_v).normalize(), e),
        ]
    }
}

/// Whether an axis-aligned box may intersect the frustum (conservative: true when unsure).
#[inline]
pub fn aabb_in_frustum(planes: &[Vec4; 6], min: Vec3, max: Vec3) -> bool {
    planes.iter().all(|p| {
        // the box corner furthest along the plane normal
        let c = Vec3::new(
            if p.x >= 0.0 { max.x } else { min.x },
            if p.y >= 0.0 { max.y } else { min.y },
            if p.z >= 0.0 { max.z } else { min.z },
        );
        p.x * c.x + p.y * c.y + p.z * c.z + p.w >= 0.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig(yaw: f32) -> CameraRig {
        CameraRig::new(
            &CameraConfig::default(),
            &Pose::new(Vec3::new(1.0, 0.0, 2.0), yaw),
        )
    }

    #[test]
    fn planes_contain_points_on_the_axis_and_reject_points_behind() {
        for yaw in [0.0, 0.7, -2.0, 3.0] {
            let r = rig(yaw);
            let planes = r.frustum_planes();
            let inside = r.eye + r.forward * 3.0;
            let behind = r.eye - r.forward * 1.0;
            let beyond = r.eye + r.forward * 11.0;
            let left_out = r.eye + r.forward * 2.0 - r.right * 2.5;
            let right_in = r.eye + r.forward * 2.0 + r.right * 1.9;
            let up_in = r.eye + r.forward * 2.0 + r.up * 1.9;
            let down_out = r.eye + r.forward * 2.0 - r.up * 2.1;
            let inb = |p: Vec3| aabb_in_frustum(&planes, p, p);
            assert!(inb(inside) && inb(right_in) && inb(up_in));
            assert!(!inb(behind) && !inb(beyond) && !inb(left_out) && !inb(down_out));
        }
    }

    #[test]
    fn projection_maps_pixel_rays_to_their_pixels() {
        let cam = CameraConfig {
            width: 64,
            height: 48,
            ..CameraConfig::default()
        };
        let (w, h) = (cam.width, cam.height);
        let r2 = CameraRig::new(&cam, &Pose::new(Vec3::new(1.0, 0.0, 2.0), 0.4));
        let vp2 = r2.view_proj();
        for (px, py) in [(0, 0), (10, 30), (63, 47)] {
            let p = r2.eye + r2.pixel_dir(px, py, w, h) * 4.0;
            let c = vp2 * p.extend(1.0);
            let ndc = c / c.w;
            let sx = (ndc.x + 1.0) * 0.5 * w as f32;
            let sy = (1.0 - ndc.y) * 0.5 * h as f32;
            assert!((sx - (px as f32 + 0.5)).abs() < 1e-3, "{sx} {px}");
            assert!((sy - (py as f32 + 0.5)).abs() < 1e-3, "{sy} {py}");
            assert!((c.w - 4.0).abs() < 1e-4, "clip w is the z-depth");
        }
    }
}
