//! Forward-backward consistency: where the flow A->B followed by B->A
//! does not return to the start, the match is unreliable (occlusion,
//! mismatch).

use rayon::prelude::*;

use super::Flow;
use crate::frame::Plane;
use crate::ops::sample::BilinearCell;

/// Per-pixel confidence in `[0, 1]` of `fwd` (A->B) given `bwd` (B->A):
/// `exp(-e^2 / (2 sigma^2))` with `e = |fwd(x) + bwd(x + fwd(x))|`, and 0
/// where `x + fwd(x)` leaves the frame.
pub fn confidence(fwd: &Flow, bwd: &Flow, sigma: f32) -> Plane {
    confidence_with(fwd, bwd, sigma, None)
}

/// [`confidence`] times a photometric check: `exp(-r^2 / (2 sigma_ph^2))`
/// with `r = a(x) - b(x + fwd(x))` (unit-range planes). Consistent but
/// wrong flows (between unrelated pictures, at a scene cut) fail here.
pub fn confidence_photometric(
    fwd: &Flow,
    bwd: &Flow,
    a: &Plane,
    b: &Plane,
    sigma: f32,
    sigma_ph: f32,
) -> Plane {
    confidence_with(fwd, bwd, sigma, Some((a, b, sigma_ph)))
}

/// Both confidences in one pass over the rows, in parallel, their product
/// taken as one exponential of the summed exponents (one `exp` a pixel).
fn confidence_with(
    fwd: &Flow,
    bwd: &Flow,
    sigma: f32,
    photo: Option<(&Plane, &Plane, f32)>,
) -> Plane {
    let (w, h) = (fwd.width(), fwd.height());
    let k = 1.0 / (2.0 * sigma * sigma);
    let photo = photo.map(|(a, b, sigma_ph)| (a, b, 1.0 / (2.0 * sigma_ph * sigma_ph)));
    let mut c = Plane::new(w, h);
    c.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let (ur, vr) = (fwd.u.row(y), fwd.v.row(y));
            for (x, o) in row.iter_mut().enumerate() {
                let (u, v) = (ur[x], vr[x]);
                let (tx, ty) = (x as f32 + u, y as f32 + v);
                // The three planes sampled at the target share one cell.
                let cell = BilinearCell::new(w, h, tx, ty);
                *o = if tx < -0.5 || ty < -0.5 || tx > w as f32 - 0.5 || ty > h as f32 - 0.5 {
                    0.0
                } else {
                    let eu = u + cell.sample(&bwd.u);
                    let ev = v + cell.sample(&bwd.v);
                    // exp(-a) exp(-b) as one exp(-(a + b)).
                    let mut e = (eu * eu + ev * ev) * k;
                    if let Some((a, b, kp)) = photo {
                        let r = a.row(y)[x] - cell.sample(b);
                        e += r * r * kp;
                    }
                    (-e).exp()
                };
            }
        });
    c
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

    #[test]
    fn photometric_check_rejects_wrong_content() {
        let a = Plane::from_fn(20, 10, |x, y| ((x * 3 + y * 5) % 7) as f32 / 7.0);
        let zero = Flow::zero(20, 10);
        let same = confidence_photometric(&zero, &zero, &a, &a, 0.5, 0.05);
        assert!((same.get(4, 4) - 1.0).abs() < 1e-6);
        let other = Plane::from_fn(20, 10, |x, y| ((x * 5 + y * 2) % 7) as f32 / 7.0);
        let cut = confidence_photometric(&zero, &zero, &a, &other, 0.5, 0.05);
        let mean = cut.data().iter().sum::<f32>() / cut.data().len() as f32;
        assert!(mean < 0.3, "{mean}");
    }
}
