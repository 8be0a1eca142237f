//! Optional post-steps after reconstruction: deblurring the HR estimate with
//! the observation model's own point-spread function, and median denoising.
//!
//! - [`psf`]: the 1-D HR-grid PSF of a [`Blur`] (the kernel behind
//!   [`observe::table`](crate::observe::table)), centred on a sample.
//! - [`wiener_deblur`] / [`Wiener`]: Wiener deconvolution with that
//!   (separable) PSF, by FFT, with mirrored borders.
//! - [`median_denoise`]: a (2r+1) x (2r+1) median filter.
//! - [`parse_deblur`], [`parse_denoise`]: the CLI's `wiener[:K]` and
//!   `median[:R]` option values.
//!
//! Samples are `f32` codes; outputs are not clamped (writers clamp).

use crate::error::{Error, Result};
use crate::interp::kernel::keys;
use crate::observe::Blur;

/// Default noise-to-signal ratio of [`wiener_deblur`]: a moderate
/// sharpening that leaves 8-bit rounding noise and small reconstruction
/// errors mostly unamplified (the frequencies the blur attenuates to below
/// `sqrt(0.01) = 0.1` of their amplitude are boosted by at most about 5x).
pub const DEFAULT_K: f32 = 0.01;

/// Default radius of [`median_denoise`] (a 3 x 3 window).
pub const DEFAULT_MEDIAN_RADIUS: usize = 1;

/// Largest radius [`parse_denoise`] accepts (an 11 x 11 window).
pub const MAX_MEDIAN_RADIUS: usize = 5;

/// The 1-D point-spread function of `blur` on the HR grid at `scale`:
/// odd length, centred on the middle tap, normalised to sum to 1.
///
/// The 2-D PSF is separable: the outer product of this vector with itself
/// (`psf2[y][x] = h[y] * h[x]`), the same on both axes.
///
/// - `Bicubic`: Keys (a = -0.5) stretched by the scale, `keys(d / s) / s`
///   at the integer offsets `|d| < 2s` (length `4s - 1`).
/// - `Gaussian(sigma)`: `exp(-d^2 / (2 sigma^2))` for `|d| <= 3 sigma`
///   (independent of the scale).
/// - `Box`: a box of width `s`: `s` taps of `1/s` for odd `s`; for even
///   `s`, `s + 1` taps whose two end taps (half inside the box) weigh half.
/// - `None`: `[1.0]`, the identity.
///
/// Taps that are exactly zero at both ends are dropped (bicubic at x1 is
/// `[1.0]`).
///
/// # Panics
///
/// If `scale` is 0.
pub fn psf(blur: Blur, scale: usize) -> Vec<f32> {
    assert!(scale >= 1, "psf: scale must be at least 1");
    let s = scale as f64;
    let mut taps: Vec<f64> = match blur {
        Blur::None => vec![1.0],
        Blur::Bicubic => {
            let r = 2 * scale as i64 - 1;
            (-r..=r).map(|d| keys(d as f64 / s, -0.5) / s).collect()
        }
        Blur::Gaussian(sigma) if sigma > 0.0 && sigma.is_finite() => {
            let r = (3.0 * sigma).floor() as i64;
            (-r..=r)
                .map(|d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp())
                .collect()
        }
        Blur::Gaussian(_) => vec![1.0],
        Blur::Box if scale % 2 == 1 => vec![1.0; scale],
        Blur::Box => {
            let mut v = vec![1.0; scale + 1];
            v[0] = 0.5;
            v[scale] = 0.5;
            v
        }
    };
    while taps.len() > 1 && taps[0] == 0.0 && taps[taps.len() - 1] == 0.0 {
        taps.pop();
        taps.remove(0);
    }
    let sum: f64 = taps.iter().sum();
    taps.iter().map(|&t| (t / sum) as f32).collect()
}

/// Parses a deblur option: `wiener` (K = [`DEFAULT_K`]) or `wiener:K` with
/// `0 < K <= 1`; returns K.
pub fn parse_deblur(s: &str) -> Result<f32> {
    let bad = || {
        Error::InvalidArgument(format!(
            "deblur {s:?}: expected wiener or wiener:K with 0 < K <= 1 (e.g. wiener:0.01)"
        ))
    };
    match s {
        "wiener" => Ok(DEFAULT_K),
        _ => match s.strip_prefix("wiener:").map(str::parse::<f32>) {
            Some(Ok(k)) if k > 0.0 && k <= 1.0 => Ok(k),
            _ => Err(bad()),
        },
    }
}

/// Parses a denoise option: `median` (radius [`DEFAULT_MEDIAN_RADIUS`]) or
/// `median:R` with `1 <= R <= 5`; returns the radius.
pub fn parse_denoise(s: &str) -> Result<usize> {
    let bad = || {
        Error::InvalidArgument(format!(
            "denoise {s:?}: expected median or median:R with R from 1 to {MAX_MEDIAN_RADIUS} \
             (a (2R+1)x(2R+1) window)"
        ))
    };
    match s {
        "median" => Ok(DEFAULT_MEDIAN_RADIUS),
        _ => match s.strip_prefix("median:").map(str::parse::<usize>) {
            Some(Ok(r)) if (1..=MAX_MEDIAN_RADIUS).contains(&r) => Ok(r),
            _ => Err(bad()),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psf_is_odd_centred_and_sums_to_one() {
        for blur in [Blur::Bicubic, Blur::Gaussian(1.6), Blur::Box, Blur::None] {
            for s in 1..=4 {
                let h = psf(blur, s);
                assert_eq!(h.len() % 2, 1, "{blur} x{s}: {h:?}");
                let sum: f32 = h.iter().sum();
                assert!((sum - 1.0).abs() < 1e-6, "{blur} x{s}: sum {sum}");
                let n = h.len();
                for i in 0..n / 2 {
                    assert_eq!(h[i], h[n - 1 - i], "{blur} x{s}: not symmetric");
                }
            }
        }
    }

    #[test]
    fn psf_matches_the_kernels() {
        for s in [2, 3, 4] {
            let h = psf(Blur::Bicubic, s);
            assert_eq!(h.len(), 4 * s - 1);
            let c = (h.len() / 2) as i64;
            for d in -c..=c {
                let want = keys(d as f64 / s as f64, -0.5) / s as f64;
                let got = h[(c + d) as usize] as f64;
                assert!((got - want).abs() < 1e-6, "x{s} d={d}: {got} vs {want}");
            }
        }
        // x2 bicubic, by hand: keys at 0, 0.5, 1, 1.5 is 1, 0.5625, 0, -0.0625.
        let h2 = psf(Blur::Bicubic, 2);
        let want = [-0.03125, 0.0, 0.28125, 0.5, 0.28125, 0.0, -0.03125];
        for (g, w) in h2.iter().zip(want) {
            assert!((g - w).abs() < 1e-7, "{h2:?}");
        }
        let g = psf(Blur::Gaussian(1.6), 4);
        assert_eq!(g.len(), 9); // |d| <= 4.8
        for d in 0..=4usize {
            let want = (-((d * d) as f64) / (2.0 * 1.6 * 1.6)).exp();
            let got = (g[4 + d] / g[4]) as f64;
            assert!((got - want).abs() < 1e-6, "d={d}: {got} vs {want}");
        }
        assert_eq!(psf(Blur::Box, 3), vec![1.0 / 3.0; 3]);
        assert_eq!(psf(Blur::Box, 2), vec![0.25, 0.5, 0.25]);
        assert_eq!(psf(Blur::Box, 4), vec![0.125, 0.25, 0.25, 0.25, 0.125]);
    }

    #[test]
    fn psf_none_is_the_identity() {
        for s in 1..=4 {
            assert_eq!(psf(Blur::None, s), vec![1.0]);
        }
        assert_eq!(psf(Blur::Bicubic, 1), vec![1.0]);
        assert_eq!(psf(Blur::Box, 1), vec![1.0]);
    }

    #[test]
    fn parse_deblur_cases() {
        assert_eq!(parse_deblur("wiener").unwrap(), DEFAULT_K);
        assert_eq!(parse_deblur("wiener:0.05").unwrap(), 0.05);
        assert_eq!(parse_deblur("wiener:1").unwrap(), 1.0);
        for bad in [
            "",
            "wiener:",
            "wiener:0",
            "wiener:-0.1",
            "wiener:2",
            "wiener:x",
            "wiener:NaN",
            "wiener:inf",
            "Wiener",
            "median",
            "wiener0.1",
        ] {
            let e = parse_deblur(bad).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{bad}");
            assert!(e.to_string().contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }

    #[test]
    fn parse_denoise_cases() {
        assert_eq!(parse_denoise("median").unwrap(), 1);
        assert_eq!(parse_denoise("median:1").unwrap(), 1);
        assert_eq!(parse_denoise("median:5").unwrap(), 5);
        for bad in [
            "",
            "median:",
            "median:0",
            "median:6",
            "median:-1",
            "median:1.5",
            "median:x",
            "Median",
            "wiener",
            "median1",
        ] {
            let e = parse_denoise(bad).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{bad}");
            assert!(e.to_string().contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }
}
