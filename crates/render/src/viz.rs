//! Pictures of frames for people: RGB, false-colour depth and mask side by side.

use image::{Rgb, RgbImage};
use task::sensor::Frame;

use crate::humanoid::PALETTE;

/// Turbo-like false colour of `x ∈ [0, 1]` (near = dark blue, far = dark red).
pub fn false_color(x: f32) -> [u8; 3] {
    // piecewise-linear through blue, cyan, green, yellow, red
    const STOPS: [[f32; 3]; 6] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.47, 0.93],
        [0.11, 0.85, 0.65],
        [0.64, 0.99, 0.24],
        [0.98, 0.60, 0.14],
        [0.48, 0.02, 0.01],
    ];
    let x = x.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let i = (x as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    std::array::from_fn(|k| ((a[k] + (b[k] - a[k]) * f) * 255.0).round() as u8)
}

/// `[rgb | depth | mask]`, each `frame.width` wide; depth false-coloured over `[0, max_depth_m]`,
/// mask pixels in their person's colour (black where no person).
pub fn frame_panel(frame: &Frame, max_depth_m: f32) -> RgbImage {
    let (w, h) = (frame.width, frame.height);
    let mut img = RgbImage::new(w * 3, h);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let c = &frame.rgb[i * 3..i * 3 + 3];
            img.put_pixel(x, y, Rgb([c[0], c[1], c[2]]));
            img.put_pixel(w + x, y, Rgb(false_color(frame.depth_m[i] / max_depth_m)));
            let m = frame.mask[i];
            let mc = if m == 0 {
                [0, 0, 0]
            } else {
                PALETTE[(m as usize - 1) % PALETTE.len()].map(|v| (v * 255.0) as u8)
            };
            img.put_pixel(2 * w + x, y, Rgb(mc));
        }
    }
    img
}
