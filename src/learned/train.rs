//! Training a filter set: ordinary least squares per hash key and phase.
//!
//! Each training pair is a picture on the HR grid (the cheap upscale of a
//! degraded frame) and the true HR frame. For every pixel the filter of
//! its key and phase should map the picture's patch `p` around it to the
//! true value `t`; each filter's normal equations `sum p p^T`, `sum p t`
//! are accumulated over every pixel of its (key, phase), each pair's
//! pixels weighed as [`Weigh`] says, and solved with a pull towards a
//! fallback,
//!
//! `(sum p p^T + mu I) w = sum p t + mu w_0`,
//!
//! where `mu` is [`Params::prior`] samples' worth of the filter's mean
//! patch energy: a filter seen in many pixels is their least-squares fit,
//! one seen in few stays near `w_0`. The fallback of a key's filter is its
//! phase's filter over every key (fitted the same way, pulled towards the
//! identity, which leaves the cheap upscale as it is). Solves are Cholesky
//! factorisations by nalgebra.
//!
//! Deterministic: each filter's sums run over its pixels in the order the
//! pairs were added (pixels are grouped by filter first), so the weights do
//! not depend on the thread count. The strength and coherence thresholds
//! are the training data's own quantiles ([`Sampler`]).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::hash::{Layout, features, quantiles};
use super::{Filters, Stage, pad};
use crate::error::{Error, Result};
use crate::frame::Plane;
use crate::interp::Method;
use crate::observe::{Blur, degrade_rounded};

/// What to train.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub scale: usize,
    pub blur: Blur,
    /// What the pictures to filter are (the cheap upscale by `base`, or a
    /// preset's output).
    pub stage: Stage,
    pub base: Method,
    /// Side of the square patch (odd).
    pub patch: usize,
    pub angles: usize,
    /// Bins of strength and coherence (their thresholds are quantiles).
    pub strengths: usize,
    pub coherences: usize,
    /// The tensor window's sigma, in pixels of the guide.
    pub sigma: f32,
    /// The pull towards the fallback, in samples ([`super::train`]).
    pub prior: f64,
    /// How much each pair counts.
    pub weigh: Weigh,
}

/// How much each training pair's pixels count in the sums.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weigh {
    /// Every pixel alike: the fit minimises the squared error summed over
    /// all pairs, where the pairs with the largest errors dominate.
    Equal,
    /// Each pair by the inverse of its picture's mean squared error
    /// against the truth (floored at 50 dB): the first-order fit of the
    /// mean PSNR over pairs, which is what the protocol scores, so a clip
    /// of hard texture does not outweigh the rest.
    Error,
}

/// The smallest mean squared error (unit range) [`Weigh::Error`] divides
/// by: 50 dB, so a flat or static picture does not take every weight.
const ERROR_FLOOR: f64 = 1e-5;

/// One accumulated filter.
#[derive(Clone)]
struct Sums {
    /// `sum p p^T`, row-major, `taps x taps`.
    ata: Vec<f64>,
    atb: Vec<f64>,
    n: u64,
    /// The samples' summed weights.
    weight: f64,
}

impl Sums {
    fn new(taps: usize) -> Self {
        Sums {
            ata: vec![0.0; taps * taps],
            atb: vec![0.0; taps],
            n: 0,
            weight: 0.0,
        }
    }

    fn add(&mut self, other: &Sums) {
        self.ata
            .iter_mut()
            .zip(&other.ata)
            .for_each(|(a, b)| *a += b);
        self.atb
            .iter_mut()
            .zip(&other.atb)
            .for_each(|(a, b)| *a += b);
        self.n += other.n;
        self.weight += other.weight;
    }
}

/// Accumulates training pairs and solves them into a [`Filters`].
pub struct Trainer {
    p: Params,
    layout: Layout,
    sums: Vec<Sums>,
}

impl Trainer {
    /// A trainer with the hash `layout` (its thresholds already chosen).
    pub fn new(p: Params, layout: Layout) -> Result<Self> {
        crate::interp::check_scale(p.scale)?;
        if p.patch % 2 == 0 || p.patch > super::MAX_PATCH {
            return Err(Error::InvalidArgument(format!(
                "patch side {} is not odd and at most {}",
                p.patch,
                super::MAX_PATCH
            )));
        }
        let n = layout.keys() * p.scale * p.scale;
        let taps = p.patch * p.patch;
        Ok(Trainer {
            sums: vec![Sums::new(taps); n],
            p,
            layout,
        })
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Samples accumulated so far.
    pub fn samples(&self) -> u64 {
        self.sums.iter().map(|s| s.n).sum()
    }

    /// Adds the pair (`cheap`, `truth`), same size, with the keys of its
    /// guide (row-major, `guide_width` wide: see [`Filters::apply`]),
    /// weighed as [`Params::weigh`] says (`unit`: 1 / the format's
    /// maximum). Pixels within `border` of the edge are left out (they see
    /// the clamp of the upscale).
    pub fn add(
        &mut self,
        cheap: &Plane,
        truth: &Plane,
        keys: &[u16],
        guide_width: usize,
        border: usize,
        unit: f32,
    ) {
        let (w, h) = (cheap.width(), cheap.height());
        debug_assert_eq!((w, h), (truth.width(), truth.height()));
        let c = super::cell(w, guide_width);
        if w <= 2 * border || h <= 2 * border {
            return;
        }
        let weight = match self.p.weigh {
            Weigh::Equal => 1.0,
            Weigh::Error => 1.0 / error(cheap, truth, border, unit).max(ERROR_FLOOR),
        };
        let s = self.p.scale;
        let n = self.sums.len();
        // Every pixel's filter, then the pixels grouped by filter (in
        // raster order within a group).
        let mut index = Vec::with_capacity((w - 2 * border) * (h - 2 * border));
        for y in border..h - border {
            for x in border..w - border {
                let key = keys[(y / c) * guide_width + x / c] as usize;
                index.push(((key * s + y % s) * s + x % s) as u32);
            }
        }
        let mut starts = vec![0usize; n + 1];
        for &i in &index {
            starts[i as usize + 1] += 1;
        }
        for k in 0..n {
            starts[k + 1] += starts[k];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; index.len()];
        let iw = w - 2 * border;
        for (j, &i) in index.iter().enumerate() {
            let (x, y) = (j % iw + border, j / iw + border);
            order[fill[i as usize]] = (y * w + x) as u32;
            fill[i as usize] += 1;
        }
        let r = self.p.patch / 2;
        let padded = pad(cheap, r);
        let pw = w + 2 * r;
        let k = self.p.patch;
        let taps = k * k;
        let vector = crate::ops::sample::has_avx2();
        self.sums.par_iter_mut().enumerate().for_each(|(f, sums)| {
            let pixels = &order[starts[f]..starts[f + 1]];
            if pixels.is_empty() {
                return;
            }
            // A batch of patches, weighed (`u`) and not (`p`), and truths.
            let mut u = vec![0f64; BATCH * taps];
            let mut p = vec![0f64; BATCH * taps];
            let mut t = [0f64; BATCH];
            for batch in pixels.chunks(BATCH) {
                for (b, &px) in batch.iter().enumerate() {
                    let (x, y) = (px as usize % w, px as usize / w);
                    let (ub, pb) = (&mut u[b * taps..][..taps], &mut p[b * taps..][..taps]);
                    for row in 0..k {
                        let src = &padded[(y + row) * pw + x..][..k];
                        for ((d, e), &v) in pb[row * k..][..k]
                            .iter_mut()
                            .zip(&mut ub[row * k..][..k])
                            .zip(src)
                        {
                            *d = v as f64;
                            *e = weight * v as f64;
                        }
                    }
                    t[b] = truth.get(x, y) as f64;
                }
                let n = batch.len();
                add_products(&mut sums.ata, &u[..n * taps], &p[..n * taps], taps, vector);
                for (i, a) in sums.atb.iter_mut().enumerate() {
                    for (b, &tb) in t[..n].iter().enumerate() {
                        *a += u[b * taps + i] * tb;
                    }
                }
                sums.n += n as u64;
                // One addition a pixel, as the weights have always been summed.
                for _ in 0..n {
                    sums.weight += weight;
                }
            }
        });
    }

    /// The filter set: each filter solved towards its phase's filter,
    /// which is solved towards the identity ([`super::train`]).
    pub fn solve(&self) -> Result<Filters> {
        let s = self.p.scale;
        let phases = s * s;
        let taps = self.p.patch * self.p.patch;
        let mut identity = vec![0f64; taps];
        identity[taps / 2] = 1.0;
        let keys = self.layout.keys();
        // Each phase's sums over every key, in key order.
        let phase_filters: Vec<Vec<f64>> = (0..phases)
            .into_par_iter()
            .map(|ph| {
                let mut all = Sums::new(taps);
                for key in 0..keys {
                    all.add(&self.sums[key * phases + ph]);
                }
                solve_towards(&all, &identity, self.p.prior)
            })
            .collect();
        let weights: Vec<f32> = self
            .sums
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, sums)| {
                let w = solve_towards(sums, &phase_filters[i % phases], self.p.prior);
                w.into_iter().map(|v| v as f32)
            })
            .collect();
        Filters::new(
            s,
            self.p.blur,
            self.p.stage,
            self.p.base,
            self.layout.clone(),
            self.p.patch,
            weights,
        )
    }
}

/// Pixels a filter's sums take at once ([`add_products`]).
const BATCH: usize = 16;

/// `ata[i][j] += u[b][i] * p[b][j]` for each patch `b` of a batch in turn
/// (`u`, `p`: patches of `taps`, one after another; `ata`: `taps x taps`,
/// row-major), with AVX2 if `vector`. Each element takes the batch's
/// products in order, rounded as one pixel at a time would round them (a
/// product, then a sum: no fused multiply-add), so the sums are the same
/// bits as adding each pixel's outer product in turn, while each element
/// is loaded and stored once a batch rather than once a pixel.
fn add_products(ata: &mut [f64], u: &[f64], p: &[f64], taps: usize, vector: bool) {
    #[cfg(target_arch = "x86_64")]
    if vector {
        // SAFETY: `vector` is only set where the CPU has AVX2.
        return unsafe { add_products_avx2(ata, u, p, taps) };
    }
    let _ = vector;
    products(ata, u, p, taps);
}

/// [`products`] compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_products_avx2(ata: &mut [f64], u: &[f64], p: &[f64], taps: usize) {
    products(ata, u, p, taps);
}

/// [`add_products`]: blocks of two rows by sixteen columns (eight vector
/// sums in flight), then of one row by four, then single elements.
#[inline(always)]
fn products(ata: &mut [f64], u: &[f64], p: &[f64], taps: usize) {
    let wide = taps / 16 * 16;
    let narrow = taps / 4 * 4;
    let mut i = 0;
    while i < taps {
        let rows = if i + 1 < taps { 2 } else { 1 };
        let mut j = 0;
        while j < wide {
            if rows == 2 {
                block::<2, 16>(ata, u, p, taps, i, j);
            } else {
                block::<1, 16>(ata, u, p, taps, i, j);
            }
            j += 16;
        }
        for r in i..i + rows {
            let mut j = wide;
            while j < narrow {
                block::<1, 4>(ata, u, p, taps, r, j);
                j += 4;
            }
            for j in narrow..taps {
                block::<1, 1>(ata, u, p, taps, r, j);
            }
        }
        i += rows;
    }
}

/// The batch's products added to rows `i..i + R`, columns `j..j + W`.
#[inline(always)]
fn block<const R: usize, const W: usize>(
    ata: &mut [f64],
    u: &[f64],
    p: &[f64],
    taps: usize,
    i: usize,
    j: usize,
) {
    let mut acc = [[0f64; W]; R];
    for (r, a) in acc.iter_mut().enumerate() {
        a.copy_from_slice(&ata[(i + r) * taps + j..][..W]);
    }
    for (ub, pb) in u.chunks_exact(taps).zip(p.chunks_exact(taps)) {
        let pj: &[f64; W] = pb[j..j + W].try_into().expect("W columns");
        for (r, a) in acc.iter_mut().enumerate() {
            let ui = ub[i + r];
            for (a, &v) in a.iter_mut().zip(pj) {
                *a += ui * v;
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        ata[(i + r) * taps + j..][..W].copy_from_slice(a);
    }
}

/// `(A + mu I) w = b + mu w0` with `mu` = `prior` samples' worth of the
/// mean patch variance; `w0` when there are no
/// samples or the system cannot be factored.
fn solve_towards(s: &Sums, w0: &[f64], prior: f64) -> Vec<f64> {
    let taps = w0.len();
    if s.n == 0 {
        return w0.to_vec();
    }
    // The mean variance of a patch about its own mean: `trace A` is the
    // patches' summed energy, `1^T A 1 / taps` that of their means.
    let trace: f64 = (0..taps).map(|i| s.ata[i * taps + i]).sum();
    let means: f64 = s.ata.iter().sum::<f64>() / taps as f64;
    let variance = (trace - means).max(0.0) / (s.weight * taps as f64);
    let mu = prior * variance.max(1e-12) + 1e-9;
    let mut a = DMatrix::from_row_slice(taps, taps, &s.ata);
    for i in 0..taps {
        a[(i, i)] += mu;
    }
    let b = DVector::from_iterator(taps, s.atb.iter().zip(w0).map(|(b, w)| b + mu * w));
    match a.cholesky() {
        Some(c) => c.solve(&b).iter().copied().collect(),
        None => w0.to_vec(),
    }
}

/// One pair added with the features of its `guide` (border: the patch
/// radius plus two).
pub fn add_pair(t: &mut Trainer, cheap: &Plane, truth: &Plane, guide: &Plane, unit: f32) {
    let keys = t.layout.keys_of(guide, unit);
    let border = t.p.patch / 2 + 2;
    t.add(cheap, truth, &keys, guide.width(), border, unit);
}

/// The mean squared error of `a` against `b` in unit range, `border`
/// pixels in from every edge.
fn error(a: &Plane, b: &Plane, border: usize, unit: f32) -> f64 {
    crate::metrics::mse_xy(a, b, border, border) * (unit as f64 * unit as f64)
}

/// One training pair: the picture the filters will see and the truth.
pub struct Pair {
    /// The LR frame, which the keys are hashed on.
    pub lr: Plane,
    pub cheap: Plane,
    pub truth: Plane,
    /// 1 / the format's maximum (the hash works in unit range).
    pub unit: f32,
}

/// The pair of one true HR luma plane (codes `0..=max`): first reduced
/// by `shrink` (bicubic antialiased, rounded: sharper, video-like
/// ground truth from a large photograph; 1 keeps it), cropped to a
/// multiple of the scale, degraded under the model and rounded like
/// `flowsr eval`'s LR frames, then upscaled by the cheap interpolant on
/// the model's grid. `None` when the plane is too small to give samples.
pub fn prepare(hr: &Plane, max: f32, p: &Params, shrink: usize) -> Option<Pair> {
    let (truth, lr) = degraded(hr, max, p, shrink)?;
    let cheap = super::cheap_upscale(&lr, p.scale, p.base, p.blur);
    Some(Pair {
        lr,
        cheap,
        truth,
        unit: 1.0 / max,
    })
}

/// [`prepare`]'s truth and LR frame, without the cheap upscale (what the
/// thresholds' first pass needs).
pub fn degraded(hr: &Plane, max: f32, p: &Params, shrink: usize) -> Option<(Plane, Plane)> {
    let hr = if shrink > 1 {
        let (w, h) = (hr.width() / shrink, hr.height() / shrink);
        if w == 0 || h == 0 {
            return None;
        }
        let cropped = crop(hr, w * shrink, h * shrink);
        degrade_rounded(&cropped, w, h, shrink, Blur::Bicubic, max)
    } else {
        hr.clone()
    };
    let s = p.scale;
    let (w, h) = (hr.width() / s * s, hr.height() / s * s);
    let min = 2 * (p.patch / 2 + 2) + s;
    if w < min || h < min {
        return None;
    }
    let truth = crop(&hr, w, h);
    let lr = degrade_rounded(&truth, w / s, h / s, s, p.blur, max);
    Some((truth, lr))
}

/// A still picture as the frames of a camera panning across it, for
/// training a refinement on photographs: `n` crops of `p`, `3 * step`
/// pixels smaller on every side, whose offsets walk by up to `step` whole
/// pixels a frame on each axis (a deterministic walk from `seed`, turned
/// back at the margin). Whole-pixel offsets keep every view exact; once
/// reduced (`--shrink`) and degraded, the views differ by sub-pixel
/// amounts, as a video's frames do. Empty if `p` is too small.
pub fn pan(p: &Plane, n: usize, step: usize, seed: u64) -> Vec<Plane> {
    let margin = 3 * step;
    let (w, h) = (p.width(), p.height());
    if w <= 2 * margin || h <= 2 * margin {
        return Vec::new();
    }
    let (cw, ch) = (w - 2 * margin, h - 2 * margin);
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = |span: usize| {
        // xorshift64*: deterministic on every platform.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) as usize % span
    };
    let walk = |at: usize, d: usize| {
        // `at + d - step`, turned back inside [0, 2 margin].
        let to = (at + d) as isize - step as isize;
        let top = 2 * margin as isize;
        let to = if to < 0 {
            -to
        } else if to > top {
            2 * top - to
        } else {
            to
        };
        to as usize
    };
    let (mut x, mut y) = (margin, margin);
    let mut views = Vec::with_capacity(n);
    for _ in 0..n {
        views.push(Plane::from_fn(cw, ch, |i, j| p.get(x + i, y + j)));
        x = walk(x, next(2 * step + 1));
        y = walk(y, next(2 * step + 1));
    }
    views
}

fn crop(p: &Plane, w: usize, h: usize) -> Plane {
    if (w, h) == (p.width(), p.height()) {
        return p.clone();
    }
    Plane::from_fn(w, h, |x, y| p.get(x, y))
}

/// Trains a set on `pairs`: the thresholds from their features (every
/// 7th pixel), then every pixel of every pair, in order. `done(k)` is
/// called after pair `k` (for progress). [`Sampler`] and [`Trainer`] do
/// the same over pairs made twice instead of kept (`flowsr train`).
pub fn train(pairs: &[Pair], p: &Params, done: impl Fn(usize)) -> Result<Filters> {
    let mut sampler = Sampler::new(p);
    for pair in pairs {
        sampler.add(&pair.lr, pair.unit);
    }
    let mut t = Trainer::new(p.clone(), sampler.layout()?)?;
    for (k, pair) in pairs.iter().enumerate() {
        add_pair(&mut t, &pair.cheap, &pair.truth, &pair.lr, pair.unit);
        done(k);
    }
    t.solve()
}

/// The first pass of training: every 7th pixel's strength and coherence
/// of each LR frame the keys are hashed on, in order, for the hash's
/// thresholds (their quantiles). Holds two values per 7 LR pixels, not the
/// pictures.
pub struct Sampler {
    p: Params,
    strength: Vec<f32>,
    coherence: Vec<f32>,
    pictures: usize,
}

impl Sampler {
    pub fn new(p: &Params) -> Self {
        Sampler {
            p: p.clone(),
            strength: Vec::new(),
            coherence: Vec::new(),
            pictures: 0,
        }
    }

    /// The samples of one pair's LR frame (`unit`: 1 / the format's
    /// maximum).
    pub fn add(&mut self, lr: &Plane, unit: f32) {
        for v in features(lr, unit, self.p.sigma).iter().step_by(7) {
            self.strength.push(v.strength);
            self.coherence.push(v.coherence);
        }
        self.pictures += 1;
    }

    /// The hash layout: the thresholds at the samples' quantiles.
    pub fn layout(mut self) -> Result<Layout> {
        if self.pictures == 0 {
            return Err(Error::InvalidArgument(
                "no training pictures large enough for the patch".into(),
            ));
        }
        Ok(Layout {
            angles: self.p.angles,
            strength: dedup(quantiles(&mut self.strength, self.p.strengths)),
            coherence: dedup(quantiles(&mut self.coherence, self.p.coherences)),
            sigma: self.p.sigma,
        })
    }
}

/// Thresholds made strictly increasing (equal quantiles of a plane with
/// many equal values merge their bins).
fn dedup(mut v: Vec<f32>) -> Vec<f32> {
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params {
            scale: 2,
            blur: Blur::Bicubic,
            stage: Stage::Interp,
            base: Method::Bicubic,
            patch: 3,
            angles: 4,
            strengths: 2,
            coherences: 2,
            sigma: 1.0,
            prior: 1e-3,
            weigh: Weigh::Equal,
        }
    }

    fn texture(w: usize, h: usize, seed: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32, y as f32);
            128.0
                + 50.0 * (0.31 * x + 0.17 * y + seed).sin()
                + 30.0 * (0.07 * x * y - seed).cos()
                + 20.0 * ((x * 12.9898 + y * 78.233 + seed).sin() * 43758.547).fract()
        })
    }

    #[test]
    fn a_known_linear_map_is_recovered() {
        // The truth is one fixed 3 x 3 filter of the picture: training
        // must find it for every key and phase that has samples.
        let taps = [0.05f32, -0.1, 0.02, 0.2, 0.9, -0.15, 0.0, 0.03, 0.05];
        let mut t = Trainer::new(
            params(),
            Layout {
                angles: 4,
                strength: vec![0.02],
                coherence: vec![0.5],
                sigma: 1.0,
            },
        )
        .unwrap();
        for seed in 0..3 {
            let cheap = texture(64, 48, seed as f32);
            let truth = Plane::from_fn(64, 48, |x, y| {
                let mut v = 0.0;
                for dy in 0..3 {
                    for dx in 0..3 {
                        v += taps[dy * 3 + dx]
                            * cheap.get_clamped(
                                x as isize + dx as isize - 1,
                                y as isize + dy as isize - 1,
                            );
                    }
                }
                v
            });
            add_pair(&mut t, &cheap, &truth, &cheap, 1.0 / 255.0);
        }
        let f = t.solve().unwrap();
        let mut seen = 0;
        for i in 0..f.len() {
            if t.sums[i].n >= 50 {
                seen += 1;
                let got = &f.weights()[i * 9..(i + 1) * 9];
                for (g, w) in got.iter().zip(&taps) {
                    assert!((g - w).abs() < 1e-3, "filter {i}: {got:?}");
                }
            }
        }
        assert!(seen >= 8, "{seen} filters with samples");
    }

    #[test]
    fn batched_products_are_the_bits_of_one_pixel_at_a_time() {
        // Every tap count the blocks split differently: below four, one
        // past a block of sixteen (81), blocks of four left over (121).
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 255.0 - 40.0
        };
        for taps in [1, 3, 9, 25, 49, 81, 121] {
            for n in [1, 7, BATCH] {
                let start: Vec<f64> = (0..taps * taps).map(|_| next()).collect();
                let p: Vec<f64> = (0..n * taps).map(|_| next()).collect();
                let weight = 1.0 / (1.0 + next().abs());
                let u: Vec<f64> = p.iter().map(|v| weight * v).collect();
                let mut want = start.clone();
                for b in 0..n {
                    for i in 0..taps {
                        let ui = u[b * taps + i];
                        for j in 0..taps {
                            want[i * taps + j] += ui * p[b * taps + j];
                        }
                    }
                }
                for vector in [false, crate::ops::sample::has_avx2()] {
                    let mut got = start.clone();
                    add_products(&mut got, &u, &p, taps, vector);
                    let same = got
                        .iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{taps} taps, {n} patches, vector {vector}");
                }
            }
        }
    }

    #[test]
    fn a_pan_is_exact_crops_that_move_within_their_margin() {
        let p = texture(50, 40, 0.5);
        let views = pan(&p, 30, 2, 7);
        assert_eq!(views.len(), 30);
        assert_eq!(pan(&p, 30, 2, 7), views, "deterministic");
        let mut moves = std::collections::HashSet::new();
        let mut last = None;
        for v in &views {
            assert_eq!((v.width(), v.height()), (38, 28));
            // Each view is the crop at one offset within the margin.
            let at = (0..=12)
                .flat_map(|y| (0..=12).map(move |x| (x, y)))
                .find(|&(x, y)| {
                    (0..28).all(|j| (0..38).all(|i| v.get(i, j) == p.get(x + i, y + j)))
                })
                .expect("an exact crop");
            if let Some((lx, ly)) = last {
                let (dx, dy) = (at.0 as isize - lx as isize, at.1 as isize - ly as isize);
                assert!(dx.abs() <= 2 && dy.abs() <= 2, "{dx}, {dy}");
                moves.insert((dx, dy));
            }
            last = Some(at);
        }
        assert!(moves.len() > 8, "{} distinct moves", moves.len());
        assert!(pan(&Plane::new(12, 40), 5, 2, 1).is_empty());
    }

    #[test]
    fn pairs_count_by_the_inverse_of_their_error() {
        // One tap and one key: each filter is the gain `sum w p t / sum w
        // p^2`. Pair A's truth is 1.1 times its flat picture, pair B's
        // 1.5 times: equal weights follow B (more energy), error weights
        // follow A, whose error is 25 times smaller.
        let one = Layout {
            angles: 1,
            strength: vec![],
            coherence: vec![],
            sigma: 1.0,
        };
        let (a, b, unit) = (100f64, 120f64, 1.0 / 255.0);
        let gain = |weigh| {
            let p = Params {
                patch: 1,
                angles: 1,
                strengths: 1,
                coherences: 1,
                weigh,
                ..params()
            };
            let mut t = Trainer::new(p, one.clone()).unwrap();
            for (v, g) in [(a, 1.1), (b, 1.5)] {
                let cheap = Plane::filled(20, 16, v as f32);
                let truth = Plane::filled(20, 16, (v * g) as f32);
                add_pair(&mut t, &cheap, &truth, &cheap, unit as f32);
            }
            let f = t.solve().unwrap();
            assert!(f.weights().windows(2).all(|w| w[0] == w[1]), "{f:?}");
            f.weights()[0] as f64
        };
        let u2 = unit * unit;
        let (wa, wb) = (1.0 / (0.01 * a * a * u2), 1.0 / (0.25 * b * b * u2));
        let want =
            |wa: f64, wb: f64| (wa * 1.1 * a * a + wb * 1.5 * b * b) / (wa * a * a + wb * b * b);
        let (equal, error) = (gain(Weigh::Equal), gain(Weigh::Error));
        assert!((equal - want(1.0, 1.0)).abs() < 1e-5, "{equal}");
        assert!((error - want(wa, wb)).abs() < 1e-5, "{error}");
        assert!(error < 1.13 && equal > 1.3, "{error} {equal}");
        // A pair at the truth counts as one at the 50 dB floor.
        let mut t = Trainer::new(
            Params {
                weigh: Weigh::Error,
                ..params()
            },
            one.clone(),
        )
        .unwrap();
        let flat = Plane::filled(20, 16, 90.0);
        add_pair(&mut t, &flat, &flat, &flat, unit as f32);
        let n = t.sums.iter().map(|s| s.n).sum::<u64>() as f64;
        let w: f64 = t.sums.iter().map(|s| s.weight).sum();
        assert!((w / n - 1.0 / ERROR_FLOOR).abs() < 1e-6, "{}", w / n);
    }

    #[test]
    fn unseen_filters_fall_back_and_training_is_deterministic() {
        let layout = Layout {
            angles: 4,
            strength: vec![0.02],
            coherence: vec![0.5],
            sigma: 1.0,
        };
        let cheap = texture(40, 30, 1.0);
        let truth = texture(40, 30, 1.1);
        let train = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut t = Trainer::new(params(), layout.clone()).unwrap();
                add_pair(&mut t, &cheap, &truth, &cheap, 1.0 / 255.0);
                (
                    t.solve().unwrap(),
                    t.sums.iter().map(|s| s.n).collect::<Vec<_>>(),
                )
            })
        };
        let (a, counts) = train(1);
        let (b, _) = train(3);
        assert_eq!(a.weights(), b.weights());
        // A filter with no sample is its phase's filter.
        let empty = counts
            .iter()
            .position(|&n| n == 0)
            .expect("an empty filter");
        let phase = empty % 4;
        let full = (0..counts.len())
            .filter(|&i| i % 4 == phase)
            .map(|i| &a.weights()[i * 9..(i + 1) * 9])
            .collect::<Vec<_>>();
        let mine = &a.weights()[empty * 9..(empty + 1) * 9];
        // Every empty filter of the phase is the same (the phase's filter).
        for (i, w) in full.iter().enumerate() {
            if counts[i * 4 + phase] == 0 {
                assert_eq!(*w, mine);
            }
        }
    }
}
