//! Exact geodesic distance to one fixed goal from every point of the navmesh.
//!
//! # Why
//! An episode's goal never moves, yet the reward asks "how far is the goal now?" after every
//! step. A polyanya point-to-point query answers that in ~12 µs on a procedural house; this
//! field is built once per goal (tens of µs) and then answers in a point location plus a
//! handful of square roots.
//!
//! # Algorithm: one-to-all interval search (Polyanya without a target)
//! The walkable area is the union of our convex polygons; shortest paths are taut strings that
//! bend only at boundary vertices ("corners"). A search node is `(root r, g(r), interval I,
//! polygon Q)`: `I` is a segment of an edge of `Q`, every point of `I` is visible from `r`, and
//! `g(r)` is the length of a path from the goal to `r`. The node stands for the cone
//! `cone(r, I) ∩ Q`: every point `p` there is reached by the path goal → … → `r` → `p` of length
//! `g(r) + |p − r|` (the segment `r → p` crosses `I`, and `Q` is convex).
//!
//! Starting from the goal's polygon (root = goal, `g = 0`, all of it visible), nodes are
//! expanded in order of `f = g + dist(r, I)` (a continuous Dijkstra):
//! - **observable successors**: each other edge of `Q` clipped to the cone, same root, pushed
//!   into the polygon across that edge;
//! - **non-observable successors**: when an end of `I` is a boundary vertex `c` of the mesh,
//!   the parts of `Q`'s other edges behind the ray `r → c` (invisible from `r`) get the new root
//!   `c` with `g(c) = g(r) + |r − c|`. A corner is re-rooted only when this `g` is not worse
//!   than the best seen for it (Polyanya's root pruning, with a 1e-6 m tie slack);
//! - **collinear nodes** (the root lies on the entry interval itself: a corner turning around
//!   itself, or a goal on an edge): all of `Q` is visible from the root, so every other edge is
//!   a successor. This walks the fan of polygons around a corner until the boundary. A root on
//!   the interval's line but beyond it (a path grazing a wall up to the corner `c` at the
//!   interval's near end) sees nothing of `Q`: all of `Q` lies behind `c`, so `Q` is re-rooted
//!   at `c` as above.
//!
//! Every node is stored on its polygon; the distance of `p` in polygon `Q` is the minimum of
//! `g + |p − r|` over the nodes of `Q` whose cone contains `p` (the goal's own polygon holds
//! the goal itself as a root: a straight line). Completeness is Polyanya's argument: the last
//! segment of the shortest path to `p` starts at a corner (or the goal) reached with its
//! optimal `g`, and crosses into `Q` through an interval of a node with that root.
//!
//! Pruning that keeps the result exact: a node whose cone covers all of `Q` is stored as a
//! "full" node, and `U(Q)` = the least, over full nodes, of their largest value at `Q`'s
//! vertices bounds the true distance over all of `Q` (the value is convex in `p`). A node
//! entering `Q` with `f > U(Q)` can never be the shortest anywhere in `Q` or beyond it (any
//! path through it is longer than going to its crossing point of `Q` optimally and on along the
//! same straight line), so it is dropped, both during the search and from the stored lists.
//! Stored lists are sorted by that lower bound so a query stops early.
//!
//! Geometry runs in `f64` during the build (ties and collinear walls are common in
//! axis-aligned houses); queries use `f32`, and accept points up to a relative 1e-5 outside a
//! cone, so a point on a cone boundary is never lost to rounding.
//!
//! The field is exact for the same polygons polyanya searches (`tests/it/goal_field.rs`
//! compares them on thousands of points); [`super::NavMesh::geodesic_distance`] stays the
//! reference, and a query falls back to it if a polygon of the goal's island were ever left
//! without a node.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::{DVec2, Vec2, Vec3, Vec3Swizzles};

use super::{NONE, NavMesh};

/// Root id of the goal (not a mesh vertex).
const GOAL_ROOT: u32 = u32::MAX - 1;
/// Slack (m) when comparing lengths for pruning: pruning keeps anything within it.
const SLACK: f64 = 1e-6;
/// Geometric tolerance (m) for cone sides and collinearity during the build.
const GEOM_EPS: f64 = 1e-9;
/// Distance (m) within which a root counts as lying on an edge's line: point location accepts
/// points this close outside a polygon, so a goal on an edge may sit on either side of it.
const NEAR: f64 = 1e-5;
/// Relative tolerance of the query's cone test.
const QUERY_EPS: f32 = 1e-5;

/// One stored candidate of a polygon: `g + |p − root|` for `p` inside the cone spanned by the
/// unit vectors `a` (left side) and `b` (right side) from `root`; `a = b = 0` admits every `p`.
#[derive(Debug, Clone, Copy)]
struct Cand {
    root: Vec2,
    g: f32,
    /// Lower bound of the candidate over its polygon (list order, early exit).
    lb: f32,
    a: Vec2,
    b: Vec2,
}

/// Exact geodesic distance from every navmesh point to one goal (see the module docs).
/// Built by [`NavMesh::goal_field`]; queries take the same navmesh.
#[derive(Clone)]
pub struct GoalField {
    goal: Vec3,
    goal_island: u32,
    poly_count: usize,
    /// Candidates of polygon `i`: `cands[starts[i]..starts[i + 1]]`.
    starts: Vec<u32>,
    cands: Vec<Cand>,
    expanded: usize,
}

impl std::fmt::Debug for GoalField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GoalField")
            .field("goal", &self.goal)
            .field("polygons", &self.poly_count)
            .field("candidates", &self.cands.len())
            .finish()
    }
}

impl GoalField {
    /// The goal, snapped onto the navmesh (non-finite goals give an empty field).
    pub fn goal(&self) -> Vec3 {
        self.goal
    }

    /// Stored candidates over all polygons (memory and query cost).
    pub fn candidate_count(&self) -> usize {
        self.cands.len()
    }

    /// Search nodes expanded while building (build cost).
    pub fn expanded_nodes(&self) -> usize {
        self.expanded
    }

    /// Geodesic distance from `p` to the goal, snapping `p` as
    /// [`NavMesh::geodesic_distance`] does; `f32::INFINITY` on another island. `navmesh` must
    /// be the one the field was built on.
    pub fn distance(&self, navmesh: &NavMesh, p: Vec3) -> f32 {
        debug_assert_eq!(navmesh.polys.len(), self.poly_count, "another navmesh");
        let Some((s, pi)) = navmesh.snap_with_polygon(p) else {
            return f32::INFINITY;
        };
        if navmesh.polys[pi].island != self.goal_island {
            return f32::INFINITY;
        }
        let d = self.distance_in_polygon(pi, s.xz());
        if d.is_finite() {
            d
        } else {
            // never seen in the tests; the reference answer rather than a wrong one
            navmesh.geodesic_distance(s, self.goal)
        }
    }

    /// Debug view: `(polygon, root, g, full)` of every stored candidate.
    #[doc(hidden)]
    pub fn debug_candidates(&self) -> Vec<(usize, Vec2, f32, bool)> {
        let mut out = Vec::new();
        for pi in 0..self.poly_count {
            for c in &self.cands[self.starts[pi] as usize..self.starts[pi + 1] as usize] {
                out.push((pi, c.root, c.g, c.a == Vec2::ZERO));
            }
        }
        out
    }

    /// Distance of xz point `q` lying in (or on) polygon `poly` (no snapping, no fallback).
    pub fn distance_in_polygon(&self, poly: usize, q: Vec2) -> f32 {
        if poly >= self.poly_count {
            return f32::INFINITY;
        }
        let range = self.starts[poly] as usize..self.starts[poly + 1] as usize;
        let mut best = f32::INFINITY;
        for c in &self.cands[range] {
            if c.lb >= best {
                break;
            }
            let d = q - c.root;
            let len = d.length();
            let tol = QUERY_EPS * len;
            if c.b.perp_dot(d) >= -tol && c.a.perp_dot(d) <= tol {
                best = best.min(c.g + len);
            }
        }
        best
    }
}

/// A search node: root, its path length, and the entry interval `[a, b]` of edge `edge` of
/// polygon `poly` (`a` at the edge's first vertex side, CCW order in `poly`).
#[derive(Debug, Clone, Copy)]
struct Node {
    root: DVec2,
    root_id: u32,
    g: f64,
    poly: u32,
    edge: u32,
    a: DVec2,
    b: DVec2,
    /// `a` is exactly the edge's first vertex / `b` its second.
    a_vert: bool,
    b_vert: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Queued {
    f: f64,
    idx: u32,
}
impl Eq for Queued {}
impl Ord for Queued {
    fn cmp(&self, o: &Self) -> Ordering {
        // min-heap on f, then FIFO on insertion
        o.f.total_cmp(&self.f).then(o.idx.cmp(&self.idx))
    }
}
impl PartialOrd for Queued {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

struct StoredCand {
    poly: u32,
    root: DVec2,
    g: f64,
    lb: f64,
    /// Unit cone sides, zero for a full candidate.
    a: DVec2,
    b: DVec2,
}

struct Builder<'a> {
    nav: &'a NavMesh,
    nodes: Vec<Node>,
    heap: BinaryHeap<Queued>,
    /// Best `g` a corner was rooted with.
    best_g: Vec<f64>,
    /// Upper bound of the distance over each polygon.
    upper: Vec<f64>,
    /// Roots (id, g) already fanned over each polygon as full nodes.
    fanned: Vec<Vec<(u32, f64)>>,
    stored: Vec<StoredCand>,
    /// Scratch list of edge parts for [`Builder::turn`].
    parts: Vec<(u32, f64, f64)>,
}

#[inline]
fn cross(a: DVec2, b: DVec2) -> f64 {
    a.perp_dot(b)
}

fn dist_to_segment(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let d = b - a;
    let l2 = d.length_squared();
    if l2 <= 0.0 {
        return p.distance(a);
    }
    let t = ((p - a).dot(d) / l2).clamp(0.0, 1.0);
    p.distance(a + d * t)
}

/// Restricts `[lo, hi]` to where the linear function with values `f0` at 0 and `f1` at 1 is
/// `≥ 0` (within `GEOM_EPS`).
fn clip_ge(lo: &mut f64, hi: &mut f64, f0: f64, f1: f64) {
    let (n0, n1) = (f0 < -GEOM_EPS, f1 < -GEOM_EPS);
    match (n0, n1) {
        (false, false) => {}
        (true, true) => {
            *lo = 1.0;
            *hi = 0.0;
        }
        (true, false) => *lo = lo.max(f0 / (f0 - f1)),
        (false, true) => *hi = hi.min(f0 / (f0 - f1)),
    }
}

impl NavMesh {
    /// The exact geodesic distance field to `goal` (snapped onto the navmesh like
    /// [`NavMesh::geodesic_distance`] snaps its ends); see [`GoalField`].
    pub fn goal_field(&self, goal: Vec3) -> GoalField {
        let npoly = self.polys.len();
        let Some((g3, p0)) = self.snap_with_polygon(goal) else {
            return GoalField {
                goal,
                goal_island: NONE,
                poly_count: npoly,
                starts: vec![0; npoly + 1],
                cands: Vec::new(),
                expanded: 0,
            };
        };
        let mut b = Builder {
            nav: self,
            nodes: Vec::with_capacity(4 * npoly),
            heap: BinaryHeap::with_capacity(4 * npoly),
            best_g: vec![f64::INFINITY; self.verts.len()],
            upper: vec![f64::INFINITY; npoly],
            fanned: vec![Vec::new(); npoly],
            stored: Vec::with_capacity(4 * npoly),
            parts: Vec::new(),
        };
        b.full(p0 as u32, g3.xz().as_dvec2(), GOAL_ROOT, 0.0, NONE);
        let mut expanded = 0;
        while let Some(Queued { f, idx }) = b.heap.pop() {
            let n = b.nodes[idx as usize];
            if f > b.upper[n.poly as usize] + SLACK {
                continue;
            }
            expanded += 1;
            b.expand(&n);
        }
        // drop candidates that cannot win anywhere in their polygon, order by lower bound
        let upper = &b.upper;
        let mut stored: Vec<StoredCand> = b
            .stored
            .into_iter()
            .filter(|c| c.lb <= upper[c.poly as usize] + SLACK)
            .collect();
        stored.sort_by(|x, y| x.poly.cmp(&y.poly).then(x.lb.total_cmp(&y.lb)));
        let mut starts = vec![0u32; npoly + 1];
        for c in &stored {
            starts[c.poly as usize + 1] += 1;
        }
        for i in 0..npoly {
            starts[i + 1] += starts[i];
        }
        let cands = stored
            .iter()
            .map(|c| Cand {
                root: c.root.as_vec2(),
                g: c.g as f32,
                lb: c.lb as f32,
                a: c.a.as_vec2(),
                b: c.b.as_vec2(),
            })
            .collect();
        GoalField {
            goal: g3,
            goal_island: self.polys[p0].island,
            poly_count: npoly,
            starts,
            cands,
            expanded,
        }
    }

    #[inline]
    fn pv2(&self, poly: usize, k: u32) -> DVec2 {
        self.pv(&self.polys[poly], k).xz().as_dvec2()
    }

    #[inline]
    fn vid(&self, poly: usize, k: u32) -> u32 {
        self.poly_verts[(self.polys[poly].first + k) as usize]
    }
}

/// A search root: a point (the goal or a corner), its vertex id and its distance to the goal.
#[derive(Debug, Clone, Copy)]
struct Root {
    pos: DVec2,
    id: u32,
    g: f64,
}

impl Builder<'_> {
    /// Everything in `poly` is visible from `root` (on its boundary): store a full candidate
    /// and push every edge but `skip` as a successor, unless this root was fanned here already.
    fn full(&mut self, poly: u32, root: DVec2, root_id: u32, g: f64, skip: u32) {
        let pi = poly as usize;
        if self.fanned[pi]
            .iter()
            .any(|&(id, g0)| id == root_id && g0 <= g + SLACK)
        {
            return;
        }
        self.fanned[pi].push((root_id, g));
        self.store_full(poly, root, g);
        let count = self.nav.polys[pi].count;
        for e in 0..count {
            if e != skip {
                let root = Root {
                    pos: root,
                    id: root_id,
                    g,
                };
                self.push(root, poly, e, [0.0, 1.0]);
            }
        }
    }

    fn store_full(&mut self, poly: u32, root: DVec2, g: f64) {
        let pi = poly as usize;
        let count = self.nav.polys[pi].count;
        let worst = (0..count)
            .map(|k| g + root.distance(self.nav.pv2(pi, k)))
            .fold(0.0f64, f64::max);
        self.upper[pi] = self.upper[pi].min(worst);
        self.stored.push(StoredCand {
            poly,
            root,
            g,
            lb: g,
            a: DVec2::ZERO,
            b: DVec2::ZERO,
        });
    }

    /// Pushes the part `t = [t0, t1]` of edge `e` of `poly` (from its vertex `e` to `e + 1`)
    /// into the neighbouring polygon, with `root`.
    fn push(&mut self, root: Root, poly: u32, e: u32, t: [f64; 2]) {
        let Root {
            pos: root,
            id: root_id,
            g,
        } = root;
        let [t0, t1] = t;
        let nav = self.nav;
        let p = &nav.polys[poly as usize];
        let slot = (p.first + e) as usize;
        let (next, next_edge) = (nav.poly_nei[slot], nav.poly_nei_edge[slot]);
        if next == NONE || next_edge == NONE {
            return;
        }
        let (t0, t1) = (
            if t0 <= GEOM_EPS { 0.0 } else { t0 },
            if t1 >= 1.0 - GEOM_EPS { 1.0 } else { t1 },
        );
        if t1 - t0 <= GEOM_EPS {
            return;
        }
        let v0 = nav.pv2(poly as usize, e);
        let v1 = nav.pv2(poly as usize, (e + 1) % p.count);
        let x = v0 + (v1 - v0) * t0;
        let y = v0 + (v1 - v0) * t1;
        let f = g + dist_to_segment(root, x, y);
        if f > self.upper[next as usize] + SLACK {
            return;
        }
        // in the neighbour the edge runs v1 → v0: its interval starts at y
        self.nodes.push(Node {
            root,
            root_id,
            g,
            poly: next,
            edge: next_edge,
            a: y,
            b: x,
            a_vert: t1 == 1.0,
            b_vert: t0 == 0.0,
        });
        self.heap.push(Queued {
            f,
            idx: self.nodes.len() as u32 - 1,
        });
    }

    fn expand(&mut self, n: &Node) {
        let nav = self.nav;
        let pi = n.poly as usize;
        let count = nav.polys[pi].count;
        let k = n.edge;
        let (ia, ib) = (nav.vid(pi, k), nav.vid(pi, (k + 1) % count));
        let (qa, qb) = (nav.pv2(pi, k), nav.pv2(pi, (k + 1) % count));
        let r = n.root;
        // the root on the entry interval: all of the polygon is visible from it
        if n.root_id == ia || n.root_id == ib {
            if (n.root_id == ia && n.a_vert) || (n.root_id == ib && n.b_vert) {
                self.full(n.poly, r, n.root_id, n.g, k);
            }
            return;
        }
        let edge = qb - qa;
        let elen = edge.length();
        let side = cross(edge, r - qa) / elen;
        if side > -NEAR {
            // on the edge's line (or, within point location's tolerance, on the polygon's
            // side: a goal on an edge): visible only if on [a, b]
            if side >= NEAR {
                return;
            }
            let u = |p: DVec2| (p - qa).dot(edge) / (elen * elen);
            let (ur, ua, ub) = (u(r), u(n.a), u(n.b));
            let tol = NEAR / elen;
            if ur >= ua - tol && ur <= ub + tol {
                self.full(n.poly, r, n.root_id, n.g, k);
            } else if ur < ua && n.a_vert && nav.vert_boundary[ia as usize] {
                // the root sees the interval edge-on along a wall: all of the polygon lies
                // behind the corner at the interval's near end
                self.turn(n, ia, qa, |_| 1.0);
            } else if ur > ub && n.b_vert && nav.vert_boundary[ib as usize] {
                self.turn(n, ib, qb, |_| 1.0);
            }
            return;
        }
        let (ra, rb) = (n.a - r, n.b - r);
        let (la, lb) = (ra.length(), rb.length());
        if la <= GEOM_EPS || lb <= GEOM_EPS {
            self.full(n.poly, r, n.root_id, n.g, k);
            return;
        }
        let (ua, ub) = (ra / la, rb / lb);
        // inside the cone: left of r → b (fb ≥ 0) and right of r → a (fa ≤ 0)
        let fb = |p: DVec2| cross(ub, p - r);
        let fa = |p: DVec2| -cross(ua, p - r);
        if (0..count).all(|j| {
            let v = nav.pv2(pi, j);
            fb(v) >= -GEOM_EPS && fa(v) >= -GEOM_EPS
        }) {
            self.full(n.poly, r, n.root_id, n.g, k);
            return;
        }
        self.stored.push(StoredCand {
            poly: n.poly,
            root: r,
            g: n.g,
            lb: n.g + dist_to_segment(r, n.a, n.b),
            a: ua,
            b: ub,
        });
        // observable successors
        for j in 1..count {
            let e = (k + j) % count;
            let (p0, p1) = (nav.pv2(pi, e), nav.pv2(pi, (e + 1) % count));
            let (mut t0, mut t1) = (0.0, 1.0);
            clip_ge(&mut t0, &mut t1, fb(p0), fb(p1));
            clip_ge(&mut t0, &mut t1, fa(p0), fa(p1));
            if t1 > t0 {
                let root = Root {
                    pos: r,
                    id: n.root_id,
                    g: n.g,
                };
                self.push(root, n.poly, e, [t0, t1]);
            }
        }
        // non-observable successors behind a corner at either end of the interval
        if n.b_vert && nav.vert_boundary[ib as usize] {
            self.turn(n, ib, qb, |p| -fb(p));
        }
        if n.a_vert && nav.vert_boundary[ia as usize] {
            self.turn(n, ia, qa, |p| -fa(p));
        }
    }

    /// Re-roots at corner `c` (id `cid`) the parts of the polygon's other edges where
    /// `behind ≥ 0` (invisible from the old root, behind the ray through `c`).
    fn turn(&mut self, n: &Node, cid: u32, c: DVec2, behind: impl Fn(DVec2) -> f64) {
        let nav = self.nav;
        let pi = n.poly as usize;
        let count = nav.polys[pi].count;
        let k = n.edge;
        let mut parts = std::mem::take(&mut self.parts);
        parts.clear();
        for j in 1..count {
            let e = (k + j) % count;
            let (p0, p1) = (nav.pv2(pi, e), nav.pv2(pi, (e + 1) % count));
            // strictly behind: points on the ray itself are the observable side's
            let (f0, f1) = (behind(p0), behind(p1));
            if f0 <= GEOM_EPS && f1 <= GEOM_EPS {
                continue;
            }
            let (mut t0, mut t1) = (0.0, 1.0);
            clip_ge(&mut t0, &mut t1, f0, f1);
            if t1 > t0 {
                parts.push((e, t0, t1));
            }
        }
        let gc = n.g + n.root.distance(c);
        let best = &mut self.best_g[cid as usize];
        if !parts.is_empty() && gc <= *best + SLACK {
            *best = best.min(gc);
            self.store_full(n.poly, c, gc);
            for &(e, t0, t1) in &parts {
                let root = Root {
                    pos: c,
                    id: cid,
                    g: gc,
                };
                self.push(root, n.poly, e, [t0, t1]);
            }
        }
        self.parts = parts;
    }
}
