//! The one-pass merge: kernel regression of every frame's samples onto the
//! HR grid, as corrections to a base estimate.
//!
//! The base is the current frame interpolated on the model's grid. Each
//! LR sample of each frame is compared with the base where the flow puts
//! it in the current frame (its *residual*, [`residuals`]); the merge
//! then adds to each HR pixel the normalised, kernel-weighted sum of the
//! residuals of the samples near it ([`Merger`]):
//!
//! `z(X) = base(X) + (sum_i w_i r_i + w_p r_p) / (w_0 + sum_i w_i + w_p)`
//!
//! where `w_i` is the sample's kernel weight ([`super::shape`]) times its
//! flow confidence, `r_p` the previous merged frame warped onto this one
//! minus the base (the dynamic prior) with weight `w_p`, and `w_0` a
//! floor that keeps a pixel no sample reaches at the base (on the
//! decimation grid the pixels under the current frame's own samples keep
//! it exactly: [`Merger`]). Regressing
//! residuals rather than values lets the kernels be narrow (they only
//! carry what the base lacks), so the merge is exact where a sample falls
//! on an HR pixel and never further from the base than its samples say.
//!
//! The gather form (each HR pixel looks up the samples near the position
//! the flow gives it in each frame) writes each output once, so rows run
//! in parallel without atomics and the result does not depend on the
//! thread count.

use rayon::prelude::*;

use super::shape::Shapes;
use crate::flow::Flow;
use crate::frame::Plane;
use crate::interp::Grid;
use crate::ops::kernel::keys4;
use crate::ops::local;
use crate::ops::sample::{has_avx2, sample_bilinear};

/// Where LR and HR samples sit relative to each other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    pub scale: usize,
    pub grid: Grid,
}

impl Geometry {
    /// LR coordinate of HR sample `o`.
    #[inline]
    pub fn lr_of_hr(self, o: usize) -> f32 {
        self.grid.centre(o, self.scale as f64) as f32
    }

    /// HR coordinate of LR position `x` (the inverse of [`Self::lr_of_hr`]).
    #[inline]
    pub fn hr_of_lr(self, x: f32) -> f32 {
        let s = self.scale as f32;
        match self.grid {
            Grid::Centred => (x + 0.5) * s - 0.5,
            Grid::Dec => x * s,
        }
    }
}

/// One frame's samples as the merge sees them.
pub struct Source<'a> {
    /// Residuals against the base on the frame's own LR grid ([`residuals`]).
    pub residual: &'a Plane,
    /// Each sample's weight (its flow confidence), on the same grid.
    pub weight: &'a Plane,
    /// Flow from the current frame to this one on the current LR grid.
    pub flow: &'a Flow,
}

/// The previous merged HR plane, with its motion.
pub struct Prior<'a> {
    pub z: &'a Plane,
    /// Flow from the current frame to the previous one (current LR grid).
    pub flow: &'a Flow,
    /// Its confidence on the current LR grid.
    pub confidence: &'a Plane,
    /// The prior's weight at full confidence.
    pub weight: f32,
}

/// `r(j) = y(j) - base(P_j)`: each sample of `y` against the HR base at
/// the HR position `P_j` of the current-frame position `p_j` the flow
/// `to_cur` (this frame -> current, on this frame's grid) gives it, into
/// `out` (the size of `y`). A residual is what the base misses at the
/// sample (aliasing, noise), measured against the plane it corrects:
/// against the current LR frame's own bicubic interpolant instead, the
/// difference between that interpolant and the base (Lanczos-3 under a
/// blur) entered every correction (0.04 to 0.1 dB lower under `bi`, 0.02
/// under `bd`, on the tuning clips). The base is read bilinearly: it is
/// already an interpolant at twice the rate, and reading it bicubically
/// took twice as long (6.7 against 3.2 ms at 640x480, one thread) for no
/// gain (tuning clips `bi` 0.690 dB over
/// Lanczos either way, `dec` 0.458 bilinear against 0.450).
pub fn residuals(y: &Plane, to_cur: &Flow, base: &Plane, g: Geometry, out: &mut Plane) {
    let w = y.width();
    let vector = has_avx2() && base.width() * base.height() > 0;
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(j, row)| {
            let mut i0 = 0;
            #[cfg(target_arch = "x86_64")]
            if vector {
                // SAFETY: the CPU has AVX2.
                i0 = unsafe { residuals_avx2(y, to_cur, base, g, j, row) };
            }
            let (yr, ur, vr) = (y.row(j), to_cur.u.row(j), to_cur.v.row(j));
            for (i, o) in row.iter_mut().enumerate().skip(i0) {
                let (x, y) = (g.hr_of_lr(i as f32 + ur[i]), g.hr_of_lr(j as f32 + vr[i]));
                *o = yr[i] - sample_bilinear(base, x, y);
            }
        });
}

/// [`residuals`] of row `j` eight samples at a time into `row`, in AVX2
/// (the same operations in the same order:
/// `the_residuals_are_the_samples_against_the_bilinear_base`); returns where the portable code takes over (the last
/// `w % 8` samples). 640x480 on one thread (`benches/merge.rs`, fastest of
/// three interleaved runs): 3.4 -> 0.8 ms.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn residuals_avx2(
    y: &Plane,
    to_cur: &Flow,
    base: &Plane,
    g: Geometry,
    j: usize,
    row: &mut [f32],
) -> usize {
    use crate::ops::sample::avx2::{Cells, load};
    use std::arch::x86_64::*;
    let n = row.len() / 8 * 8;
    let (yr, ur, vr) = (y.row(j), to_cur.u.row(j), to_cur.v.row(j));
    let s = _mm256_set1_ps(g.scale as f32);
    let half = _mm256_set1_ps(0.5);
    // `Geometry::hr_of_lr`.
    let hr = |x: __m256| match g.grid {
        Grid::Centred => _mm256_sub_ps(_mm256_mul_ps(_mm256_add_ps(x, half), s), half),
        Grid::Dec => _mm256_mul_ps(x, s),
    };
    let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
    let jf = _mm256_set1_ps(j as f32);
    for i in (0..n).step_by(8) {
        // SAFETY: the caller's CPU has AVX2.
        let (yv, u, v) = unsafe { (load(yr, i), load(ur, i), load(vr, i)) };
        let x = hr(_mm256_add_ps(
            _mm256_add_ps(_mm256_set1_ps(i as f32), lanes),
            u,
        ));
        let yy = hr(_mm256_add_ps(jf, v));
        let sample = Cells::new(base.width(), base.height(), x, yy).sample(base);
        // SAFETY: as the loads.
        unsafe { _mm256_storeu_ps(row[i..].as_mut_ptr(), _mm256_sub_ps(yv, sample)) };
    }
    n
}

/// The merge with its working buffers, kept from one frame to the next
/// (a video's frames have one size, so they are allocated once).
///
/// The work is organised by LR cell: the `scale x scale` HR pixels of LR
/// pixel (i, j) share its footprint and read its flows (the flows are
/// smooth on this scale), and each HR pixel gathers the 2 x 2 samples
/// around its position in each neighbour. The current frame's own samples
/// (the 3 x 3 around the cell) enter with zero residual: the base
/// interpolates them, so they only hold the pixels near them to it. On
/// the decimation grid an own sample *is* the HR pixel it falls on (the
/// model has no blur and no noise), so those pixels keep the base, which
/// equals the sample: merging the neighbours' samples and the prior into
/// them as well only averaged temporal noise and misregistration in
/// (`dec`, mean over bicubic on the decimation grid with the prior at
/// 0.5: +0.54 -> +0.59 dB on the shared clips, +0.42 -> +0.48 on the
/// tuning clips, no clip lower).
/// The previous merged plane is read bicubically where the flow puts the
/// pixel.
///
/// Each source is first copied into a padded table of (residual x weight,
/// weight) pairs with a border of zero-weight samples, and the prior into
/// a copy with a border of repeated edges, so the gathers need no bounds
/// tests: a sample outside the frame weighs nothing, a prior tap outside
/// it reads the edge (a clamp).
#[derive(Default)]
pub struct Merger {
    samples: Vec<Vec<[f32; 2]>>,
    prior: Vec<f32>,
    /// Run the portable code even where the CPU has AVX (tests).
    #[cfg(test)]
    portable: bool,
}

/// Border of the padded sample tables (LR pixels: one before, two after,
/// for the 3 x 3 blocks of [`gather_lanes`]) and of the prior (HR).
const SAMPLE_PAD: usize = 1;
const SAMPLE_PAD_AFTER: usize = 2;
const PRIOR_PAD: usize = 2;

impl Merger {
    /// The merged plane (see the module docs) into `out`, the size of
    /// `base` (`scale` times the LR size); `floor` is the constant weight
    /// that holds a pixel at the base.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        base: &Plane,
        sources: &[Source],
        prior: Option<&Prior>,
        shapes: &Shapes,
        g: Geometry,
        floor: f32,
        out: &mut Plane,
    ) {
        let (hw, hh) = (base.width(), base.height());
        let (lw, lh) = (shapes.width(), shapes.height());
        let s = g.scale;
        debug_assert_eq!((hw, hh), (lw * s, lh * s));
        debug_assert_eq!((out.width(), out.height()), (hw, hh));
        if hw == 0 || hh == 0 {
            return;
        }
        self.samples.resize_with(sources.len(), Vec::new);
        for (table, src) in self.samples.iter_mut().zip(sources) {
            pad_samples(src, table);
        }
        if let Some(p) = prior {
            pad_edges(p.z, PRIOR_PAD, &mut self.prior);
        }
        #[cfg(test)]
        let portable = self.portable;
        #[cfg(not(test))]
        let portable = false;
        let tables: Vec<&[[f32; 2]]> = self.samples.iter().map(|t| t.as_slice()).collect();
        let padded_prior = prior.map(|p| (p, self.prior.as_slice()));
        // The LR offset of each phase from its cell's LR pixel.
        let offs: Vec<f32> = (0..s).map(|p| g.lr_of_hr(p)).collect();
        let phases: Vec<usize> = (0..s * s).collect();
        let groups: Vec<PhaseGroup> = phases
            .chunks(LANES)
            .map(|group| PhaseGroup::new(group, &offs))
            .collect();
        let cells = Cells {
            base,
            sources,
            tables: &tables,
            prior: padded_prior,
            shapes,
            offs: &offs,
            groups: &groups,
            floor,
            pin: g.grid == Grid::Dec,
            avx: has_avx() && !portable,
            avx2: has_avx2() && !portable,
        };
        out.data_mut()
            .par_chunks_mut(hw * s)
            .enumerate()
            .for_each(|(j, rows)| local::with(&ROW_BUFFERS, |buf| cells.row(j, rows, buf)));
    }
}

thread_local! {
    /// Each worker's [`RowBuffers`], kept from frame to frame.
    static ROW_BUFFERS: std::cell::Cell<RowBuffers> = std::cell::Cell::default();
}

/// What one row of cells reads.
struct Cells<'a> {
    base: &'a Plane,
    sources: &'a [Source<'a>],
    tables: &'a [&'a [[f32; 2]]],
    prior: Option<(&'a Prior<'a>, &'a [f32])>,
    shapes: &'a Shapes,
    offs: &'a [f32],
    groups: &'a [PhaseGroup<'a>],
    floor: f32,
    /// Keep phase 0 at the base (the decimation grid).
    pin: bool,
    /// Gather pairs of cells with [`gather_pair_avx`] ([`has_avx`]).
    avx: bool,
    /// Run [`Cells::row`] compiled for AVX2 ([`has_avx2`]).
    avx2: bool,
}

/// Up to [`LANES`] phases merged side by side: their indices
/// (`py * s + px`), offsets (unused lanes repeat the first phase's) and
/// the offsets' least and greatest on each axis (x, x, y, y).
struct PhaseGroup<'a> {
    phases: &'a [usize],
    ox: Lanes,
    oy: Lanes,
    span: (f32, f32, f32, f32),
}

impl<'a> PhaseGroup<'a> {
    fn new(phases: &'a [usize], offs: &[f32]) -> Self {
        let s = offs.len();
        let phase = |l: usize| phases[l.min(phases.len() - 1)];
        let ox: Lanes = std::array::from_fn(|l| offs[phase(l) % s]);
        let oy: Lanes = std::array::from_fn(|l| offs[phase(l) / s]);
        let lo = |v: &Lanes| v.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = |v: &Lanes| v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        PhaseGroup {
            phases,
            ox,
            oy,
            span: (lo(&ox), hi(&ox), lo(&oy), hi(&oy)),
        }
    }
}

/// Phases merged side by side (one SIMD register of `f32`).
const LANES: usize = 4;
type Lanes = [f32; LANES];

/// The per-row working memory of [`Cells::row`].
#[derive(Default)]
struct RowBuffers {
    /// Own-sample weights per phase, `(py * s + px) * width + i`.
    own: Vec<f32>,
    /// The row's footprint coefficients, one array each.
    abc: [Vec<f32>; 3],
    /// The sums of every phase, cell-major within each group of phases:
    /// phase `groups[g].phases[l]` of cell `i` at `(g * width + i) *
    /// LANES + l`, so that a cell's (and a pair's) lanes are added to it
    /// as one vector (phase-major, each lane was added on its own: the
    /// merge without the prior at 640x480 on one thread, fastest of three
    /// interleaved runs, 40.5 -> 38.7 ms on the 2-core AMD EPYC VM).
    num: Vec<f32>,
    den: Vec<f32>,
    /// The prior's tap block per cell, if it reaches the cell.
    prior: Vec<Option<PriorCell>>,
}

/// Where the prior's bicubic taps start for a cell (HR displacement,
/// its floor) and their weights, the same for all the cell's pixels.
#[derive(Clone, Copy)]
struct PriorCell {
    du: f32,
    dv: f32,
    fx: isize,
    fy: isize,
    wx: [f32; 4],
    wy: [f32; 4],
    weight: f32,
}

impl Cells<'_> {
    /// The `scale` HR rows of LR row `j` into `rows`: for each source one
    /// pass over the row's cells, every phase of a cell at once ([`LANES`]
    /// at a time); then per phase one pass for the prior, every quotient
    /// in one pass, and per phase one pass writing its pixels, so that
    /// each loop is short and its cells independent.
    fn row(&self, j: usize, rows: &mut [f32], buf: &mut RowBuffers) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.row_avx2(j, rows, buf) };
        }
        self.row_with::<false>(j, rows, buf)
    }

    /// [`Cells::row`] compiled for AVX2: the same code, so the same bits
    /// (Rust never fuses a multiply and an add on its own), its loops
    /// eight lanes wide, the pair gathers inlined ([`gather_pair_add`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn row_avx2(&self, j: usize, rows: &mut [f32], buf: &mut RowBuffers) {
        self.row_with::<true>(j, rows, buf)
    }

    /// The row; `WIDE` only in the AVX2 build.
    #[inline(always)]
    fn row_with<const WIDE: bool>(&self, j: usize, rows: &mut [f32], buf: &mut RowBuffers) {
        let (lw, lh) = (self.shapes.width(), self.shapes.height());
        let s = self.offs.len();
        let (hw, hh) = (lw * s, lh * s);
        let sf = s as f32;
        let pw = lw + SAMPLE_PAD + SAMPLE_PAD_AFTER;
        let phw = hw + 2 * PRIOR_PAD;
        let qrow = self.shapes.row(j);
        buf.own.resize(s * s * lw, 0.0);
        own_row(self.shapes, j, self.offs, &mut buf.own, &mut buf.abc);
        buf.prior.clear();
        if let Some((p, _)) = self.prior {
            let (fu, fv, conf) = (p.flow.u.row(j), p.flow.v.row(j), p.confidence.row(j));
            buf.prior.extend((0..lw).map(|i| {
                let weight = p.weight * conf[i];
                (weight > 0.0).then(|| {
                    let (du, dv) = (fu[i] * sf, fv[i] * sf);
                    let (fx, fy) = (du.floor(), dv.floor());
                    PriorCell {
                        du,
                        dv,
                        fx: fx as isize,
                        fy: fy as isize,
                        wx: keys4(du - fx),
                        wy: keys4(dv - fy),
                        weight,
                    }
                })
            }));
        }
        // The sums of every phase (see `RowBuffers`): the floor and the
        // own samples, then the sources' samples, all of a cell's phases
        // at once.
        let slots = self.groups.len() * lw * LANES;
        buf.num.clear();
        buf.num.resize(slots, 0.0);
        buf.den.clear();
        buf.den.resize(slots, 0.0);
        for (gi, g) in self.groups.iter().enumerate() {
            let den = &mut buf.den[gi * lw * LANES..(gi + 1) * lw * LANES];
            for (l, &ph) in g.phases.iter().enumerate() {
                let own = &buf.own[ph * lw..(ph + 1) * lw];
                for (d, &o) in den.chunks_exact_mut(LANES).zip(own) {
                    d[l] = self.floor + o;
                }
            }
        }
        let frame = (lw as f32, lh as f32);
        for (gi, g) in self.groups.iter().enumerate() {
            let offsets = (&g.ox, &g.oy);
            let num = &mut buf.num[gi * lw * LANES..(gi + 1) * lw * LANES];
            let den = &mut buf.den[gi * lw * LANES..(gi + 1) * lw * LANES];
            for (src, table) in self.sources.iter().zip(self.tables) {
                let (fu, fv) = (src.flow.u.row(j), src.flow.v.row(j));
                let at = |i: usize| (i as f32 + fu[i], j as f32 + fv[i]);
                // Two cells at a time where both blocks are inside.
                let mut i = 0;
                while i + 1 < lw {
                    let (a, b) = (at(i), at(i + 1));
                    let o = i * LANES;
                    let (n, d) = if let (Some(ba), Some(bb)) =
                        (block_of(a, g.span, frame), block_of(b, g.span, frame))
                    {
                        let q = [qrow[i], qrow[i + 1]];
                        let (blocks, at) = ([ba, bb], [a, b]);
                        #[cfg(target_arch = "x86_64")]
                        if WIDE {
                            let (num, den) = (&mut num[o..o + PAIR], &mut den[o..o + PAIR]);
                            // SAFETY: the AVX2 build runs on a CPU with AVX2.
                            unsafe { gather_pair_add(table, pw, q, at, blocks, offsets, num, den) };
                            i += 2;
                            continue;
                        }
                        match self.avx {
                            // SAFETY: the CPU has AVX.
                            #[cfg(target_arch = "x86_64")]
                            true => unsafe { gather_pair_avx(table, pw, q, at, blocks, offsets) },
                            _ => gather_pair(table, pw, q, at, blocks, offsets),
                        }
                    } else {
                        let ca = gather_lanes(table, pw, qrow[i], a, offsets, g.span, frame);
                        let cb = gather_lanes(table, pw, qrow[i + 1], b, offsets, g.span, frame);
                        let join = |x: Lanes, y: Lanes| {
                            std::array::from_fn(|l| if l < LANES { x[l] } else { y[l - LANES] })
                        };
                        (join(ca.0, cb.0), join(ca.1, cb.1))
                    };
                    add(&mut num[o..o + PAIR], &n);
                    add(&mut den[o..o + PAIR], &d);
                    i += 2;
                }
                if i < lw {
                    let (n, d) = gather_lanes(table, pw, qrow[i], at(i), offsets, g.span, frame);
                    let o = i * LANES;
                    add(&mut num[o..o + LANES], &n);
                    add(&mut den[o..o + LANES], &d);
                }
            }
        }
        // The prior, phase by phase; then every quotient at once, and
        // each phase's pixels.
        let pinned = |ph: usize| ph == 0 && self.pin;
        for (gi, g) in self.groups.iter().enumerate() {
            for (l, &ph) in g.phases.iter().enumerate() {
                let (py, px) = (ph / s, ph % s);
                let yh = j * s + py;
                let brow = self.base.row(yh);
                let slot = |i: usize| (gi * lw + i) * LANES + l;
                if let (Some((_, z)), false) = (self.prior, pinned(ph)) {
                    for (i, cell) in buf.prior.iter().enumerate() {
                        let Some(c) = cell else { continue };
                        let xh = i * s + px;
                        let (x, y) = (xh as f32 + c.du, yh as f32 + c.dv);
                        let inside =
                            x >= -0.5 && y >= -0.5 && x <= hw as f32 - 0.5 && y <= hh as f32 - 0.5;
                        if inside {
                            // Padded coordinates of the top-left tap.
                            let x0 = (xh as isize + c.fx - 1 + PRIOR_PAD as isize) as usize;
                            let y0 = (yh as isize + c.fy - 1 + PRIOR_PAD as isize) as usize;
                            let zp = taps16(z, phw, x0, y0, &c.wx, &c.wy);
                            buf.num[slot(i)] += c.weight * (zp - brow[xh]);
                            buf.den[slot(i)] += c.weight;
                        }
                    }
                }
            }
        }
        // (The unused lanes of a group divide 0 by 0 and are never read.)
        for (n, &d) in buf.num.iter_mut().zip(&buf.den) {
            *n /= d;
        }
        for (gi, g) in self.groups.iter().enumerate() {
            for (l, &ph) in g.phases.iter().enumerate() {
                let (py, px) = (ph / s, ph % s);
                let brow = self.base.row(j * s + py);
                let orow = &mut rows[py * hw..(py + 1) * hw];
                if pinned(ph) {
                    // The own sample itself (see `Merger`).
                    for i in 0..lw {
                        orow[i * s] = brow[i * s];
                    }
                    continue;
                }
                let quotients = buf.num[gi * lw * LANES..(gi + 1) * lw * LANES].chunks_exact(LANES);
                for (i, q) in quotients.enumerate() {
                    let xh = i * s + px;
                    orow[xh] = brow[xh] + q[l];
                }
            }
        }
    }
}

/// `acc[l] += v[l]` for each lane.
#[inline(always)]
fn add(acc: &mut [f32], v: &[f32]) {
    for (a, &v) in acc.iter_mut().zip(v) {
        *a += v;
    }
}

/// `src`'s (residual x weight, weight) pairs with a border of
/// zero-weight samples ([`SAMPLE_PAD`] before, [`SAMPLE_PAD_AFTER`]
/// after), into `table`.
fn pad_samples(src: &Source, table: &mut Vec<[f32; 2]>) {
    let (w, h) = (src.residual.width(), src.residual.height());
    let pw = w + SAMPLE_PAD + SAMPLE_PAD_AFTER;
    // Every entry is written below: the table's memory is kept from frame
    // to frame without zeroing it first.
    table.resize(pw * (h + SAMPLE_PAD + SAMPLE_PAD_AFTER), [0.0; 2]);
    let (top, rest) = table.split_at_mut(SAMPLE_PAD * pw);
    let (inside, bottom) = rest.split_at_mut(h * pw);
    top.fill([0.0; 2]);
    bottom.fill([0.0; 2]);
    // Row by row in parallel (the merge's rows wait for the tables).
    inside.par_chunks_mut(pw).enumerate().for_each(|(y, row)| {
        let (r, c) = (src.residual.row(y), src.weight.row(y));
        let (before, row) = row.split_at_mut(SAMPLE_PAD);
        let (row, after) = row.split_at_mut(w);
        before.fill([0.0; 2]);
        after.fill([0.0; 2]);
        for ((t, &r), &c) in row.iter_mut().zip(r).zip(c) {
            *t = [r * c, c];
        }
    });
}

/// `p` with a border of `pad` repeated edge samples, into `out`.
fn pad_edges(p: &Plane, pad: usize, out: &mut Vec<f32>) {
    let (w, h) = (p.width(), p.height());
    let pw = w + 2 * pad;
    out.clear();
    out.reserve(pw * (h + 2 * pad));
    for y in 0..h + 2 * pad {
        let row = p.row(y.saturating_sub(pad).min(h - 1));
        out.extend(std::iter::repeat_n(row[0], pad));
        out.extend_from_slice(row);
        out.extend(std::iter::repeat_n(row[w - 1], pad));
    }
}

/// The 4 x 4 taps of the row-major plane `d` (row length `w`) from
/// (x0, y0) with weights `wx`, `wy`: the columns' weighted sum first, as
/// one 4-wide operation per row.
#[inline]
fn taps16(d: &[f32], w: usize, x0: usize, y0: usize, wx: &[f32; 4], wy: &[f32; 4]) -> f32 {
    let mut col = [0f32; 4];
    for (k, &wyk) in wy.iter().enumerate() {
        let r = &d[(y0 + k) * w + x0..][..4];
        for (c, &v) in col.iter_mut().zip(r) {
            *c += wyk * v;
        }
    }
    (col[0] * wx[0] + col[1] * wx[1]) + (col[2] * wx[2] + col[3] * wx[3])
}

/// The kernel weight of the current frame's own samples (the 3 x 3
/// around each LR pixel of row `j`, those inside the frame) at each
/// phase's offset, into `own` (`(py * s + px) * width + i`). Per phase
/// each pixel's nine weights are summed in registers in one pass over the
/// row, over the forms split into one array per coefficient (`abc`,
/// scratch) so that the pass vectorises; a sample outside the frame adds
/// +0, which changes no sum (they start at +0 and only add squares).
#[inline(always)]
fn own_row(shapes: &Shapes, j: usize, offs: &[f32], own: &mut [f32], abc: &mut [Vec<f32>; 3]) {
    let (w, h, s) = (shapes.width(), shapes.height(), offs.len());
    if w == 0 {
        return;
    }
    for (k, coef) in abc.iter_mut().enumerate() {
        coef.clear();
        coef.extend(shapes.row(j).iter().map(|q| q[k]));
    }
    let [qa, qb, qc] = &*abc;
    // One sample's weight under the footprint (a, b, c), from its
    // offset's products (dx^2, 2 dx dy, dy^2); +0 where it is not there.
    let weight = |(a, b, c): (f32, f32, f32), (xx, xy, yy): (f32, f32, f32), there: bool| {
        let k = (1.0 - (a * xx + b * xy + c * yy)).max(0.0);
        if there { k * k } else { 0.0 }
    };
    let row_there = |m: i64| (0..h as i64).contains(&(j as i64 + m));
    for (py, &oy) in offs.iter().enumerate() {
        for (px, &ox) in offs.iter().enumerate() {
            let acc = &mut own[(py * s + px) * w..(py * s + px + 1) * w];
            // The nine samples row by row: offset products, whether the
            // row is in the frame, the column offset.
            let terms: [((f32, f32, f32), bool, i64); 9] = std::array::from_fn(|t| {
                let (m, n) = (t as i64 / 3 - 1, t as i64 % 3 - 1);
                let (dx, dy) = (n as f32 - ox, m as f32 - oy);
                ((dx * dx, 2.0 * dx * dy, dy * dy), row_there(m), n)
            });
            // Every column of the inner pixels exists.
            let inner = 1..w.saturating_sub(1).max(1);
            let coefs = qa[inner.clone()]
                .iter()
                .zip(&qb[inner.clone()])
                .zip(&qc[inner.clone()]);
            for (o, ((&a, &b), &c)) in acc[inner].iter_mut().zip(coefs) {
                let mut sum = 0.0;
                for &(p, there, _) in &terms {
                    sum += weight((a, b, c), p, there);
                }
                *o = sum;
            }
            // The ends, without the samples past them.
            for i in [0, w - 1] {
                let mut sum = 0.0;
                for &(p, there, n) in &terms {
                    let column = (0..w as i64).contains(&(i as i64 + n));
                    sum += weight((qa[i], qb[i], qc[i]), p, there && column);
                }
                acc[i] = sum;
            }
        }
    }
}

/// [`gather`] for up to [`LANES`] phases of one cell: the cell's LR pixel
/// lands at `at` in the source, phase `l` at `at + (ox[l], oy[l])` (the
/// offsets' least and greatest on each axis in `span`: x, x, y, y); the
/// sums of the 2 x 2 samples around each phase's position (none for a
/// position more than a pixel outside the `frame` size).
///
/// The phases' offsets span less than a pixel, so their 2 x 2 windows lie
/// in one 3 x 3 block of samples; inside the frame the block is read once
/// and each lane keeps the samples of its own window (those within (-1, 1]
/// of its position on both axes), all lanes in one vector operation.
#[inline]
fn gather_lanes(
    table: &[[f32; 2]],
    pw: usize,
    q: [f32; 3],
    at: (f32, f32),
    (ox, oy): (&Lanes, &Lanes),
    span: (f32, f32, f32, f32),
    (w, h): (f32, f32),
) -> (Lanes, Lanes) {
    let qx: Lanes = std::array::from_fn(|l| at.0 + ox[l]);
    let qy: Lanes = std::array::from_fn(|l| at.1 + oy[l]);
    // The extremes of the lanes' positions, from those of the offsets.
    let (mut num, mut den) = ([0f32; LANES], [0f32; LANES]);
    let Some((bx, by)) = block_of(at, span, (w, h)) else {
        // At the border: each phase on its own.
        for l in 0..LANES {
            if qx[l] > -1.0 && qy[l] > -1.0 && qx[l] < w && qy[l] < h {
                (num[l], den[l]) = gather(table, pw, q, qx[l], qy[l]);
            }
        }
        return (num, den);
    };
    let (qa, qb, qc) = (q[0], 2.0 * q[1], q[2]);
    for r in 0..3 {
        let row = &table[(by + r) * pw + bx..][..3];
        let sy = (by + r) as f32 - 1.0;
        let dy: Lanes = std::array::from_fn(|l| sy - qy[l]);
        // Bitwise `&` of the comparisons keeps the lanes branch-free.
        let row_in: [bool; LANES] = std::array::from_fn(|l| (dy[l] > -1.0) & (dy[l] <= 1.0));
        for (c, cell) in row.iter().enumerate() {
            let sx = (bx + c) as f32 - 1.0;
            let mut k2 = [0f32; LANES];
            for l in 0..LANES {
                let dx = sx - qx[l];
                let t = (qa * dx + qb * dy[l]) * dx + qc * dy[l] * dy[l];
                let keep = (t < 1.0) & (dx > -1.0) & (dx <= 1.0) & row_in[l];
                let k = 1.0 - t;
                k2[l] = if keep { k * k } else { 0.0 };
            }
            for l in 0..LANES {
                num[l] += k2[l] * cell[0];
                den[l] += k2[l] * cell[1];
            }
        }
    }
    (num, den)
}

/// The padded index of the top-left sample of the 3 x 3 block that holds
/// the 2 x 2 windows of every phase of a cell whose LR pixel lands at `at`
/// (the floor of the lowest position, plus the pad of one), or `None` when
/// a phase's position is outside (-1, w) x (-1, h) (the border cells).
#[inline(always)]
fn block_of(
    at: (f32, f32),
    span: (f32, f32, f32, f32),
    (w, h): (f32, f32),
) -> Option<(usize, usize)> {
    let (x_lo, x_hi) = (at.0 + span.0, at.0 + span.1);
    let (y_lo, y_hi) = (at.1 + span.2, at.1 + span.3);
    (x_lo > -1.0 && y_lo > -1.0 && x_hi < w && y_hi < h)
        .then_some(((x_lo + 1.0) as u32 as usize, (y_lo + 1.0) as u32 as usize))
}

/// Lanes of two cells side by side (cell `c` in lanes `c * LANES..`).
const PAIR: usize = 2 * LANES;

/// Whether this CPU runs [`gather_pair_avx`] (x86-64 with AVX); both
/// gathers give the same bits.
fn has_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// [`gather_lanes`] for two cells at once, both inside (their blocks from
/// [`block_of`]): the same sums lane by lane, in the same order. The
/// portable definition of [`gather_pair_avx`].
// The column index also places the sample (`sx`), as in the AVX build.
#[allow(clippy::needless_range_loop)]
fn gather_pair(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    (ox, oy): (&Lanes, &Lanes),
) -> ([f32; PAIR], [f32; PAIR]) {
    let cell = |l: usize| l / LANES;
    let qx: [f32; PAIR] = std::array::from_fn(|l| at[cell(l)].0 + ox[l % LANES]);
    let qy: [f32; PAIR] = std::array::from_fn(|l| at[cell(l)].1 + oy[l % LANES]);
    let qa: [f32; PAIR] = std::array::from_fn(|l| q[cell(l)][0]);
    let qb: [f32; PAIR] = std::array::from_fn(|l| 2.0 * q[cell(l)][1]);
    let qc: [f32; PAIR] = std::array::from_fn(|l| q[cell(l)][2]);
    let (mut num, mut den) = ([0f32; PAIR], [0f32; PAIR]);
    for r in 0..3 {
        let rows = block.map(|(bx, by)| &table[(by + r) * pw + bx..][..3]);
        let sy = block.map(|(_, by)| (by + r) as f32 - 1.0);
        let sy: [f32; PAIR] = std::array::from_fn(|l| sy[cell(l)]);
        let mut dy = [0f32; PAIR];
        let mut row_in = [false; PAIR];
        for l in 0..PAIR {
            dy[l] = sy[l] - qy[l];
            row_in[l] = (dy[l] > -1.0) & (dy[l] <= 1.0);
        }
        for c in 0..3 {
            let sx = block.map(|(bx, _)| (bx + c) as f32 - 1.0);
            let sx: [f32; PAIR] = std::array::from_fn(|l| sx[cell(l)]);
            let rv: [f32; PAIR] = std::array::from_fn(|l| rows[cell(l)][c][0]);
            let wv: [f32; PAIR] = std::array::from_fn(|l| rows[cell(l)][c][1]);
            for l in 0..PAIR {
                let dx = sx[l] - qx[l];
                let t = (qa[l] * dx + qb[l] * dy[l]) * dx + qc[l] * dy[l] * dy[l];
                let keep = (t < 1.0) & (dx > -1.0) & (dx <= 1.0) & row_in[l];
                let k = 1.0 - t;
                let k2 = if keep { k * k } else { 0.0 };
                num[l] += k2 * rv[l];
                den[l] += k2 * wv[l];
            }
        }
    }
    (num, den)
}

/// [`gather_pair`] in AVX: the two cells' eight lanes in one register,
/// the same operations in the same order (no fused multiply-add), so the
/// same bits (`the_avx_pair_gather_is_the_portable_one`). The merge at
/// 640x480, x2, one thread (`benches/merge.rs`, fastest of three runs
/// interleaved with the code before): without the prior 28.5 -> 23.3 ms,
/// with it 44.7 -> 37.3 ms. (The portable pairs compiled for AVX2 stayed in
/// four-lane operations: 28.8 -> 25.9 ms without the prior.) What a
/// column of the blocks gives every row is made once per pair: 30.6 ->
/// 27.9 ms without the prior (AMD EPYC VM, fastest of three interleaved
/// runs).
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn gather_pair_avx(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    offsets: (&Lanes, &Lanes),
) -> ([f32; PAIR], [f32; PAIR]) {
    use std::arch::x86_64::_mm256_storeu_ps;
    // SAFETY: the CPU has AVX.
    let (num, den) = unsafe { gather_pair_sums(table, pw, q, at, block, offsets) };
    let (mut n, mut d) = ([0f32; PAIR], [0f32; PAIR]);
    // SAFETY: eight f32 each, written unaligned.
    unsafe {
        _mm256_storeu_ps(n.as_mut_ptr(), num);
        _mm256_storeu_ps(d.as_mut_ptr(), den);
    }
    (n, d)
}

/// [`gather_pair_avx`] added to the lanes `num` and `den` (eight each) in
/// place, for the AVX2 build of [`Cells::row`], into which it inlines (a
/// function compiled for AVX is a call there: the pair's sums went
/// through memory, and the call saved and restored registers). The same
/// additions in the same order as adding the returned lanes. The sums
/// are [`gather_pair_windows`]' where it applies.
///
/// # Safety
/// The CPU must have AVX2; `num` and `den` hold eight lanes.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn gather_pair_add(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    offsets: (&Lanes, &Lanes),
    num: &mut [f32],
    den: &mut [f32],
) {
    use std::arch::x86_64::*;
    assert!(num.len() >= PAIR && den.len() >= PAIR);
    // SAFETY: the caller's CPU has AVX; eight lanes each, unaligned.
    unsafe {
        let (n, d) = gather_pair_windows(table, pw, q, at, block, offsets)
            .unwrap_or_else(|| gather_pair_sums(table, pw, q, at, block, offsets));
        let (pn, pd) = (num.as_mut_ptr(), den.as_mut_ptr());
        _mm256_storeu_ps(pn, _mm256_add_ps(_mm256_loadu_ps(pn), n));
        _mm256_storeu_ps(pd, _mm256_add_ps(_mm256_loadu_ps(pd), d));
    }
}

/// [`gather_pair_sums`] from each lane's own 2 x 2 window instead of the
/// cells' 3 x 3 blocks: four terms a lane where the block took nine (at
/// zero motion every lane's window is four of its block's nine samples,
/// and the rest only add zeros), each lane's samples loaded and
/// transposed into place.
///
/// The same sums to the bit, where it applies: a lane's window is the
/// samples at the floor of its position and one past it, on each axis;
/// the block's other samples are outside the lane's (-1, 1] (those
/// before the window by their offset, those after it checked, as the
/// offset is rounded), so their terms are +0, and adding +0 changes no
/// sum (a sum that starts at +0 is never -0: the table's values are
/// finite). The window's terms come in the block's order, and each is
/// computed from the same integer sample coordinate by the same
/// operations. `None` (take the blocks) where a window is not inside its
/// cell's block or a sample after it is within reach (positions within
/// an ulp of an integer below one).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn gather_pair_windows(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    offsets: (&Lanes, &Lanes),
) -> Option<(std::arch::x86_64::__m256, std::arch::x86_64::__m256)> {
    use avx_pair::{Pair, add, cells};
    use std::arch::x86_64::*;
    let [(bx0, by0), (bx1, by1)] = block;
    let base = [by0 * pw + bx0, by1 * pw + bx1];
    // The lanes' indices are i32 (the reads are checked).
    if table.len() > i32::MAX as usize {
        return None;
    }
    // SAFETY: the caller's CPU has AVX2; the table's reads are checked.
    unsafe {
        let pair = Pair::new(q, at, offsets);
        let (qx, qy) = (pair.qx, pair.qy);
        let (fx, fy) = (_mm256_floor_ps(qx), _mm256_floor_ps(qy));
        // The blocks' first samples (unpadded) and where each window
        // starts in its block (0 or 1).
        let (bx, by) = (
            cells(bx0 as f32 - 1.0, bx1 as f32 - 1.0),
            cells(by0 as f32 - 1.0, by1 as f32 - 1.0),
        );
        let (wx, wy) = (_mm256_sub_ps(fx, bx), _mm256_sub_ps(fy, by));
        let (zero, one, two) = (
            _mm256_setzero_ps(),
            _mm256_set1_ps(1.0),
            _mm256_set1_ps(2.0),
        );
        let (x1, y1) = (
            _mm256_cmp_ps::<_CMP_EQ_OQ>(wx, one),
            _mm256_cmp_ps::<_CMP_EQ_OQ>(wy, one),
        );
        // Inside the block, and the block's third sample (that of the
        // blocks' code) out of reach where the window starts at its first.
        let axis = |w: __m256, w1: __m256, b: __m256, q: __m256| {
            let inside = _mm256_or_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(w, zero), w1);
            let third = _mm256_sub_ps(_mm256_add_ps(b, two), q);
            let far = _mm256_or_ps(w1, _mm256_cmp_ps::<_CMP_GT_OQ>(third, one));
            _mm256_and_ps(inside, far)
        };
        let ok = _mm256_and_ps(axis(wx, x1, bx, qx), axis(wy, y1, by, qy));
        if _mm256_movemask_ps(ok) != 0xff {
            return None;
        }
        // Each lane's window: its padded index, from its cell's block.
        let index = _mm256_add_epi32(
            _mm256_setr_epi32(
                base[0] as i32,
                base[0] as i32,
                base[0] as i32,
                base[0] as i32,
                base[1] as i32,
                base[1] as i32,
                base[1] as i32,
                base[1] as i32,
            ),
            _mm256_add_epi32(
                _mm256_and_si256(_mm256_castps_si256(y1), _mm256_set1_epi32(pw as i32)),
                _mm256_and_si256(_mm256_castps_si256(x1), _mm256_set1_epi32(1)),
            ),
        );
        let mut at_lane = [0i32; PAIR];
        _mm256_storeu_si256(at_lane.as_mut_ptr().cast(), index);
        // Row `r` of every window: (residual, weight) of its left samples
        // and of its right ones, lane by lane.
        let samples = |r: usize| {
            let lane = |l: usize| {
                let window = &table[at_lane[l] as usize + r * pw..][..2];
                _mm_loadu_ps(window.as_ptr().cast())
            };
            // Lanes k and k + 4: [r_left w_left r_right w_right] each.
            let y = |k: usize| _mm256_setr_m128(lane(k), lane(k + LANES));
            let (y0, y1, y2, y3) = (y(0), y(1), y(2), y(3));
            let (t0, t1) = (_mm256_unpacklo_ps(y0, y1), _mm256_unpackhi_ps(y0, y1));
            let (t2, t3) = (_mm256_unpacklo_ps(y2, y3), _mm256_unpackhi_ps(y2, y3));
            [
                (
                    _mm256_shuffle_ps::<0b01_00_01_00>(t0, t2),
                    _mm256_shuffle_ps::<0b11_10_11_10>(t0, t2),
                ),
                (
                    _mm256_shuffle_ps::<0b01_00_01_00>(t1, t3),
                    _mm256_shuffle_ps::<0b11_10_11_10>(t1, t3),
                ),
            ]
        };
        // As the blocks' columns and rows, from the window's samples.
        let column = |c: f32| pair.column(_mm256_add_ps(fx, _mm256_set1_ps(c)));
        let columns = [column(0.0), column(1.0)];
        let mut sums = (zero, zero);
        for r in 0..2 {
            let row = pair.row(_mm256_add_ps(fy, _mm256_set1_ps(r as f32)));
            for (column, &sample) in columns.iter().zip(&samples(r)) {
                add(column, &row, sample, &mut sums);
            }
        }
        Some(sums)
    }
}

/// [`gather_pair_add`]'s sums as lanes, and whether they came from the
/// windows (tests).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
unsafe fn gather_pair_avx2(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    offsets: (&Lanes, &Lanes),
) -> (([f32; PAIR], [f32; PAIR]), bool) {
    let (mut n, mut d) = ([0f32; PAIR], [0f32; PAIR]);
    // SAFETY: the CPU has AVX2.
    let windowed = unsafe {
        gather_pair_add(table, pw, q, at, block, offsets, &mut n, &mut d);
        gather_pair_windows(table, pw, q, at, block, offsets).is_some()
    };
    ((n, d), windowed)
}

/// The body of [`gather_pair_avx`]: the two cells' sums as vectors.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn gather_pair_sums(
    table: &[[f32; 2]],
    pw: usize,
    q: [[f32; 3]; 2],
    at: [(f32, f32); 2],
    block: [(usize, usize); 2],
    offsets: (&Lanes, &Lanes),
) -> (std::arch::x86_64::__m256, std::arch::x86_64::__m256) {
    use avx_pair::{Pair, add, cells};
    // SAFETY: the caller's CPU has AVX (the table's reads are checked).
    unsafe {
        let [(bx0, by0), (bx1, by1)] = block;
        let pair = Pair::new(q, at, offsets);
        // What a column of the blocks gives every row.
        let column = |c: usize| pair.column(cells((bx0 + c) as f32 - 1.0, (bx1 + c) as f32 - 1.0));
        let columns = [column(0), column(1), column(2)];
        let mut sums = (
            std::arch::x86_64::_mm256_setzero_ps(),
            std::arch::x86_64::_mm256_setzero_ps(),
        );
        for r in 0..3 {
            let (row0, row1) = (
                &table[(by0 + r) * pw + bx0..][..3],
                &table[(by1 + r) * pw + bx1..][..3],
            );
            let row = pair.row(cells((by0 + r) as f32 - 1.0, (by1 + r) as f32 - 1.0));
            for (c, column) in columns.iter().enumerate() {
                let (s0, s1) = (row0[c], row1[c]);
                let sample = (cells(s0[0], s1[0]), cells(s0[1], s1[1]));
                add(column, &row, sample, &mut sums);
            }
        }
        sums
    }
}

/// What the AVX pair gathers ([`gather_pair_sums`],
/// [`gather_pair_windows`]) are made of: two cells' lanes side by side,
/// cell 0's in the low four. Each function must be inlined into code
/// built for AVX.
#[cfg(target_arch = "x86_64")]
mod avx_pair {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// Cell 0's value in the low four lanes, cell 1's in the high four.
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[inline(always)]
    pub unsafe fn cells(a: f32, b: f32) -> __m256 {
        // SAFETY: as the function's.
        unsafe { _mm256_setr_m128(_mm_set1_ps(a), _mm_set1_ps(b)) }
    }

    /// The lanes' positions and their cells' footprints `(a, 2 b, c)`.
    pub struct Pair {
        pub qx: __m256,
        pub qy: __m256,
        qa: __m256,
        qb: __m256,
        qc: __m256,
    }

    /// A sample column as every row uses it: its offset from the lanes,
    /// the offset times `a`, and its half of the window test (the portable
    /// code's `(t < 1) & (dx > -1) & (dx <= 1) & row_in`, the same bits in
    /// another order of `&`).
    #[derive(Clone, Copy)]
    pub struct Column {
        dx: __m256,
        qa_dx: __m256,
        inside: __m256,
    }

    /// A sample row: `b dy`, `c dy^2` and its half of the window test.
    #[derive(Clone, Copy)]
    pub struct Row {
        qb_dy: __m256,
        qc_dy2: __m256,
        inside: __m256,
    }

    /// Whether each lane's offset is in (-1, 1].
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[inline(always)]
    unsafe fn within_one(d: __m256) -> __m256 {
        // SAFETY: as the function's.
        unsafe {
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(d, _mm256_set1_ps(-1.0)),
                _mm256_cmp_ps::<_CMP_LE_OQ>(d, _mm256_set1_ps(1.0)),
            )
        }
    }

    impl Pair {
        /// The lanes of two cells whose LR pixels land at `at`, with
        /// footprints `q` and the phases' offsets.
        ///
        /// # Safety
        /// The CPU must have AVX.
        #[inline(always)]
        pub unsafe fn new(
            q: [[f32; 3]; 2],
            at: [(f32, f32); 2],
            (ox, oy): (&Lanes, &Lanes),
        ) -> Self {
            // SAFETY: as the function's; `Lanes` is four f32, read unaligned.
            unsafe {
                let (ox, oy) = (_mm_loadu_ps(ox.as_ptr()), _mm_loadu_ps(oy.as_ptr()));
                Pair {
                    qx: _mm256_add_ps(cells(at[0].0, at[1].0), _mm256_setr_m128(ox, ox)),
                    qy: _mm256_add_ps(cells(at[0].1, at[1].1), _mm256_setr_m128(oy, oy)),
                    qa: cells(q[0][0], q[1][0]),
                    qb: cells(2.0 * q[0][1], 2.0 * q[1][1]),
                    qc: cells(q[0][2], q[1][2]),
                }
            }
        }

        /// The column of samples at `sx` (each lane's).
        ///
        /// # Safety
        /// The CPU must have AVX.
        #[inline(always)]
        pub unsafe fn column(&self, sx: __m256) -> Column {
            // SAFETY: as the function's.
            unsafe {
                let dx = _mm256_sub_ps(sx, self.qx);
                Column {
                    dx,
                    qa_dx: _mm256_mul_ps(self.qa, dx),
                    inside: within_one(dx),
                }
            }
        }

        /// The row of samples at `sy` (each lane's).
        ///
        /// # Safety
        /// The CPU must have AVX.
        #[inline(always)]
        pub unsafe fn row(&self, sy: __m256) -> Row {
            // SAFETY: as the function's.
            unsafe {
                let dy = _mm256_sub_ps(sy, self.qy);
                Row {
                    qb_dy: _mm256_mul_ps(self.qb, dy),
                    qc_dy2: _mm256_mul_ps(_mm256_mul_ps(self.qc, dy), dy),
                    inside: within_one(dy),
                }
            }
        }
    }

    /// The term of the sample `(r, w)` (each lane's) at `column` and `row`
    /// added to the sums: `k^2 r` and `k^2 w`, `k = 1 - t` where kept and
    /// +0 elsewhere (as the portable select).
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[inline(always)]
    pub unsafe fn add(
        c: &Column,
        r: &Row,
        (rv, wv): (__m256, __m256),
        sums: &mut (__m256, __m256),
    ) {
        // SAFETY: as the function's.
        unsafe {
            let one = _mm256_set1_ps(1.0);
            let t = _mm256_add_ps(
                _mm256_mul_ps(_mm256_add_ps(c.qa_dx, r.qb_dy), c.dx),
                r.qc_dy2,
            );
            let keep = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_LT_OQ>(t, one),
                _mm256_and_ps(c.inside, r.inside),
            );
            let k = _mm256_sub_ps(one, t);
            let k2 = _mm256_and_ps(_mm256_mul_ps(k, k), keep);
            sums.0 = _mm256_add_ps(sums.0, _mm256_mul_ps(k2, rv));
            sums.1 = _mm256_add_ps(sums.1, _mm256_mul_ps(k2, wv));
        }
    }
}

/// The weighted sums (residual, weight) of the 2 x 2 samples of a padded
/// table (row length `pw`) around LR position (qx, qy), which is inside
/// (-1, w) x (-1, h), with the footprint `Q = [[a, b], [b, c]]`.
#[inline]
fn gather(table: &[[f32; 2]], pw: usize, q: [f32; 3], qx: f32, qy: f32) -> (f32, f32) {
    // Truncation of a positive number is its floor; with the pad of one,
    // (x0, y0) is the padded index of the left/top sample.
    let (x0, y0) = ((qx + 1.0) as u32 as usize, (qy + 1.0) as u32 as usize);
    let (tx, ty) = (qx + 1.0 - x0 as f32, qy + 1.0 - y0 as f32);
    // The four samples as lanes: top-left, top-right, bottom-left,
    // bottom-right.
    let (top, bottom) = (
        &table[y0 * pw + x0..][..2],
        &table[(y0 + 1) * pw + x0..][..2],
    );
    let cells = [top[0], top[1], bottom[0], bottom[1]];
    let dx = [-tx, 1.0 - tx, -tx, 1.0 - tx];
    let dy = [-ty, -ty, 1.0 - ty, 1.0 - ty];
    let mut k2 = [0f32; 4];
    for l in 0..4 {
        let t = (q[0] * dx[l] + 2.0 * q[1] * dy[l]) * dx[l] + q[2] * dy[l] * dy[l];
        let k = (1.0 - t).max(0.0);
        k2[l] = k * k;
    }
    let num =
        (k2[0] * cells[0][0] + k2[1] * cells[1][0]) + (k2[2] * cells[2][0] + k2[3] * cells[3][0]);
    let den =
        (k2[0] * cells[0][1] + k2[1] * cells[1][1]) + (k2[2] * cells[2][1] + k2[3] * cells[3][1]);
    (num, den)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cell `c`'s lanes of a pair.
    #[inline(always)]
    fn lanes(v: &[f32; PAIR], c: usize) -> Lanes {
        std::array::from_fn(|l| v[c * LANES + l])
    }

    /// The merge written out pixel by pixel from the module docs: every
    /// sample of every source within reach, the 3 x 3 own samples, and
    /// the prior read by a clamped bicubic sample.
    fn reference(
        base: &Plane,
        sources: &[Source],
        prior: Option<&Prior>,
        shapes: &Shapes,
        g: Geometry,
        floor: f32,
    ) -> Plane {
        let (lw, lh) = (shapes.width(), shapes.height());
        let s = g.scale;
        let k = |q: [f32; 3], dx: f32, dy: f32| {
            let t = q[0] * dx * dx + 2.0 * q[1] * dx * dy + q[2] * dy * dy;
            (1.0 - t).max(0.0).powi(2)
        };
        Plane::from_fn(base.width(), base.height(), |xh, yh| {
            if g.grid == Grid::Dec && xh % s == 0 && yh % s == 0 {
                return base.get(xh, yh);
            }
            let (i, j) = (xh / s, yh / s);
            let (ox, oy) = (g.lr_of_hr(xh % s), g.lr_of_hr(yh % s));
            let q = shapes.at(i, j);
            let (mut num, mut den) = (0f32, floor);
            for m in -1i64..=1 {
                for n in -1i64..=1 {
                    let (x, y) = (i as i64 + n, j as i64 + m);
                    if (0..lw as i64).contains(&x) && (0..lh as i64).contains(&y) {
                        den += k(q, n as f32 - ox, m as f32 - oy);
                    }
                }
            }
            for src in sources {
                let qx = i as f32 + ox + src.flow.u.get(i, j);
                let qy = j as f32 + oy + src.flow.v.get(i, j);
                for y in 0..lh {
                    for x in 0..lw {
                        // The 2 x 2 samples around the position.
                        let (dx, dy) = (x as f32 - qx, y as f32 - qy);
                        if !(dx > -1.0 && dx <= 1.0 && dy > -1.0 && dy <= 1.0) {
                            continue;
                        }
                        let wt = k(q, dx, dy) * src.weight.get(x, y);
                        num += wt * src.residual.get(x, y);
                        den += wt;
                    }
                }
            }
            if let Some(p) = prior {
                let wp = p.weight * p.confidence.get(i, j);
                let (px, py) = (
                    xh as f32 + p.flow.u.get(i, j) * s as f32,
                    yh as f32 + p.flow.v.get(i, j) * s as f32,
                );
                let (w, h) = (base.width() as f32, base.height() as f32);
                if wp > 0.0 && px >= -0.5 && py >= -0.5 && px <= w - 0.5 && py <= h - 0.5 {
                    // Bicubic on the plane extended by its edges.
                    let (fx, fy) = (px.floor(), py.floor());
                    let (wx, wy) = (keys4(px - fx), keys4(py - fy));
                    let mut zp = 0.0;
                    for (b, wyb) in wy.iter().enumerate() {
                        for (a, wxa) in wx.iter().enumerate() {
                            let x = fx as isize + a as isize - 1;
                            let y = fy as isize + b as isize - 1;
                            zp += wyb * wxa * p.z.get_clamped(x, y);
                        }
                    }
                    num += wp * (zp - base.get(xh, yh));
                    den += wp;
                }
            }
            base.get(xh, yh) + num / den
        })
    }

    /// A smooth pseudo-random field (values and flows alike).
    fn field(w: usize, h: usize, seed: f32, amp: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32, y as f32);
            amp * ((0.37 * x + seed).sin() * (0.23 * y - seed).cos()
                + 0.3 * (1.3 * x * y + seed).sin())
        })
    }

    /// Pseudo-random numbers in [0, 1).
    fn lcg(seed: &mut u32) -> f32 {
        *seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (*seed >> 8) as f32 / (1u32 << 24) as f32
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx_pair_gather_is_the_portable_one() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let (w, h) = (12usize, 9usize);
        let pw = w + SAMPLE_PAD + SAMPLE_PAD_AFTER;
        let mut seed = 11;
        let table: Vec<[f32; 2]> = (0..pw * (h + 3))
            .map(|_| [lcg(&mut seed) * 2.0 - 1.0, lcg(&mut seed)])
            .collect();
        let frame = (w as f32, h as f32);
        // How often the AVX2 gather read the lanes' windows, and fell back.
        let (mut windows, mut blocks) = (0, 0);
        let grids = [Grid::Centred, Grid::Dec];
        for (s, grid) in [2usize, 3, 4]
            .into_iter()
            .flat_map(|s| grids.map(|g| (s, g)))
        {
            let g = Geometry { scale: s, grid };
            let offs: Vec<f32> = (0..s).map(|p| g.lr_of_hr(p)).collect();
            let phases: Vec<usize> = (0..s * s).collect();
            for group in phases.chunks(LANES) {
                let pg = PhaseGroup::new(group, &offs);
                let mut tried = 0;
                while tried < 2000 {
                    // Footprints from round to strongly stretched, and
                    // positions anywhere in the frame (sub-pixel).
                    let mut q = || {
                        let (a, c) = (0.3 + 4.0 * lcg(&mut seed), 0.3 + 4.0 * lcg(&mut seed));
                        [a, (lcg(&mut seed) - 0.5) * (a * c).sqrt(), c]
                    };
                    let qs = [q(), q()];
                    // A third of them on quarter pixels, where samples
                    // fall exactly on the windows' edges, and a third an
                    // ulp below an integer (or just below zero), where
                    // rounding brings a third sample within reach.
                    let mode = tried % 3;
                    let mut at = || {
                        let mut v = [lcg(&mut seed) * w as f32, lcg(&mut seed) * h as f32];
                        if mode == 1 {
                            v = v.map(|x| (x * 4.0).floor() / 4.0);
                        } else if mode == 2 {
                            let below = |x: f32| match x.ceil() {
                                0.0 => -1e-8,
                                c => f32::from_bits(c.to_bits() - 1),
                            };
                            v = v.map(|x| if x < 1.5 { below(x - 1.0) } else { below(x) });
                        }
                        (v[0], v[1])
                    };
                    let ats = [at(), at()];
                    let (Some(b0), Some(b1)) = (
                        block_of(ats[0], pg.span, frame),
                        block_of(ats[1], pg.span, frame),
                    ) else {
                        continue;
                    };
                    tried += 1;
                    let offsets = (&pg.ox, &pg.oy);
                    let want = gather_pair(&table, pw, qs, ats, [b0, b1], offsets);
                    // SAFETY: the CPU has AVX (checked above).
                    let got = unsafe { gather_pair_avx(&table, pw, qs, ats, [b0, b1], offsets) };
                    let bits = |v: &[f32; PAIR]| v.map(f32::to_bits);
                    assert_eq!(bits(&got.0), bits(&want.0), "x{s} {qs:?} {ats:?}");
                    assert_eq!(bits(&got.1), bits(&want.1), "x{s} {qs:?} {ats:?}");
                    if std::arch::is_x86_feature_detected!("avx2") {
                        // SAFETY: the CPU has AVX2.
                        let (got, windowed) =
                            unsafe { gather_pair_avx2(&table, pw, qs, ats, [b0, b1], offsets) };
                        *if windowed { &mut windows } else { &mut blocks } += 1;
                        assert_eq!(bits(&got.0), bits(&want.0), "x{s} {qs:?} {ats:?}");
                        assert_eq!(bits(&got.1), bits(&want.1), "x{s} {qs:?} {ats:?}");
                    }
                    // And the portable pair is the single-cell gather.
                    for c in 0..2 {
                        let one = gather_lanes(&table, pw, qs[c], ats[c], offsets, pg.span, frame);
                        assert_eq!(lanes(&want.0, c).map(f32::to_bits), one.0.map(f32::to_bits));
                        assert_eq!(lanes(&want.1, c).map(f32::to_bits), one.1.map(f32::to_bits));
                    }
                }
            }
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(
                windows > 1000 && blocks > 10,
                "{windows} windows, {blocks} blocks"
            );
        }
    }

    #[test]
    fn the_residuals_are_the_samples_against_the_bilinear_base() {
        for (w, h, grid) in [
            (23, 17, Grid::Centred),
            (16, 5, Grid::Dec),
            (7, 3, Grid::Centred),
        ] {
            for s in [2, 3] {
                let g = Geometry { scale: s, grid };
                let base = field(w * s, h * s, 0.3, 50.0);
                let y = field(w, h, 1.7, 40.0);
                // Flows of up to 3 px, on quarter pixels (cells and the
                // plane's edges met exactly) and off them.
                let to_cur = Flow {
                    u: Plane::from_fn(w, h, |x, y| ((x * 7 + y * 3) % 25) as f32 / 4.0 - 3.0),
                    v: field(w, h, 2.9, 3.0),
                };
                let mut got = Plane::new(w, h);
                residuals(&y, &to_cur, &base, g, &mut got);
                for j in 0..h {
                    for i in 0..w {
                        let (x, yy) = (
                            g.hr_of_lr(i as f32 + to_cur.u.get(i, j)),
                            g.hr_of_lr(j as f32 + to_cur.v.get(i, j)),
                        );
                        let want = y.get(i, j) - sample_bilinear(&base, x, yy);
                        assert_eq!(
                            got.get(i, j).to_bits(),
                            want.to_bits(),
                            "{grid:?} x{s} ({i}, {j})"
                        );
                    }
                }
            }
        }
    }

    /// A merge's inputs on an `lw` x `lh` grid at scale `s`: smooth fields
    /// (seeds shifted by `d`), two sources whose flows of up to 3 px take
    /// samples and prior taps out of the frame at the borders, and a
    /// prior plane.
    struct Case {
        base: Plane,
        shapes: Shapes,
        flows: Vec<Flow>,
        res: Vec<Plane>,
        wts: Vec<Plane>,
        z: Plane,
    }

    impl Case {
        fn new(lw: usize, lh: usize, s: usize, d: f32) -> Self {
            let params = super::super::shape::ShapeParams {
                radius: 0.7,
                stretch: 1.5,
                shrink: 1.0,
                strength: 0.05,
            };
            Case {
                base: field(lw * s, lh * s, 0.1 + d, 100.0),
                shapes: Shapes::of(&field(lw, lh, 0.7 + d, 0.3), &params),
                flows: (0..2)
                    .map(|k| Flow {
                        u: field(lw, lh, 1.1 + d + k as f32, 3.0),
                        v: field(lw, lh, 2.3 + d - k as f32, 3.0),
                    })
                    .collect(),
                res: (0..2)
                    .map(|k| field(lw, lh, 3.0 + d + k as f32, 9.0))
                    .collect(),
                wts: (0..2)
                    .map(|k| {
                        let f = field(lw, lh, 5.0 + d + k as f32, 1.0);
                        Plane::from_fn(lw, lh, |x, y| f.get(x, y).abs())
                    })
                    .collect(),
                z: field(lw * s, lh * s, 4.2 + d, 120.0),
            }
        }

        fn sources(&self) -> Vec<Source<'_>> {
            (0..2)
                .map(|k| Source {
                    residual: &self.res[k],
                    weight: &self.wts[k],
                    flow: &self.flows[k],
                })
                .collect()
        }

        /// The prior moved by flow `f`, weighted by `c`.
        fn prior(&self, f: usize, c: usize) -> Prior<'_> {
            Prior {
                z: &self.z,
                flow: &self.flows[f],
                confidence: &self.wts[c],
                weight: 0.5,
            }
        }
    }

    #[test]
    fn the_vector_rows_are_the_portable_ones() {
        // The rows compiled for AVX2 and the AVX pair gathers against the
        // portable code, to the bit: x2 and x3, both grids, with the prior
        // and without, flows that leave the frame.
        let (lw, lh) = (37, 19);
        for (grid, s) in [(Grid::Centred, 2), (Grid::Dec, 2), (Grid::Centred, 3)] {
            let g = Geometry { scale: s, grid };
            let case = Case::new(lw, lh, s, 0.3);
            let (sources, prior) = (case.sources(), case.prior(1, 0));
            for with_prior in [false, true] {
                let run = |portable| {
                    let mut m = Merger {
                        portable,
                        ..Merger::default()
                    };
                    let mut out = Plane::new(lw * s, lh * s);
                    let p = with_prior.then_some(&prior);
                    m.run(&case.base, &sources, p, &case.shapes, g, 0.2, &mut out);
                    out.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                };
                assert_eq!(run(false), run(true), "{grid:?} x{s} prior {with_prior}");
            }
        }
    }

    #[test]
    fn the_padded_merge_is_the_reference() {
        let (lw, lh) = (23, 17);
        for (grid, s) in [(Grid::Centred, 2), (Grid::Dec, 2), (Grid::Centred, 3)] {
            let g = Geometry { scale: s, grid };
            let case = Case::new(lw, lh, s, 0.0);
            let (base, shapes) = (&case.base, &case.shapes);
            let (sources, prior) = (case.sources(), case.prior(0, 1));
            let want = reference(base, &sources, Some(&prior), shapes, g, 0.2);
            let mut got = Plane::new(lw * s, lh * s);
            let mut m = Merger::default();
            // Twice through the same buffers.
            for _ in 0..2 {
                m.run(base, &sources, Some(&prior), shapes, g, 0.2, &mut got);
                for (a, b) in got.data().iter().zip(want.data()) {
                    assert!((a - b).abs() < 1e-3, "{grid:?} x{s}: {a} against {b}");
                }
            }
            let want = reference(base, &sources[..1], None, shapes, g, 0.2);
            m.run(base, &sources[..1], None, shapes, g, 0.2, &mut got);
            for (a, b) in got.data().iter().zip(want.data()) {
                assert!((a - b).abs() < 1e-3, "{grid:?} x{s}: {a} against {b}");
            }
        }
    }

    #[test]
    fn no_samples_keep_the_base() {
        let base = Plane::from_fn(8, 6, |x, y| (x * y) as f32);
        let mut out = Plane::new(8, 6);
        let g = Geometry {
            scale: 2,
            grid: Grid::Dec,
        };
        Merger::default().run(
            &base,
            &[],
            None,
            &Shapes::round(4, 3, 0.7),
            g,
            0.01,
            &mut out,
        );
        assert_eq!(out, base);
    }

    #[test]
    fn a_sample_on_an_own_sample_leaves_it_and_moves_its_neighbours() {
        // One LR sample of residual 10 exactly on HR pixel (2, 2) under
        // dec: that pixel is the current frame's own sample and keeps the
        // base; the pixels beside it move towards the sample.
        let base = Plane::filled(8, 8, 5.0);
        let mut r = Plane::new(4, 4);
        r.set(1, 1, 10.0);
        let weight = Plane::filled(4, 4, 1.0);
        let g = Geometry {
            scale: 2,
            grid: Grid::Dec,
        };
        let still = Flow::zero(4, 4);
        let src = Source {
            residual: &r,
            weight: &weight,
            flow: &still,
        };
        let mut out = Plane::new(8, 8);
        Merger::default().run(
            &base,
            &[src],
            None,
            &Shapes::round(4, 4, 0.7),
            g,
            1e-4,
            &mut out,
        );
        assert_eq!(out.get(2, 2), 5.0);
        assert!(
            out.get(3, 2) > 6.0 && out.get(3, 2) < 15.0,
            "{}",
            out.get(3, 2)
        );
        assert!(
            out.get(2, 3) > 6.0 && out.get(2, 3) < 15.0,
            "{}",
            out.get(2, 3)
        );
        assert_eq!(out.get(6, 6), 5.0);
    }
}
