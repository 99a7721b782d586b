//! Tracing one tile of rays through the BVH: the boxes a tile's rays can hit, the triangle
//! tests over ray packets, and the frustum planes of a tile.

use super::*;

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
    pub(super) static STACK: RefCell<Vec<(u32, f32)>> = const { RefCell::new(Vec::new()) };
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
pub(super) struct TileTarget<'a> {
    pub(super) mesh: &'a RtMesh,
    pub(super) cam: &'a LocalCam,
    pub(super) planes: &'a [Plane; 4],
    pub(super) inst: u32,
}

/// Traces a tile's rays through one mesh (nearest subtree first, skipping subtrees behind every
/// ray's current hit).
pub(super) fn trace_tile(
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
pub(super) fn tile_planes(
    rig: &CameraRig,
    w: usize,
    h: usize,
    x: [usize; 2],
    y: [usize; 2],
) -> [Plane; 4] {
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
