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
//! - [`format`]: the versioned binary file a filter set is kept in;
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

use std::sync::Arc;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frame::{Frame, Plane};
use crate::interp::{self, Grid, Method};
use crate::observe::Blur;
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

    /// [`Filters::apply`] with the keys given (row-major on a grid
    /// `key_width` wide, each key covering `c x c` pixels of `p`), rows in
    /// parallel. (A second build of the row loop for AVX2, picked at run
    /// time, gave the same bits and no speed: 3.62 s against 3.36 s for
    /// 150 frames at 640x480 x2, so it is not kept.)
    pub fn apply_keys(&self, p: &Plane, keys: &[u16], key_width: usize, max: f32, out: &mut Plane) {
        let (w, h) = (p.width(), p.height());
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
        let padded = pad(p, r);
        let pw = w + 2 * r;
        let columns: Vec<(u32, u32)> = (0..w)
            .map(|x| ((x / c) as u32, (x % self.scale) as u32))
            .collect();
        let rows = Rows {
            f: self,
            columns: &columns,
            keys,
            key_width,
            cell: c,
            padded: &padded,
            pw,
            max,
        };
        out.data_mut()
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(y, row)| rows.row(y, row));
    }
}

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
    /// Row `y` into `out`.
    fn row(&self, y: usize, out: &mut [f32]) {
        let (f, pw) = (self.f, self.pw);
        let s = f.scale;
        let taps = f.patch * f.patch;
        let krow = &self.keys[(y / self.cell) * self.key_width..][..self.key_width];
        let win = &self.padded[y * pw..];
        let row_phase = (y % s) * s;
        let filter = |x: usize| {
            let (kx, px) = self.columns[x];
            let i = (krow[kx as usize] as usize * s * s) + row_phase + px as usize;
            &f.weights[i * taps..(i + 1) * taps]
        };
        for (x, o) in out.iter_mut().enumerate() {
            let taps = filter(x);
            let v = match f.patch {
                5 => dot::<5>(win, pw, x, taps),
                7 => dot::<7>(win, pw, x, taps),
                9 => dot::<9>(win, pw, x, taps),
                11 => dot::<11>(win, pw, x, taps),
                n => dot_any(win, pw, x, taps, n),
            };
            *o = v.clamp(0.0, self.max);
        }
    }
}

/// How many pixels of a plane `w` wide one key of a grid `key_width`
/// wide covers along each axis.
pub(crate) fn cell(w: usize, key_width: usize) -> usize {
    (w / key_width.max(1)).max(1)
}

/// The patch of side `K` at column `x` of the padded rows `win` (row
/// length `pw`) against the filter `f`, row by row into `K` partial sums
/// added in order at the end, as [`dot_any`] does. (Measured slower, at
/// 640x480 x2 with 9 x 9 taps: four pixels at a time, 4.24 s against 3.99
/// for 150 frames, and two sets of partial sums, 5.91 s.)
#[inline(always)]
fn dot<const K: usize>(win: &[f32], pw: usize, x: usize, f: &[f32]) -> f32 {
    let mut acc = [0f32; K];
    for (r, fr) in f.chunks_exact(K).enumerate() {
        let src = &win[r * pw + x..][..K];
        for ((a, &v), &c) in acc.iter_mut().zip(src).zip(fr) {
            *a += v * c;
        }
    }
    acc.iter().sum()
}

/// One pixel of any patch side, in [`dot`]'s order.
fn dot_any(win: &[f32], pw: usize, x: usize, f: &[f32], k: usize) -> f32 {
    let mut acc = [0f32; MAX_PATCH];
    for (r, fr) in f.chunks_exact(k).enumerate() {
        let src = &win[r * pw + x..][..k];
        for ((a, &v), &c) in acc.iter_mut().zip(src).zip(fr) {
            *a += v * c;
        }
    }
    acc[..k].iter().sum()
}

/// `p` with a border of `r` repeated edge samples, row-major.
pub(crate) fn pad(p: &Plane, r: usize) -> Vec<f32> {
    let (w, h) = (p.width(), p.height());
    let mut out = Vec::with_capacity((w + 2 * r) * (h + 2 * r));
    for y in 0..h + 2 * r {
        let row = p.row(y.saturating_sub(r).min(h - 1));
        out.extend(std::iter::repeat_n(row[0], r));
        out.extend_from_slice(row);
        out.extend(std::iter::repeat_n(row[w - 1], r));
    }
    out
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
}

impl Learned {
    pub fn new(filters: Arc<Filters>) -> Self {
        Learned {
            filters,
            time: Duration::ZERO,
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
                    f.apply(&cheap_upscale(p, s, f.base, f.blur), p, max)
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
