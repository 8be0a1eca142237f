//! The merge's one correction: a fixed restoration filter matched to the
//! observation model's blur.
//!
//! The merged plane estimates the scene as the camera saw it, through the
//! model's point-spread function `h` (separable, [`crate::observe::psf`]).
//! Undoing `h` is a Wiener filter per axis, `G(w) = H(w) / (H(w)^2 + k)`,
//! here designed once as a short symmetric FIR: `G` sampled on a fine
//! frequency grid, transformed back, truncated to `2 radius + 1` taps under
//! a Hann window and normalised to unit DC gain. Applying it is two
//! passes of a few taps per pixel; no transform per frame.
//!
//! A linear inverse rings at edges (its taps alternate in sign), which
//! holds its gain down: the stronger the filter, the larger the
//! overshoot. With *de-ringing* the restored pixel is clamped to the range
//! of the merged plane over the 3 x 3 pixels around it, the one non-linear
//! step: no overshoot past what the merge saw nearby, so a stronger
//! filter pays (see [`crate::presets::realtime`] for the figures).

use std::f64::consts::PI;

use rayon::prelude::*;

use crate::frame::Plane;
use crate::ops::blur::separable_into;
use crate::ops::local;
use crate::ops::sample::has_avx2;

/// The 1-D restoration taps for the PSF `h` (odd length, centred), `k`
/// the noise-to-signal ratio; `[1.0]` when `h` is the identity.
pub fn inverse_taps(h: &[f32], radius: usize, k: f64) -> Vec<f32> {
    if h.len() <= 1 {
        return vec![1.0];
    }
    let c = (h.len() / 2) as i64;
    let response = |w: f64| -> f64 {
        h.iter()
            .enumerate()
            .map(|(i, &t)| t as f64 * (w * (i as i64 - c) as f64).cos())
            .sum()
    };
    const N: usize = 1024;
    let g: Vec<f64> = (0..N)
        .map(|i| {
            let w = PI * (i as f64 + 0.5) / N as f64;
            let hw = response(w);
            hw / (hw * hw + k)
        })
        .collect();
    let r = radius as i64;
    let mut taps: Vec<f64> = (-r..=r)
        .map(|t| {
            // The inverse transform of the even response over [0, pi].
            let v: f64 = g
                .iter()
                .enumerate()
                .map(|(i, &gw)| gw * (PI * (i as f64 + 0.5) / N as f64 * t as f64).cos())
                .sum::<f64>()
                / N as f64;
            let hann = 0.5 + 0.5 * (PI * t as f64 / (r + 1) as f64).cos();
            v * hann
        })
        .collect();
    let sum: f64 = taps.iter().sum();
    taps.iter_mut().for_each(|t| *t /= sum);
    taps.iter().map(|&t| t as f32).collect()
}

/// A plane filtered by `taps` along both axes, edges clamped, and
/// optionally de-ringed (module docs).
pub struct Restore {
    taps: Vec<f32>,
    dering: bool,
    /// The row pass's plane, kept from frame to frame.
    tmp: Plane,
}

impl Restore {
    pub fn new(taps: Vec<f32>, dering: bool) -> Self {
        Restore {
            taps,
            dering,
            tmp: Plane::default(),
        }
    }

    /// True if the filter is the identity.
    pub fn is_identity(&self) -> bool {
        self.taps.len() <= 1
    }

    pub fn apply(&mut self, p: &Plane) -> Plane {
        let mut out = Plane::default();
        self.apply_into(p, &mut out);
        out
    }

    /// [`Restore::apply`] into `out`: a plane kept from frame to frame.
    pub fn apply_into(&mut self, p: &Plane, out: &mut Plane) {
        if self.is_identity() {
            // (De-ringing the identity changes nothing.)
            out.reshape(p.width(), p.height());
            out.data_mut().copy_from_slice(p.data());
            return;
        }
        separable_into(p, &self.taps, &mut self.tmp, out);
        if self.dering {
            clamp_to_local_range(out, p);
        }
    }
}

/// Each pixel of `out` clamped to the least and greatest of `z` over the
/// 3 x 3 pixels around it (rows and columns past the edge left out);
/// `out` and `z` have one size.
pub fn clamp_to_local_range(out: &mut Plane, z: &Plane) {
    let (w, h) = (z.width(), z.height());
    debug_assert_eq!((out.width(), out.height()), (w, h));
    if w == 0 || h == 0 {
        return;
    }
    let vector = has_avx2();
    let each = |y: usize, row: &mut [f32], (lo, hi): &mut (Vec<f32>, Vec<f32>)| {
        lo.resize(w, 0.0);
        hi.resize(w, 0.0);
        #[cfg(target_arch = "x86_64")]
        if vector {
            // SAFETY: the CPU has AVX2.
            return unsafe { clamp_row_avx2(z, y, row, lo, hi) };
        }
        clamp_row(z, y, row, lo, hi)
    };
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| local::with(&RANGES, |b| each(y, row, b)));
}

thread_local! {
    /// Each worker's row of least and greatest values, kept from frame to
    /// frame.
    static RANGES: std::cell::Cell<(Vec<f32>, Vec<f32>)> = std::cell::Cell::default();
}

/// [`clamp_row`] compiled for AVX2: the same code, so the same bits, its
/// `min` and `max` eight lanes at a time (SSE took four, each `min` and
/// `max` three instructions for its NaN rule: the clamp was 3 to 4% of
/// the real-time tier's CPU time).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn clamp_row_avx2(z: &Plane, y: usize, row: &mut [f32], lo: &mut [f32], hi: &mut [f32]) {
    clamp_row(z, y, row, lo, hi)
}

/// Row `y` of [`clamp_to_local_range`] (`lo` and `hi` scratch of the
/// row's length).
#[inline(always)]
fn clamp_row(z: &Plane, y: usize, row: &mut [f32], lo: &mut [f32], hi: &mut [f32]) {
    let (w, h) = (z.width(), z.height());
    // Column ranges over the rows around y, then along the row.
    let rows = y.saturating_sub(1)..(y + 2).min(h);
    lo.copy_from_slice(z.row(y));
    hi.copy_from_slice(z.row(y));
    for r in rows.map(|r| z.row(r)) {
        for ((l, u), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(r) {
            *l = l.min(v);
            *u = u.max(v);
        }
    }
    // The columns' range over three columns: the ends over two,
    // the interior from three shifted slices (so that it
    // vectorises; `max` then `min` is the clamp, as lo <= hi).
    if w == 1 {
        row[0] = row[0].clamp(lo[0], hi[0]);
        return;
    }
    row[0] = row[0].clamp(lo[0].min(lo[1]), hi[0].max(hi[1]));
    row[w - 1] = row[w - 1].clamp(lo[w - 2].min(lo[w - 1]), hi[w - 2].max(hi[w - 1]));
    let lows = lo.iter().zip(&lo[1..]).zip(&lo[2..]);
    let highs = hi.iter().zip(&hi[1..]).zip(&hi[2..]);
    for (o, (((&l0, &l1), &l2), ((&h0, &h1), &h2))) in row[1..w - 1].iter_mut().zip(lows.zip(highs))
    {
        *o = o.max(l0.min(l1).min(l2)).min(h0.max(h1).max(h2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::{Blur, psf};
    use crate::ops::blur::separable;

    fn convolve(a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut out = vec![0f32; a.len() + b.len() - 1];
        for (i, &x) in a.iter().enumerate() {
            for (j, &y) in b.iter().enumerate() {
                out[i + j] += x * y;
            }
        }
        out
    }

    #[test]
    fn the_filter_undoes_the_blur_where_it_is_invertible() {
        let h = psf(Blur::Gaussian(1.0), 2);
        let g = inverse_taps(&h, 8, 1e-4);
        assert!((g.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let gh = convolve(&g, &h);
        let c = gh.len() / 2;
        // Close to a unit impulse, much closer than the blur itself.
        let err = |v: &[f32]| {
            let c = v.len() / 2;
            v.iter()
                .enumerate()
                .map(|(i, &t)| (t - if i == c { 1.0 } else { 0.0 }).powi(2))
                .sum::<f32>()
        };
        assert!(gh[c] > 0.9, "{gh:?}");
        assert!(err(&gh) < 0.1 * err(&h), "{} vs {}", err(&gh), err(&h));
        assert_eq!(g, g.iter().rev().copied().collect::<Vec<_>>(), "symmetric");
    }

    #[test]
    fn no_blur_is_the_identity_and_constants_stay() {
        assert_eq!(inverse_taps(&psf(Blur::None, 2), 4, 0.01), vec![1.0]);
        for dering in [false, true] {
            let mut r = Restore::new(inverse_taps(&psf(Blur::Bicubic, 2), 4, 0.01), dering);
            let p = Plane::filled(9, 5, 7.0);
            assert!(r.apply(&p).data().iter().all(|v| (v - 7.0).abs() < 1e-4));
        }
    }

    #[test]
    fn the_clamp_is_the_3x3_range_and_removes_the_overshoot_at_an_edge() {
        // Against a direct reference, on sizes down to one pixel.
        let mut seed = 7u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for (w, h) in [(1, 1), (1, 5), (6, 1), (2, 2), (17, 9)] {
            let z = Plane::from_vec(w, h, (0..w * h).map(|_| rnd()).collect());
            let v = Plane::from_vec(w, h, (0..w * h).map(|_| 2.0 * rnd() - 0.5).collect());
            let mut out = v.clone();
            clamp_to_local_range(&mut out, &z);
            for y in 0..h {
                for x in 0..w {
                    let (mut a, mut b) = (f32::MAX, f32::MIN);
                    for yy in y.saturating_sub(1)..(y + 2).min(h) {
                        for xx in x.saturating_sub(1)..(x + 2).min(w) {
                            a = a.min(z.get(xx, yy));
                            b = b.max(z.get(xx, yy));
                        }
                    }
                    assert_eq!(out.get(x, y), v.get(x, y).clamp(a, b), "{w}x{h} at {x},{y}");
                }
            }
        }
        // A step blurred by a positive kernel: the linear restoration
        // overshoots both sides, the de-ringed one stays within the
        // step's levels.
        let step = Plane::from_fn(24, 4, |x, _| if x < 12 { 0.2 } else { 0.8 });
        let h = psf(Blur::Gaussian(1.0), 2);
        let blurred = separable(&step, &h);
        let taps = inverse_taps(&h, 4, 0.01);
        let linear = Restore::new(taps.clone(), false).apply(&blurred);
        let dering = Restore::new(taps, true).apply(&blurred);
        let range = |p: &Plane| {
            let d = p.data();
            (
                d.iter().fold(1.0f32, |m, &v| m.min(v)),
                d.iter().fold(0.0f32, |m, &v| m.max(v)),
            )
        };
        let (lo, hi) = range(&linear);
        assert!(lo < 0.19 && hi > 0.81, "the linear filter rings: {lo} {hi}");
        let (lo, hi) = range(&dering);
        assert!(lo >= 0.2 - 1e-6 && hi <= 0.8 + 1e-6, "{lo} {hi}");
    }
}
