//! PNG plots of the report (plotters, bitmap backend, encoded by `image`): encounter counts
//! and ESR per class, AD/ALV against the percentage of encounter completion, and top-down
//! maps of sample encounters.
//!
//! Drawn with the workspace's one plotting stack (`plotting`: plotters' bitmap backend, text in
//! the embedded DejaVu Sans subset, no fontconfig or installed font needed).

use encounters::{Encounter, EncounterClass, EpisodeLog};
use glam::Vec3;
use plotters::coord::Shift;
use plotters::prelude::*;
pub use plotting::PALETTE;
use plotting::{FAMILY, PlotError};

use crate::error::Result;

fn agent_colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Linear interpolation through colour anchors, `t` in [0, 1].
fn ramp(anchors: &[(u8, u8, u8)], t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0) * (anchors.len() - 1) as f64;
    let i = (t.floor() as usize).min(anchors.len() - 2);
    let f = t - i as f64;
    let (a, b) = (anchors[i], anchors[i + 1]);
    let mix = |x: u8, y: u8| (f64::from(x) + (f64::from(y) - f64::from(x)) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Viridis-like ramp (agent track: dark blue → yellow).
const VIRIDIS: [(u8, u8, u8); 5] = [
    (68, 1, 84),
    (59, 82, 139),
    (33, 145, 140),
    (94, 201, 98),
    (253, 231, 37),
];
/// Magma-like ramp (person track: dark red → orange → light).
const PERSON: [(u8, u8, u8); 4] = [(120, 0, 20), (200, 30, 40), (245, 120, 30), (250, 200, 90)];

/// Draws with `f` on a white `w × h` canvas and returns the PNG bytes.
fn render_png(
    name: &str,
    size: (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> PlotResult,
) -> Result<Vec<u8>> {
    Ok(plotting::render_png(name, size, f)?)
}

/// What a drawing step returns: plotters' errors convert with `?`.
type PlotResult<T = ()> = std::result::Result<T, PlotError>;

/// Grouped bars: one group per category, one bar per series (`None` = no bar, marked "n/a").
pub fn grouped_bars(
    name: &str,
    title: &str,
    y_label: &str,
    categories: &[&str],
    series: &[(String, Vec<Option<f64>>)],
    y_max: Option<f64>,
) -> Result<Vec<u8>> {
    let (top, axis_top) = bar_axis(series, y_max);
    let integer = y_max.is_none();
    render_png(name, (820, 450), |canvas| {
        let (_, ch) = canvas.dim_in_pixel();
        let (root, foot) = canvas.split_vertically(ch - 28);
        let root = &root;
        legend_strip(
            &foot,
            series.iter().enumerate().map(|(i, (l, _))| (i, l.clone())),
        )?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..categories.len() as f64, 0.0..axis_top)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc(y_label)
            .y_label_formatter(&|v: &f64| {
                if *v > top + 1e-9 {
                    // the head room above a fixed scale carries value labels, not ticks
                    String::new()
                } else if integer {
                    format!("{v:.0}")
                } else {
                    format!("{v:.1}")
                }
            })
            .label_style((FAMILY, 13))
            .draw()?;
        let k = series.len().max(1) as f64;
        let group = 0.8;
        let bw = group / k;
        for (si, (_, vals)) in series.iter().enumerate() {
            let c = agent_colour(si);
            let rects = vals.iter().enumerate().filter_map(|(ci, v)| {
                v.map(|v| {
                    let x0 = ci as f64 + 0.1 + si as f64 * bw;
                    Rectangle::new([(x0, 0.0), (x0 + bw * 0.92, v)], c.filled())
                })
            });
            chart.draw_series(rects)?;
            // value labels
            let texts = vals.iter().enumerate().map(|(ci, v)| {
                let x = ci as f64 + 0.1 + (si as f64 + 0.46) * bw;
                let (txt, y) = match v {
                    Some(v) if integer => (format!("{v:.0}"), *v),
                    Some(v) => (format!("{v:.2}"), *v),
                    None => ("n/a".to_string(), 0.0),
                };
                Text::new(
                    txt,
                    (x, y + top * 0.01),
                    (FAMILY, 11).into_font().color(&BLACK).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Bottom,
                        ),
                    ),
                )
            });
            chart.draw_series(texts)?;
        }
        // category names under the axis, in the label area
        for (ci, c) in categories.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(ci as f64 + 0.5, 0.0));
            root.draw(&Text::new(
                (*c).to_string(),
                (px, py + 8),
                (FAMILY, 14)
                    .into_font()
                    .color(&BLACK)
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Top,
                    )),
            ))?;
        }
        Ok(())
    })
}

/// The bar chart's scale `(top, axis_top)`: a fixed `y_max` (a rate: ESR) keeps its scale and
/// gets 10 % head room for the value labels, unlabelled, so the axis reads 0…`y_max`; counts
/// get 35 % above the largest bar.
pub fn bar_axis(series: &[(String, Vec<Option<f64>>)], y_max: Option<f64>) -> (f64, f64) {
    match y_max {
        Some(top) => (top, top * 1.1),
        None => {
            let m = series
                .iter()
                .flat_map(|(_, v)| v.iter().flatten().copied())
                .fold(0.0f64, f64::max);
            let top = if m <= 0.0 { 1.0 } else { m * 1.35 };
            (top, top)
        }
    }
}

/// The ALV panel's y range: the full [0, 1] of forward driving with a margin, widened to take
/// every value drawn (ALV reaches −1 for an agent backing away), so no bin sits flat on an edge.
pub fn alv_axis(curves: &[&[Option<f64>]]) -> (f64, f64) {
    let (lo, hi) = curves
        .iter()
        .flat_map(|c| c.iter().flatten().copied())
        .filter(|v| v.is_finite())
        .fold((0.0f64, 1.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    (lo - 0.05, hi + 0.05)
}

/// One row of legend entries (colour swatch + label) along the bottom of a plot.
fn legend_strip(
    foot: &DrawingArea<BitMapBackend<'_>, Shift>,
    entries: impl Iterator<Item = (usize, String)>,
) -> PlotResult {
    let mut x = 60i32;
    for (colour, text) in entries {
        let c = agent_colour(colour);
        foot.draw(&Rectangle::new([(x, 6), (x + 14, 18)], c.filled()))?;
        foot.draw(&Text::new(
            text.clone(),
            (x + 20, 5),
            (FAMILY, 13).into_font().color(&BLACK),
        ))?;
        x += 34 + 8 * text.chars().count() as i32;
    }
    Ok(())
}

/// How a map names its episode: episode ids repeat across scenes (habitat numbers them per
/// scene), so the scene's file stem goes with the id.
pub fn episode_label(log: &EpisodeLog) -> String {
    let scene = std::path::Path::new(&log.scene_id).file_stem().map_or_else(
        || log.scene_id.clone(),
        |s| s.to_string_lossy().into_owned(),
    );
    let scene = scene.strip_suffix(".basis").unwrap_or(&scene).to_string();
    format!("scene {scene}, episode {}", log.episode_id)
}

/// One agent's curves of one class.
#[derive(Debug, Clone)]
pub struct CurveSeries<'a> {
    /// Index into [`PALETTE`] (the agent's position in the report, so colours match the bars).
    pub colour: usize,
    /// Agent name.
    pub label: String,
    /// Encounters behind the curves.
    pub count: usize,
    /// AD per bin, metres.
    pub ad: &'a [Option<f64>],
    /// ALV per bin.
    pub alv: &'a [Option<f64>],
}

/// AD (left) and ALV (right) against the percentage of encounter completion, one line per
/// agent (`(colour index, name, encounters, AD curve, ALV curve)`); each curve has one value
/// per bin (`None` = no step in that bin).
pub fn completion_curves(
    name: &str,
    class: EncounterClass,
    agents: &[CurveSeries<'_>],
) -> Result<Vec<u8>> {
    render_png(name, (980, 430), |canvas| {
        let title = format!("{}: AD and ALV vs encounter completion", class.label());
        let canvas = canvas.titled(&title, (FAMILY, 20))?;
        let (_, ch) = canvas.dim_in_pixel();
        let (root, foot) = canvas.split_vertically(ch - 28);
        let mut x = 60i32;
        for a in agents {
            let c = agent_colour(a.colour);
            let (label, count) = (&a.label, a.count);
            foot.draw(&PathElement::new(
                vec![(x, 12), (x + 22, 12)],
                c.stroke_width(3),
            ))?;
            let text = format!("{label} (n = {count})");
            foot.draw(&Text::new(
                text.clone(),
                (x + 28, 5),
                (FAMILY, 13).into_font().color(&BLACK),
            ))?;
            x += 40 + 8 * text.len() as i32;
        }
        if agents.is_empty() {
            foot.draw(&Text::new(
                "no encounters of this class",
                (60, 5),
                (FAMILY, 13).into_font().color(&BLACK),
            ))?;
        }
        let (left, right) = root.split_horizontally(490);
        let alv_curves: Vec<&[Option<f64>]> = agents.iter().map(|a| a.alv).collect();
        let (alv_lo, alv_hi) = alv_axis(&alv_curves);
        let ad_max = agents
            .iter()
            .flat_map(|a| a.ad.iter().flatten().copied())
            .fold(0.0f64, f64::max)
            .max(0.5)
            * 1.1;
        for (area, is_ad) in [(&left, true), (&right, false)] {
            let y = if is_ad { 0.0..ad_max } else { alv_lo..alv_hi };
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(0.0..100.0, y)?;
            chart
                .configure_mesh()
                .x_desc("encounter completion (%)")
                .y_desc(if is_ad {
                    "AD: agent-person distance (m)"
                } else {
                    "ALV: normalised linear velocity"
                })
                .label_style((FAMILY, 12))
                .draw()?;
            for a in agents {
                let curve = if is_ad { a.ad } else { a.alv };
                let bins = curve.len().max(1) as f64;
                let pts: Vec<(f64, f64)> = curve
                    .iter()
                    .enumerate()
                    .filter_map(|(b, v)| v.map(|v| ((b as f64 + 0.5) * 100.0 / bins, v)))
                    .collect();
                let c = agent_colour(a.colour);
                chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?;
                chart.draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
            }
        }
        Ok(())
    })
}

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

/// One checkpoint of a held-out curve: training steps and `(mean, std)` of each metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldoutPoint {
    pub env_steps: f64,
    pub success: (f64, f64),
    pub spl: (f64, f64),
    pub human_collision: (f64, f64),
}

/// One line of a held-out curve plot (a run, or a model pooled over seeds).
#[derive(Debug, Clone, PartialEq)]
pub struct HeldoutSeries {
    pub label: String,
    pub points: Vec<HeldoutPoint>,
}

/// Held-out success, SPL and human collision against training steps (three panels), one line
/// per series with ± std bars; NaN points are left out.
pub fn heldout_curve(name: &str, series: &[HeldoutSeries]) -> Result<Vec<u8>> {
    render_png(name, (1200, 420), |canvas| {
        let canvas = canvas.titled(
            "Held-out curve: every checkpoint on the held-out split",
            (FAMILY, 20),
        )?;
        let (_, ch) = canvas.dim_in_pixel();
        let (root, foot) = canvas.split_vertically(ch - 28);
        let mut x = 60i32;
        for (i, sr) in series.iter().enumerate() {
            let c = agent_colour(i);
            foot.draw(&PathElement::new(
                vec![(x, 12), (x + 22, 12)],
                c.stroke_width(3),
            ))?;
            foot.draw(&Text::new(
                sr.label.clone(),
                (x + 28, 5),
                (FAMILY, 13).into_font().color(&BLACK),
            ))?;
            x += 40 + 8 * sr.label.len() as i32;
        }
        let x_max = series
            .iter()
            .flat_map(|sr| sr.points.iter().map(|p| p.env_steps))
            .fold(1.0f64, f64::max);
        let panels = root.split_evenly((1, 3));
        type Pick = fn(&HeldoutPoint) -> (f64, f64);
        let metrics: [(&str, Pick); 3] = [
            ("success", |p| p.success),
            ("SPL", |p| p.spl),
            ("human collision", |p| p.human_collision),
        ];
        for (area, (label, pick)) in panels.iter().zip(metrics) {
            let mut chart = ChartBuilder::on(area)
                .caption(label, (FAMILY, 15))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(44)
                .build_cartesian_2d(0.0..x_max * 1.02, 0.0..1.0)?;
            chart
                .configure_mesh()
                .x_desc("training steps")
                .x_labels(4)
                .x_label_formatter(&|v| {
                    if *v >= 1e6 {
                        format!("{:.1}M", v / 1e6)
                    } else if *v >= 1e3 {
                        format!("{:.0}k", v / 1e3)
                    } else {
                        format!("{v:.0}")
                    }
                })
                .label_style((FAMILY, 12))
                .draw()?;
            for (i, sr) in series.iter().enumerate() {
                let c = agent_colour(i);
                let pts: Vec<(f64, f64, f64)> = sr
                    .points
                    .iter()
                    .map(|p| (p.env_steps, pick(p).0, pick(p).1))
                    .filter(|(_, m, _)| m.is_finite())
                    .collect();
                chart.draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))?;
                chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, c.filled())))?;
                chart.draw_series(pts.iter().filter(|p| p.2 > 0.0).map(|p| {
                    PathElement::new(
                        vec![(p.0, (p.1 - p.2).max(0.0)), (p.0, (p.1 + p.2).min(1.0))],
                        c.stroke_width(1),
                    )
                }))?;
            }
        }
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
