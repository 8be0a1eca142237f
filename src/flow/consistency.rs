//! Forward-backward consistency: where the flow A->B followed by B->A
//! does not return to the start, the match is unreliable (occlusion,
//! mismatch).

use super::Flow;
use super::pyramid::sample_bilinear;
use crate::frame::Plane;

/// Per-pixel confidence in `[0, 1]` of `fwd` (A->B) given `bwd` (B->A):
/// `exp(-e^2 / (2 sigma^2))` with `e = |fwd(x) + bwd(x + fwd(x))|`, and 0
/// where `x + fwd(x)` leaves the frame.
pub fn confidence(fwd: &Flow, bwd: &Flow, sigma: f32) -> Plane {
    let (w, h) = (fwd.width(), fwd.height());
    let k = 1.0 / (2.0 * sigma * sigma);
    Plane::from_fn(w, h, |x, y| {
        let (u, v) = (fwd.u.get(x, y), fwd.v.get(x, y));
        let (tx, ty) = (x as f32 + u, y as f32 + v);
        if tx < -0.5 || ty < -0.5 || tx > w as f32 - 0.5 || ty > h as f32 - 0.5 {
            return 0.0;
        }
        let eu = u + sample_bilinear(&bwd.u, tx, ty);
        let ev = v + sample_bilinear(&bwd.v, tx, ty);
        (-(eu * eu + ev * ev) * k).exp()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consistent_shift_is_confident_inside() {
        let f = Flow::constant(20, 10, 2.0, 0.0);
        let b = Flow::constant(20, 10, -2.0, 0.0);
        let c = confidence(&f, &b, 0.5);
        assert!((c.get(5, 5) - 1.0).abs() < 1e-6);
        assert_eq!(c.get(19, 5), 0.0, "leaves the frame");
        let bad = Flow::constant(20, 10, 0.0, 0.0);
        assert!(confidence(&f, &bad, 0.5).get(5, 5) < 1e-3);
    }
}
