//! Integration tests of `plotting`: text really comes out of the embedded font.

use plotters::prelude::*;
use plotting::{label, render_png};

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
fn a_failing_drawing_names_the_plot() {
    let e = render_png("curve.png", (10, 10), |_| Err("no data".into())).unwrap_err();
    assert_eq!(e, "plot curve.png: no data");
}
