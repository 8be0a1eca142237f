//! One-dimensional kernels as functions of the distance in input samples,
//! and the per-fraction tap forms the point samplers use.
//!
//! Every kernel in flowsr is defined here once: the interpolators
//! ([`crate::interp::Method`]), the observation model's blurs and PSFs
//! ([`crate::observe::Blur`]), the pyramid blur ([`super::blur`]) and the
//! point samplers ([`super::sample`], the DIS patch sampler, the HR warp)
//! all evaluate these functions.
//!
//! Keys' cubic has two forms that are *not* bit-identical and are both
//! kept: [`keys`] (any `a`, `f64`, by distance: weight tables, sampled once
//! per output coordinate) and [`keys4`] (`a = -0.5`, `f32`, the four taps
//! of a fraction as expanded polynomials: per-pixel sampling in the flow
//! solvers). They agree to rounding (see the tests); the outputs of each
//! caller are fixed by the golden tests, so neither is rewritten as the
//! other.

use std::f64::consts::PI;
use std::ops::{Div, Mul, Neg};

/// Keys (1981) cubic convolution kernel with parameter `a`.
pub fn keys(x: f64, a: f64) -> f64 {
    let x = x.abs();
    if x <= 1.0 {
        (a + 2.0) * x * x * x - (a + 3.0) * x * x + 1.0
    } else if x < 2.0 {
        a * x * x * x - 5.0 * a * x * x + 8.0 * a * x - 4.0 * a
    } else {
        0.0
    }
}

/// The four Keys (a = -0.5) weights for offsets -1, 0, 1, 2 at fraction `t`
/// (the [`keys`] kernel at distances `1 + t`, `t`, `1 - t`, `2 - t`, as
/// polynomials in `t`, in `f32`).
#[inline]
pub fn keys4(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]
}

/// Lanczos kernel with `lobes` lobes.
pub fn lanczos(x: f64, lobes: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else if x.abs() < lobes {
        let px = PI * x;
        lobes * px.sin() * (px / lobes).sin() / (px * px)
    } else {
        0.0
    }
}

/// The triangle (linear interpolation) kernel, support `(-1, 1)`.
#[inline]
pub fn triangle(x: f64) -> f64 {
    (1.0 - x.abs()).max(0.0)
}

/// The two linear-interpolation taps (offsets 0 and 1) at fraction `t`:
/// `[1 - t, t]`.
#[inline]
pub fn linear2(t: f32) -> [f32; 2] {
    [1.0 - t, t]
}

/// Nearest-neighbour selection: 1 on the half-open `[-0.5, 0.5)`, so that
/// exactly one of the samples a unit apart is chosen.
#[inline]
pub fn nearest(x: f64) -> f64 {
    if (-0.5..0.5).contains(&x) { 1.0 } else { 0.0 }
}

/// A box of half-width `r`: 1 inside, 1/2 exactly on the edges (where it is
/// sampled at `|x| = r`, half the sample lies inside), 0 outside.
#[inline]
pub fn boxcar(x: f64, r: f64) -> f64 {
    let x = x.abs();
    if x < r {
        1.0
    } else if x == r {
        0.5
    } else {
        0.0
    }
}

/// The floating-point types [`gaussian`] is evaluated in.
pub trait Real: Copy + Neg<Output = Self> + Mul<Output = Self> + Div<Output = Self> {
    const TWO: Self;
    fn exp(self) -> Self;
}

impl Real for f32 {
    const TWO: Self = 2.0;
    fn exp(self) -> Self {
        f32::exp(self)
    }
}

impl Real for f64 {
    const TWO: Self = 2.0;
    fn exp(self) -> Self {
        f64::exp(self)
    }
}

/// The unnormalised Gaussian `exp(-x^2 / (2 sigma^2))`, in the precision of
/// its arguments (`f32` for the pyramid blur, `f64` for the observation
/// model's tables and PSF).
#[inline]
pub fn gaussian<T: Real>(x: T, sigma: T) -> T {
    (-x * x / (T::TWO * sigma * sigma)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_known_values() {
        // Catmull-Rom at 0.5: (1.5 * 0.125) - (2.5 * 0.25) + 1 = 0.5625
        assert!((keys(0.5, -0.5) - 0.5625).abs() < 1e-12);
        // and at 1.5: -0.0625
        assert!((keys(1.5, -0.5) + 0.0625).abs() < 1e-12);
    }

    #[test]
    fn keys4_is_keys_at_the_four_offsets() {
        for i in 0..=20 {
            let t = i as f32 / 20.0;
            let w = keys4(t);
            let d = [1.0 + t, t, 1.0 - t, 2.0 - t];
            for (wk, dk) in w.iter().zip(d) {
                assert!((*wk as f64 - keys(dk as f64, -0.5)).abs() < 1e-6, "{t}");
            }
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn linear_taps_are_the_triangle() {
        for t in [0.0f32, 0.25, 0.5, 0.8] {
            let w = linear2(t);
            assert_eq!(w[0] as f64, triangle(t as f64));
            assert!((w[1] as f64 - triangle(1.0 - t as f64)).abs() < 1e-7);
        }
    }

    #[test]
    fn boxes() {
        assert_eq!(nearest(-0.5), 1.0);
        assert_eq!(nearest(0.5), 0.0);
        assert_eq!(boxcar(1.0, 1.0), 0.5);
        assert_eq!(boxcar(0.9, 1.0), 1.0);
        assert_eq!(boxcar(-1.1, 1.0), 0.0);
    }

    #[test]
    fn gaussian_in_both_precisions() {
        assert_eq!(gaussian(0.0f32, 1.0), 1.0);
        let (a, b) = (gaussian(1.5f32, 0.8), gaussian(1.5f64, 0.8));
        assert!((a as f64 - b).abs() < 1e-6);
        // Exact on integer offsets: -(i * i) / (2 s^2) either way.
        let s = 1.3f32;
        assert_eq!(gaussian(3.0f32, s), (-(9.0f32) / (2.0 * s * s)).exp());
    }
}
