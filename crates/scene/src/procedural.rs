//! Seeded procedural apartments: a corridor with rooms on both sides (doorways meet the
//! corridor at 90°, i.e. blind corners), an optional end room, doors between neighbouring rooms,
//! furniture against walls and in the middle, per-surface colours.
//!
//! Deterministic per seed (`ChaCha8Rng`); different seeds give different layouts.

use glam::{Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::mesh::{Material, SceneMesh};

mod furniture;

use furniture::furnish;

/// Generator parameters; sizes in metres.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct HouseConfig {
    /// Fewest rooms (the corridor not counted).
    pub min_rooms: usize,
    /// Most rooms.
    pub max_rooms: usize,
    /// Room side lengths are drawn from this range.
    pub room_size_m: (f32, f32),
    /// Corridor width range.
    pub corridor_width_m: (f32, f32),
    /// Doorway width range.
    pub door_width_m: (f32, f32),
    /// Doorway height (a lintel fills the wall above).
    pub door_height_m: f32,
    /// Wall height.
    pub wall_height_m: f32,
    /// Wall thickness (each side of a shared wall is half of it).
    pub wall_thickness_m: f32,
    /// Furniture pieces a room, range.
    pub furniture_per_room: (usize, usize),
    /// Probability of a door between two neighbouring rooms of the same row.
    pub inner_door_prob: f64,
    /// Probability of a room at the corridor's end.
    pub end_room_prob: f64,
    /// Emit ceilings (renderers want them; the navmesh ignores them).
    pub ceilings: bool,
}

impl Default for HouseConfig {
    fn default() -> Self {
        Self {
            min_rooms: 3,
            max_rooms: 8,
            room_size_m: (3.0, 6.0),
            corridor_width_m: (1.1, 1.6),
            door_width_m: (0.8, 1.2),
            door_height_m: 2.05,
            wall_height_m: 2.5,
            wall_thickness_m: 0.1,
            furniture_per_room: (1, 3),
            inner_door_prob: 0.4,
            end_room_prob: 0.5,
            ceilings: true,
        }
    }
}

/// A named floor rectangle (inside the walls), world metres in xz.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Room {
    /// e.g. `bedroom 2`, `corridor`.
    pub name: String,
    /// Minimum (x, z) corner of the floor inside the walls.
    pub min_xz: Vec2,
    /// Maximum (x, z) corner.
    pub max_xz: Vec2,
}

impl Room {
    /// Centre of the floor rectangle at floor height 0.
    pub fn center(&self) -> Vec3 {
        let c = 0.5 * (self.min_xz + self.max_xz);
        Vec3::new(c.x, 0.0, c.y)
    }
}

/// A doorway (a gap in a wall, with a lintel above).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Doorway {
    /// Centre of the gap on the floor (y = 0), on the wall's centre line.
    pub center: Vec3,
    /// Clear width of the gap.
    pub width_m: f32,
    /// The wall runs along x (the doorway is crossed along z), else along z.
    pub along_x: bool,
}

/// A generated house: the mesh (floor at y = 0, +Y up), its rooms and doorways.
#[derive(Debug, Clone, PartialEq)]
pub struct House {
    /// Triangles with per-vertex surface colours.
    pub mesh: SceneMesh,
    /// The corridor (first) and the rooms (inner floor rectangles).
    pub rooms: Vec<Room>,
    /// Every doorway.
    pub doorways: Vec<Doorway>,
}

#[derive(Debug, Clone, Copy)]
struct Rect {
    min: Vec2,
    max: Vec2,
}

impl Rect {
    fn new(x0: f32, z0: f32, x1: f32, z1: f32) -> Rect {
        Rect {
            min: Vec2::new(x0.min(x1), z0.min(z1)),
            max: Vec2::new(x0.max(x1), z0.max(z1)),
        }
    }
    fn inset(&self, d: f32) -> Rect {
        Rect {
            min: self.min + d,
            max: self.max - d,
        }
    }
    fn intersects(&self, o: &Rect) -> bool {
        self.min.x < o.max.x && o.min.x < self.max.x && self.min.y < o.max.y && o.min.y < self.max.y
    }
    fn contains(&self, o: &Rect) -> bool {
        o.min.x >= self.min.x
            && o.min.y >= self.min.y
            && o.max.x <= self.max.x
            && o.max.y <= self.max.y
    }
}

/// A doorway on an axis-aligned wall line: `along_x` walls lie on `z = at`, else on `x = at`.
#[derive(Debug, Clone, Copy)]
struct Door {
    along_x: bool,
    at: f32,
    s0: f32,
    s1: f32,
}

const ROOM_KINDS: [&str; 7] = [
    "living room",
    "kitchen",
    "bedroom",
    "bathroom",
    "study",
    "dining room",
    "storage",
];

fn jitter(rng: &mut ChaCha8Rng, base: [f32; 3], amount: f32) -> [f32; 4] {
    let mut c = [0.0; 4];
    for (i, b) in base.iter().enumerate() {
        c[i] = (b + rng.random_range(-amount..=amount)).clamp(0.02, 0.98);
    }
    c[3] = 1.0;
    c
}

fn range(rng: &mut ChaCha8Rng, (a, b): (f32, f32)) -> f32 {
    if b > a { rng.random_range(a..=b) } else { a }
}

/// Generates house `seed` (deterministic): the rooms along a corridor, their doors, then
/// each room's floor, ceiling, walls with door gaps, name and furniture.
pub fn generate_house(seed: u64, cfg: &HouseConfig) -> House {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let lo = cfg.min_rooms.max(2);
    let hi = cfg.max_rooms.max(lo);
    let n = rng.random_range(lo..=hi);
    let plan = floor_plan(&mut rng, cfg, n);
    let doors = place_doors(&mut rng, cfg, &plan);
    let t = cfg.wall_thickness_m;

    let mut b = Builder::default();
    let ceiling_col = [0.92, 0.92, 0.90, 1.0];
    let mut rooms = Vec::new();
    let mut all: Vec<(Rect, Option<u8>)> = vec![(plan.corridor, None)];
    all.extend(plan.rects.iter().map(|(r, row)| (*r, Some(*row))));
    let mut kind_counts = [0usize; ROOM_KINDS.len()];
    for (ri, (r, row)) in all.iter().enumerate() {
        let floor_col = if row.is_none() {
            jitter(&mut rng, [0.55, 0.50, 0.45], 0.05)
        } else if rng.random_bool(0.5) {
            jitter(&mut rng, [0.55, 0.38, 0.22], 0.08) // wood
        } else {
            jitter(&mut rng, [0.75, 0.75, 0.72], 0.08) // tiles
        };
        let wall_col = jitter(&mut rng, [0.82, 0.80, 0.74], 0.12);
        b.quad_up(r.min, r.max, 0.0, floor_col);
        if cfg.ceilings {
            b.quad_down(r.min, r.max, cfg.wall_height_m, ceiling_col);
        }
        let h = t * 0.5;
        walls(&mut b, r, &doors, wall_col, cfg);
        let inner = r.inset(h);
        let name = match row {
            None => "corridor".to_string(),
            Some(_) => {
                let k = rng.random_range(0..ROOM_KINDS.len());
                kind_counts[k] += 1;
                format!("{} {}", ROOM_KINDS[k], kind_counts[k])
            }
        };
        rooms.push(Room {
            name,
            min_xz: inner.min,
            max_xz: inner.max,
        });
        if row.is_some() {
            furnish(&mut rng, &mut b, cfg, inner, &doors, ri);
        }
    }
    let doorways = doors.iter().map(Door::doorway).collect();
    House {
        mesh: b.finish(),
        rooms,
        doorways,
    }
}

/// The rooms of a house along its corridor (`z` in `[zc0, zc1]`, from `x = 0` to `len`).
struct FloorPlan {
    /// Rooms with their row: 0 = north (z < 0), 1 = south, 2 = the end room.
    rects: Vec<(Rect, u8)>,
    corridor: Rect,
    len: f32,
    zc0: f32,
    zc1: f32,
    /// Corridor width.
    wc: f32,
}

/// `n` rooms: north and south rows along the corridor and maybe an end room.
fn floor_plan(rng: &mut ChaCha8Rng, cfg: &HouseConfig, n: usize) -> FloorPlan {
    let wc = range(rng, cfg.corridor_width_m);
    let end_room = n >= 3 && rng.random_bool(cfg.end_room_prob);
    let row_rooms = n - end_room as usize;
    let k_north = row_rooms.div_ceil(2);
    let k_south = row_rooms - k_north;
    let depth_n = range(rng, cfg.room_size_m);
    let depth_s = range(rng, cfg.room_size_m);
    let zc0 = 0.0f32;
    let zc1 = wc;

    let mut rects: Vec<(Rect, u8)> = Vec::new();
    let mut x = 0.0f32;
    for _ in 0..k_north {
        let w = range(rng, cfg.room_size_m);
        rects.push((Rect::new(x, zc0 - depth_n, x + w, zc0), 0));
        x += w;
    }
    let len_n = x;
    x = 0.0;
    for _ in 0..k_south {
        let w = range(rng, cfg.room_size_m);
        rects.push((Rect::new(x, zc1, x + w, zc1 + depth_s), 1));
        x += w;
    }
    let len = len_n.max(x);
    let corridor = Rect::new(0.0, zc0, len, zc1);
    if end_room {
        let w = range(rng, cfg.room_size_m);
        let d = range(rng, cfg.room_size_m).max(wc + 1.0);
        let z0 = zc0 - rng.random_range(0.0..=(d - wc));
        rects.push((Rect::new(len, z0, len + w, z0 + d), 2));
    }

    FloorPlan {
        rects,
        corridor,
        len,
        zc0,
        zc1,
        wc,
    }
}

/// A door from each room into the corridor (the end room's in the corridor's end wall), and
/// between neighbours of a row with `inner_door_prob`.
fn place_doors(rng: &mut ChaCha8Rng, cfg: &HouseConfig, plan: &FloorPlan) -> Vec<Door> {
    let FloorPlan {
        rects,
        len,
        zc0,
        zc1,
        wc,
        ..
    } = plan;
    let (len, zc0, zc1, wc) = (*len, *zc0, *zc1, *wc);
    let t = cfg.wall_thickness_m;
    let margin = 0.3 + t;
    let mut doors: Vec<Door> = Vec::new();
    for (r, row) in rects.iter() {
        let dw = range(rng, cfg.door_width_m);
        match row {
            0 | 1 => {
                let (a, b) = (r.min.x + margin, r.max.x.min(len) - margin - dw);
                let s0 = if b > a { rng.random_range(a..=b) } else { a };
                let at = if *row == 0 { zc0 } else { zc1 };
                doors.push(Door {
                    along_x: true,
                    at,
                    s0,
                    s1: s0 + dw,
                });
            }
            _ => {
                let dw = dw.min(wc - 2.0 * t - 0.1);
                let mid = 0.5 * (zc0 + zc1);
                doors.push(Door {
                    along_x: false,
                    at: len,
                    s0: mid - 0.5 * dw,
                    s1: mid + 0.5 * dw,
                });
            }
        }
    }
    // doors between neighbours of a row
    for i in 0..rects.len() {
        for j in (i + 1)..rects.len() {
            let (a, ra) = rects[i];
            let (b, rb) = rects[j];
            if ra != rb || ra == 2 || (a.max.x - b.min.x).abs() > 1e-4 {
                continue;
            }
            if !rng.random_bool(cfg.inner_door_prob) {
                continue;
            }
            let dw = range(rng, cfg.door_width_m);
            let (z0, z1) = (
                a.min.y.max(b.min.y) + margin,
                a.max.y.min(b.max.y) - margin - dw,
            );
            if z1 <= z0 {
                continue;
            }
            let s0 = rng.random_range(z0..=z1);
            doors.push(Door {
                along_x: false,
                at: a.max.x,
                s0,
                s1: s0 + dw,
            });
        }
    }

    doors
}

/// The four walls of `r`, each inset by half the wall thickness into it, with gaps for the
/// doors on them.
fn walls(b: &mut Builder, r: &Rect, doors: &[Door], wall_col: [f32; 4], cfg: &HouseConfig) {
    let t = cfg.wall_thickness_m;
    let h = t * 0.5;
    let lines = [
        (true, r.min.y, r.min.x, r.max.x, 1.0f32),
        (true, r.max.y, r.min.x, r.max.x, -1.0),
        (false, r.min.x, r.min.y, r.max.y, 1.0),
        (false, r.max.x, r.min.y, r.max.y, -1.0),
    ];
    for (along_x, at, e0, e1, inward) in lines {
        let mut gaps: Vec<(f32, f32)> = doors
            .iter()
            .filter(|d| d.along_x == along_x && (d.at - at).abs() < 1e-4)
            .map(|d| (d.s0.max(e0), d.s1.min(e1)))
            .filter(|(a, b)| b > a)
            .collect();
        gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut s = e0;
        let emit = |s0: f32, s1: f32, y0: f32, y1: f32, b: &mut Builder| {
            if s1 - s0 < 1e-4 {
                return;
            }
            let (w0, w1) = (at, at + inward * h);
            let rect = if along_x {
                Rect::new(s0, w0, s1, w1)
            } else {
                Rect::new(w0, s0, w1, s1)
            };
            b.cuboid(rect, y0, y1, wall_col);
        };
        for (g0, g1) in gaps {
            emit(s, g0, 0.0, cfg.wall_height_m, b);
            emit(g0, g1, cfg.door_height_m, cfg.wall_height_m, b);
            s = g1;
        }
        emit(s, e1, 0.0, cfg.wall_height_m, b);
    }
}

impl Door {
    /// The doorway a caller sees: the door's centre on the floor, width and orientation.
    fn doorway(&self) -> Doorway {
        let m = 0.5 * (self.s0 + self.s1);
        Doorway {
            center: if self.along_x {
                Vec3::new(m, 0.0, self.at)
            } else {
                Vec3::new(self.at, 0.0, m)
            },
            width_m: self.s1 - self.s0,
            along_x: self.along_x,
        }
    }
}

#[derive(Default)]
struct Builder {
    mesh: SceneMesh,
}

impl Builder {
    /// A quad whose front face points along `normal` (winding fixed to match).
    fn quad(&mut self, p: [Vec3; 4], normal: Vec3, color: [f32; 4]) {
        let v0 = self.mesh.positions.len() as u32;
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        let order = if n.dot(normal) >= 0.0 {
            [p[0], p[1], p[2], p[3]]
        } else {
            [p[0], p[3], p[2], p[1]]
        };
        for q in order {
            self.mesh.positions.push(q);
            self.mesh.colors.push(color);
            self.mesh.uvs.push(Vec2::ZERO);
        }
        self.mesh.indices.push([v0, v0 + 1, v0 + 2]);
        self.mesh.indices.push([v0, v0 + 2, v0 + 3]);
        self.mesh.tri_material.extend([0, 0]);
    }
    fn quad_up(&mut self, min: Vec2, max: Vec2, y: f32, c: [f32; 4]) {
        self.quad(
            [
                Vec3::new(min.x, y, min.y),
                Vec3::new(max.x, y, min.y),
                Vec3::new(max.x, y, max.y),
                Vec3::new(min.x, y, max.y),
            ],
            Vec3::Y,
            c,
        );
    }
    fn quad_down(&mut self, min: Vec2, max: Vec2, y: f32, c: [f32; 4]) {
        self.quad(
            [
                Vec3::new(min.x, y, min.y),
                Vec3::new(max.x, y, min.y),
                Vec3::new(max.x, y, max.y),
                Vec3::new(min.x, y, max.y),
            ],
            Vec3::NEG_Y,
            c,
        );
    }
    /// An axis-aligned box over `r` from `y0` to `y1`, faces pointing out.
    fn cuboid(&mut self, r: Rect, y0: f32, y1: f32, c: [f32; 4]) {
        let (x0, z0, x1, z1) = (r.min.x, r.min.y, r.max.x, r.max.y);
        self.quad_up(r.min, r.max, y1, c);
        self.quad_down(r.min, r.max, y0, c);
        let v = |x, y, z| Vec3::new(x, y, z);
        self.quad(
            [v(x0, y0, z0), v(x1, y0, z0), v(x1, y1, z0), v(x0, y1, z0)],
            Vec3::NEG_Z,
            c,
        );
        self.quad(
            [v(x0, y0, z1), v(x1, y0, z1), v(x1, y1, z1), v(x0, y1, z1)],
            Vec3::Z,
            c,
        );
        self.quad(
            [v(x0, y0, z0), v(x0, y0, z1), v(x0, y1, z1), v(x0, y1, z0)],
            Vec3::NEG_X,
            c,
        );
        self.quad(
            [v(x1, y0, z0), v(x1, y0, z1), v(x1, y1, z1), v(x1, y1, z0)],
            Vec3::X,
            c,
        );
    }
    fn finish(mut self) -> SceneMesh {
        self.mesh.materials.push(Material::default());
        self.mesh
    }
}
