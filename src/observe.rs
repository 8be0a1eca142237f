//! The observation model: how a low-resolution frame arises from the
//! high-resolution one, `y = D B x` (blur, then keep one sample per s x s
//! block), and its adjoint.
//!
//! - `bicubic`: MATLAB `imresize`-style antialiased bicubic downscaling
//!   (Keys a = -0.5, kernel stretched by s, LR pixel `i` centred at HR
//!   `(i + 0.5) * s - 0.5`): the `bi` protocol of video-SR papers.
//! - `gaussian:SIGMA`: a Gaussian of standard deviation SIGMA HR pixels
//!   (truncated at 3 sigma), sampled at the same centres (the `bd`
//!   protocol with SIGMA = 1.6 at x4).
//! - `box`: the mean of each s x s block (an ideal sensor's area sampling).
//! - `none`: plain decimation, LR pixel (i, j) = HR pixel (s*i, s*j), the
//!   seed report's model and the `dec` protocol.
//!
//! Both directions are separable weight tables ([`WeightTable`]), so
//! `degrade` and `adjoint` are exact transposes of each other; borders
//! repeat the edge sample.
//!
//! Blur and warp commute under a constant shift, so frame k's samples are
//! also those of `B' x` (the blur on the HR grid, [`hr_table`]) read at
//! `s i + w_k`: one blur for every frame, and each frame's warp read at its
//! LR samples only. Exact for translations, approximate where the motion
//! varies within the blur: the solver's CG steps may use it
//! (`solver::Settings::commute`), its residuals never do.
//!
//! Each blur's kernel is defined once, by [`Blur::weight`] and
//! [`Blur::radius`] (from [`crate::ops::kernel`]): [`table`] evaluates it
//! at the LR sample centres, [`psf`] at the integer HR offsets (the PSF the
//! Wiener post-step deconvolves).

use std::fmt;
use std::str::FromStr;

use rayon::prelude::*;

use crate::error::Error;
use crate::frame::Plane;
use crate::interp::Grid;
use crate::ops::kernel::{boxcar, gaussian, keys};
use crate::ops::resample::{Rows, WeightTable, apply, apply_into, apply_rows_into};
use crate::warp::WarpOp;

/// The blur of the observation model.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Blur {
    Bicubic,
    Gaussian(f64),
    Box,
    None,
}

impl Blur {
    /// The blur's kernel at distance `d` in HR pixels at `scale`,
    /// unnormalised:
    ///
    /// - `Bicubic`: Keys (a = -0.5) stretched by the scale, `keys(d / s)`;
    /// - `Gaussian(sigma)`: `exp(-d^2 / (2 sigma^2))`;
    /// - `Box`: a box of width `s` ([`boxcar`]: half weight exactly on its
    ///   edges);
    /// - `None`: a unit box of width 1 (only `d = 0` on the sample grid).
    pub fn weight(self, scale: usize, d: f64) -> f64 {
        let s = scale as f64;
        match self {
            Blur::Bicubic => keys(d / s, -0.5),
            Blur::Gaussian(sigma) => gaussian(d, sigma),
            Blur::Box => boxcar(d, s / 2.0),
            Blur::None => boxcar(d, 0.5),
        }
    }

    /// Half-width of [`Blur::weight`]'s support in HR pixels: `2s` for
    /// bicubic, `3 sigma` (at least 1/2) for the Gaussian, `s / 2` for the
    /// box, 1/2 for none.
    pub fn radius(self, scale: usize) -> f64 {
        let s = scale as f64;
        match self {
            Blur::Bicubic => 2.0 * s,
            Blur::Gaussian(sigma) => (3.0 * sigma).max(0.5),
            Blur::Box => s / 2.0,
            Blur::None => 0.5,
        }
    }

    /// Where the LR samples sit on the HR grid.
    pub fn grid(self) -> Grid {
        match self {
            Blur::None => Grid::Dec,
            _ => Grid::Centred,
        }
    }
}

impl fmt::Display for Blur {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Blur::Bicubic => write!(f, "bicubic"),
            Blur::Gaussian(s) => write!(f, "gaussian:{s}"),
            Blur::Box => write!(f, "box"),
            Blur::None => write!(f, "none"),
        }
    }
}

impl FromStr for Blur {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "bicubic" => Ok(Blur::Bicubic),
            "box" => Ok(Blur::Box),
            "none" => Ok(Blur::None),
            _ => match s.strip_prefix("gaussian:").map(str::parse::<f64>) {
                Some(Ok(sigma)) if sigma > 0.0 && sigma <= 16.0 => Ok(Blur::Gaussian(sigma)),
                _ => Err(Error::InvalidArgument(format!(
                    "blur {s:?}: expected bicubic, gaussian:SIGMA (0 < SIGMA <= 16), box or none"
                ))),
            },
        }
    }
}

/// `p` degraded to `lw x lh` under `blur` at `scale` and rounded to the
/// codes `0..=max`: how `flowsr eval` and `flowsr train` make LR frames.
pub fn degrade_rounded(
    p: &Plane,
    lw: usize,
    lh: usize,
    scale: usize,
    blur: Blur,
    max: f32,
) -> Plane {
    let obs = Observation::with_lr_size(p.width(), p.height(), lw, lh, scale, blur);
    let mut lr = obs.degrade(p);
    lr.data_mut()
        .iter_mut()
        .for_each(|v| *v = crate::frame::quantize(*v, max) as f32);
    lr
}

/// The table taking `n_hr` HR samples to `n_lr` LR samples along one axis:
/// [`Blur::weight`] over [`Blur::radius`] around each LR sample's centre
/// (`(o + 0.5) s - 0.5`; `s o` for `None`, which takes one tap).
pub fn table(n_hr: usize, n_lr: usize, scale: usize, blur: Blur) -> WeightTable {
    let r = blur.radius(scale);
    let kernel = |d| blur.weight(scale, d);
    match blur {
        Blur::None => WeightTable::build(n_hr, n_lr, 1, r, |o| (o * scale) as f64, kernel),
        _ => {
            let s = scale as f64;
            let centred = |o: usize| (o as f64 + 0.5) * s - 0.5;
            WeightTable::build(n_hr, n_lr, taps(r), r, centred, kernel)
        }
    }
}

/// The 1-D point-spread function of `blur` on the HR grid at `scale`:
/// [`Blur::weight`] at the integer offsets `|d| <= radius`, odd length,
/// centred on the middle tap, normalised to sum to 1.
///
/// The 2-D PSF is separable: the outer product of this vector with itself
/// (`psf2[y][x] = h[y] * h[x]`), the same on both axes.
///
/// - `Bicubic`: `keys(d / s) / s` at `|d| < 2s` (length `4s - 1`).
/// - `Gaussian(sigma)`: `exp(-d^2 / (2 sigma^2))` for `|d| <= 3 sigma`
///   (independent of the scale); `[1.0]` if sigma is not positive and finite.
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
    let mut taps: Vec<f64> = match blur {
        Blur::Gaussian(sigma) if !(sigma > 0.0 && sigma.is_finite()) => vec![1.0],
        _ => {
            let r = blur.radius(scale).floor() as i64;
            // The stretched Keys kernel's own normalisation (its integral
            // is s); kept for the exact rounding of the taps.
            let norm = if blur == Blur::Bicubic {
                scale as f64
            } else {
                1.0
            };
            (-r..=r)
                .map(|d| blur.weight(scale, d as f64) / norm)
                .collect()
        }
    };
    while taps.len() > 1 && taps[0] == 0.0 && taps[taps.len() - 1] == 0.0 {
        taps.pop();
        taps.remove(0);
    }
    let sum: f64 = taps.iter().sum();
    taps.iter().map(|&t| (t / sum) as f32).collect()
}

/// The observation operator for one plane size: `degrade` is `D B`,
/// `adjoint` its transpose.
#[derive(Clone, Debug)]
pub struct Observation {
    pub scale: usize,
    pub blur: Blur,
    hr: (usize, usize),
    lr: (usize, usize),
    tx: WeightTable,
    ty: WeightTable,
    tx_t: WeightTable,
    ty_t: WeightTable,
    /// Without a blur, whether each LR sample copies one HR sample, each
    /// copied once ([`Self::picks`]); decided with the tables.
    picked: bool,
    /// The blur on the HR grid, each output centred half a sample block
    /// past its pixel (`(s - 1) / 2`), and the transposes, made at first
    /// use (only the commuted solver steps use them); `None` for
    /// `Blur::None`.
    pre: std::sync::OnceLock<Option<[WeightTable; 4]>>,
}

/// The table of the blur on the HR grid (`n` samples), output `o` centred
/// at `o + (s - 1) / 2`: the blur whose value at HR pixel `s i` is LR
/// sample `i`'s.
pub fn hr_table(n: usize, scale: usize, blur: Blur) -> WeightTable {
    let r = blur.radius(scale);
    let d = (scale as f64 - 1.0) / 2.0;
    WeightTable::build(
        n,
        n,
        taps(r),
        r,
        |o| o as f64 + d,
        |x| blur.weight(scale, x),
    )
}

/// The taps a kernel of half-width `r` reaches from any centre.
fn taps(r: f64) -> usize {
    (2.0 * r).floor() as usize + 1
}

impl Observation {
    /// The model for an HR plane of `hr_w` x `hr_h`; the LR plane is
    /// `hr / scale` (rounded down).
    pub fn new(hr_w: usize, hr_h: usize, scale: usize, blur: Blur) -> Self {
        Self::with_lr_size(hr_w, hr_h, hr_w / scale, hr_h / scale, scale, blur)
    }

    /// The model with an explicit LR size (chroma of odd-sized frames).
    pub fn with_lr_size(
        hr_w: usize,
        hr_h: usize,
        lr_w: usize,
        lr_h: usize,
        scale: usize,
        blur: Blur,
    ) -> Self {
        let tx = table(hr_w, lr_w, scale, blur);
        let ty = table(hr_h, lr_h, scale, blur);
        let tx_t = tx.transpose(hr_w);
        let ty_t = ty.transpose(hr_h);
        let pick = |t: &WeightTable| {
            t.taps == 1
                && t.weight.iter().all(|&w| w == 1.0)
                && t.index.windows(2).all(|p| p[0] < p[1])
        };
        Observation {
            picked: blur == Blur::None && pick(&tx) && pick(&ty),
            pre: std::sync::OnceLock::new(),
            scale,
            blur,
            hr: (hr_w, hr_h),
            lr: (lr_w, lr_h),
            tx,
            ty,
            tx_t,
            ty_t,
        }
    }

    pub fn hr_size(&self) -> (usize, usize) {
        self.hr
    }

    pub fn lr_size(&self) -> (usize, usize) {
        self.lr
    }

    /// `D B x`: the LR frame the model predicts from HR `x`.
    pub fn degrade(&self, x: &Plane) -> Plane {
        debug_assert_eq!((x.width(), x.height()), self.hr);
        apply(x, &self.tx, &self.ty)
    }

    /// `(D B)^T r`: spreads an LR plane back onto the HR grid.
    pub fn adjoint(&self, r: &Plane) -> Plane {
        debug_assert_eq!((r.width(), r.height()), self.lr);
        apply(r, &self.tx_t, &self.ty_t)
    }

    /// [`degrade`](Self::degrade) into `out` (LR size).
    pub fn degrade_into(&self, x: &Plane, out: &mut Plane) {
        apply_into(x, &self.tx, &self.ty, out);
    }

    /// `D B W x` (the frame `warp` reads from `x`, degraded) into `out`:
    /// the same as [`degrade_into`](Self::degrade_into) of `warp.apply(x)`,
    /// with each warped row made where the horizontal pass reads it rather
    /// than stored as a whole plane first.
    pub fn degrade_warped_into(&self, warp: &WarpOp, x: &Plane, out: &mut Plane) {
        let (width, height) = warp.target_size();
        debug_assert_eq!((width, height), self.hr);
        if let Some((cols, rows)) = self.picks() {
            // Only the picked samples of the warp are made.
            assert_eq!((out.width(), out.height()), self.lr, "output size");
            let w = cols.len().max(1);
            out.data_mut()
                .par_chunks_mut(w)
                .zip(rows)
                .for_each(|(o, &y)| warp.apply_at(x, y as usize, cols, o));
            return;
        }
        let row = |y: usize, buf: &mut [f32]| warp.apply_row(x, y, buf);
        let rows = Rows::Made {
            width,
            height,
            row: &row,
        };
        apply_rows_into(rows, &self.tx, &self.ty, out);
    }

    /// [`adjoint`](Self::adjoint) into `out` (HR size).
    pub fn adjoint_into(&self, r: &Plane, out: &mut Plane) {
        apply_into(r, &self.tx_t, &self.ty_t, out);
    }

    /// `W^T A^T r` into `out` (the warp's source size), through `up` (HR
    /// size) where it has to be made: the same bits as
    /// [`adjoint_into`](Self::adjoint_into) then
    /// [`WarpOp::adjoint_into`]. Without a blur `A^T r` is `r` put at the
    /// picked samples, and the warp spreads it from there directly.
    pub fn adjoint_warped_into(&self, warp: &WarpOp, r: &Plane, up: &mut Plane, out: &mut Plane) {
        match self.picks() {
            Some((cols, rows)) => warp.adjoint_at_into(r, cols, rows, out),
            None => {
                self.adjoint_into(r, up);
                warp.adjoint_into(up, out);
            }
        }
    }

    /// Without a blur, the HR columns and rows that LR samples copy, if
    /// each is copied once (1-tap tables of weight one, strictly
    /// increasing): `A x` picks `x` there and `A^T` puts `r` back.
    fn picks(&self) -> Option<(&[u32], &[u32])> {
        self.picked
            .then_some((&self.tx.index[..], &self.ty.index[..]))
    }

    /// The mean over HR pixels of `sum_i a_ip^2 / sum_i a_ip` for the
    /// model's matrix `A` (the share of a data term's column sum that is
    /// its diagonal): for the solver's diagonal preconditioner.
    pub fn square_ratio(&self) -> f32 {
        let axis = |t: &WeightTable| {
            let (mut sq, mut sum) = (0f64, 0f64);
            for &w in &t.weight {
                sq += (w as f64) * (w as f64);
                sum += w as f64;
            }
            if sum > 0.0 { sq / sum } else { 1.0 }
        };
        (axis(&self.tx) * axis(&self.ty)) as f32
    }

    /// The HR-grid blur's tables ([`hr_table`]), made once.
    fn pre(&self) -> &Option<[WeightTable; 4]> {
        self.pre.get_or_init(|| {
            let (blur, s, (w, h)) = (self.blur, self.scale, self.hr);
            (blur != Blur::None).then(|| {
                let (px, py) = (hr_table(w, s, blur), hr_table(h, s, blur));
                let (px_t, py_t) = (px.transpose(w), py.transpose(h));
                [px, py, px_t, py_t]
            })
        })
    }

    /// `B' x` into `out` (HR size): the blur on the HR grid whose sample at
    /// `s i` is `D B x`'s sample `i`, so the model reads frame k as the
    /// samples of `B' x` at `s i + w_k` (blur and warp commuted).
    pub fn prefilter_into(&self, x: &Plane, out: &mut Plane) {
        match self.pre() {
            Some([px, py, ..]) => apply_into(x, px, py, out),
            None => out.data_mut().copy_from_slice(x.data()),
        }
    }

    /// `B'^T` of the rows `src` into `out` (HR size).
    pub fn prefilter_adjoint_into(&self, src: Rows, out: &mut Plane) {
        match self.pre() {
            Some([.., px_t, py_t]) => apply_rows_into(src, px_t, py_t, out),
            None => {
                let w = out.width();
                let mut buf = Vec::new();
                for (y, o) in out.data_mut().chunks_mut(w.max(1)).enumerate() {
                    o.copy_from_slice(src.row(y, &mut buf));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            ((x * 37 + y * 91) % 101) as f32 + if (x / 3 + y / 5) % 2 == 0 { 60.0 } else { 0.0 }
        })
    }

    fn dot(a: &Plane, b: &Plane) -> f64 {
        a.data()
            .iter()
            .zip(b.data())
            .map(|(&x, &y)| x as f64 * y as f64)
            .sum()
    }

    #[test]
    fn warped_passes_are_the_two_step_ones_bit_for_bit() {
        // Degrade of the warp and the warp's adjoint of the model's adjoint:
        // without a blur they pick and put back samples directly, and must
        // give the bits of the two passes (HR sides a multiple of the
        // factor or not); with a blur they are the two passes.
        for blur in [Blur::None, Blur::Bicubic] {
            for (w, h, s) in [(24, 18, 2), (25, 19, 2), (27, 21, 3), (5, 4, 4)] {
                let obs = Observation::new(w, h, s, blur);
                let (lw, lh) = obs.lr_size();
                let flow = crate::flow::Flow {
                    u: Plane::from_fn(w, h, |x, y| 1.3 * ((x * 5 + y) % 7) as f32 / 7.0 - 0.9),
                    v: Plane::from_fn(w, h, |x, y| 2.1 * ((x + y * 3) % 5) as f32 / 5.0 - 1.2),
                };
                let warp = WarpOp::new(&flow, w, h);
                assert_eq!(obs.picks().is_some(), blur == Blur::None, "{w}x{h} x{s}");
                let x = pattern(w, h);
                let mut fast = Plane::new(lw, lh);
                obs.degrade_warped_into(&warp, &x, &mut fast);
                let slow = obs.degrade(&warp.apply(&x));
                assert_eq!((fast.width(), fast.height()), (lw, lh));
                assert!(
                    fast.data().iter().zip(slow.data()).all(|(a, b)| a == b),
                    "{blur} {w}x{h} x{s}: forward"
                );
                let r = Plane::from_fn(lw, lh, |i, j| ((i * 3 + j * 7) % 5) as f32 - 2.0);
                let (mut up, mut back) = (Plane::new(w, h), Plane::new(w, h));
                back.data_mut().fill(7.0);
                obs.adjoint_warped_into(&warp, &r, &mut up, &mut back);
                let slow = warp.adjoint(&obs.adjoint(&r));
                assert!(
                    back.data()
                        .iter()
                        .zip(slow.data())
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{blur} {w}x{h} x{s}: adjoint"
                );
            }
        }
    }

    #[test]
    fn adjoint_identity_holds() {
        for blur in [Blur::Bicubic, Blur::Gaussian(1.6), Blur::Box, Blur::None] {
            for s in [2, 3, 4] {
                let obs = Observation::new(24, 18, s, blur);
                let x = pattern(24, 18);
                let y = Plane::from_fn(24 / s, 18 / s, |i, j| (i * 3 + j * 7 % 5) as f32 - 4.0);
                let lhs = dot(&obs.degrade(&x), &y);
                let rhs = dot(&x, &obs.adjoint(&y));
                assert!(
                    (lhs - rhs).abs() < 1e-3 * lhs.abs().max(1.0),
                    "{blur} x{s}: {lhs} vs {rhs}"
                );
            }
        }
    }

    #[test]
    fn degrading_a_warp_row_by_row_is_the_same_as_warping_first() {
        let (w, h) = (26, 18);
        let x = pattern(w, h);
        let flow = crate::flow::Flow {
            u: Plane::from_fn(w, h, |a, b| ((a * 3 + b) % 5) as f32 * 0.3 - 0.6),
            v: Plane::from_fn(w, h, |a, b| ((a + b * 7) % 4) as f32 * 0.45 - 0.9),
        };
        let warp = WarpOp::new(&flow, w, h);
        for blur in [Blur::Bicubic, Blur::None, Blur::Box] {
            for s in [2, 3] {
                let obs = Observation::new(w, h, s, blur);
                let want = obs.degrade(&warp.apply(&x));
                let (lw, lh) = obs.lr_size();
                let mut got = Plane::new(lw, lh);
                obs.degrade_warped_into(&warp, &x, &mut got);
                let bits = |p: &Plane| p.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{blur} x{s}");
            }
        }
    }

    #[test]
    fn the_hr_blur_adjoint_is_its_transpose() {
        let (w, h) = (23, 17);
        let (x, y) = (
            pattern(w, h),
            Plane::from_fn(w, h, |a, b| ((a * 5 + b * 11) % 13) as f32),
        );
        for blur in [Blur::Bicubic, Blur::Gaussian(1.6), Blur::Box, Blur::None] {
            for s in [2, 3, 4] {
                let obs = Observation::new(w, h, s, blur);
                let (mut bx, mut bty) = (Plane::new(w, h), Plane::new(w, h));
                obs.prefilter_into(&x, &mut bx);
                obs.prefilter_adjoint_into(Rows::Plane(&y), &mut bty);
                let (lhs, rhs) = (dot(&bx, &y), dot(&x, &bty));
                assert!(
                    (lhs - rhs).abs() < 1e-5 * lhs.abs().max(1.0),
                    "{blur} x{s}: {lhs} vs {rhs}"
                );
            }
        }
    }

    #[test]
    fn blur_and_warp_commute_under_a_constant_shift() {
        let (w, h) = (48, 40);
        let x = pattern(w, h);
        for blur in [Blur::Bicubic, Blur::None, Blur::Box] {
            for s in [2, 3] {
                let (du, dv) = (1.3f32, -0.6f32);
                let flow = crate::flow::Flow::constant(w, h, du, dv);
                let warp = WarpOp::new(&flow, w, h);
                let obs = Observation::new(w, h, s, blur);
                let want = obs.degrade(&warp.apply(&x));
                let (lw, lh) = obs.lr_size();
                let mut z = Plane::new(w, h);
                obs.prefilter_into(&x, &mut z);
                let f = crate::flow::Flow::constant(lw, lh, du, dv);
                let got = WarpOp::sampling(&f, w, h, s).apply(&z);
                let mut worst = 0f32;
                for j in 3..lh - 3 {
                    for i in 3..lw - 3 {
                        worst = worst.max((got.get(i, j) - want.get(i, j)).abs());
                    }
                }
                assert!(worst < 1e-3, "{blur} x{s}: {worst}");
            }
        }
    }

    #[test]
    fn decimation_keeps_top_left_samples() {
        let x = pattern(10, 6);
        let y = Observation::new(10, 6, 2, Blur::None).degrade(&x);
        assert_eq!((y.width(), y.height()), (5, 3));
        for j in 0..3 {
            for i in 0..5 {
                assert_eq!(y.get(i, j), x.get(2 * i, 2 * j));
            }
        }
    }

    #[test]
    fn box_is_the_block_mean() {
        let x = pattern(9, 6);
        let y = Observation::new(9, 6, 3, Blur::Box).degrade(&x);
        let want: f32 = (0..3)
            .flat_map(|j| (3..6).map(move |i| (i, j)))
            .map(|(i, j)| x.get(i, j))
            .sum::<f32>()
            / 9.0;
        assert!((y.get(1, 0) - want).abs() < 1e-3);
    }

    /// MATLAB-style bicubic downscaling, per LR pixel, as ../shared/tools/degrade.py.
    fn naive_bicubic(x: &Plane, s: usize) -> Plane {
        let sf = s as f64;
        let w = |n_in: usize, o: usize| -> Vec<(usize, f64)> {
            let c = (o as f64 + 0.5) * sf - 0.5;
            let left = (c - 2.0 * sf).floor() as i64;
            let taps = (4.0 * sf).ceil() as i64 + 2;
            let mut v: Vec<(usize, f64)> = (0..taps)
                .map(|k| {
                    let i = left + k;
                    let wt = keys((c - i as f64) / sf, -0.5) / sf;
                    (i.clamp(0, n_in as i64 - 1) as usize, wt)
                })
                .collect();
            let sum: f64 = v.iter().map(|e| e.1).sum();
            v.iter_mut().for_each(|e| e.1 /= sum);
            v
        };
        Plane::from_fn(x.width() / s, x.height() / s, |i, j| {
            let mut acc = 0.0;
            for (yy, wy) in w(x.height(), j) {
                for &(xx, wx) in &w(x.width(), i) {
                    acc += wy * wx * x.get(xx, yy) as f64;
                }
            }
            acc as f32
        })
    }

    #[test]
    fn bicubic_matches_matlab_style_reference() {
        let x = pattern(32, 20);
        for s in [2, 4] {
            let fast = Observation::new(32, 20, s, Blur::Bicubic).degrade(&x);
            let slow = naive_bicubic(&x, s);
            for (a, b) in fast.data().iter().zip(slow.data()) {
                assert!((a - b).abs() < 1e-3, "x{s}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn parse_blur() {
        assert_eq!("bicubic".parse::<Blur>().unwrap(), Blur::Bicubic);
        assert_eq!("gaussian:1.6".parse::<Blur>().unwrap(), Blur::Gaussian(1.6));
        assert_eq!("none".parse::<Blur>().unwrap(), Blur::None);
        for bad in ["gaussian", "gaussian:-1", "gaussian:x", "sinc", ""] {
            assert!(bad.parse::<Blur>().is_err(), "{bad}");
        }
    }
}
