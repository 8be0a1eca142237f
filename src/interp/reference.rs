//! Naive per-pixel resampling: the definition the fast path must match.
//!
//! Each output sample is the 2-D kernel sum over every input sample whose
//! distance is inside the support, in f64, edge-clamped, normalised. Slow
//! and obviously right; used by tests and benches only.

use super::{Grid, Method};
use crate::frame::Plane;

/// The value of output pixel (ox, oy) when resampling `src` by `scale`.
pub fn sample(src: &Plane, scale: f64, ox: usize, oy: usize, method: Method, grid: Grid) -> f64 {
    let cx = grid.centre(ox, scale);
    let cy = grid.centre(oy, scale);
    let r = method.radius().ceil() as i64 + 1;
    let (mut acc, mut norm) = (0.0, 0.0);
    for j in cy.floor() as i64 - r..=cy.floor() as i64 + r {
        let wy = method.weight(cy - j as f64);
        for i in cx.floor() as i64 - r..=cx.floor() as i64 + r {
            let w = wy * method.weight(cx - i as f64);
            if w != 0.0 {
                acc += w * src.get_clamped(i as isize, j as isize) as f64;
                norm += w;
            }
        }
    }
    acc / norm
}

/// Resamples the whole plane with [`sample`].
pub fn resize(
    src: &Plane,
    scale: f64,
    out_w: usize,
    out_h: usize,
    method: Method,
    grid: Grid,
) -> Plane {
    Plane::from_fn(out_w, out_h, |x, y| {
        sample(src, scale, x, y, method, grid) as f32
    })
}
