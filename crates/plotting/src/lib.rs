//! The one plotting stack of the workspace: every PNG (the evaluator's report, the trainer's
//! `curve.png`, xtask's dataset histograms) is drawn with plotters' bitmap backend, its text set
//! in the DejaVu Sans subset embedded from `assets/` (plotters' `ab_glyph` feature), and
//! encoded by `image` — so plotting needs neither fontconfig nor any installed font, and every
//! plot reads the same.
//!
//! - [`FAMILY`] and [`register_font`]: the font, registered once per process;
//! - [`render_png`]: draw on a white canvas, get PNG bytes; [`write_png`]: the same into a
//!   file, atomically (the one PNG path of the trainer's curve and xtask's histograms);
//! - [`label`]: one line of text at a pixel position (for hand-laid-out panels), and
//!   [`caption`], the same at a tick or title scale where text is decoration;
//! - [`PALETTE`]: the series colours.
//!
//! Must not know: anything of the simulator, the learner or the report (it is a leaf).

use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// DejaVu Sans 2.37, subset to ASCII and a few symbols (licence: `assets/LICENSE-DejaVu.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

/// The font family every plot's text uses (registered by [`register_font`]).
pub const FAMILY: &str = "sans-serif";

/// Registers the embedded font under [`FAMILY`] (normal and bold); idempotent, and called by
/// [`render_png`], so only code that draws on its own backend needs to call it.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is known-good; a failure would only mean text-less plots.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
        let _ = plotters::style::register_font(FAMILY, FontStyle::Bold, FONT);
    });
}

/// Distinct colours for series (Okabe–Ito, colour-blind safe).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
    RGBColor(120, 120, 120),
];

/// Draws with `f` on a white `w × h` canvas and returns the PNG bytes; an error names `name`.
pub fn render_png(
    name: &str,
    (w, h): (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<Vec<u8>, String> {
    register_font();
    let fail = |e: String| format!("plot {name}: {e}");
    let mut buf = vec![255u8; (w as usize) * (h as usize) * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        f(&root).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let img =
        image::RgbImage::from_raw(w, h, buf).ok_or_else(|| fail("canvas size mismatch".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| fail(e.to_string()))?;
    Ok(png)
}

/// One line of `text` with its top-left corner at pixel `(x, y)`, `size_px` high, in the
/// embedded font.
pub fn label<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    (x, y): (i32, i32),
    size_px: u32,
    color: &RGBColor,
) -> Result<(), String> {
    register_font();
    area.draw(&Text::new(
        text.to_string(),
        (x, y),
        (FAMILY, f64::from(size_px)).into_font().color(color),
    ))
    .map_err(|e| e.to_string())
}

/// [`render_png`] into the file `path`, atomically (a temporary file beside it renamed over
/// it, so no partial PNG is ever left at `path`); an error names the file.
pub fn write_png(
    path: &std::path::Path,
    size: (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<(), String> {
    let png = render_png(&path.display().to_string(), size, f)?;
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    let fail = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
    std::fs::write(&tmp, &png).map_err(fail)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })
}

/// Decoration text: one line of `s` with its top-left corner near `(x, y)`, at `scale` 1 (tick
/// labels, 13 px) or 2 and above (titles, 18 px; a layout reserves about 8 px a character at
/// scale 1). A glyph that cannot be drawn is skipped: text must not fail a plot.
pub fn caption<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &str,
    (x, y): (i32, i32),
    scale: i32,
    color: &RGBColor,
) {
    let size = if scale > 1 { 18 } else { 13 };
    let _ = label(area, s, (x, y - 2), size, color);
}
