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

/// Whether some ray of the tile meets the box before its current closest hit (slab test).
#[inline]
fn box_hit_by_any_ray(min: Vec3A, max: Vec3A, eye: Vec3A, dirs: &TileDirs, h: &TileHits) -> bool {
    let (lo, hi) = (min - eye, max - eye);
    let near = Vec4::splat(NEAR_M);
    for q in 0..QUADS {
        let mut t_in = near;
        let mut t_out = h.t[q];
        for axis in 0..3 {
            let inv = dirs.inv[axis][q];
            let t1 = Vec4::splat(lo[axis]) * inv;
            let t2 = Vec4::splat(hi[axis]) * inv;
            t_in = t_in.max(t1.min(t2));
            t_out = t_out.min(t1.max(t2));
        }
        if t_in.cmple(t_out).any() {
            return true;
        }
    }
    false
}

thread_local! {
    /// Traversal stack of the current thread: (node, nearest depth of its box).
    static STACK: RefCell<Vec<(u32, f32)>> = const { RefCell::new(Vec::new()) };
}

/// Nearest z-depth of a box if it may hold something a tile's rays can hit before `max_t`.
#[inline]
fn box_in_tile(
    min: Vec3A,
    max: Vec3A,
    cam: &LocalCam,
    planes: &[Plane; 4],
    max_t: f32,
) -> Option<f32> {
    for p in planes {
        // the corner furthest along the plane normal
        if p.dist(Vec3A::select(p.n.cmpge(Vec3A::ZERO), max, min)) < 0.0 {
            return None;
        }
    }
    let ahead = cam.f.cmpge(Vec3A::ZERO);
    let ef = cam.f.dot(cam.eye);
    let z_near = cam.f.dot(Vec3A::select(ahead, min, max)) - ef;
    let z_far = cam.f.dot(Vec3A::select(ahead, max, min)) - ef;
    (z_near < max_t && z_far > NEAR_M).then_some(z_near)
}

/// Intersects one triangle with all rays of a tile, keeping the closer hits.
#[inline]
fn intersect_tile(
    tri: &Tri,
    cam: &LocalCam,
    rays: &TileRays,
    id: u32,
    inst: u32,
    h: &mut TileHits,
) {
    // Möller–Trumbore with s = eye − v0: det = d·(e2×e1), u·det = d·(e2×s), v·det = d·(s×e1),
    // t·det = e2·(s×e1); with d = f + a·r + b·u each is affine in (a, b)
    let s = cam.eye - tri.v0;
    let kd = tri.e2.cross(tri.e1);
    let ku = tri.e2.cross(s);
    let kv = s.cross(tri.e1);
    let kt = tri.e2.dot(kv);
    let s4 = |k: Vec3A| {
        (
            Vec4::splat(k.dot(cam.f)),
            Vec4::splat(k.dot(cam.r)),
            Vec4::splat(k.dot(cam.u)),
        )
    };
    let ((d0, d1, d2), (u0, u1, u2), (v0, v1, v2)) = (s4(kd), s4(ku), s4(kv));
    let (kt, near) = (Vec4::splat(kt), Vec4::splat(NEAR_M));
    let (id, inst) = (
        Vec4::splat(f32::from_bits(id)),
        Vec4::splat(f32::from_bits(inst)),
    );
    for q in 0..QUADS {
        let (a, b) = (rays.a[q], rays.b[q]);
        // a ray parallel to the plane gets inv = ±inf and u or v = NaN: no hit
        let inv = Vec4::ONE / (d0 + a * d1 + b * d2);
        let u = (u0 + a * u1 + b * u2) * inv;
        let v = (v0 + a * v1 + b * v2) * inv;
        let t = kt * inv;
        let hit = u.cmpge(Vec4::ZERO)
            & v.cmpge(Vec4::ZERO)
            & (u + v).cmple(Vec4::ONE)
            & t.cmpgt(near)
            & t.cmplt(h.t[q]);
        if hit.any() {
            h.t[q] = Vec4::select(hit, t, h.t[q]);
            h.u[q] = Vec4::select(hit, u, h.u[q]);
            h.v[q] = Vec4::select(hit, v, h.v[q]);
            h.prim[q] = Vec4::select(hit, id, h.prim[q]);
            h.inst[q] = Vec4::select(hit, inst, h.inst[q]);
        }
    }
}

/// One mesh as a tile sees it: the camera and the tile's side planes in the mesh's frame, and
/// the instance id its hits carry.
struct TileTarget<'a> {
    mesh: &'a RtMesh,
    cam: &'a LocalCam,
    planes: &'a [Plane; 4],
    inst: u32,
}

/// Traces a tile's rays through one mesh (nearest subtree first, skipping subtrees behind every
/// ray's current hit).
fn trace_tile(
    target: &TileTarget<'_>,
    rays: &TileRays,
    h: &mut TileHits,
    stack: &mut Vec<(u32, f32)>,
) {
    let TileTarget {
        mesh,
        cam,
        planes,
        inst,
    } = *target;
    let nodes = &mesh.bvh.nodes;
    let Some(root) = nodes.first() else {
        return;
    };
    let Some(z) = box_in_tile(root.aabb().min, root.aabb().max, cam, planes, h.max_t) else {
        return;
    };
    let dirs = TileDirs::new(cam, rays);
    // the frustum and depth tests first (cheap), then the rays themselves
    let visit = |b: &obvhs::aabb::Aabb, h: &TileHits| {
        box_in_tile(b.min, b.max, cam, planes, h.max_t)
            .filter(|_| box_hit_by_any_ray(b.min, b.max, cam.eye, &dirs, h))
    };
    if !box_hit_by_any_ray(root.aabb().min, root.aabb().max, cam.eye, &dirs, h) {
        return;
    }
    stack.clear();
    stack.push((0, z));
    while let Some((index, z)) = stack.pop() {
        if z >= h.max_t {
            continue;
        }
        let node = &nodes[index as usize];
        if node.is_leaf() {
            let first = node.first_index;
            for id in first..first + node.prim_count {
                let tri = &mesh.tris[id as usize];
                let (p0, p1, p2) = (tri.v0, tri.v0 + tri.e1, tri.v0 + tri.e2);
                // wholly behind every ray's closest hit
                let z = |p: Vec3A| cam.f.dot(p - cam.eye);
                if z(p0).min(z(p1)).min(z(p2)) >= h.max_t {
                    continue;
                }
                // all three corners outside one side plane: the triangle misses the tile
                if planes
                    .iter()
                    .any(|p| p.dist(p0) < 0.0 && p.dist(p1) < 0.0 && p.dist(p2) < 0.0)
                {
                    continue;
                }
                intersect_tile(tri, cam, rays, id, inst, h);
            }
            h.update_max();
            continue;
        }
        let (l, r) = (node.first_index, node.first_index + 1);
        let (bl, br) = (nodes[l as usize].aabb(), nodes[r as usize].aabb());
        let (zl, zr) = (visit(bl, h), visit(br, h));
        // push the farther child first so the nearer one is popped next
        match (zl, zr) {
            (Some(a), Some(b)) if a <= b => stack.extend([(r, b), (l, a)]),
            (Some(a), Some(b)) => stack.extend([(l, a), (r, b)]),
            (Some(a), None) => stack.push((l, a)),
            (None, Some(b)) => stack.push((r, b)),
            (None, None) => {}
        }
    }
}

/// The four side planes of the tile of pixels `[x0, x1) × [y0, y1)` (through the eye and the
/// tile's pixel edges, normals inwards), world frame.
fn tile_planes(rig: &CameraRig, w: usize, h: usize, x: [usize; 2], y: [usize; 2]) -> [Plane; 4] {
    let ax = |x: usize| (2.0 * x as f32 / w as f32 - 1.0) * rig.tan_half_h;
    let by = |y: usize| (1.0 - 2.0 * y as f32 / h as f32) * rig.tan_half_v;
    let (f, r, u) = (
        Vec3A::from(rig.forward),
        Vec3A::from(rig.right),
        Vec3A::from(rig.up),
    );
    let eye = Vec3A::from(rig.eye);
    let (a0, a1, b0, b1) = (ax(x[0]), ax(x[1]), by(y[0]), by(y[1]));
    let centre = f + r * ((a0 + a1) * 0.5) + u * ((b0 + b1) * 0.5);
    let plane = |n: Vec3A| {
        let n = if n.dot(centre) < 0.0 { -n } else { n };
        Plane { n, d: -n.dot(eye) }
    };
    [
        plane(u.cross(f + r * a0)),
        plane(u.cross(f + r * a1)),
        plane(r.cross(f + u * b0)),
        plane(r.cross(f + u * b1)),
    ]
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
