//! One view traced tile by tile: the tile rows of a frame, each tile's hits shaded into RGB,
//! depth and the person mask.

use super::*;

pub(super) fn world_cam(rig: &CameraRig) -> LocalCam {
    LocalCam {
        eye: rig.eye.into(),
        f: rig.forward.into(),
        r: rig.right.into(),
        u: rig.up.into(),
    }
}

/// What every tile of one camera needs.
pub(super) struct ViewCtx<'a> {
    pub(super) cam: &'a CameraConfig,
    /// Image-plane coordinate `a` of each pixel column, `b` of each row.
    pub(super) cols: &'a [f32],
    pub(super) rows: &'a [f32],
    pub(super) rig: &'a CameraRig,
    pub(super) scene: &'a RtScene,
    pub(super) human: &'a RtMesh,
    pub(super) people: &'a [PersonXf],
}

/// One row of tiles of a frame (`TILE` pixel rows, fewer at the bottom).
struct TileRowOut<'a> {
    rgb: &'a mut [u8],
    depth: &'a mut [f32],
    mask: &'a mut [u8],
}

/// Renders one camera, rayon over rows of tiles.
pub(super) fn render_view(ctx: &ViewCtx<'_>, frame: &mut Frame) {
    let w = ctx.cam.width as usize;
    let tile_row = TILE * w;
    frame
        .rgb
        .par_chunks_mut(tile_row * 3)
        .zip(frame.depth_m.par_chunks_mut(tile_row))
        .zip(frame.mask.par_chunks_mut(tile_row))
        .enumerate()
        .for_each(|(ty, ((rgb, depth), mask))| {
            STACK.with_borrow_mut(|stack| {
                let mut out = TileRowOut { rgb, depth, mask };
                for x0 in (0..w).step_by(TILE) {
                    render_tile(ctx, [x0, ty * TILE], stack, &mut out);
                }
            });
        });
}

/// Traces and shades the tile whose top-left pixel is `origin`.
fn render_tile(
    ctx: &ViewCtx<'_>,
    origin: [usize; 2],
    stack: &mut Vec<(u32, f32)>,
    out: &mut TileRowOut<'_>,
) {
    let (w, h) = (ctx.cam.width as usize, ctx.cam.height as usize);
    let rig = ctx.rig;
    let [x0, y0] = origin;
    let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
    let lane = |i: usize| (x0 + i % TILE, y0 + i / TILE);
    // image-plane coordinates of the pixel columns and rows, clamped into the image for the
    // lanes beyond its edge (those rays are dead anyway)
    let rays = TileRays {
        a: std::array::from_fn(|q| {
            Vec4::from_array(std::array::from_fn(|k| {
                ctx.cols[lane(q * 4 + k).0.min(w - 1)]
            }))
        }),
        b: std::array::from_fn(|q| {
            Vec4::from_array(std::array::from_fn(|k| {
                ctx.rows[lane(q * 4 + k).1.min(h - 1)]
            }))
        }),
    };
    // rays outside the image start with t = 0: they never hit and never hold up culling
    let mut hits = TileHits::new(rig.far_m, |i| {
        let (px, py) = lane(i);
        px < x1 && py < y1
    });
    let planes = tile_planes(rig, w, h, [x0, x1], [y0, y1]);
    // people first: they are near, and their hits let the scene skip what they hide
    for (k, p) in ctx.people.iter().enumerate() {
        let local = planes.map(|pl| p.plane_to_local(&pl));
        let target = TileTarget {
            mesh: ctx.human,
            cam: &p.cam,
            planes: &local,
            inst: k as u32 + 1,
        };
        trace_tile(&target, &rays, &mut hits, stack);
    }
    if let Some(mesh) = &ctx.scene.mesh {
        let target = TileTarget {
            mesh,
            cam: &world_cam(rig),
            planes: &planes,
            inst: SCENE,
        };
        trace_tile(&target, &rays, &mut hits, stack);
    }
    shade_tile(ctx, &hits, [x0, y0], [x1, y1], out);
}

/// Writes the shaded pixels `[x0, x1) × [y0, y1)` of a traced tile (`origin = [x0, y0]`,
/// `end = [x1, y1]`).
fn shade_tile(
    ctx: &ViewCtx<'_>,
    hits: &TileHits,
    origin: [usize; 2],
    end: [usize; 2],
    out: &mut TileRowOut<'_>,
) {
    let w = ctx.cam.width as usize;
    let rig = ctx.rig;
    let ([x0, y0], [x1, y1]) = (origin, end);
    for ly in 0..y1 - y0 {
        for lx in 0..x1 - x0 {
            let i = ly * TILE + lx;
            let o = ly * w + x0 + lx;
            let (t, u, v, prim, inst) = hits.get(i);
            let prim = prim as usize;
            let (color, m) = match (inst, &ctx.scene.mesh) {
                (NO_HIT, _) => {
                    out.depth[o] = rig.far_m;
                    out.rgb[o * 3..o * 3 + 3].fill(0);
                    out.mask[o] = 0;
                    continue;
                }
                (SCENE, Some(mesh)) => {
                    let s = &mesh.shade[prim];
                    let tex = ctx.scene.textures.sample_linear(s.layer, s.uv(u, v));
                    (s.color(u, v) * Vec3::from(tex), 0)
                }
                (k, _) => {
                    let p = &ctx.people[k as usize - 1];
                    (ctx.human.shade[prim].color(u, v) * p.tint, p.mask)
                }
            };
            out.depth[o] = t.min(rig.far_m);
            out.rgb[o * 3] = linear_to_srgb8(color.x);
            out.rgb[o * 3 + 1] = linear_to_srgb8(color.y);
            out.rgb[o * 3 + 2] = linear_to_srgb8(color.z);
            out.mask[o] = m;
        }
    }
}

crate::forward_sensor!(RaycastRenderer);
