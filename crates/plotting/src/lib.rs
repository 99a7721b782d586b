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
//! - [`PALETTE`]: the series colours;
//! - [`PlotError`]: what a plot fails with — plotters' own error kept as the source, never as
//!   text; `?` converts any drawing area's error.
//!
//! Must not know: anything of the simulator, the learner or the report (it is a leaf).

use std::error::Error as StdError;
use std::path::PathBuf;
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

/// What drawing or writing a plot fails with; messages are one line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// plotters could not draw (a drawing area's error, of any backend, kept as the source).
    #[error("drawing: {0}")]
    Draw(#[source] Box<dyn StdError + Send + Sync + 'static>),
    /// A pixel buffer does not hold `width × height` pixels.
    #[error("canvas {width}x{height} does not match its pixel buffer")]
    Canvas {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// Encoding the image (PNG, GIF) failed.
    #[error("encoding: {0}")]
    Encode(#[from] image::ImageError),
    /// Writing the file failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The plot `name` failed (the error that stopped it as the source).
    #[error("plot {name}: {source}")]
    Named {
        /// The plot (its file or title).
        name: String,
        /// Why.
        source: Box<PlotError>,
    },
}

impl<E: StdError + Send + Sync + 'static> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(Box::new(e))
    }
}

impl PlotError {
    /// This error as the failure of the plot `name`.
    pub fn named(self, name: impl Into<String>) -> PlotError {
        PlotError::Named {
            name: name.into(),
            source: Box::new(self),
        }
    }
}

/// Draws with `f` on a white `w × h` canvas and returns the PNG bytes; an error names `name`.
pub fn render_png(
    name: &str,
    (w, h): (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<Vec<u8>, PlotError> {
    register_font();
    let draw = || -> Result<Vec<u8>, PlotError> {
        let mut buf = vec![255u8; (w as usize) * (h as usize) * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE)?;
            f(&root)?;
            root.present()?;
        }
        let img = image::RgbImage::from_raw(w, h, buf).ok_or(PlotError::Canvas {
            width: w,
            height: h,
        })?;
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
        Ok(png)
    };
    draw().map_err(|e| e.named(name))
}

/// One line of `text` with its top-left corner at pixel `(x, y)`, `size_px` high, in the
/// embedded font.
pub fn label<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    (x, y): (i32, i32),
    size_px: u32,
    color: &RGBColor,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    register_font();
    area.draw(&Text::new(
        text.to_string(),
        (x, y),
        (FAMILY, f64::from(size_px)).into_font().color(color),
    ))?;
    Ok(())
}

/// [`render_png`] into the file `path`, atomically (a temporary file beside it renamed over
/// it, so no partial PNG is ever left at `path`); an error names the file.
pub fn write_png(
    path: &std::path::Path,
    size: (u32, u32),
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<(), PlotError> {
    let png = render_png(&path.display().to_string(), size, f)?;
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    let fail = |source: std::io::Error| PlotError::Write {
        path: path.to_path_buf(),
        source,
    };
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
) where
    DB::ErrorType: 'static,
{
    let size = if scale > 1 { 18 } else { 13 };
    let _ = label(area, s, (x, y - 2), size, color);
}
