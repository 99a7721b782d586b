//! Top-down maps of sample encounters (equal scale on both axes) and their titles, fitted to
//! the map's width.

use encounters::{Encounter, EpisodeLog};
use glam::Vec3;
use plotters::prelude::*;
use plotting::{FAMILY, PlotError};

use super::{PERSON, VIRIDIS, episode_label, ramp, render_png};
use crate::error::Result;

/// Top-down map (x right, z down: seen from above) of one encounter: navmesh boundary edges
/// (walls and furniture), the agent's and the person's whole tracks faintly, their tracks
/// during the encounter coloured by time, start (circle) and end (square) of the encounter,
/// and the goal (cross).
/// The ranges `x` and `z`, the one of them with more pixels per metre widened about its centre,
/// so that a plotting area of `(w, h)` pixels shows both at the same scale.
pub fn equal_scale(x: (f64, f64), z: (f64, f64), (w, h): (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (dx, dz) = ((x.1 - x.0).max(1e-9), (z.1 - z.0).max(1e-9));
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let widen = |(a, b): (f64, f64), len: f64| {
        let c = 0.5 * (a + b);
        (c - 0.5 * len, c + 0.5 * len)
    };
    if w / dx > h / dz {
        (widen(x, dz * w / h), z)
    } else {
        (x, widen(z, dx * h / w))
    }
}

pub fn encounter_map(
    name: &str,
    walls: &[(Vec3, Vec3)],
    log: &EpisodeLog,
    e: &Encounter,
    agent_label: &str,
) -> Result<Vec<u8>> {
    let mut lo = (f32::INFINITY, f32::INFINITY);
    let mut hi = (f32::NEG_INFINITY, f32::NEG_INFINITY);
    let mut grow = |x: f32, z: f32| {
        lo = (lo.0.min(x), lo.1.min(z));
        hi = (hi.0.max(x), hi.1.max(z));
    };
    for (a, b) in walls {
        grow(a.x, a.z);
        grow(b.x, b.z);
    }
    for st in &log.steps {
        grow(st.agent.position[0], st.agent.position[2]);
        if let Some(p) = st.people.get(e.person) {
            grow(p.position[0], p.position[2]);
        }
    }
    if !lo.0.is_finite() {
        lo = (-1.0, -1.0);
        hi = (1.0, 1.0);
    }
    let pad = 0.5;
    let (x0, x1) = (f64::from(lo.0) - pad, f64::from(hi.0) + pad);
    let (z0, z1) = (f64::from(lo.1) - pad, f64::from(hi.1) + pad);
    let w = 760u32;
    let plot_w = f64::from(w - 90);
    let plot_h = (plot_w * (z1 - z0) / (x1 - x0)).clamp(200.0, 900.0);
    let span = e.t2 - e.t1;
    let lines = fit_title(&encounter_map_title(log, e, agent_label), MAP_TITLE_PX, w);
    let title_h = TITLE_LINE_PX * lines.len() as u32 + 8;
    let h = plot_h as u32 + 110 + title_h;
    render_png(name, (w, h), |canvas| {
        let (head, rest) = canvas.split_vertically(title_h);
        for (i, line) in lines.iter().enumerate() {
            plotting::label(
                &head,
                line,
                (
                    TITLE_MARGIN_PX as i32,
                    6 + (TITLE_LINE_PX as usize * i) as i32,
                ),
                MAP_TITLE_PX,
                &BLACK,
            )?;
        }
        let (root, foot) = rest.split_vertically(h - title_h - 30);
        let root = &root;
        let build = |(x0, x1): (f64, f64), (z0, z1): (f64, f64)| {
            ChartBuilder::on(root)
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(44)
                .build_cartesian_2d(x0..x1, z1..z0)
                .map_err(PlotError::from)
        };
        // one metre is as many pixels across as down (the canvas height is clamped, so the
        // extent is widened to the plotting area's own aspect): squares stay square
        let px = build((x0, x1), (z0, z1))?.plotting_area().dim_in_pixel();
        let (xs, zs) = equal_scale((x0, x1), (z0, z1), px);
        let mut chart = build(xs, zs)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m)")
            .y_desc("z (m)")
            .label_style((FAMILY, 11))
            .draw()?;
        let wall = RGBColor(60, 60, 60);
        chart.draw_series(walls.iter().map(|(a, b)| {
            PathElement::new(
                vec![
                    (f64::from(a.x), f64::from(a.z)),
                    (f64::from(b.x), f64::from(b.z)),
                ],
                wall.stroke_width(2),
            )
        }))?;
        let pt = |p: [f32; 3]| (f64::from(p[0]), f64::from(p[2]));
        // whole tracks, faint
        let agent_all: Vec<(f64, f64)> = log.steps.iter().map(|st| pt(st.agent.position)).collect();
        let person_all: Vec<(f64, f64)> = log
            .steps
            .iter()
            .filter_map(|st| st.people.get(e.person).map(|p| pt(p.position)))
            .collect();
        chart.draw_series(LineSeries::new(
            agent_all,
            RGBColor(59, 82, 139).mix(0.25).stroke_width(2),
        ))?;
        chart.draw_series(LineSeries::new(
            person_all,
            RGBColor(200, 30, 40).mix(0.2).stroke_width(2),
        ))?;
        // the encounter, coloured by time
        let steps = &log.steps[e.t1..=e.t2];
        let frac = |k: usize| k as f64 / span.max(1) as f64;
        for k in 1..steps.len() {
            let (a0, a1) = (pt(steps[k - 1].agent.position), pt(steps[k].agent.position));
            chart.draw_series(std::iter::once(PathElement::new(
                vec![a0, a1],
                ramp(&VIRIDIS, frac(k)).stroke_width(4),
            )))?;
            if let (Some(p0), Some(p1)) = (
                steps[k - 1].people.get(e.person),
                steps[k].people.get(e.person),
            ) {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![pt(p0.position), pt(p1.position)],
                    ramp(&PERSON, frac(k)).stroke_width(3),
                )))?;
            }
        }
        // markers: circles at t1, squares at t2; hollow when the person is not visible
        let r = 0.12;
        for (k, st) in [
            (0usize, &steps[0]),
            (steps.len() - 1, &steps[steps.len() - 1]),
        ] {
            let a = pt(st.agent.position);
            let ca = ramp(&VIRIDIS, frac(k));
            if k == 0 {
                chart.draw_series(std::iter::once(Circle::new(a, 6, ca.filled())))?;
            } else {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(a.0 - r, a.1 - r), (a.0 + r, a.1 + r)],
                    ca.filled(),
                )))?;
            }
            if let Some(p) = st.people.get(e.person) {
                let q = pt(p.position);
                let cp = ramp(&PERSON, frac(k));
                let style = if p.visible {
                    cp.filled()
                } else {
                    cp.stroke_width(2)
                };
                if k == 0 {
                    chart.draw_series(std::iter::once(Circle::new(q, 6, style)))?;
                } else {
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(q.0 - r, q.1 - r), (q.0 + r, q.1 + r)],
                        style,
                    )))?;
                }
            }
        }
        if let Some(g) = log.goal_position {
            let g = pt(g);
            chart.draw_series(std::iter::once(Cross::new(
                g,
                7,
                RGBColor(0, 140, 60).stroke_width(3),
            )))?;
        }
        // legend along the bottom
        let legend = format!(
            "agent blue→yellow, person red→orange over time; ● start, ■ end (hollow: person not visible); × goal; Δ = {:.0}°, d_diff(t1) = {:.2} m",
            e.delta_rad.to_degrees(),
            e.d_diff_t1_m
        );
        foot.draw(&Text::new(
            legend,
            (12, 6),
            (FAMILY, 12).into_font().color(&BLACK),
        ))?;
        Ok(())
    })
}

/// Size of the encounter maps' title text, pixels.
pub const MAP_TITLE_PX: u32 = 16;
/// Height of one title line, pixels.
const TITLE_LINE_PX: u32 = 21;
/// Blank margin left and right of a title, pixels.
pub const TITLE_MARGIN_PX: u32 = 10;

/// The one-line title of an encounter map (before [`fit_title`] breaks it).
pub fn encounter_map_title(log: &EpisodeLog, e: &Encounter, agent_label: &str) -> String {
    format!(
        "{} - {}: {}, person {}, steps {}-{} ({} steps){}",
        e.class.label(),
        agent_label,
        episode_label(log),
        e.person,
        e.t1,
        e.t2,
        e.t2 - e.t1 + 1,
        if e.collided { ", collision" } else { "" }
    )
}

/// Width of `text` set in the plots' font at `size_px`, pixels.
pub fn text_width_px(text: &str, size_px: u32) -> u32 {
    plotting::register_font();
    (FAMILY, f64::from(size_px))
        .into_font()
        .box_size(text)
        .map_or(8 * size_px / 13 * text.len() as u32, |(w, _)| w)
}

/// `title` broken into lines that each fit `width_px` less the margins at `size_px`: breaks
/// after `": "` or `", "` (then spaces); a word longer than a line is cut with `...`.
pub fn fit_title(title: &str, size_px: u32, width_px: u32) -> Vec<String> {
    let room = width_px.saturating_sub(2 * TITLE_MARGIN_PX);
    let fits = |t: &str| text_width_px(t, size_px) <= room;
    // pieces that end at a break: "a: ", "b, ", then words
    let mut pieces: Vec<String> = Vec::new();
    let mut cur = String::new();
    for ch in title.chars() {
        cur.push(ch);
        if cur.ends_with(": ") || cur.ends_with(", ") {
            pieces.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        pieces.push(cur);
    }
    let pieces: Vec<String> = pieces
        .into_iter()
        .flat_map(|p| {
            if fits(&p) {
                vec![p]
            } else {
                p.split_inclusive(' ').map(str::to_string).collect()
            }
        })
        .collect();
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for p in pieces {
        let joined = format!("{line}{p}");
        if line.is_empty() || fits(joined.trim_end()) {
            line = joined;
        } else {
            lines.push(line.trim_end().to_string());
            line = p;
        }
    }
    if !line.trim().is_empty() {
        lines.push(line.trim_end().to_string());
    }
    for l in &mut lines {
        while !fits(l) && l.chars().count() > 3 {
            let keep: String = l.chars().take(l.chars().count() - 4).collect();
            *l = format!("{keep}...");
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::equal_scale;

    #[test]
    fn equal_scale_widens_the_axis_with_more_pixels_per_metre() {
        // 50 px/m across, 250 px/m down: z widens to 10 m about its centre 1
        assert_eq!(
            equal_scale((0.0, 10.0), (0.0, 2.0), (500, 500)),
            ((0.0, 10.0), (-4.0, 6.0))
        );
        // 400 px/m across, 40 px/m down: x widens to 20 m about its centre 1
        assert_eq!(
            equal_scale((0.0, 2.0), (0.0, 10.0), (800, 400)),
            ((-9.0, 11.0), (0.0, 10.0))
        );
        // already 100 px/m both ways: unchanged
        assert_eq!(
            equal_scale((0.0, 4.0), (-1.0, 1.0), (400, 200)),
            ((0.0, 4.0), (-1.0, 1.0))
        );
    }
}
