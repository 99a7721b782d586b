//! The CPU ray caster: one ray per pixel through an `obvhs` compressed wide BVH of the scene,
//! people tested against one humanoid BVH in each person's local frame, rayon over cameras and
//! rows. Same camera, colour model, z-depth and mask as the rasteriser.
//!
//! Each pixel's ray direction has a unit component along the optical axis, so the ray
//! parameter of a hit *is* its z-depth; rays run from the near plane to `max_depth_m`, the
//! rasteriser's clip range.

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::{
    BvhBuildParams,
    cwbvh::{CwBvh, builder::build_cwbvh_from_tris},
    ray::{Ray, RayHit},
    rt_triangle::RtTriangle,
    triangle::Triangle,
};
use rayon::prelude::*;
use task::sensor::{CameraConfig, Frame, SceneHandle, Sensor, SensorError, View};

use crate::camera::{CameraRig, NEAR_M, aabb_in_frustum};
use crate::humanoid::{self, person_color, person_mask};
use crate::prep::{self, PreparedMesh, TextureSet, Vertex, linear_to_srgb8};
use crate::{Result, check_camera, check_views};

/// Meshes above this many triangles get obvhs's faster build preset.
const FAST_BUILD_TRIANGLES: usize = 200_000;

/// Triangles in BVH order, with their corners' attributes.
struct RtMesh {
    bvh: CwBvh,
    tris: Vec<RtTriangle>,
    corners: Vec<[Vertex; 3]>,
    min: Vec3A,
    max: Vec3A,
}

impl RtMesh {
    fn build(mesh: &PreparedMesh) -> Option<Self> {
        if mesh.vertices.is_empty() {
            return None;
        }
        let tris: Vec<Triangle> = mesh
            .vertices
            .chunks_exact(3)
            .map(|c| Triangle {
                v0: Vec3A::from(c[0].pos),
                v1: Vec3A::from(c[1].pos),
                v2: Vec3A::from(c[2].pos),
            })
            .collect();
        let params = if tris.len() > FAST_BUILD_TRIANGLES {
            BvhBuildParams::fast_build()
        } else {
            BvhBuildParams::medium_build()
        };
        let bvh = build_cwbvh_from_tris(&tris, params, &mut Duration::default());
        let order = &bvh.primitive_indices;
        let rt = order
            .iter()
            .map(|&i| RtTriangle::from(&tris[i as usize]))
            .collect();
        let corners = order
            .iter()
            .map(|&i| {
                let i = i as usize * 3;
                [mesh.vertices[i], mesh.vertices[i + 1], mesh.vertices[i + 2]]
            })
            .collect();
        let (min, max) = mesh.vertices.iter().fold(
            (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY)),
            |(lo, hi), v| (lo.min(v.pos.into()), hi.max(v.pos.into())),
        );
        Some(Self {
            bvh,
            tris: rt,
            corners,
            min,
            max,
        })
    }

    /// Closest hit `(t, bvh-order triangle)` within the ray's range.
    #[inline]
    fn closest(&self, ray: Ray) -> Option<(f32, usize)> {
        let mut hit = RayHit::none();
        if self
            .bvh
            .ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r))
        {
            Some((hit.t, hit.primitive_id as usize))
        } else {
            None
        }
    }

    /// Interpolated linear colour, uv and texture layer at a hit.
    #[inline]
    fn attributes(&self, prim: usize, ray: &Ray) -> ([f32; 3], [f32; 2], i32) {
        let b = self.tris[prim].compute_barycentric(ray);
        let (u, v) = (b.x, b.y);
        let w = 1.0 - u - v;
        let c = &self.corners[prim];
        let mix3 = |k: usize| c[0].color[k] * w + c[1].color[k] * u + c[2].color[k] * v;
        let mix2 = |k: usize| c[0].uv[k] * w + c[1].uv[k] * u + c[2].uv[k] * v;
        ([mix3(0), mix3(1), mix3(2)], [mix2(0), mix2(1)], c[0].layer)
    }
}

struct RtScene {
    mesh: Option<RtMesh>,
    textures: TextureSet,
}

/// A person as the rays see it.
#[derive(Debug, Clone, Copy)]
struct PersonXf {
    pos: Vec3A,
    cos: f32,
    sin: f32,
    tint: [f32; 3],
    mask: u8,
}

impl PersonXf {
    /// World → person-local (inverse of rotation about +Y by yaw, then translation).
    #[inline]
    fn world_to_local(&self, p: Vec3A) -> Vec3A {
        Vec3A::new(
            self.cos * p.x - self.sin * p.z,
            p.y,
            self.sin * p.x + self.cos * p.z,
        )
    }
}

/// The CPU ray-cast renderer.
pub struct RaycastRenderer {
    camera: CameraConfig,
    scenes: Vec<RtScene>,
    humanoid: RtMesh,
    // per-batch scratch, reused: people of all views, and each view's range
    people: Vec<PersonXf>,
    ranges: Vec<std::ops::Range<usize>>,
}

impl RaycastRenderer {
    /// A ray caster for `camera`.
    pub fn new(camera: CameraConfig) -> Result<Self> {
        check_camera(&camera)?;
        let human = prep::prepare(&humanoid::humanoid_mesh(), 10.0)?;
        let humanoid = RtMesh::build(&human).expect("the humanoid has triangles");
        Ok(Self {
            camera,
            scenes: Vec::new(),
            humanoid,
            people: Vec::new(),
            ranges: Vec::new(),
        })
    }

    /// Builds the BVH of a prepared scene.
    pub fn add_prepared(&mut self, mesh: &PreparedMesh) -> Result<SceneHandle> {
        self.scenes.push(RtScene {
            mesh: RtMesh::build(mesh),
            textures: mesh.textures.clone(),
        });
        Ok(SceneHandle(self.scenes.len() - 1))
    }

    /// Renders a batch (the [`Sensor::render`] contract) with the crate's error type.
    pub fn render_batch(&mut self, views: &[View<'_>], out: &mut [Frame]) -> Result<()> {
        check_views(views, out, self.scenes.len())?;
        let cam = self.camera;
        let (hlo, hhi) = (self.humanoid.min, self.humanoid.max);
        let hr = hlo.x.abs().max(hhi.x).max(hlo.z.abs()).max(hhi.z);
        self.people.clear();
        self.ranges.clear();
        for v in views {
            let rig = CameraRig::new(&cam, &v.agent);
            let planes = rig.frustum_planes();
            let first = self.people.len();
            for (i, p) in v.people.iter().enumerate() {
                let lo = p.position + Vec3::new(-hr, hlo.y, -hr);
                let hi = p.position + Vec3::new(hr, hhi.y, hr);
                if aabb_in_frustum(&planes, lo, hi) {
                    self.people.push(PersonXf {
                        pos: p.position.into(),
                        cos: p.yaw_rad.cos(),
                        sin: p.yaw_rad.sin(),
                        tint: person_color(i),
                        mask: person_mask(i),
                    });
                }
            }
            self.ranges.push(first..self.people.len());
        }
        for f in out.iter_mut() {
            crate::ensure_frame(f, &cam);
        }
        let (scenes, human, people) = (&self.scenes, &self.humanoid, &self.people);
        out.par_iter_mut()
            .zip(views.par_iter().zip(self.ranges.par_iter()))
            .for_each(|(frame, (view, range))| {
                let rig = CameraRig::new(&cam, &view.agent);
                let scene = &scenes[view.scene.0];
                let people = &people[range.clone()];
                render_view(&cam, &rig, scene, human, people, frame);
            });
        Ok(())
    }
}

fn render_view(
    cam: &CameraConfig,
    rig: &CameraRig,
    scene: &RtScene,
    human: &RtMesh,
    people: &[PersonXf],
    frame: &mut Frame,
) {
    let (w, h) = (cam.width, cam.height);
    let wu = w as usize;
    let eye = Vec3A::from(rig.eye);
    frame
        .rgb
        .par_chunks_mut(wu * 3)
        .zip(frame.depth_m.par_chunks_mut(wu))
        .zip(frame.mask.par_chunks_mut(wu))
        .enumerate()
        .for_each(|(py, ((rgb, depth), mask))| {
            for px in 0..w {
                let dir = Vec3A::from(rig.pixel_dir(px, py as u32, w, h));
                let ray = Ray::new(eye, dir, NEAR_M, rig.far_m);
                let mut best_t = f32::INFINITY;
                let mut color = [0.0f32; 3];
                let mut m = 0u8;
                if let Some(mesh) = &scene.mesh
                    && let Some((t, prim)) = mesh.closest(ray)
                {
                    best_t = t;
                    let (c, uv, layer) = mesh.attributes(prim, &ray);
                    let tex = scene.textures.sample_linear(layer, uv);
                    color = [c[0] * tex[0], c[1] * tex[1], c[2] * tex[2]];
                }
                for p in people {
                    let o = p.world_to_local(eye - p.pos);
                    let d = p.world_to_local(dir);
                    let tmax = best_t.min(rig.far_m);
                    let local = Ray::new(o, d, NEAR_M, tmax);
                    if !slab_hit(&local, human.min, human.max) {
                        continue;
                    }
                    if let Some((t, prim)) = human.closest(local)
                        && t < best_t
                    {
                        best_t = t;
                        let (c, _, _) = human.attributes(prim, &local);
                        color = [c[0] * p.tint[0], c[1] * p.tint[1], c[2] * p.tint[2]];
                        m = p.mask;
                    }
                }
                let i = px as usize;
                if best_t.is_finite() {
                    depth[i] = best_t.min(rig.far_m);
                    rgb[i * 3] = linear_to_srgb8(color[0]);
                    rgb[i * 3 + 1] = linear_to_srgb8(color[1]);
                    rgb[i * 3 + 2] = linear_to_srgb8(color[2]);
                } else {
                    depth[i] = rig.far_m;
                    rgb[i * 3..i * 3 + 3].fill(0);
                }
                mask[i] = m;
            }
        });
}

/// Whether a ray meets a box within `[tmin, tmax]`.
#[inline]
fn slab_hit(ray: &Ray, min: Vec3A, max: Vec3A) -> bool {
    let t1 = (min - ray.origin) * ray.inv_direction;
    let t2 = (max - ray.origin) * ray.inv_direction;
    let near = t1.min(t2).max_element().max(ray.tmin);
    let far = t1.max(t2).min_element().min(ray.tmax);
    near <= far
}

impl Sensor for RaycastRenderer {
    fn camera(&self) -> &CameraConfig {
        &self.camera
    }

    fn add_scene(
        &mut self,
        mesh: &scene::SceneMesh,
    ) -> std::result::Result<SceneHandle, SensorError> {
        let prepared = prep::prepare(mesh, prep::default_chunk_size(mesh))?;
        Ok(self.add_prepared(&prepared)?)
    }

    fn render(
        &mut self,
        views: &[View<'_>],
        out: &mut [Frame],
    ) -> std::result::Result<(), SensorError> {
        Ok(self.render_batch(views, out)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn barycentrics_weight_the_corners_as_assumed() {
        let v = |p: [f32; 3], c: f32| Vertex {
            pos: p,
            color: [c; 3],
            uv: [0.0; 2],
            layer: -1,
        };
        let mesh = PreparedMesh {
            vertices: vec![
                v([0.0, 0.0, -2.0], 0.0),
                v([1.0, 0.0, -2.0], 1.0),
                v([0.0, 1.0, -2.0], 0.5),
            ],
            chunks: vec![],
            textures: TextureSet {
                size: 1,
                layers: 1,
                rgba8: vec![255; 4],
            },
        };
        let m = RtMesh::build(&mesh).unwrap();
        // a point at weights (0.2 v0, 0.5 v1, 0.3 v2)
        let target = Vec3A::new(0.5, 0.3, -2.0);
        let ray = Ray::new(Vec3A::ZERO, target / 2.0, 0.0, 100.0);
        let (t, prim) = m.closest(ray).unwrap();
        assert!((t - 2.0).abs() < 1e-5);
        let (c, _, _) = m.attributes(prim, &ray);
        assert!((c[0] - (0.5 + 0.3 * 0.5)).abs() < 1e-5, "{c:?}");
    }
}
