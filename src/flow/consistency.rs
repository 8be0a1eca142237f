//! Forward-backward consistency: where the flow A->B followed by B->A
//! does not return to the start, the match is unreliable (occlusion,
//! mismatch).

use rayon::prelude::*;

use super::Flow;
use crate::frame::Plane;
use crate::ops::exp::exp_in_place;
use crate::ops::sample::{BilinearCell, has_avx2};

/// Per-pixel confidence in `[0, 1]` of `fwd` (A->B) given `bwd` (B->A):
/// `exp(-e^2 / (2 sigma^2))` with `e = |fwd(x) + bwd(x + fwd(x))|`, and 0
/// where `x + fwd(x)` leaves the frame.
pub fn confidence(fwd: &Flow, bwd: &Flow, sigma: f32) -> Plane {
    let mut c = Plane::new(0, 0);
    confidence_with(fwd, bwd, sigma, None, &mut c);
    c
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
    let mut c = Plane::new(0, 0);
    confidence_with(fwd, bwd, sigma, Some((a, b, sigma_ph)), &mut c);
    c
}

/// [`confidence_photometric`] into `c`: a plane kept from frame to frame.
pub fn confidence_photometric_into(
    fwd: &Flow,
    bwd: &Flow,
    (a, b): (&Plane, &Plane),
    (sigma, sigma_ph): (f32, f32),
    c: &mut Plane,
) {
    confidence_with(fwd, bwd, sigma, Some((a, b, sigma_ph)), c)
}

/// Both confidences in one pass over the rows, in parallel, their product
/// taken as one exponential of the summed exponents (one `exp` a pixel,
/// a row at a time: [`exp_in_place`]; a point outside the frame gets
/// `exp(-inf) = 0`).
fn confidence_with(
    fwd: &Flow,
    bwd: &Flow,
    sigma: f32,
    photo: Option<(&Plane, &Plane, f32)>,
    c: &mut Plane,
) {
    let (w, h) = (fwd.width(), fwd.height());
    // The vector rows gather from these planes by the index of `fwd`'s.
    assert!(
        (bwd.width(), bwd.height()) == (w, h)
            && photo.is_none_or(|(a, b, _)| {
                (a.width(), a.height()) == (w, h) && (b.width(), b.height()) == (w, h)
            }),
        "flows and frames of one size"
    );
    let k = 1.0 / (2.0 * sigma * sigma);
    let photo = photo.map(|(a, b, sigma_ph)| (a, b, 1.0 / (2.0 * sigma_ph * sigma_ph)));
    let vector = photo.is_some() && w * h < i32::MAX as usize && has_avx2();
    c.reshape(w, h);
    c.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let mut x0 = 0;
            #[cfg(target_arch = "x86_64")]
            if let (true, Some(photo)) = (vector, photo) {
                // SAFETY: the CPU has AVX2, the planes have one size
                // (asserted above) of fewer than 2^31 samples.
                x0 = unsafe { exponents_avx2(fwd, bwd, y, k, photo, row) };
            }
            for (x, o) in row.iter_mut().enumerate().skip(x0) {
                *o = exponent(fwd, bwd, x, y, k, photo);
            }
            exp_in_place(row);
        });
}

/// The confidence's exponent at (x, y): minus the summed exponents, or
/// `-inf` where `x + fwd(x)` leaves the frame.
#[inline]
fn exponent(
    fwd: &Flow,
    bwd: &Flow,
    x: usize,
    y: usize,
    k: f32,
    photo: Option<(&Plane, &Plane, f32)>,
) -> f32 {
    let (w, h) = (fwd.width(), fwd.height());
    let (u, v) = (fwd.u.row(y)[x], fwd.v.row(y)[x]);
    let (tx, ty) = (x as f32 + u, y as f32 + v);
    if tx < -0.5 || ty < -0.5 || tx > w as f32 - 0.5 || ty > h as f32 - 0.5 {
        return f32::NEG_INFINITY;
    }
    // The three planes sampled at the target share one cell.
    let cell = BilinearCell::new(w, h, tx, ty);
    let eu = u + cell.sample(&bwd.u);
    let ev = v + cell.sample(&bwd.v);
    // exp(-a) exp(-b) as one exp(-(a + b)).
    let mut e = (eu * eu + ev * ev) * k;
    if let Some((a, b, kp)) = photo {
        let r = a.row(y)[x] - cell.sample(b);
        e += r * r * kp;
    }
    -e
}

/// [`exponent`] with the photometric check for the pixels of row `y`
/// eight at a time into `row`, in AVX2 (the bilinear samples gathered by
/// [`crate::ops::sample::avx2::Cells`], the same operations in the same
/// order, so the same bits:
/// `the_vector_rows_are_the_portable_ones`); returns where the portable
/// code takes over (the row's last `w % 8` pixels). The confidence at
/// 640x480 on one thread (`benches/merge.rs`, fastest of three runs
/// interleaved): 6.4 ms with the portable rows and `expf` a pixel, 5.4 ms
/// with the exponentials a row at a time, 1.5 ms with these.
///
/// # Safety
/// The CPU must have AVX2; `fwd`, `bwd` and both planes of `photo` must
/// have one size, of fewer than `2^31` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exponents_avx2(
    fwd: &Flow,
    bwd: &Flow,
    y: usize,
    k: f32,
    (a, b, kp): (&Plane, &Plane, f32),
    row: &mut [f32],
) -> usize {
    use crate::ops::sample::avx2::{Cells, load};
    use std::arch::x86_64::*;
    let (w, h) = (fwd.width(), fwd.height());
    let n = w / 8 * 8;
    let (ur, vr, ar) = (fwd.u.row(y), fwd.v.row(y), a.row(y));
    let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let (lim_x, lim_y) = (
        _mm256_set1_ps(w as f32 - 0.5),
        _mm256_set1_ps(h as f32 - 0.5),
    );
    let half = _mm256_set1_ps(-0.5);
    let (kv, kpv) = (_mm256_set1_ps(k), _mm256_set1_ps(kp));
    let sign = _mm256_set1_ps(-0.0);
    let yf = _mm256_set1_ps(y as f32);
    for x in (0..n).step_by(8) {
        // SAFETY: the caller's CPU has AVX2.
        let (u, v, av) = unsafe { (load(ur, x), load(vr, x), load(ar, x)) };
        let tx = _mm256_add_ps(_mm256_add_ps(_mm256_set1_ps(x as f32), lanes), u);
        let ty = _mm256_add_ps(yf, v);
        let outside = _mm256_or_ps(
            _mm256_or_ps(
                _mm256_cmp_ps::<_CMP_LT_OQ>(tx, half),
                _mm256_cmp_ps::<_CMP_LT_OQ>(ty, half),
            ),
            _mm256_or_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(tx, lim_x),
                _mm256_cmp_ps::<_CMP_GT_OQ>(ty, lim_y),
            ),
        );
        let cells = Cells::new(w, h, tx, ty);
        let eu = _mm256_add_ps(u, cells.sample(&bwd.u));
        let ev = _mm256_add_ps(v, cells.sample(&bwd.v));
        let e = _mm256_mul_ps(
            _mm256_add_ps(_mm256_mul_ps(eu, eu), _mm256_mul_ps(ev, ev)),
            kv,
        );
        let r = _mm256_sub_ps(av, cells.sample(b));
        let e = _mm256_add_ps(e, _mm256_mul_ps(_mm256_mul_ps(r, r), kpv));
        let out = _mm256_blendv_ps(
            _mm256_xor_ps(e, sign),
            _mm256_set1_ps(f32::NEG_INFINITY),
            outside,
        );
        // SAFETY: as the loads.
        unsafe { _mm256_storeu_ps(row[x..].as_mut_ptr(), out) };
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_vector_rows_are_the_portable_ones() {
        if !has_avx2() {
            return;
        }
        let mut seed = 5u32;
        let mut rnd = move || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for (w, h) in [(8, 1), (9, 3), (17, 5), (40, 2), (33, 31), (64, 64)] {
            // Flows of up to 3 px (some leave the frame), half of them on
            // quarter pixels (cells and bounds met exactly).
            let mut plane = |amp: f32, snap: bool| {
                Plane::from_fn(w, h, |_, _| {
                    let v = (rnd() * 2.0 - 1.0) * amp;
                    if snap { (v * 4.0).round() / 4.0 } else { v }
                })
            };
            for snap in [false, true] {
                let fwd = Flow {
                    u: plane(3.0, snap),
                    v: plane(3.0, snap),
                };
                let bwd = Flow {
                    u: plane(3.0, snap),
                    v: plane(3.0, snap),
                };
                let (a, b) = (plane(1.0, false), plane(1.0, false));
                let photo = (&a, &b, 1.0 / (2.0 * 0.06 * 0.06));
                let k = 2.0;
                for y in 0..h {
                    let mut got = vec![0f32; w];
                    // SAFETY: the CPU has AVX2 (checked above), the planes
                    // one size.
                    let n = unsafe { exponents_avx2(&fwd, &bwd, y, k, photo, &mut got) };
                    assert_eq!(n, w / 8 * 8);
                    for (x, g) in got.iter().enumerate().take(n) {
                        let want = exponent(&fwd, &bwd, x, y, k, Some(photo));
                        assert_eq!(g.to_bits(), want.to_bits(), "{w}x{h} ({x}, {y})");
                    }
                }
            }
        }
    }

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
