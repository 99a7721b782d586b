//! The CPU ray caster: one ray per pixel, traced in 8×8-pixel tiles through an `obvhs` BVH2 of
//! the scene and, for each person, the humanoid's BVH2 in that person's local frame; rayon over
//! cameras and rows of tiles. Same camera, colour model, z-depth and mask as the rasteriser.
//!
//! Each pixel's ray direction has a unit component along the optical axis, so the ray
//! parameter of a hit *is* its z-depth; rays run from the near plane to `max_depth_m`, the
//! rasteriser's clip range.
//!
//! Primary rays share the eye and their directions are affine in the pixel coordinates, so a
//! tile is traced as one packet: the BVH is walked once per tile with the tile's frustum (its four
//! side planes, the near plane and the farthest hit so far), nearest child first, and each
//! triangle that may touch the tile is intersected with all 64 rays at once. Möller–Trumbore's
//! determinant and numerators are dot products of the ray direction with per-triangle vectors,
//! hence affine in the pixel's image-plane coordinates: three multiply-adds and a reciprocal per
//! ray and triangle, a loop the compiler vectorises. Once every ray of a tile has hit something
//! nearer than a subtree's nearest corner, the subtree is skipped (occlusion by packet).

use std::cell::RefCell;
use std::time::Duration;

use glam::{Vec3, Vec3A, Vec4};
use obvhs::{
    BvhBuildParams,
    bvh2::{Bvh2, builder::build_bvh2_from_tris},
    triangle::Triangle,
};
use rayon::prelude::*;
use task::sensor::{CameraConfig, Frame, SceneHandle, View};

use crate::camera::{CameraRig, NEAR_M, aabb_in_frustum};
use crate::humanoid::{self, person_color, person_mask};
use crate::prep::{self, PreparedMesh, TextureSet, linear_to_srgb8};
use crate::{Result, check_camera, check_views};

mod view;

mod tile;

use tile::{STACK, TileTarget, tile_planes, trace_tile};

use view::{ViewCtx, render_view, world_cam};

/// Meshes above this many triangles get obvhs's faster build preset.
const FAST_BUILD_TRIANGLES: usize = 200_000;
/// Side of a tile of rays traced together, pixels.
const TILE: usize = 8;
/// Rays in a tile.
const LANES: usize = TILE * TILE;
/// Groups of four rays in a tile (one `Vec4`, an SSE/NEON register, each).
const QUADS: usize = LANES / 4;
/// `TileHits::inst` of a ray that hit nothing.
const NO_HIT: u32 = u32::MAX;
/// `TileHits::inst` of a scene hit; person `k` of the view is `k + 1`.
const SCENE: u32 = 0;

/// One triangle for intersection, in BVH order: a corner and the two edges from it.
#[derive(Debug, Clone, Copy)]
struct Tri {
    v0: Vec3A,
    e1: Vec3A,
    e2: Vec3A,
}

/// Shading data of one triangle, in BVH order: each attribute at corner 0 and its change towards
/// corners 1 and 2, so the value at barycentrics `(u, v)` is `a0 + u·d1 + v·d2`.
#[derive(Debug, Clone, Copy)]
struct TriShade {
    c0: Vec3,
    dc1: Vec3,
    dc2: Vec3,
    uv0: [f32; 2],
    duv1: [f32; 2],
    duv2: [f32; 2],
    layer: i32,
}

impl TriShade {
    #[inline]
    fn color(&self, u: f32, v: f32) -> Vec3 {
        self.c0 + self.dc1 * u + self.dc2 * v
    }

    #[inline]
    fn uv(&self, u: f32, v: f32) -> [f32; 2] {
        [
            self.uv0[0] + self.duv1[0] * u + self.duv2[0] * v,
            self.uv0[1] + self.duv1[1] * u + self.duv2[1] * v,
        ]
    }
}

/// A mesh as the rays see it: BVH2 and per-triangle data in the BVH's primitive order.
struct RtMesh {
    bvh: Bvh2,
    tris: Vec<Tri>,
    shade: Vec<TriShade>,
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
        let bvh = build_bvh2_from_tris(&tris, params, &mut Duration::default());
        let order = &bvh.primitive_indices;
        let rt = order
            .iter()
            .map(|&i| {
                let t = &tris[i as usize];
                Tri {
                    v0: t.v0,
                    e1: t.v1 - t.v0,
                    e2: t.v2 - t.v0,
                }
            })
            .collect();
        let shade = order
            .iter()
            .map(|&i| {
                let c = &mesh.vertices[i as usize * 3..i as usize * 3 + 3];
                let col = |k: usize| Vec3::from(c[k].color);
                let uv = |k: usize, j: usize| c[k].uv[j];
                TriShade {
                    c0: col(0),
                    dc1: col(1) - col(0),
                    dc2: col(2) - col(0),
                    uv0: [uv(0, 0), uv(0, 1)],
                    duv1: [uv(1, 0) - uv(0, 0), uv(1, 1) - uv(0, 1)],
                    duv2: [uv(2, 0) - uv(0, 0), uv(2, 1) - uv(0, 1)],
                    layer: c[0].layer,
                }
            })
            .collect();
        let (min, max) = mesh.vertices.iter().fold(
            (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY)),
            |(lo, hi), v| (lo.min(v.pos.into()), hi.max(v.pos.into())),
        );
        Some(Self {
            bvh,
            tris: rt,
            shade,
            min,
            max,
        })
    }
}

struct RtScene {
    mesh: Option<RtMesh>,
    textures: TextureSet,
}

/// A camera expressed in one mesh's frame: eye and the (unnormalised) pixel-direction basis,
/// direction of pixel `(a, b)` = `f + a·r + b·u`.
#[derive(Debug, Clone, Copy)]
struct LocalCam {
    eye: Vec3A,
    f: Vec3A,
    r: Vec3A,
    u: Vec3A,
}

/// A plane `n·p + d ≥ 0` inside.
#[derive(Debug, Clone, Copy)]
struct Plane {
    n: Vec3A,
    d: f32,
}

impl Plane {
    #[inline]
    fn dist(&self, p: Vec3A) -> f32 {
        self.n.dot(p) + self.d
    }
}

/// A person as the rays see it.
#[derive(Debug, Clone, Copy)]
struct PersonXf {
    pos: Vec3A,
    cos: f32,
    sin: f32,
    /// The view's camera in this person's local frame.
    cam: LocalCam,
    tint: Vec3,
    mask: u8,
}

impl PersonXf {
    /// World → person-local rotation (inverse of rotation about +Y by yaw).
    #[inline]
    fn rotate_to_local(&self, p: Vec3A) -> Vec3A {
        Vec3A::new(
            self.cos * p.x - self.sin * p.z,
            p.y,
            self.sin * p.x + self.cos * p.z,
        )
    }

    /// A world plane in the person's local frame.
    #[inline]
    fn plane_to_local(&self, p: &Plane) -> Plane {
        Plane {
            n: self.rotate_to_local(p.n),
            d: p.d + p.n.dot(self.pos),
        }
    }
}

/// Image-plane coordinates of a tile's rays, four to a `Vec4`, row-major: ray `i` has
/// direction `f + a·r + b·u` with `a = a[i / 4][i % 4]`, `b` likewise.
struct TileRays {
    a: [Vec4; QUADS],
    b: [Vec4; QUADS],
}

/// Closest hits of a tile's rays so far, laid out like [`TileRays`]. `prim` and `inst` hold
/// `u32`s as `f32` bit patterns, so that one bitwise select updates them with the rest.
struct TileHits {
    t: [Vec4; QUADS],
    u: [Vec4; QUADS],
    v: [Vec4; QUADS],
    prim: [Vec4; QUADS],
    inst: [Vec4; QUADS],
    /// Largest `t` over the rays: nothing farther can change the tile.
    max_t: f32,
}

impl TileHits {
    /// No hits; rays `i` with `live(i)` reach `far`, the others (outside the image) nothing.
    fn new(far: f32, live: impl Fn(usize) -> bool) -> Self {
        let mut t = [Vec4::ZERO; QUADS];
        for (q, tq) in t.iter_mut().enumerate() {
            *tq = Vec4::from_array(std::array::from_fn(
                |k| {
                    if live(q * 4 + k) { far } else { 0.0 }
                },
            ));
        }
        let mut h = Self {
            t,
            u: [Vec4::ZERO; QUADS],
            v: [Vec4::ZERO; QUADS],
            prim: [Vec4::ZERO; QUADS],
            inst: [Vec4::splat(f32::from_bits(NO_HIT)); QUADS],
            max_t: 0.0,
        };
        h.update_max();
        h
    }

    fn update_max(&mut self) {
        self.max_t = self
            .t
            .iter()
            .fold(Vec4::ZERO, |m, &t| m.max(t))
            .max_element();
    }

    /// `(t, u, v, prim, inst)` of ray `i`.
    #[inline]
    fn get(&self, i: usize) -> (f32, f32, f32, u32, u32) {
        let (q, k) = (i / 4, i % 4);
        (
            self.t[q][k],
            self.u[q][k],
            self.v[q][k],
            self.prim[q][k].to_bits(),
            self.inst[q][k].to_bits(),
        )
    }
}

/// Reciprocals of a tile's ray directions in one mesh's frame, per axis (for box tests).
struct TileDirs {
    inv: [[Vec4; QUADS]; 3],
}

impl TileDirs {
    fn new(cam: &LocalCam, rays: &TileRays) -> Self {
        let mut inv = [[Vec4::ZERO; QUADS]; 3];
        for (axis, per_axis) in inv.iter_mut().enumerate() {
            let (f, r, u) = (
                Vec4::splat(cam.f[axis]),
                Vec4::splat(cam.r[axis]),
                Vec4::splat(cam.u[axis]),
            );
            for ((out, &a), &b) in per_axis.iter_mut().zip(&rays.a).zip(&rays.b) {
                let c = f + a * r + b * u;
                // keep 1/c finite so that box tests never see 0·inf = NaN
                *out = Vec4::ONE / c.abs().max(Vec4::splat(1e-20)).copysign(c);
            }
        }
        Self { inv }
    }
}

/// The CPU ray-cast renderer.
pub struct RaycastRenderer {
    camera: CameraConfig,
    scenes: Vec<RtScene>,
    humanoid: RtMesh,
    /// Image-plane coordinate of each pixel column (`a`) and row (`b`), as
    /// `CameraRig::pixel_dir` computes them.
    cols: Vec<f32>,
    rows: Vec<f32>,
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
        let rig = CameraRig::new(&camera, &scene::Pose::new(Vec3::ZERO, 0.0));
        let (w, h) = (camera.width, camera.height);
        // the same expressions as `CameraRig::pixel_dir`
        let cols = (0..w)
            .map(|px| (2.0 * (px as f32 + 0.5) / w as f32 - 1.0) * rig.tan_half_h)
            .collect();
        let rows = (0..h)
            .map(|py| (1.0 - 2.0 * (py as f32 + 0.5) / h as f32) * rig.tan_half_v)
            .collect();
        Ok(Self {
            camera,
            scenes: Vec::new(),
            humanoid,
            cols,
            rows,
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

    /// Renders a batch (the [`Sensor::render`](crate::Sensor::render) contract) with the crate's
    /// error type.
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
                if !aabb_in_frustum(&planes, lo, hi) {
                    continue;
                }
                let mut person = PersonXf {
                    pos: p.position.into(),
                    cos: p.yaw_rad.cos(),
                    sin: p.yaw_rad.sin(),
                    cam: world_cam(&rig),
                    tint: Vec3::from(person_color(i)),
                    mask: person_mask(i),
                };
                let w = person.cam;
                person.cam = LocalCam {
                    eye: person.rotate_to_local(w.eye - person.pos),
                    f: person.rotate_to_local(w.f),
                    r: person.rotate_to_local(w.r),
                    u: person.rotate_to_local(w.u),
                };
                self.people.push(person);
            }
            self.ranges.push(first..self.people.len());
        }
        for f in out.iter_mut() {
            crate::ensure_frame(f, &cam);
        }
        let (scenes, human, people) = (&self.scenes, &self.humanoid, &self.people);
        let (cols, rows) = (&self.cols[..], &self.rows[..]);
        out.par_iter_mut()
            .zip(views.par_iter().zip(self.ranges.par_iter()))
            .for_each(|(frame, (view, range))| {
                let rig = CameraRig::new(&cam, &view.agent);
                let scene = &scenes[view.scene.0];
                let people = &people[range.clone()];
                let ctx = ViewCtx {
                    cam: &cam,
                    cols,
                    rows,
                    rig: &rig,
                    scene,
                    human,
                    people,
                };
                render_view(&ctx, frame);
            });
        Ok(())
    }
}

#[cfg(test)]
mod tests;
