//! PNG plots of the report (plotters, bitmap backend, encoded by `image`): encounter counts
//! and ESR per class, AD/ALV against the percentage of encounter completion, and top-down
//! maps of sample encounters.
//!
//! Drawn with the workspace's one plotting stack (`plotting`: plotters' bitmap backend, text in
//! the embedded DejaVu Sans subset, no fontconfig or installed font needed).

use encounters::{EncounterClass, EpisodeLog};
use plotters::coord::Shift;
use plotters::prelude::*;
pub use plotting::PALETTE;
use plotting::{FAMILY, PlotError};

use crate::error::Result;

mod map;

pub use map::{
    MAP_TITLE_PX, TITLE_MARGIN_PX, encounter_map, encounter_map_title, equal_scale, fit_title,
    text_width_px,
};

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
