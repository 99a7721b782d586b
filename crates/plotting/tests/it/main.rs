//! Integration tests of `plotting`: text really comes out of the embedded font.

use plotters::prelude::*;
use plotting::{PlotError, label, render_png, write_png};

/// Dark pixels of a decoded PNG.
fn ink(png: &[u8]) -> usize {
    let img = image::load_from_memory(png).expect("a PNG").to_rgb8();
    img.pixels()
        .filter(|p| p.0.iter().all(|c| *c < 128))
        .count()
}

#[test]
fn labels_are_drawn_in_the_embedded_font() {
    let blank = render_png("blank", (120, 40), |_| Ok(())).unwrap();
    let text = render_png("text", (120, 40), |root| {
        label(root, "ESR 0.83", (4, 8), 20, &BLACK)
    })
    .unwrap();
    assert_eq!(ink(&blank), 0);
    // a 20 px line of eight glyphs inks a few hundred pixels; an unregistered font draws none
    assert!(ink(&text) > 80, "{} dark pixels", ink(&text));
    let img = image::load_from_memory(&text).unwrap();
    assert_eq!((img.width(), img.height()), (120, 40));
}

#[test]
fn a_failing_drawing_names_the_plot_and_keeps_plotters_error_as_the_source() {
    // a font family no one registered: plotters' own error, not text made of it
    let e = render_png("curve.png", (40, 20), |root| {
        root.draw(&Text::new(
            "x",
            (0, 0),
            ("no-such-family", 12.0).into_font(),
        ))?;
        Ok(())
    })
    .unwrap_err();
    let PlotError::Named { name, source } = &e else {
        panic!("not named: {e:?}");
    };
    assert_eq!(name, "curve.png");
    assert!(matches!(**source, PlotError::Draw(_)), "{source:?}");
    let text = e.to_string();
    assert!(text.starts_with("plot curve.png: drawing: "), "{text}");
    assert!(!text.contains('\n'), "{text}");
    assert!(std::error::Error::source(source.as_ref()).is_some());
}

#[test]
fn a_png_that_cannot_be_written_names_the_file() {
    let dir = std::env::temp_dir().join(format!("plotting-no-dir-{}", std::process::id()));
    let path = dir.join("missing").join("curve.png");
    let e = write_png(&path, (8, 8), |_| Ok(())).unwrap_err();
    assert!(matches!(e, PlotError::Write { .. }), "{e:?}");
    assert!(e.to_string().contains("missing/curve.png"), "{e}");
    assert!(!path.exists());
}
