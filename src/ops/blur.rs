//! Separable blurs of a plane.

use rayon::prelude::*;

use super::kernel::gaussian;
use super::taps::weighted_sum;
use crate::frame::Plane;

/// Separable Gaussian blur of standard deviation `sigma` (truncated at
/// 3 sigma), edges clamped. `sigma <= 0` returns a copy.
///
/// The kernel is [`gaussian`] in `f32`, normalised in `f32`, applied by
/// [`separable`].
pub fn gaussian_blur(p: &Plane, sigma: f32) -> Plane {
    if sigma <= 0.0 {
        return p.clone();
    }
    separable(p, &gaussian_taps(sigma))
}

/// [`gaussian_blur`] into `out`, with its taps in `taps` and its row pass
/// in `tmp`: buffers kept from frame to frame.
pub fn gaussian_blur_into(
    p: &Plane,
    sigma: f32,
    taps: &mut Vec<f32>,
    tmp: &mut Plane,
    out: &mut Plane,
) {
    if sigma <= 0.0 {
        out.reshape(p.width(), p.height());
        out.data_mut().copy_from_slice(p.data());
        return;
    }
    gaussian_taps_into(sigma, taps);
    separable_into(p, taps, tmp, out)
}

/// The taps of [`gaussian_blur`] (`sigma > 0`): [`gaussian`] at the
/// integers within `3 sigma` (at least one each side), normalised in `f32`.
pub fn gaussian_taps(sigma: f32) -> Vec<f32> {
    let mut k = Vec::new();
    gaussian_taps_into(sigma, &mut k);
    k
}

/// [`gaussian_taps`] into `k` (its memory kept).
pub fn gaussian_taps_into(sigma: f32, k: &mut Vec<f32>) {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    k.clear();
    k.extend((-r..=r).map(|i| gaussian(i as f32, sigma)));
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
}

/// `p` filtered by the centred kernel `k` (odd length) along both axes,
/// edges clamped: rows first ([`row_pass`]), then columns
/// ([`column_pass`]), each output's sum taken over the taps in order.
pub fn separable(p: &Plane, k: &[f32]) -> Plane {
    let (mut tmp, mut out) = (Plane::new(0, 0), Plane::new(0, 0));
    separable_into(p, k, &mut tmp, &mut out);
    out
}

/// [`separable`] into `out`, its row pass in `tmp`: planes kept from frame
/// to frame (reshaped to `p`'s size, every sample written).
pub fn separable_into(p: &Plane, k: &[f32], tmp: &mut Plane, out: &mut Plane) {
    debug_assert!(k.len() % 2 == 1, "a centred kernel");
    let (w, h) = (p.width(), p.height());
    tmp.reshape(w, h);
    out.reshape(w, h);
    tmp.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| row_pass(p.row(y), k, row));
    let tmp = &*tmp;
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each_init(Vec::new, |rows, (y, row)| {
            column_pass(|yy| tmp.row(yy), h, y, k, rows, row)
        });
}

/// One row of [`separable`]'s first pass: `src` filtered by the centred
/// kernel `k` into `row` (as long), edges clamped.
pub fn row_pass(src: &[f32], k: &[f32], row: &mut [f32]) {
    let w = src.len();
    let ru = k.len() / 2;
    let r = ru as isize;
    // Interior: no clamps, each output's sum in the same order as at the
    // clamped borders.
    if w > 2 * ru {
        weighted_sum(&mut row[ru..w - ru], k, |j| &src[j..], None);
    }
    let borders = if w > 2 * ru {
        (0..ru).chain(w - ru..w)
    } else {
        (0..w).chain(0..0)
    };
    for x in borders {
        let mut acc = 0.0;
        for (j, &kv) in k.iter().enumerate() {
            let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
            acc += kv * src[xx];
        }
        row[x] = acc;
    }
}

/// Output row `y` of [`separable`]'s second pass into `row`: the rows
/// `src(y')` of a plane `h` rows high filtered down the columns by `k`,
/// edges clamped; `rows` is scratch for the tap rows.
pub fn column_pass<'a>(
    src: impl Fn(usize) -> &'a [f32],
    h: usize,
    y: usize,
    k: &[f32],
    rows: &mut Vec<&'a [f32]>,
    row: &mut [f32],
) {
    let r = (k.len() / 2) as isize;
    // The tap rows, edges clamped, found once per output row.
    rows.clear();
    rows.extend(
        (0..k.len()).map(|j| src((y as isize + j as isize - r).clamp(0, h as isize - 1) as usize)),
    );
    weighted_sum(row, k, |j| rows[j], None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each output as one clamped sum over the taps, in order.
    fn reference(p: &Plane, sigma: f32) -> Plane {
        let r = (3.0 * sigma).ceil().max(1.0) as isize;
        let mut k: Vec<f32> = (-r..=r).map(|i| gaussian(i as f32, sigma)).collect();
        let sum: f32 = k.iter().sum();
        k.iter_mut().for_each(|v| *v /= sum);
        let rows = Plane::from_fn(p.width(), p.height(), |x, y| {
            let mut acc = 0.0;
            for (j, &kv) in k.iter().enumerate() {
                acc += kv * p.get_clamped(x as isize + j as isize - r, y as isize);
            }
            acc
        });
        Plane::from_fn(p.width(), p.height(), |x, y| {
            let mut acc = 0.0;
            for (j, &kv) in k.iter().enumerate() {
                acc += kv * rows.get_clamped(x as isize, y as isize + j as isize - r);
            }
            acc
        })
    }

    #[test]
    fn blur_is_the_clamped_sum_exactly() {
        for (w, h, sigma) in [(40, 9, 1.0), (7, 5, 1.0), (3, 4, 0.87), (1, 6, 2.0)] {
            let p = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 13) % 11) as f32 * 0.37);
            assert_eq!(gaussian_blur(&p, sigma), reference(&p, sigma), "{w}x{h}");
        }
    }

    #[test]
    fn blur_keeps_constants_and_mean() {
        let p = Plane::filled(13, 8, 3.0);
        let b = gaussian_blur(&p, 1.3);
        assert!(b.data().iter().all(|&v| (v - 3.0).abs() < 1e-5));
    }
}
