//! Furniture: what each kind of room gets, placed clear of its doorways.

use super::*;

/// Furniture against walls (sofa, shelf, bed) and free-standing tables, never in front of a
/// doorway and with walkable gaps between pieces.
pub(super) fn furnish(
    rng: &mut ChaCha8Rng,
    b: &mut Builder,
    cfg: &HouseConfig,
    inner: Rect,
    doors: &[Door],
    _room: usize,
) {
    // keep-out zones in front of (both sides of) every doorway touching this room
    let keep: Vec<Rect> = doors
        .iter()
        .map(|d| {
            if d.along_x {
                Rect::new(d.s0 - 0.35, d.at - 1.3, d.s1 + 0.35, d.at + 1.3)
            } else {
                Rect::new(d.at - 1.3, d.s0 - 0.35, d.at + 1.3, d.s1 + 0.35)
            }
        })
        .collect();
    let gap = 0.8; // between pieces: the agent (0.36 m) passes with room to spare
    let (fmin, fmax) = cfg.furniture_per_room;
    let count = rng.random_range(fmin..=fmax.max(fmin));
    let mut placed: Vec<Rect> = Vec::new();
    for _ in 0..count {
        for _attempt in 0..25 {
            let kind = rng.random_range(0..4u8);
            let (len, depth) = match kind {
                0 => (rng.random_range(1.6..=2.2), 0.9),  // sofa
                1 => (rng.random_range(0.8..=1.6), 0.35), // shelf
                2 => (1.5, 2.0),                          // bed, head against the wall
                _ => (rng.random_range(0.8..=1.4), rng.random_range(0.6..=0.9)), // table
            };
            let rect = if kind == 3 {
                // free-standing, 0.9 m from every wall
                let area = inner.inset(0.9);
                if area.max.x - area.min.x < len || area.max.y - area.min.y < depth {
                    continue;
                }
                let x = rng.random_range(area.min.x..=area.max.x - len);
                let z = rng.random_range(area.min.y..=area.max.y - depth);
                Rect::new(x, z, x + len, z + depth)
            } else {
                let side = rng.random_range(0..4u8);
                let along_x = side < 2;
                let span = if along_x {
                    (inner.min.x, inner.max.x)
                } else {
                    (inner.min.y, inner.max.y)
                };
                if span.1 - span.0 < len + 0.2 {
                    continue;
                }
                let s = rng.random_range(span.0 + 0.1..=span.1 - len - 0.1);
                match side {
                    0 => Rect::new(s, inner.min.y, s + len, inner.min.y + depth),
                    1 => Rect::new(s, inner.max.y - depth, s + len, inner.max.y),
                    2 => Rect::new(inner.min.x, s, inner.min.x + depth, s + len),
                    _ => Rect::new(inner.max.x - depth, s, inner.max.x, s + len),
                }
            };
            if !inner.contains(&rect)
                || keep.iter().any(|k| k.intersects(&rect))
                || placed.iter().any(|p| p.inset(-gap).intersects(&rect))
            {
                continue;
            }
            // the free floor must stay wide: at least 1.2 m across the room beside the piece
            let across = if (rect.max.x - rect.min.x) < (rect.max.y - rect.min.y) {
                (inner.max.x - inner.min.x) - (rect.max.x - rect.min.x)
            } else {
                (inner.max.y - inner.min.y) - (rect.max.y - rect.min.y)
            };
            if kind != 3 && across < 1.2 {
                continue;
            }
            placed.push(rect);
            match kind {
                0 => {
                    let c = jitter(rng, [0.35, 0.40, 0.55], 0.15);
                    b.cuboid(rect, 0.0, 0.45, c);
                    // backrest along the wall side: the thin strip touching the wall
                    let back = backrest(rect, inner, 0.2);
                    b.cuboid(back, 0.45, 0.85, c);
                }
                1 => {
                    let c = jitter(rng, [0.45, 0.32, 0.20], 0.08);
                    b.cuboid(rect, 0.0, rng.random_range(1.6..=2.0), c);
                }
                2 => {
                    let c = jitter(rng, [0.80, 0.78, 0.70], 0.10);
                    b.cuboid(rect, 0.0, 0.5, c);
                }
                _ => {
                    let c = jitter(rng, [0.60, 0.45, 0.30], 0.10);
                    let top = 0.75;
                    b.cuboid(rect, top - 0.04, top, c);
                    let l = 0.05;
                    for (x, z) in [
                        (rect.min.x, rect.min.y),
                        (rect.max.x - l, rect.min.y),
                        (rect.min.x, rect.max.y - l),
                        (rect.max.x - l, rect.max.y - l),
                    ] {
                        b.cuboid(Rect::new(x, z, x + l, z + l), 0.0, top - 0.04, c);
                    }
                }
            }
            break;
        }
    }
}

pub(super) fn backrest(r: Rect, inner: Rect, d: f32) -> Rect {
    let e = 1e-3;
    if (r.min.y - inner.min.y).abs() < e {
        Rect::new(r.min.x, r.min.y, r.max.x, r.min.y + d)
    } else if (r.max.y - inner.max.y).abs() < e {
        Rect::new(r.min.x, r.max.y - d, r.max.x, r.max.y)
    } else if (r.min.x - inner.min.x).abs() < e {
        Rect::new(r.min.x, r.min.y, r.min.x + d, r.max.y)
    } else {
        Rect::new(r.max.x - d, r.min.y, r.max.x, r.max.y)
    }
}
