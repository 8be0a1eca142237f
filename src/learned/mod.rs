//! Learned hashed filters (after Romano, Isidoro and Milanfar, "RAISR:
//! Rapid and Accurate Image Super Resolution", 2016): every pixel of a
//! picture on the HR grid is replaced by a small least-squares filter of
//! its neighbourhood, the filter picked by hashing the local gradient
//! structure ([`hash`]) and the pixel's phase (its position modulo the
//! scale).
//!
//! - [`hash`]: angle, strength and coherence of the structure tensor,
//!   binned into keys;
//! - [`train`]: pairs of (picture to filter, truth) accumulated per key and
//!   phase into normal equations and solved, deterministic and parallel;
//! - [`format`](mod@format): the versioned binary file a filter set is kept in;
//! - [`shipped`]: the sets built into the binary;
//! - [`Learned`] (here): `--interp learned`, the filters applied to a
//!   cheap upscale on the model's grid;
//! - [`refine`]: `--refine learned`, the filters applied to a multi-frame
//!   preset's output.
//!
//! A filter set is tied to what it was trained for: the scale, the
//! observation model (its grid and blur), the cheap upscale it filters and
//! the stage ([`Stage`]). Applying it is a dot product of `patch x patch`
//! taps per HR pixel, rows in parallel, each row's arithmetic independent
//! of the thread count.

pub mod format;
pub mod hash;
pub mod refine;
pub mod shipped;
pub mod train;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frame::{Frame, Plane};
use crate::interp::{self, Grid, Method};
use crate::observe::Blur;
use crate::ops::sample::has_fma;
use crate::presets::Preset;
use crate::strategy::{Reconstruct, StageTimes};
use crate::window::Triple;
pub use hash::Layout;
pub use refine::Refined;

/// What a filter set filters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Stage {
    /// A single frame's cheap upscale (`--interp learned`).
    Interp,
    /// A multi-frame preset's output (`--refine learned`, [`Refined`]),
    /// trained on that preset's output (`None`: on several presets').
    Refine(Option<Preset>),
}

impl Stage {
    /// True if a set of this stage applies where `other` is asked for: the
    /// same kind (a refinement trained on one preset may refine another).
    pub fn serves(self, other: Stage) -> bool {
        matches!(
            (self, other),
            (Stage::Interp, Stage::Interp) | (Stage::Refine(_), Stage::Refine(_))
        )
    }

    /// As the CLI names it: `interp`, `refine (balanced)`, `refine`.
    pub fn name(self) -> String {
        match self {
            Stage::Interp => "interp".into(),
            Stage::Refine(Some(p)) => format!("refine ({})", p.name()),
            Stage::Refine(None) => "refine".into(),
        }
    }
}

/// A trained filter set: one `patch x patch` filter per hash key and
/// phase, with what it was trained for.
#[derive(Clone, Debug, PartialEq)]
pub struct Filters {
    pub scale: usize,
    /// The observation model of the training pairs (its grid is the
    /// upscale's).
    pub blur: Blur,
    pub stage: Stage,
    /// The cheap upscale the filters apply to.
    pub base: Method,
    pub layout: Layout,
    /// Side of the square patch (odd).
    pub patch: usize,
    /// `((key * scale^2 + phase) * patch + row) * patch + column`, where
    /// `phase = (y % scale) * scale + x % scale`.
    weights: Vec<f32>,
}

/// The largest patch side a set may have.
pub const MAX_PATCH: usize = 15;

impl Filters {
    /// A set from its parts; the weights' length must match the layout.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scale: usize,
        blur: Blur,
        stage: Stage,
        base: Method,
        layout: Layout,
        patch: usize,
        weights: Vec<f32>,
    ) -> Result<Self> {
        interp::check_scale(scale)?;
        let bad = |m: String| Err(Error::InvalidArgument(format!("filter set: {m}")));
        if patch % 2 == 0 || patch > MAX_PATCH {
            return bad(format!(
                "patch side {patch} is not odd and at most {MAX_PATCH}"
            ));
        }
        if layout.angles == 0 || layout.keys() > hash::MAX_KEYS {
            return bad(format!("{} hash keys", layout.keys()));
        }
        let increasing =
            |v: &[f32]| v.windows(2).all(|w| w[0] < w[1]) && v.iter().all(|t| t.is_finite());
        if !increasing(&layout.strength) || !increasing(&layout.coherence) {
            return bad("thresholds are not finite and increasing".into());
        }
        if !(layout.sigma.is_finite() && layout.sigma > 0.0 && layout.sigma <= 16.0) {
            return bad(format!("tensor window sigma {}", layout.sigma));
        }
        let want = layout.keys() * scale * scale * patch * patch;
        if weights.len() != want {
            return bad(format!(
                "{} weights where the layout needs {want}",
                weights.len()
            ));
        }
        if weights.iter().any(|w| !w.is_finite()) {
            return bad("a weight is not finite".into());
        }
        Ok(Filters {
            scale,
            blur,
            stage,
            base,
            layout,
            patch,
            weights,
        })
    }

    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// Number of filters (keys times phases).
    pub fn len(&self) -> usize {
        self.layout.keys() * self.scale * self.scale
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The taps of filter (key, phase).
    pub fn filter(&self, key: usize, phase: usize) -> &[f32] {
        let taps = self.patch * self.patch;
        let i = key * self.scale * self.scale + phase;
        &self.weights[i * taps..(i + 1) * taps]
    }

    /// Checks that this set is for `scale` under `blur` at a stage that
    /// serves `stage` ([`Stage::serves`]).
    pub fn check_for(&self, scale: usize, blur: Blur, stage: Stage) -> Result<()> {
        if self.scale != scale || self.blur != blur || !self.stage.serves(stage) {
            return Err(Error::InvalidArgument(format!(
                "the filter set is for x{} under --blur {} ({}), not x{scale} under --blur {blur} ({})",
                self.scale,
                self.blur,
                self.stage.name(),
                stage.name()
            )));
        }
        Ok(())
    }

    /// `p` (an HR plane, values up to `max`) with every pixel replaced by
    /// its filter's response, clamped to `0..=max`. The keys are hashed on
    /// `guide`: the picture itself, or (`--interp learned`) the LR frame
    /// it was upscaled from, whose pixel `(x / c, y / c)` gives the key of
    /// pixel `(x, y)` (`c` = `p`'s width over `guide`'s).
    pub fn apply(&self, p: &Plane, guide: &Plane, max: f32) -> Plane {
        let keys = self.layout.keys_of(guide, 1.0 / max);
        let mut out = Plane::new(p.width(), p.height());
        self.apply_keys(p, &keys, guide.width(), max, &mut out);
        out
    }

    /// A single-frame set's upscale of the LR plane `p` (values up to
    /// `max`): `apply(&cheap_upscale(p, ..), p, max)`, the cheap upscale
    /// made straight into `buf`, padded by half the patch (a buffer reused from
    /// call to call is neither zeroed nor copied).
    pub fn upscale(&self, p: &Plane, max: f32, buf: &mut Vec<f32>) -> Plane {
        let s = self.scale;
        cheap_upscale_padded(p, s, self.base, self.blur, self.patch / 2, buf);
        let keys = self.layout.keys_of(p, 1.0 / max);
        let mut out = Plane::new(p.width() * s, p.height() * s);
        self.apply_keys_padded(buf, &keys, p.width(), max, &mut out);
        out
    }

    /// [`Filters::apply`] with the keys given (row-major on a grid
    /// `key_width` wide, each key covering `c x c` pixels of `p`), rows in
    /// parallel; each pixel is `dot` of its patch and its filter.
    pub fn apply_keys(&self, p: &Plane, keys: &[u16], key_width: usize, max: f32, out: &mut Plane) {
        if p.width() == 0 || p.height() == 0 {
            return;
        }
        let padded = pad(p, self.patch / 2);
        self.apply_keys_padded(&padded, keys, key_width, max, out);
    }

    /// [`Filters::apply_keys`] on the picture already padded (by
    /// [`pad`] or in its layout: a border of `patch / 2` repeated edge
    /// samples), `out`'s size.
    pub(crate) fn apply_keys_padded(
        &self,
        padded: &[f32],
        keys: &[u16],
        key_width: usize,
        max: f32,
        out: &mut Plane,
    ) {
        let (w, h) = (out.width(), out.height());
        if w == 0 || h == 0 {
            return;
        }
        let c = cell(w, key_width);
        assert!(
            key_width * c >= w && keys.len() >= key_width * h.div_ceil(c),
            "{} keys on a grid {key_width} wide for a {w}x{h} picture",
            keys.len()
        );
        let r = self.patch / 2;
        let pw = w + 2 * r;
        assert_eq!(padded.len(), pw * (h + 2 * r), "a padded {w}x{h} picture");
        let columns: Vec<(u32, u32)> = (0..w)
            .map(|x| ((x / c) as u32, (x % self.scale) as u32))
            .collect();
        let rows = Rows {
            f: self,
            columns: &columns,
            keys,
            key_width,
            cell: c,
            padded,
            pw,
            max,
        };
        let vector = has_fma();
        out.data_mut()
            .par_chunks_mut(w * ROWS)
            .enumerate()
            .for_each(|(i, band)| {
                let y0 = i * ROWS;
                if vector {
                    rows.rows_fma(y0, band)
                } else {
                    for (y, row) in (y0..).zip(band.chunks_exact_mut(w)) {
                        if cfg!(target_arch = "x86_64") {
                            // No fused multiply-add in hardware:
                            // `f32::mul_add` would call the C library's,
                            // many times slower.
                            rows.row_by(y, row, mul_add_f64)
                        } else {
                            rows.row(y, row)
                        }
                    }
                }
            });
    }
}

/// How many rows [`Filters::apply_keys`]'s vector path makes at once: the
/// padded rows their patches share are loaded once for all of them.
const ROWS: usize = 4;

/// What the rows of [`Filters::apply_keys`] read.
struct Rows<'a> {
    f: &'a Filters,
    /// Per column of the picture: its key's column and its phase.
    columns: &'a [(u32, u32)],
    keys: &'a [u16],
    key_width: usize,
    cell: usize,
    padded: &'a [f32],
    pw: usize,
    max: f32,
}

impl Rows<'_> {
    /// The padded rows from row `y`'s patches on, and a function from a
    /// column to its filter.
    #[inline(always)]
    fn of<'s>(&'s self, y: usize) -> (&'s [f32], impl Fn(usize) -> &'s [f32] + 's) {
        let f = self.f;
        let s = f.scale;
        let taps = f.patch * f.patch;
        let krow = &self.keys[(y / self.cell) * self.key_width..][..self.key_width];
        let row_phase = (y % s) * s;
        let filter = move |x: usize| {
            let (kx, px) = self.columns[x];
            let i = (krow[kx as usize] as usize * s * s) + row_phase + px as usize;
            &f.weights[i * taps..(i + 1) * taps]
        };
        (&self.padded[y * self.pw..], filter)
    }

    /// Row `y` into `out`, [`dot`] pixel by pixel.
    fn row(&self, y: usize, out: &mut [f32]) {
        self.row_by(y, out, f32::mul_add)
    }

    /// [`Rows::row`] with the multiply-add `fma` (`fma(a, b, c)` is `a b +
    /// c`).
    #[inline(always)]
    fn row_by(&self, y: usize, out: &mut [f32], fma: impl Fn(f32, f32, f32) -> f32 + Copy) {
        let (win, filter) = self.of(y);
        let k = self.f.patch;
        for (x, o) in out.iter_mut().enumerate() {
            *o = dot(win, self.pw, x, filter(x), k, fma).clamp(0.0, self.max);
        }
    }

    /// Rows `y0..` into `out` (whole rows, at most [`ROWS`]): [`Rows::row`]
    /// in AVX2 with fused multiply-adds, the same bits.
    fn rows_fma(&self, y0: usize, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `rows_fma` runs only where `has_fma` holds.
        unsafe {
            match self.f.patch {
                3 => self.rows_avx2::<3>(y0, out),
                5 => self.rows_avx2::<5>(y0, out),
                7 => self.rows_avx2::<7>(y0, out),
                9 => self.rows_avx2::<9>(y0, out),
                11 => self.rows_avx2::<11>(y0, out),
                13 => self.rows_avx2::<13>(y0, out),
                _ => self.rows_avx2::<15>(y0, out),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        for (y, row) in (y0..).zip(out.chunks_exact_mut(self.columns.len())) {
            self.row(y, row)
        }
    }

    /// [`Rows::rows_fma`] for patch side `K`: [`ROWS`] rows at a time, one
    /// at a time for the rest.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rows_avx2<const K: usize>(&self, y0: usize, out: &mut [f32]) {
        let w = self.columns.len();
        if out.len() == ROWS * w {
            // SAFETY: as this function's.
            unsafe { self.band_avx2::<K, ROWS>(y0, out) }
        } else {
            for (y, row) in (y0..).zip(out.chunks_exact_mut(w)) {
                // SAFETY: as this function's.
                unsafe { self.band_avx2::<K, 1>(y, row) }
            }
        }
    }

    /// Rows `y0..y0 + N` into `out` for patch side `K` (odd, at most 15).
    /// A column's `N` pixels read `K + N - 1` padded rows: each is loaded
    /// once, columns 0..8 in one register and 8..K in another (a single
    /// lane when `K` is 9), and multiplied into every pixel whose patch
    /// holds it, each pixel's sums down its own rows in order as in
    /// [`dot`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn band_avx2<const K: usize, const N: usize>(&self, y0: usize, out: &mut [f32]) {
        use std::arch::x86_64::*;
        debug_assert_eq!(self.f.patch, K);
        let w = self.columns.len();
        assert_eq!(out.len(), N * w);
        let pw = self.pw;
        let win = &self.padded[y0 * pw..];
        let filters: [_; N] = std::array::from_fn(|i| self.of(y0 + i).1);
        // Lane i of a mask of n lanes is set for i < n.
        let mask = |n: usize| {
            let i = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), i)
        };
        let (lo_mask, hi_mask) = (mask(K.min(8)), mask(K.saturating_sub(8)));
        let (zero, max) = (_mm_setzero_ps(), _mm_set_ss(self.max));
        for x in 0..w {
            let mut f: [&[f32]; N] = [&[]; N];
            for (f, filter) in f.iter_mut().zip(&filters) {
                *f = filter(x);
            }
            assert!(f.iter().all(|f| f.len() == K * K));
            assert!(win.len() >= (K + N - 2) * pw + x + K);
            let mut lo = [_mm256_setzero_ps(); N];
            let mut hi = [_mm256_setzero_ps(); N];
            let mut last = [_mm_setzero_ps(); N];
            // Columns 0..8, then 8..K: fewer registers live at once.
            for r in 0..K + N - 1 {
                // SAFETY: padded row r's K samples from x are in bounds
                // (the assertion); a masked load reads only its lanes.
                let a = unsafe {
                    let src = win.as_ptr().add(r * pw + x);
                    if K >= 8 {
                        _mm256_loadu_ps(src)
                    } else {
                        _mm256_maskload_ps(src, lo_mask)
                    }
                };
                for i in 0..N {
                    // Padded row r is row r - i of pixel i's patch.
                    if r < i || r - i >= K {
                        continue;
                    }
                    // SAFETY: the filter's row r - i is in bounds (the
                    // assertion); a masked load reads only its lanes.
                    unsafe {
                        let taps = f[i].as_ptr().add((r - i) * K);
                        let t = if K >= 8 {
                            _mm256_loadu_ps(taps)
                        } else {
                            _mm256_maskload_ps(taps, lo_mask)
                        };
                        lo[i] = _mm256_fmadd_ps(a, t, lo[i]);
                    }
                }
            }
            for r in 0..(K > 8) as usize * (K + N - 1) {
                // SAFETY: as above, from column 8.
                unsafe {
                    let src = win.as_ptr().add(r * pw + x + 8);
                    let (b, b1) = if K == 9 {
                        (_mm256_setzero_ps(), _mm_load_ss(src))
                    } else {
                        (_mm256_maskload_ps(src, hi_mask), _mm_setzero_ps())
                    };
                    for i in 0..N {
                        if r < i || r - i >= K {
                            continue;
                        }
                        let taps = f[i].as_ptr().add((r - i) * K + 8);
                        if K == 9 {
                            last[i] = _mm_fmadd_ss(b1, _mm_load_ss(taps), last[i]);
                        } else {
                            hi[i] = _mm256_fmadd_ps(b, _mm256_maskload_ps(taps, hi_mask), hi[i]);
                        }
                    }
                }
            }
            for i in 0..N {
                if K == 9 {
                    hi[i] = _mm256_zextps128_ps256(last[i]);
                }
                let v = _mm256_add_ps(lo[i], hi[i]);
                let s4 = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
                let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
                let s1 = _mm_add_ss(s2, _mm_shuffle_ps::<1>(s2, s2));
                out[i * w + x] = _mm_cvtss_f32(_mm_min_ss(_mm_max_ss(s1, zero), max));
            }
        }
    }
}

/// The filter `f` (`k x k` taps, row-major) on the patch of side `k` at
/// column `x` of the padded rows `win` (row length `pw`): per column of the
/// patch, a sum of multiply-adds `fma(a, b, c) = a b + c` down its rows in
/// order; columns 0..8 and 8..16 (those past `k` zero) added lane by lane
/// into eight, which are summed as a tree, `((0 + 4) + (2 + 6)) + ((1 +
/// 5) + (3 + 7))`. This order is what eight-lane vectors do fastest.
///
/// The multiply-add is fused (`f32::mul_add`, rounded once): in AVX2
/// ([`Rows::row_fma`], the same bits) or the CPU's own off x86-64. An
/// x86-64 CPU without FMA (from before 2013, or a low-power one) uses
/// [`mul_add_f64`] instead: the same but for rare double roundings.
#[inline(always)]
fn dot(
    win: &[f32],
    pw: usize,
    x: usize,
    f: &[f32],
    k: usize,
    fma: impl Fn(f32, f32, f32) -> f32,
) -> f32 {
    let mut acc = [0f32; 16];
    for (r, fr) in f.chunks_exact(k).enumerate() {
        let src = &win[r * pw + x..][..k];
        for ((a, &v), &c) in acc.iter_mut().zip(src).zip(fr) {
            *a = fma(v, c, *a);
        }
    }
    let v: [f32; 8] = std::array::from_fn(|i| acc[i] + acc[i + 8]);
    ((v[0] + v[4]) + (v[2] + v[6])) + ((v[1] + v[5]) + (v[3] + v[7]))
}

/// `a b + c` in `f64`, rounded to `f32`: the product is exact, so this is
/// the fused multiply-add except in the rare cases where rounding the sum
/// to `f64` and then to `f32` differs from rounding it once.
#[inline(always)]
fn mul_add_f64(a: f32, b: f32, c: f32) -> f32 {
    (a as f64 * b as f64 + c as f64) as f32
}

/// How many pixels of a plane `w` wide one key of a grid `key_width`
/// wide covers along each axis.
pub(crate) fn cell(w: usize, key_width: usize) -> usize {
    (w / key_width.max(1)).max(1)
}

/// `p` with a border of `r` repeated edge samples, row-major.
pub(crate) fn pad(p: &Plane, r: usize) -> Vec<f32> {
    let mut out = Vec::new();
    pad_into(p, r, &mut out);
    out
}

/// [`pad`] made in `buf`.
fn pad_into(p: &Plane, r: usize, buf: &mut Vec<f32>) {
    let (w, h) = (p.width(), p.height());
    let pw = w + 2 * r;
    fit_padded(buf, w, h, r);
    let rows = p.data().chunks_exact(w.max(1));
    for (dst, src) in buf.chunks_exact_mut(pw).skip(r).zip(rows) {
        dst[r..r + w].copy_from_slice(src);
    }
    fill_border(buf, w, h, r);
}

/// `buf` made the length of a padded `w x h` picture, border `r`; a
/// buffer of that length already is left as it is (its samples are all
/// written by whoever fills it).
fn fit_padded(buf: &mut Vec<f32>, w: usize, h: usize, r: usize) {
    let n = (w + 2 * r) * (h + 2 * r);
    if buf.len() != n {
        buf.clear();
        buf.resize(n, 0.0);
    }
}

/// [`pad`]'s border filled in around the `w x h` picture already in `buf`.
fn fill_border(buf: &mut [f32], w: usize, h: usize, r: usize) {
    if w == 0 || h == 0 {
        return;
    }
    let pw = w + 2 * r;
    for row in buf.chunks_exact_mut(pw).skip(r).take(h) {
        let (first, last) = (row[r], row[r + w - 1]);
        row[..r].fill(first);
        row[r + w..].fill(last);
    }
    let (top, rest) = buf.split_at_mut(r * pw);
    let first = &rest[..pw];
    top.chunks_exact_mut(pw)
        .for_each(|t| t.copy_from_slice(first));
    let (rest, bottom) = buf.split_at_mut((r + h) * pw);
    let last = &rest[(r + h - 1) * pw..];
    bottom
        .chunks_exact_mut(pw)
        .for_each(|b| b.copy_from_slice(last));
}

/// [`cheap_upscale`] of `p` in [`pad`]'s layout, border `r`, made in
/// `buf` (its old contents all overwritten; a buffer reused from frame to
/// frame is neither zeroed nor copied): the same samples as `pad` of the
/// cheap upscale.
pub(crate) fn cheap_upscale_padded(
    p: &Plane,
    scale: usize,
    base: Method,
    blur: Blur,
    r: usize,
    buf: &mut Vec<f32>,
) {
    if base == Method::Nedi {
        // No strided form: upscaled, then copied.
        return pad_into(&cheap_upscale(p, scale, base, blur), r, buf);
    }
    let (w, h) = (p.width() * scale, p.height() * scale);
    let pw = w + 2 * r;
    fit_padded(buf, w, h, r);
    let inside = &mut buf[r * pw..(r + h) * pw];
    interp::separable::resize_strided(p, scale as f64, (w, h), base, blur.grid(), inside, pw, r);
    fill_border(buf, w, h, r);
}

/// The cheap upscale a set of `base` filters applies to: `base` on the
/// grid of `blur`, not clamped (the filters see what the interpolant
/// gives).
pub fn cheap_upscale(p: &Plane, scale: usize, base: Method, blur: Blur) -> Plane {
    interp::resize_plane(
        p,
        scale,
        p.width() * scale,
        p.height() * scale,
        base,
        blur.grid(),
    )
}

/// `--interp learned`: the current frame's luma upscaled by the set's
/// cheap interpolant on the model's grid, then filtered, the keys hashed
/// on the LR frame (its structure is what is known; hashing it costs
/// `scale^2` times less than hashing the upscale); chroma is Lanczos-3 on
/// the same grid.
pub struct Learned {
    filters: Arc<Filters>,
    time: Duration,
    /// Padded cheap upscales, one per frame in the making, reused.
    padded: Mutex<Vec<Vec<f32>>>,
}

impl Learned {
    pub fn new(filters: Arc<Filters>) -> Self {
        Learned {
            filters,
            time: Duration::ZERO,
            padded: Mutex::default(),
        }
    }

    /// The frame upscaled (see [`Learned`]).
    pub fn upscale(&self, frame: &Frame) -> Frame {
        let f = &*self.filters;
        let s = f.scale;
        let grid: Grid = f.blur.grid();
        let max = frame.format.max_value();
        let sizes = frame.format.plane_sizes(frame.width * s, frame.height * s);
        let planes = frame
            .planes
            .par_iter()
            .zip(sizes)
            .enumerate()
            .map(|(k, (p, (pw, ph)))| {
                if k == 0 {
                    let taken = self.padded.lock().map(|mut v| v.pop());
                    let mut buf = taken.ok().flatten().unwrap_or_default();
                    let out = f.upscale(p, max, &mut buf);
                    if let Ok(mut pool) = self.padded.lock() {
                        pool.push(buf);
                    }
                    out
                } else {
                    interp::separable::resize_clamped(
                        p,
                        s as f64,
                        pw,
                        ph,
                        Method::Lanczos3,
                        grid,
                        Some(max),
                    )
                }
            })
            .collect();
        Frame {
            format: frame.format,
            width: frame.width * s,
            height: frame.height * s,
            planes,
            meta: frame.meta,
        }
    }
}

impl Reconstruct for Learned {
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let t = Instant::now();
        let out = self.upscale(&w.cur);
        self.time += t.elapsed();
        Ok(out)
    }

    fn batch(&self) -> usize {
        crate::strategy::INDEPENDENT_BATCH
    }

    fn reconstruct_all(&mut self, ws: &[Triple]) -> Vec<Result<Frame>> {
        let t = Instant::now();
        let this = &*self;
        let out = ws.par_iter().map(|w| Ok(this.upscale(&w.cur))).collect();
        self.time += t.elapsed();
        out
    }

    fn scale(&self) -> usize {
        self.filters.scale
    }

    fn stage_times(&self) -> StageTimes {
        StageTimes {
            reconstruct: self.time,
            ..StageTimes::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout {
            angles: 4,
            strength: vec![0.02],
            coherence: vec![0.5],
            sigma: 1.0,
        }
    }

    /// A set whose every filter is `taps`.
    fn constant_set(scale: usize, patch: usize, taps: &[f32]) -> Filters {
        let l = layout();
        let weights = taps.repeat(l.keys() * scale * scale);
        Filters::new(
            scale,
            Blur::Bicubic,
            Stage::Interp,
            Method::Bicubic,
            l,
            patch,
            weights,
        )
        .unwrap()
    }

    fn texture(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32, y as f32);
            128.0 + 60.0 * (0.3 * x + 0.2 * y).sin() + 40.0 * (0.05 * x * y).cos()
        })
    }

    #[test]
    fn the_padded_upscale_is_the_upscale_padded() {
        // Made in a buffer of the wrong size and in one reused full of
        // NaN: the same samples as padding the cheap upscale.
        let mut buf = vec![f32::NAN; 7];
        for (w, h, s, base) in [
            (13, 9, 2, Method::Lanczos3),
            (13, 9, 3, Method::Bicubic),
            (1, 1, 2, Method::Lanczos3),
            (5, 4, 4, Method::Bilinear),
            (6, 5, 2, Method::Nedi),
        ] {
            for blur in [Blur::Bicubic, Blur::None] {
                let p = texture(w, h);
                let want = pad(&cheap_upscale(&p, s, base, blur), 4);
                for _ in 0..2 {
                    cheap_upscale_padded(&p, s, base, blur, 4, &mut buf);
                    let same = buf
                        .iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(
                        buf.len() == want.len() && same,
                        "{w}x{h} x{s} {base:?} {blur}"
                    );
                    buf.fill(f32::NAN);
                }
            }
        }
    }

    #[test]
    fn the_identity_filter_returns_the_plane() {
        for patch in [3, 5, 7, 9, 11, 13] {
            let mut taps = vec![0.0; patch * patch];
            taps[patch * patch / 2] = 1.0;
            let set = constant_set(2, patch, &taps);
            let p = texture(21, 14);
            assert_eq!(set.apply(&p, &p, 255.0), p, "patch {patch}");
        }
    }

    #[test]
    fn a_filter_is_its_dot_product_with_clamped_edges() {
        // Each tap weighted by its index: against a direct sum over the
        // clamped neighbourhood, for every patch size's code path.
        for patch in [5, 7, 9, 11, 13] {
            let taps: Vec<f32> = (0..patch * patch)
                .map(|i| (i as f32 - 20.0) * 1e-3)
                .collect();
            let set = constant_set(3, patch, &taps);
            let p = texture(17, 12);
            let got = set.apply(&p, &p, 1e9);
            let r = (patch / 2) as isize;
            for y in 0..12 {
                for x in 0..17 {
                    let mut want = 0.0f64;
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let t = taps[((dy + r) * patch as isize + dx + r) as usize] as f64;
                            want += t * p.get_clamped(x as isize + dx, y as isize + dy) as f64;
                        }
                    }
                    let want = want.clamp(0.0, 1e9);
                    let g = got.get(x, y) as f64;
                    assert!(
                        (g - want).abs() < 1e-3 * want.abs().max(1.0),
                        "{patch} at ({x}, {y}): {g} against {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn phases_and_keys_pick_their_filter() {
        // Filter (key, phase) = identity scaled by phase + 1: each pixel's
        // output tells which phase it used.
        let l = layout();
        let (s, patch) = (2, 3);
        let mut weights = Vec::new();
        for _key in 0..l.keys() {
            for phase in 0..s * s {
                let mut t = vec![0.0; 9];
                t[4] = (phase + 1) as f32;
                weights.extend(t);
            }
        }
        let set = Filters::new(
            s,
            Blur::Bicubic,
            Stage::Interp,
            Method::Bicubic,
            l,
            patch,
            weights,
        )
        .unwrap();
        let p = Plane::filled(6, 4, 1.0);
        let out = set.apply(&p, &p, 255.0);
        for y in 0..4 {
            for x in 0..6 {
                assert_eq!(out.get(x, y), ((y % 2) * 2 + x % 2 + 1) as f32);
            }
        }
        assert_eq!(set.filter(0, 3)[4], 4.0);
    }

    #[test]
    fn the_vector_rows_are_the_portable_ones() {
        // Random taps, keys and pictures (values well beyond the clamp, so
        // both ends are met), every patch side: the AVX2 rows give the
        // portable rows' bits, and the f64 multiply-add of CPUs without
        // FMA is within rounding of them and nearly always equal.
        let vector = has_fma();
        let (mut same, mut all) = (0, 0);
        let mut seed = 0x1234_5678u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let l = layout();
        for patch in [3, 5, 7, 9, 11, 13, 15] {
            for s in [2, 3] {
                let n = l.keys() * s * s * patch * patch;
                let t = (patch * patch) as f32;
                let weights: Vec<f32> = (0..n).map(|_| (rnd() * 4.0 - 1.0) / t).collect();
                let set = Filters::new(
                    s,
                    Blur::Bicubic,
                    Stage::Interp,
                    Method::Bicubic,
                    l.clone(),
                    patch,
                    weights,
                )
                .unwrap();
                let (w, h) = (7 * s + 3, 5 * s);
                let p = Plane::from_fn(w, h, |_, _| rnd() * 400.0 - 50.0);
                let (kw, kh) = (w / s + 1, h / s);
                let keys: Vec<u16> = (0..kw * kh)
                    .map(|_| (rnd() * l.keys() as f32) as u16)
                    .collect();
                let r = patch / 2;
                let padded = pad(&p, r);
                let columns: Vec<(u32, u32)> =
                    (0..w).map(|x| ((x / s) as u32, (x % s) as u32)).collect();
                let rows = Rows {
                    f: &set,
                    columns: &columns,
                    keys: &keys,
                    key_width: kw,
                    cell: s,
                    padded: &padded,
                    pw: w + 2 * r,
                    max: 255.0,
                };
                // The vector rows in bands of ROWS and the rest one by one.
                let mut vectored = vec![0f32; w * h];
                if vector {
                    for (i, band) in vectored.chunks_mut(w * ROWS).enumerate() {
                        rows.rows_fma(i * ROWS, band);
                    }
                }
                let (mut a, mut e) = (vec![0f32; w], vec![0f32; w]);
                let mut inside = 0;
                for y in 0..h {
                    rows.row(y, &mut a);
                    rows.row_by(y, &mut e, mul_add_f64);
                    let b = &vectored[y * w..][..w];
                    for x in 0..w {
                        let at = format!("{patch} x{s} at ({x}, {y})");
                        if vector {
                            assert_eq!(a[x].to_bits(), b[x].to_bits(), "{at}");
                        }
                        assert!((a[x] - e[x]).abs() <= 1e-5 * a[x].abs().max(1.0), "{at}");
                        same += (a[x] == e[x]) as usize;
                        inside += (a[x] > 0.0 && a[x] < 255.0) as usize;
                    }
                    all += w;
                }
                assert!(inside > w * h / 4, "{inside} of {} unclamped", w * h);
            }
        }
        assert!(same * 1000 >= all * 999, "{same} of {all} the same");
    }

    #[test]
    fn bad_sets_are_refused() {
        let l = layout();
        let n = l.keys() * 4 * 9;
        let ok = |patch, len| {
            Filters::new(
                2,
                Blur::Bicubic,
                Stage::Interp,
                Method::Bicubic,
                l.clone(),
                patch,
                vec![0.0; len],
            )
        };
        assert!(ok(3, n).is_ok());
        assert!(ok(3, n - 1).is_err());
        assert!(ok(4, l.keys() * 4 * 16).is_err());
        let mut nan = vec![0.0; n];
        nan[5] = f32::NAN;
        assert!(
            Filters::new(
                2,
                Blur::Bicubic,
                Stage::Interp,
                Method::Bicubic,
                l.clone(),
                3,
                nan
            )
            .is_err()
        );
        let mut bad = l.clone();
        bad.strength = vec![0.5, 0.1];
        assert!(
            Filters::new(
                2,
                Blur::Bicubic,
                Stage::Interp,
                Method::Bicubic,
                bad,
                3,
                vec![0.0; n * 2]
            )
            .is_err()
        );
    }
}
