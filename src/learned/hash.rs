//! The hash that picks a filter for each pixel: the local gradient
//! structure of the picture being filtered (RAISR's angle, strength and
//! coherence), quantised.
//!
//! At each pixel the structure tensor `T = G_sigma * (grad I grad I^T)`
//! (gradients of the plane in unit range, averaged by a Gaussian of
//! `sigma` pixels) has eigenvalues `l1 >= l2`. Then:
//! - the **angle** is the direction of the dominant eigenvector (the
//!   gradient's), in `[0, pi)`, in `angles` equal bins;
//! - the **strength** is `sqrt(l1)`, and the **coherence**
//!   `(sqrt l1 - sqrt l2) / (sqrt l1 + sqrt l2)` (0 for isotropic texture, 1
//!   for a straight edge), each binned by its thresholds.
//!
//! The key of a pixel is `(angle * strengths + strength) * coherences +
//! coherence`; the filter set has one filter per key and phase (the pixel's
//! position modulo the scale, see [`super::Filters`]).

use rayon::prelude::*;

use crate::frame::Plane;
use crate::ops::blur::gaussian_blur;
use crate::ops::gradient::gradient;

/// How pixels are hashed: bins and thresholds (stored in the filter
/// file, [`super::format`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Equal bins of the angle over `[0, pi)`.
    pub angles: usize,
    /// Upper bounds of the strength bins but the last (increasing; unit
    /// range per pixel).
    pub strength: Vec<f32>,
    /// Upper bounds of the coherence bins but the last (increasing, in
    /// (0, 1)).
    pub coherence: Vec<f32>,
    /// Standard deviation of the tensor's Gaussian window, pixels.
    pub sigma: f32,
}

impl Layout {
    /// Number of keys.
    pub fn keys(&self) -> usize {
        self.angles * (self.strength.len() + 1) * (self.coherence.len() + 1)
    }

    /// The key of (angle bin, strength bin, coherence bin).
    #[inline]
    pub fn key(&self, a: usize, s: usize, c: usize) -> usize {
        (a * (self.strength.len() + 1) + s) * (self.coherence.len() + 1) + c
    }
}

/// The three features of one pixel, before binning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Features {
    /// Radians in `[0, pi)`.
    pub angle: f32,
    pub strength: f32,
    pub coherence: f32,
}

/// The structure tensor of `p` at every pixel: the planes of `gx^2`,
/// `gx gy` and `gy^2` (gradients in unit range; `unit` is 1 / the
/// format's maximum) averaged by a Gaussian of `sigma` pixels.
pub fn tensor(p: &Plane, unit: f32, sigma: f32) -> [Plane; 3] {
    let (gx, gy) = gradient(p);
    let (w, h) = (p.width(), p.height());
    let mut prods = [Plane::new(w, h), Plane::new(w, h), Plane::new(w, h)];
    let [xx, xy, yy] = &mut prods;
    let w1 = w.max(1);
    xx.data_mut()
        .par_chunks_mut(w1)
        .zip(xy.data_mut().par_chunks_mut(w1))
        .zip(yy.data_mut().par_chunks_mut(w1))
        .enumerate()
        .for_each(|(y, ((oxx, oxy), oyy))| {
            let (a, b) = (gx.row(y), gy.row(y));
            for x in 0..w {
                let (a, b) = (a[x] * unit, b[x] * unit);
                oxx[x] = a * a;
                oxy[x] = a * b;
                oyy[x] = b * b;
            }
        });
    prods.map(|q| gaussian_blur(&q, sigma))
}

/// Each pixel's features from its structure tensor (see the module docs),
/// for choosing thresholds ([`super::train::Sampler`]) and for tests;
/// the keys themselves come from [`Layout::keys_of`].
pub fn features(p: &Plane, unit: f32, sigma: f32) -> Vec<Features> {
    let [xx, xy, yy] = tensor(p, unit, sigma);
    xx.data()
        .par_iter()
        .zip(xy.data().par_iter().zip(yy.data()))
        .map(|(&a, (&b, &c))| tensor_features(a, b, c))
        .collect()
}

/// The features of the tensor `[[a, b], [b, c]]`.
#[inline]
pub fn tensor_features(a: f32, b: f32, c: f32) -> Features {
    let half = 0.5 * (a - c);
    let root = (half * half + b * b).sqrt();
    let mean = 0.5 * (a + c);
    let l1 = (mean + root).max(0.0);
    let l2 = (mean - root).max(0.0);
    let (s1, s2) = (l1.sqrt(), l2.sqrt());
    // The dominant eigenvector's direction: half the angle of (a - c, 2b).
    let mut angle = 0.5 * atan2(2.0 * b, a - c);
    if angle < 0.0 {
        angle += std::f32::consts::PI;
    }
    Features {
        angle,
        strength: s1,
        coherence: if s1 + s2 > 1e-12 {
            (s1 - s2) / (s1 + s2)
        } else {
            0.0
        },
    }
}

/// `y.atan2(x)` to within 2e-5 rad (a degree-11 odd polynomial for the
/// arctangent on [0, 1] and the octant's symmetries), several times
/// cheaper than the exact one.
/// Training and filtering use the same function, so a pixel near a bin
/// edge lands in the same bin in both.
#[inline]
pub fn atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    if hi == 0.0 {
        return 0.0;
    }
    let t = lo / hi;
    let t2 = t * t;
    let mut r = t
        * (0.999_977_26
            + t2 * (-0.332_623_47
                + t2 * (0.193_543_46
                    + t2 * (-0.116_432_87 + t2 * (0.052_653_32 - 0.011_721_2 * t2)))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

/// The bin of `v` under increasing upper bounds `bounds`.
#[inline]
fn bin(v: f32, bounds: &[f32]) -> usize {
    bounds.iter().take_while(|&&t| v >= t).count()
}

impl Layout {
    /// The key of one pixel's features.
    #[inline]
    pub fn key_of(&self, f: &Features) -> usize {
        let a =
            ((f.angle / std::f32::consts::PI * self.angles as f32) as usize).min(self.angles - 1);
        self.key(
            a,
            bin(f.strength, &self.strength),
            bin(f.coherence, &self.coherence),
        )
    }

    /// The key of the tensor `[[a, b], [b, c]]`: [`Layout::key_of`] of its
    /// features, with the strength and coherence compared squared (`l1 >=
    /// t^2`; `l1 (1 - t)^2 >= l2 (1 + t)^2`), so no square root of an
    /// eigenvalue and no division is taken.
    #[inline]
    pub fn key_of_tensor(&self, a: f32, b: f32, c: f32) -> usize {
        let half = 0.5 * (a - c);
        let root = (half * half + b * b).sqrt();
        let mean = 0.5 * (a + c);
        let l1 = (mean + root).max(0.0);
        let l2 = (mean - root).max(0.0);
        let mut angle = 0.5 * atan2(2.0 * b, a - c);
        if angle < 0.0 {
            angle += std::f32::consts::PI;
        }
        let ab =
            ((angle / std::f32::consts::PI * self.angles as f32) as usize).min(self.angles - 1);
        let sb = self.strength.iter().take_while(|&&t| l1 >= t * t).count();
        let cb = if l1 > 0.0 {
            self.coherence
                .iter()
                .take_while(|&&t| l1 * (1.0 - t) * (1.0 - t) >= l2 * (1.0 + t) * (1.0 + t))
                .count()
        } else {
            0
        };
        self.key(ab, sb, cb)
    }

    /// Every pixel's key (row-major), as `u16` (a layout has at most
    /// [`MAX_KEYS`] keys).
    pub fn keys_of(&self, p: &Plane, unit: f32) -> Vec<u16> {
        let [xx, xy, yy] = tensor(p, unit, self.sigma);
        xx.data()
            .par_iter()
            .zip(xy.data().par_iter().zip(yy.data()))
            .map(|(&a, (&b, &c))| self.key_of_tensor(a, b, c) as u16)
            .collect()
    }
}

/// The most keys a layout may have.
pub const MAX_KEYS: usize = 1 << 16;

/// Thresholds splitting `values` into `bins` bins of equal count (its
/// quantiles), increasing; `values` is sorted in place.
pub fn quantiles(values: &mut [f32], bins: usize) -> Vec<f32> {
    values.sort_by(f32::total_cmp);
    if values.is_empty() {
        return vec![0.0; bins.saturating_sub(1)];
    }
    (1..bins)
        .map(|k| values[(k * values.len() / bins).min(values.len() - 1)])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout {
            angles: 8,
            strength: vec![0.01, 0.05],
            coherence: vec![0.3, 0.6],
            sigma: 1.5,
        }
    }

    #[test]
    fn an_edge_has_the_angle_of_its_gradient_and_is_coherent() {
        // A straight edge across the plane at angle t: the gradient points
        // along (cos t, sin t).
        for k in 0..8 {
            let t = (k as f32 + 0.5) * std::f32::consts::PI / 8.0;
            let (c, s) = (t.cos(), t.sin());
            let p = Plane::from_fn(41, 41, |x, y| {
                let d = (x as f32 - 20.0) * c + (y as f32 - 20.0) * s;
                255.0 / (1.0 + (-d).exp())
            });
            let f = features(&p, 1.0 / 255.0, 1.5);
            let centre = f[20 * 41 + 20];
            assert!(
                (centre.angle - t).abs() < 0.05,
                "angle {} against {t}",
                centre.angle
            );
            assert!(centre.coherence > 0.95, "{}", centre.coherence);
            assert!(centre.strength > 0.05);
            let key = layout().key_of(&centre);
            assert_eq!(key, layout().key(k, 2, 2));
        }
    }

    #[test]
    fn flat_and_isotropic_pixels() {
        let flat = Plane::filled(16, 16, 100.0);
        let f = features(&flat, 1.0 / 255.0, 1.5);
        assert!(f.iter().all(|f| f.strength == 0.0 && f.coherence == 0.0));
        assert_eq!(layout().key_of(&f[0]), layout().key(0, 0, 0));
        // The tensor of equal eigenvalues.
        let iso = tensor_features(0.04, 0.0, 0.04);
        assert!((iso.strength - 0.2).abs() < 1e-6 && iso.coherence.abs() < 1e-6);
        // A diagonal tensor along y: angle pi / 2.
        let vert = tensor_features(0.0, 0.0, 1.0);
        assert!((vert.angle - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((vert.coherence - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_fast_atan2_is_the_exact_one_to_2e_5() {
        let mut worst = 0f32;
        for i in 0..2000 {
            let t = (i as f32 / 1000.0 - 1.0) * std::f32::consts::PI;
            for r in [1e-6f32, 0.3, 1.0, 250.0] {
                let (y, x) = (r * t.sin(), r * t.cos());
                worst = worst.max((atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2e-5, "{worst}");
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, -1.0), std::f32::consts::PI);
    }

    #[test]
    fn keys_from_the_tensor_are_the_keys_of_its_features() {
        let l = Layout {
            angles: 16,
            strength: vec![0.003, 0.02],
            coherence: vec![0.2, 0.45],
            sigma: 1.0,
        };
        let p = Plane::from_fn(61, 47, |x, y| {
            let (x, y) = (x as f32, y as f32);
            128.0 + 80.0 * (0.21 * x * x.sqrt() + 0.13 * y).sin() * (0.05 * x * y).cos()
        });
        let f = features(&p, 1.0 / 255.0, 1.0);
        let keys = l.keys_of(&p, 1.0 / 255.0);
        let same = f
            .iter()
            .zip(&keys)
            .filter(|(f, k)| l.key_of(f) == **k as usize)
            .count();
        // Only a pixel within rounding of a threshold may differ.
        assert!(same + 3 >= keys.len(), "{same} of {}", keys.len());
        assert!(keys.iter().collect::<std::collections::HashSet<_>>().len() > 40);
    }

    #[test]
    fn quantiles_split_evenly() {
        let mut v: Vec<f32> = (0..100).rev().map(|i| i as f32).collect();
        assert_eq!(quantiles(&mut v, 4), vec![25.0, 50.0, 75.0]);
        assert_eq!(bin(24.9, &[25.0, 50.0, 75.0]), 0);
        assert_eq!(bin(25.0, &[25.0, 50.0, 75.0]), 1);
        assert_eq!(bin(99.0, &[25.0, 50.0, 75.0]), 3);
    }
}
