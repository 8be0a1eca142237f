//! The interpolation methods: each names a kernel of [`crate::ops::kernel`]
//! (as a function of the distance in input pixels) and its support.

use crate::ops::kernel::{keys, lanczos, nearest, triangle};

/// A single-frame interpolation method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Method {
    /// Pixel replication.
    Nearest,
    /// Linear in each direction (triangle kernel).
    Bilinear,
    /// Keys cubic convolution with a = -0.5 (Catmull-Rom).
    Bicubic,
    /// Windowed sinc with 3 lobes.
    Lanczos3,
    /// New edge-directed interpolation (Li and Orchard 2001; [`super::nedi`]):
    /// not a kernel, and only for powers of two. As a kernel (a weight
    /// table) it stands for the one it falls back to on flat sites, Keys
    /// bicubic; [`super::resize_plane`] and [`super::upscale_frame`] run NEDI
    /// itself.
    Nedi,
    /// Learned hashed filters over a cheap upscale ([`crate::learned`]):
    /// not a kernel either. The filters are data, so the engine runs them
    /// ([`crate::learned::Learned`], with the built-in set or the one
    /// given to [`crate::engine::Config::with_filters`]); as a kernel, and
    /// in [`super::resize_plane`] and [`super::upscale_frame`], it stands
    /// for its cheap upscale, Keys bicubic.
    Learned,
}

impl Method {
    /// The separable kernels, in order of cost (NEDI is not one).
    pub const ALL: [Method; 4] = [
        Method::Nearest,
        Method::Bilinear,
        Method::Bicubic,
        Method::Lanczos3,
    ];

    /// Half-width of the kernel's support in input pixels.
    pub fn radius(self) -> f64 {
        match self {
            Method::Nearest => 0.5,
            Method::Bilinear => 1.0,
            Method::Bicubic | Method::Nedi | Method::Learned => 2.0,
            Method::Lanczos3 => 3.0,
        }
    }

    /// Kernel weight at distance `x` (input pixels).
    pub fn weight(self, x: f64) -> f64 {
        match self {
            // Half-open so that exactly one input sample is chosen.
            Method::Nearest => nearest(x),
            Method::Bilinear => triangle(x),
            Method::Bicubic | Method::Nedi | Method::Learned => keys(x, -0.5),
            Method::Lanczos3 => lanczos(x, 3.0),
        }
    }

    /// Name as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Nearest => "nearest",
            Method::Bilinear => "bilinear",
            Method::Bicubic => "bicubic",
            Method::Lanczos3 => "lanczos",
            Method::Nedi => "nedi",
            Method::Learned => "learned",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_interpolate() {
        // An interpolating kernel is 1 at 0 and 0 at the other integers.
        for m in Method::ALL {
            assert_eq!(m.weight(0.0), 1.0, "{m:?}");
            for k in 1..=4 {
                assert!(m.weight(k as f64).abs() < 1e-12, "{m:?} at {k}");
                assert!(m.weight(-(k as f64)).abs() < 1e-12, "{m:?} at -{k}");
            }
        }
    }

    #[test]
    fn partition_of_unity() {
        // Shifted copies of bilinear and Keys sum to one (Lanczos nearly).
        for m in Method::ALL {
            for t in [0.1, 0.25, 0.5, 0.75] {
                let s: f64 = (-4..=4).map(|k| m.weight(t + k as f64)).sum();
                let tol = if m == Method::Lanczos3 { 0.02 } else { 1e-12 };
                assert!((s - 1.0).abs() < tol, "{m:?} {t}: {s}");
            }
        }
    }
}
