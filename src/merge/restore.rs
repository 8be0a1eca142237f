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

use std::f64::consts::PI;

use crate::frame::Plane;
use crate::ops::blur::separable;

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

/// A plane filtered by `taps` along both axes, edges clamped.
pub struct Restore {
    taps: Vec<f32>,
}

impl Restore {
    pub fn new(taps: Vec<f32>) -> Self {
        Restore { taps }
    }

    /// True if the filter is the identity.
    pub fn is_identity(&self) -> bool {
        self.taps.len() <= 1
    }

    pub fn apply(&self, p: &Plane) -> Plane {
        if self.is_identity() {
            return p.clone();
        }
        separable(p, &self.taps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::{Blur, psf};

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
        let r = Restore::new(inverse_taps(&psf(Blur::Bicubic, 2), 4, 0.01));
        let p = Plane::filled(9, 5, 7.0);
        assert!(r.apply(&p).data().iter().all(|v| (v - 7.0).abs() < 1e-4));
    }
}
