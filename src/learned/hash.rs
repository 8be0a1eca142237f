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
        let w = p.width().max(1);
        let mut keys = vec![0u16; p.width() * p.height()];
        #[cfg(target_arch = "x86_64")]
        let vector = crate::ops::sample::has_avx2().then(|| avx2::Bins::new(self));
        keys.par_chunks_mut(w)
            .zip(xx.data().par_chunks(w))
            .zip(xy.data().par_chunks(w).zip(yy.data().par_chunks(w)))
            .for_each(|((out, a), (b, c))| {
                let mut done = 0;
                #[cfg(target_arch = "x86_64")]
                if let Some(bins) = &vector {
                    // SAFETY: `vector` is set only where the CPU has AVX2.
                    done = unsafe { bins.row(a, b, c, out) };
                }
                for x in done..out.len() {
                    out[x] = self.key_of_tensor(a[x], b[x], c[x]) as u16;
                }
            });
        keys
    }
}

/// [`Layout::key_of_tensor`] for eight pixels at once in AVX2: the same
/// operations in the same order lane by lane, so the same keys (a test
/// holds the two to each other).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Layout;
    use crate::ops::sample::avx2::load;

    /// A layout's constants, as the vector rows use them.
    pub struct Bins {
        angles: usize,
        /// The squared strength thresholds.
        strength: Vec<f32>,
        /// Per coherence threshold `t`: `1 - t` and `1 + t`.
        coherence: Vec<(f32, f32)>,
    }

    impl Bins {
        pub fn new(l: &Layout) -> Self {
            Bins {
                angles: l.angles,
                strength: l.strength.iter().map(|t| t * t).collect(),
                coherence: l.coherence.iter().map(|t| (1.0 - t, 1.0 + t)).collect(),
            }
        }

        /// The keys of the tensors `[[a, b], [b, c]]` of a row into `out`
        /// eight at a time; returns how many were done (the rest, fewer
        /// than eight, are the caller's).
        ///
        /// # Safety
        /// The CPU must have AVX2.
        #[target_feature(enable = "avx2")]
        pub unsafe fn row(&self, a: &[f32], b: &[f32], c: &[f32], out: &mut [u16]) -> usize {
            use std::f32::consts::{FRAC_PI_2, PI};
            let n = out.len().min(a.len()).min(b.len()).min(c.len()) / 8 * 8;
            let ps = _mm256_set1_ps;
            let (zero, half) = (_mm256_setzero_ps(), ps(0.5));
            let sign = ps(-0.0);
            let (strengths, coherences) = (self.strength.len() + 1, self.coherence.len() + 1);
            let mut keys = [0i32; 8];
            for x in (0..n).step_by(8) {
                // SAFETY: the caller's CPU has AVX2.
                let (a, b, c) = unsafe { (load(a, x), load(b, x), load(c, x)) };
                let d = _mm256_sub_ps(a, c);
                let h = _mm256_mul_ps(half, d);
                let root = _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(h, h), _mm256_mul_ps(b, b)));
                let mean = _mm256_mul_ps(half, _mm256_add_ps(a, c));
                let l1 = _mm256_max_ps(_mm256_add_ps(mean, root), zero);
                let l2 = _mm256_max_ps(_mm256_sub_ps(mean, root), zero);
                // atan2(2b, a - c), as super::atan2.
                let (yv, xv) = (_mm256_mul_ps(ps(2.0), b), d);
                let (ax, ay) = (_mm256_andnot_ps(sign, xv), _mm256_andnot_ps(sign, yv));
                let (lo, hi) = (_mm256_min_ps(ax, ay), _mm256_max_ps(ax, ay));
                let t = _mm256_div_ps(lo, hi);
                let t2 = _mm256_mul_ps(t, t);
                let mut p = _mm256_sub_ps(ps(0.052_653_32), _mm256_mul_ps(ps(0.011_721_2), t2));
                p = _mm256_add_ps(ps(-0.116_432_87), _mm256_mul_ps(t2, p));
                p = _mm256_add_ps(ps(0.193_543_46), _mm256_mul_ps(t2, p));
                p = _mm256_add_ps(ps(-0.332_623_47), _mm256_mul_ps(t2, p));
                p = _mm256_add_ps(ps(0.999_977_26), _mm256_mul_ps(t2, p));
                let mut r = _mm256_mul_ps(t, p);
                let steep = _mm256_cmp_ps::<_CMP_GT_OQ>(ay, ax);
                r = _mm256_blendv_ps(r, _mm256_sub_ps(ps(FRAC_PI_2), r), steep);
                let left = _mm256_cmp_ps::<_CMP_LT_OQ>(xv, zero);
                r = _mm256_blendv_ps(r, _mm256_sub_ps(ps(PI), r), left);
                let below = _mm256_cmp_ps::<_CMP_LT_OQ>(yv, zero);
                r = _mm256_blendv_ps(r, _mm256_xor_ps(r, sign), below);
                let none = _mm256_cmp_ps::<_CMP_EQ_OQ>(hi, zero);
                r = _mm256_blendv_ps(r, zero, none);
                // The angle's bin.
                let mut angle = _mm256_mul_ps(half, r);
                let neg = _mm256_cmp_ps::<_CMP_LT_OQ>(angle, zero);
                angle = _mm256_blendv_ps(angle, _mm256_add_ps(angle, ps(PI)), neg);
                let scaled = _mm256_mul_ps(_mm256_div_ps(angle, ps(PI)), ps(self.angles as f32));
                let ab = _mm256_min_epi32(
                    _mm256_max_epi32(_mm256_cvttps_epi32(scaled), _mm256_setzero_si256()),
                    _mm256_set1_epi32(self.angles as i32 - 1),
                );
                // The strength's and coherence's bins: the run of
                // thresholds met from the first.
                let mut run = _mm256_set1_epi32(-1);
                let mut sb = _mm256_setzero_si256();
                for &t2 in &self.strength {
                    let met = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GE_OQ>(l1, ps(t2)));
                    run = _mm256_and_si256(run, met);
                    sb = _mm256_sub_epi32(sb, run);
                }
                let mut run = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(l1, zero));
                let mut cb = _mm256_setzero_si256();
                for &(m, p) in &self.coherence {
                    let (m, p) = (ps(m), ps(p));
                    let lhs = _mm256_mul_ps(_mm256_mul_ps(l1, m), m);
                    let rhs = _mm256_mul_ps(_mm256_mul_ps(l2, p), p);
                    let met = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GE_OQ>(lhs, rhs));
                    run = _mm256_and_si256(run, met);
                    cb = _mm256_sub_epi32(cb, run);
                }
                let key = _mm256_add_epi32(
                    _mm256_mullo_epi32(
                        _mm256_add_epi32(
                            _mm256_mullo_epi32(ab, _mm256_set1_epi32(strengths as i32)),
                            sb,
                        ),
                        _mm256_set1_epi32(coherences as i32),
                    ),
                    cb,
                );
                // SAFETY: eight i32 into an array of eight.
                unsafe { _mm256_storeu_si256(keys.as_mut_ptr() as *mut __m256i, key) };
                for (o, &k) in out[x..x + 8].iter_mut().zip(&keys) {
                    *o = k as u16;
                }
            }
            n
        }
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
    #[cfg(target_arch = "x86_64")]
    fn the_vector_keys_are_the_scalar_ones() {
        if !crate::ops::sample::has_avx2() {
            return;
        }
        // Tensors from structure tensors of every kind, with exact ties
        // (a = c, b = 0, zeros, eigenvalues on a threshold) among them.
        let l = Layout {
            angles: 16,
            strength: vec![0.003, 0.02],
            coherence: vec![0.2, 0.45],
            sigma: 1.0,
        };
        let mut seed = 99u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let n = 8 * 4000 + 5;
        let mut t = [Vec::new(), Vec::new(), Vec::new()];
        for i in 0..n {
            // Two gradients' outer products: from isotropic to straight.
            let (gx, gy, q) = (rnd() - 0.5, rnd() - 0.5, rnd());
            let (hx, hy) = (rnd() - 0.5, rnd() - 0.5);
            let s = [1e-6, 1e-3, 0.05, 0.3][i % 4] * rnd();
            let (mut a, mut b, mut c) = (
                (gx * gx + q * hx * hx) * s,
                (gx * gy + q * hx * hy) * s,
                (gy * gy + q * hy * hy) * s,
            );
            match i % 11 {
                0 => (a, b, c) = (0.0, 0.0, 0.0),
                1 => c = a,
                2 => b = 0.0,
                3 => b = -b,
                4 => (a, b, c) = (0.0004, 0.0, 0.0),
                5 => (a, c) = (c, a),
                _ => {}
            }
            t[0].push(a);
            t[1].push(b);
            t[2].push(c);
        }
        let bins = avx2::Bins::new(&l);
        let mut out = vec![0u16; n];
        // SAFETY: the CPU has AVX2.
        let done = unsafe { bins.row(&t[0], &t[1], &t[2], &mut out) };
        assert_eq!(done, n / 8 * 8);
        let mut seen = std::collections::HashSet::new();
        for x in 0..done {
            let want = l.key_of_tensor(t[0][x], t[1][x], t[2][x]) as u16;
            assert_eq!(out[x], want, "{x}: {:?}", (t[0][x], t[1][x], t[2][x]));
            seen.insert(want);
        }
        assert!(seen.len() > 100, "{} keys met", seen.len());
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
