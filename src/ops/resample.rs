//! Resampling a plane to another size.
//!
//! - [`WeightTable`], [`apply`], [`apply_phased`]: separable resampling by
//!   per-axis weight tables (`f64` weights, normalised, stored as `f32`;
//!   indices clamped, i.e. edge repetition). The interpolators
//!   ([`crate::interp`]) and the observation model ([`crate::observe`])
//!   build their tables from the kernels in [`super::kernel`] and apply
//!   them here; [`WeightTable::transpose`] gives the exact adjoint.
//!   Each band of output rows makes the horizontal rows it reads in a
//!   per-thread buffer and sums them vertically (no intermediate plane);
//!   the sums run eight at a time in AVX2 where the CPU has it, with the
//!   portable code's bits.
//! - [`resize_bilinear`]: resampling to any size by bilinear point
//!   sampling in `f32` ([`super::sample::sample_bilinear`]), for pyramid
//!   levels, flow fields and confidence maps.
//!
//! The two bilinear paths are not interchangeable bit for bit: the table
//! computes `(1 - f) a + f b` with weights from `f64` coordinates
//! (`(o + 0.5) / s - 0.5` for an integer factor `s`), the point sampler
//! `a + f (b - a)` from `f32` coordinates (`(o + 0.5) * n_in / n_out - 0.5`,
//! any ratio, different per axis). Each caller's output is pinned by the
//! golden tests, so both stay.

use rayon::prelude::*;

use super::sample::bilinear_cell;
use crate::frame::{PixelFormat, Plane, pack_codes};

/// For each output coordinate: the clamped input indices and the weights.
#[derive(Clone, Debug)]
pub struct WeightTable {
    /// Taps per output sample.
    pub taps: usize,
    /// `taps` input indices per output sample, clamped to the input.
    pub index: Vec<u32>,
    /// `taps` weights per output sample, summing to one.
    pub weight: Vec<f32>,
    /// Set when every output has the same weights and output `o` starts
    /// at input `stride * o + first` (an integer-factor downscale): the
    /// horizontal pass then runs as contiguous convolutions.
    uniform: Option<Uniform>,
    /// Set when a run of outputs repeats every `period` outputs one input
    /// further on (a transpose's interior): those run phase by phase.
    periodic: Option<Periodic>,
}

/// Outputs `first..end` of a table in which output `o + period` has output
/// `o`'s weights (bit for bit) at indices one greater: for each phase `p`,
/// tap `k` of outputs `first + p + period * j` reads one contiguous run of
/// inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Periodic {
    period: usize,
    first: usize,
    end: usize,
}

/// The shape of a table whose outputs are all alike: output `o`, tap `k`
/// reads input `stride * o + first + k` (clamped).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Uniform {
    stride: usize,
    first: i64,
}

impl WeightTable {
    /// The general table: output `o` is centred at input coordinate
    /// `centre(o)`; its `taps` inputs start at the first one strictly
    /// inside `radius`; weights are `kernel(centre - i)`, normalised to sum
    /// to one; indices are clamped to the input (edge repetition).
    pub fn build(
        n_in: usize,
        n_out: usize,
        taps: usize,
        radius: f64,
        centre: impl Fn(usize) -> f64,
        kernel: impl Fn(f64) -> f64,
    ) -> Self {
        let mut index = Vec::with_capacity(n_out * taps);
        let mut weight = Vec::with_capacity(n_out * taps);
        let last = n_in as i64 - 1;
        let mut ws = vec![0f64; taps];
        let mut lefts = Vec::with_capacity(n_out);
        for o in 0..n_out {
            let c = centre(o);
            let left = (c - radius).floor() as i64 + 1;
            lefts.push(left);
            for (k, w) in ws.iter_mut().enumerate() {
                *w = kernel(c - (left + k as i64) as f64);
            }
            let sum: f64 = ws.iter().sum();
            for (k, w) in ws.iter().enumerate() {
                index.push((left + k as i64).clamp(0, last) as u32);
                weight.push((w / sum) as f32);
            }
        }
        // Alike outputs: the same weights (bit for bit) and a constant step.
        let stride = lefts.get(1).map_or(1, |l| l - lefts[0]);
        let alike = taps > 0
            && stride >= 1
            && lefts
                .iter()
                .enumerate()
                .all(|(o, &l)| l == lefts[0] + stride * o as i64)
            && weight.chunks_exact(taps).all(|w| {
                w.iter()
                    .zip(&weight[..taps])
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            });
        WeightTable {
            taps,
            index,
            weight,
            uniform: alike.then_some(Uniform {
                stride: stride as usize,
                first: lefts.first().copied().unwrap_or(0),
            }),
            periodic: None,
        }
    }

    /// The longest run of outputs that repeats every `period` outputs one
    /// input further on, if it spans more than two periods.
    fn find_periodic(&self, period: usize) -> Option<Periodic> {
        let (n, taps) = (self.len(), self.taps);
        if period == 0 || n <= period || taps == 0 {
            return None;
        }
        // Output o repeats as o + period.
        let repeats = |o: usize| {
            let ((i0, w0), (i1, w1)) = (self.at(o), self.at(o + period));
            i0.iter().zip(i1).all(|(&a, &b)| b == a + 1)
                && w0.iter().zip(w1).all(|(a, b)| a.to_bits() == b.to_bits())
        };
        let (mut best, mut run) = ((0, 0), 0);
        for o in 0..n - period {
            run = if repeats(o) { run + 1 } else { 0 };
            if run > best.1 - best.0 {
                best = (o + 1 - run, o + 1);
            }
        }
        // Every output of first..end is one of the first period's outputs,
        // repeated.
        let (first, end) = (best.0, best.1 + period);
        (best.1 - best.0 > 2 * period).then_some(Periodic { period, first, end })
    }

    /// Number of outputs.
    pub fn len(&self) -> usize {
        self.index.len() / self.taps.max(1)
    }

    /// True if the table has no outputs.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The transpose: applying it computes the adjoint of applying `self`
    /// (`n_in` is the size of `self`'s input). Rows are padded with zero
    /// weights to the longest one.
    pub fn transpose(&self, n_in: usize) -> WeightTable {
        let mut rows: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n_in];
        for o in 0..self.len() {
            let (idx, w) = self.at(o);
            for (&i, &wk) in idx.iter().zip(w) {
                if wk == 0.0 {
                    continue;
                }
                let row = &mut rows[i as usize];
                match row.iter_mut().find(|(j, _)| *j == o as u32) {
                    Some(e) => e.1 += wk,
                    None => row.push((o as u32, wk)),
                }
            }
        }
        let taps = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut index = Vec::with_capacity(n_in * taps);
        let mut weight = Vec::with_capacity(n_in * taps);
        for row in rows {
            let pad = row.first().map_or(0, |e| e.0);
            for k in 0..taps {
                let (i, w) = row.get(k).copied().unwrap_or((pad, 0.0));
                index.push(i);
                weight.push(w);
            }
        }
        let mut t = WeightTable {
            taps,
            index,
            weight,
            uniform: None,
            periodic: None,
        };
        // A downscale by an integer factor transposes to rows that repeat
        // with that factor.
        t.periodic = self.uniform.and_then(|u| t.find_periodic(u.stride));
        t
    }

    /// Input indices and weights of output `o`.
    pub fn at(&self, o: usize) -> (&[u32], &[f32]) {
        let r = o * self.taps..(o + 1) * self.taps;
        (&self.index[r.clone()], &self.weight[r])
    }
}

/// The phases of an integer-factor horizontal upscale: the factor and
/// one [`Phase`] per output phase.
pub type Phases = (usize, Vec<Phase>);

/// One phase of an integer-factor horizontal upscale: output `s*i + p`
/// reads input samples `i + offset ..= i + offset + taps - 1` with
/// `weight` (the table's weights of that phase).
pub struct Phase {
    pub offset: isize,
    pub weight: Vec<f32>,
}

/// Applies separable tables: `out = Ty * src * Tx^T` (rows through `tx`,
/// columns through `ty`), any sizes, in parallel over bands of rows.
pub fn apply(src: &Plane, tx: &WeightTable, ty: &WeightTable) -> Plane {
    apply_phased(src, tx, ty, None, None)
}

/// [`apply`], with the horizontal pass optionally in polyphase form: with an
/// integer factor `s` every output of phase `p` has the same weights, so
/// each phase is a short convolution over contiguous input that the
/// compiler vectorises. `phases` must hold exactly `tx`'s weights (the
/// result is then the same as without them). With `clamp`, every output
/// is clamped to `[0, clamp]` as its row is finished (one pass fewer than
/// clamping afterwards).
pub fn apply_phased(
    src: &Plane,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<&Phases>,
    clamp: Option<f32>,
) -> Plane {
    let mut out = Plane::new(tx.len(), ty.len());
    apply_phased_to(src, tx, ty, phases, clamp, &mut out);
    out
}

/// [`apply_phased`] into `out`, reshaped to `tx.len()` x `ty.len()`: a
/// plane kept from frame to frame, every sample written.
pub fn apply_phased_to(
    src: &Plane,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<&Phases>,
    clamp: Option<f32>,
    out: &mut Plane,
) {
    out.reshape(tx.len(), ty.len());
    apply_phased_into(
        Rows::Plane(src),
        tx,
        ty,
        phases,
        clamp,
        VECTOR,
        Out::plane(out, tx, ty),
    );
}

/// [`apply_phased`] into rows `stride` apart: output row `y` is
/// `out[y * stride + x0..][..tx.len()]`, a plane inside a wider buffer
/// (one with a border, say). Nothing else in `out` is written.
#[allow(clippy::too_many_arguments)]
pub fn apply_phased_strided(
    src: &Plane,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<&Phases>,
    clamp: Option<f32>,
    out: &mut [f32],
    stride: usize,
    x0: usize,
) {
    let out = Out::Samples {
        data: out,
        stride,
        x0,
    };
    apply_phased_into(Rows::Plane(src), tx, ty, phases, clamp, VECTOR, out);
}

/// [`apply_phased`] straight to codes: `out` holds the `tx.len()` x
/// `ty.len()` outputs packed in `format` ([`crate::frame::pack_codes`]),
/// each row packed as soon as its sums are made, so the `f32` outputs never
/// leave the cache. The codes are those of packing [`apply_phased`]'s plane.
pub fn apply_phased_packed(
    src: &Plane,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<&Phases>,
    clamp: Option<f32>,
    format: PixelFormat,
    out: &mut [u8],
) {
    let out = Out::Codes { data: out, format };
    apply_phased_into(Rows::Plane(src), tx, ty, phases, clamp, VECTOR, out);
}

/// How a band hands over output row `i`: `put(i, sums, make)` calls `make`
/// on the row's place (or on `sums`, then packs them).
type Put<'a> = dyn FnMut(usize, &mut Vec<f32>, &mut Make) + 'a;
/// Writes a row of vertical sums.
type Make<'a> = dyn FnMut(&mut [f32]) + 'a;

/// Where the output rows go.
enum Out<'a> {
    /// Row `y` at `data[y * stride + x0..]`.
    Samples {
        data: &'a mut [f32],
        stride: usize,
        x0: usize,
    },
    /// Rows packed one after another as the codes of `format`.
    Codes {
        data: &'a mut [u8],
        format: PixelFormat,
    },
}

impl<'a> Out<'a> {
    /// The rows of `p`, which must be the tables' output size.
    fn plane(p: &'a mut Plane, tx: &WeightTable, ty: &WeightTable) -> Self {
        assert_eq!((p.width(), p.height()), (tx.len(), ty.len()), "output size");
        Out::Samples {
            stride: p.width(),
            data: p.data_mut(),
            x0: 0,
        }
    }
}

/// [`apply`] into `out` (`tx.len()` x `ty.len()`): the same result,
/// without allocating (the solver's steady state).
pub fn apply_into(src: &Plane, tx: &WeightTable, ty: &WeightTable, out: &mut Plane) {
    apply_phased_into(
        Rows::Plane(src),
        tx,
        ty,
        None,
        None,
        VECTOR,
        Out::plane(out, tx, ty),
    );
}

/// The first `n` elements of `v`, which grows to hold them and never
/// shrinks: a buffer whose every element read is written first needs no
/// zeroing (growing writes zeros once; resizing down and up again would
/// write them on every call).
fn room(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

/// Where the horizontal pass reads its input rows.
#[derive(Clone, Copy)]
pub enum Rows<'a> {
    /// The rows of a plane.
    Plane(&'a Plane),
    /// Rows made on demand (a `width` x `height` input whose row `y` the
    /// function writes into its buffer): an input that is itself the
    /// output of a row-wise operator (a warp) is then never stored whole.
    Made {
        width: usize,
        height: usize,
        row: &'a (dyn Fn(usize, &mut [f32]) + Sync),
    },
}

impl Rows<'_> {
    fn size(&self) -> (usize, usize) {
        match *self {
            Rows::Plane(p) => (p.width(), p.height()),
            Rows::Made { width, height, .. } => (width, height),
        }
    }

    /// Row `y`, made in `buf` if it has to be.
    pub fn row<'b>(&'b self, y: usize, buf: &'b mut Vec<f32>) -> &'b [f32] {
        match *self {
            Rows::Plane(p) => p.row(y),
            Rows::Made { width, row, .. } => {
                let buf = room(buf, width);
                row(y, buf);
                buf
            }
        }
    }
}

/// [`apply_into`] on rows from `src` ([`Rows::Made`] lets a row-wise
/// operator feed the horizontal pass directly).
pub fn apply_rows_into(src: Rows, tx: &WeightTable, ty: &WeightTable, out: &mut Plane) {
    apply_phased_into(src, tx, ty, None, None, VECTOR, Out::plane(out, tx, ty));
}

/// Whether the public entry points use the vector sums (where the CPU has
/// them); the tests compare both.
const VECTOR: bool = true;

/// A worker's buffers for one band: its horizontal rows and the
/// horizontal pass's line buffers. Kept per thread, so a video's steady
/// state allocates nothing; every element a band reads it has written.
#[derive(Default)]
struct Scratch {
    /// The band's horizontal rows (input rows `lo..=hi`, output width).
    mid: Vec<f32>,
    /// Which of those rows the band's outputs read.
    read: Vec<bool>,
    /// A made input row.
    line: Vec<f32>,
    /// The edge-padded or phase-split input row.
    split: Vec<f32>,
    /// One phase's outputs.
    acc: Vec<f32>,
    /// An output row's vertical sums.
    sums: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::Cell<Scratch> = std::cell::Cell::default();
}

/// Output rows per band: about eight bands per thread, so the rows a band
/// shares with the next (made twice) stay few, and at least eight rows.
fn band_rows(out_h: usize) -> usize {
    out_h.div_ceil(8 * rayon::current_num_threads()).max(8)
}

/// The input rows a band of outputs reads, by its tables' indices `idx`:
/// `lo..=hi`, returned, and in `read` which of them (`read[i]` for row
/// `lo + i`).
pub(crate) fn band_reads(idx: &[u32], read: &mut Vec<bool>) -> (usize, usize) {
    let lo = idx.iter().copied().min().unwrap_or(0) as usize;
    let hi = idx.iter().copied().max().unwrap_or(0) as usize;
    read.clear();
    read.resize(hi + 1 - lo, false);
    idx.iter().for_each(|&i| read[i as usize - lo] = true);
    (lo, hi)
}

/// Each band of output rows makes the horizontal rows it reads (input
/// rows, each through `tx`), then its vertical sums from them: no
/// intermediate plane, and the result does not depend on the band size
/// (each sample is the same sums in the same order). With `vector` the
/// sums run in AVX2 where the CPU has it (the same bits).
fn apply_phased_into(
    src: Rows,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<&Phases>,
    clamp: Option<f32>,
    vector: bool,
    out: Out,
) {
    let vector = vector && super::sample::has_avx2();
    let (in_w, in_h) = src.size();
    let (out_w, out_h) = (tx.len(), ty.len());
    if out_w == 0 || out_h == 0 {
        return;
    }
    let band = band_rows(out_h);
    // Makes the band of outputs `y0..y0 + n`: its horizontal rows, then
    // each output row `i` through `put(i, sums, make)`, `make` writing the
    // row's vertical sums where it is given (`sums` a buffer for them).
    let each = |y0: usize, n: usize, s: &mut Scratch, put: &mut Put| {
        if in_w == 0 || in_h == 0 {
            (0..n).for_each(|i| put(i, &mut s.sums, &mut |row| row.fill(0.0)));
            return;
        }
        let (lo, hi) = band_reads(&ty.index[y0 * ty.taps..(y0 + n) * ty.taps], &mut s.read);
        let Scratch {
            mid,
            read,
            line,
            split,
            acc,
            sums,
        } = s;
        let mid = room(mid, (hi + 1 - lo) * out_w);
        let pad = tx.taps + 1;
        let split = match (phases, tx.uniform) {
            (Some(&(s, _)), _) => room(split, in_w + 2 * pad + s),
            (None, Some(u)) => room(split, u.stride * (out_w + tx.taps.div_ceil(u.stride) + 1)),
            (None, None) => &mut split[..],
        };
        for ((i, m), _) in mid
            .chunks_exact_mut(out_w)
            .enumerate()
            .zip(read.iter())
            .filter(|(_, r)| **r)
        {
            let line = src.row(lo + i, line);
            match (phases, tx.uniform) {
                (Some(&(s, ref ph)), _) => {
                    let acc = room(acc, out_w.div_ceil(s));
                    horizontal_polyphase(line, s, ph, pad, split, acc, vector, m)
                }
                (None, Some(u)) => horizontal_uniform(line, tx, u, split, vector, m),
                (None, None) => horizontal(line, tx, acc, vector, m),
            }
        }
        for i in 0..n {
            // Output row `y0 + i`: its taps' horizontal rows, weighted.
            let (idx, w) = ty.at(y0 + i);
            let src = |j: usize| &mid[(idx[j] as usize - lo) * out_w..][..out_w];
            put(i, sums, &mut |row| {
                super::taps::weighted_sum_with(row, w, src, clamp, vector)
            });
        }
    };
    // (A row maker that itself ran a parallel loop could start another
    // band on this thread: it gets its own buffers.)
    match out {
        Out::Samples { data, stride, x0 } => {
            assert!(
                x0 + out_w <= stride && data.len() >= (out_h - 1) * stride + x0 + out_w,
                "{out_w}x{out_h} outputs from {x0} in rows {stride} apart in {}",
                data.len()
            );
            let data = &mut data[..(out_h - 1) * stride + x0 + out_w];
            data.par_chunks_mut(stride * band)
                .enumerate()
                .for_each(|(b, rows)| {
                    let n = (rows.len() + stride - x0 - out_w) / stride;
                    let mut put = |i: usize, _: &mut Vec<f32>, make: &mut Make| {
                        make(&mut rows[i * stride + x0..][..out_w])
                    };
                    super::local::with(&SCRATCH, |s| each(b * band, n, s, &mut put))
                });
        }
        Out::Codes { data, format } => {
            let row = out_w * format.bytes_per_sample();
            assert_eq!(data.len(), row * out_h, "{out_w}x{out_h} codes");
            data.par_chunks_mut(row * band)
                .enumerate()
                .for_each(|(b, rows)| {
                    let n = rows.len() / row;
                    let mut put = |i: usize, sums: &mut Vec<f32>, make: &mut Make| {
                        // (The sums of a row in the cache, packed at once.)
                        let sums = room(sums, out_w);
                        make(sums);
                        pack_codes(sums, format, &mut rows[i * row..][..row])
                    };
                    super::local::with(&SCRATCH, |s| each(b * band, n, s, &mut put))
                });
        }
    }
}

/// `row[o] = sum_k w_k * line[idx_k]` for every output column; a
/// periodic run of outputs phase by phase (`acc` holds one phase), the
/// same sums in the same order.
fn horizontal(line: &[f32], tx: &WeightTable, acc: &mut Vec<f32>, vector: bool, row: &mut [f32]) {
    let Some(per) = tx.periodic else {
        return gather(line, tx, 0, row);
    };
    let (head, rest) = row.split_at_mut(per.first);
    let (run, tail) = rest.split_at_mut(per.end - per.first);
    gather(line, tx, 0, head);
    gather(line, tx, per.end, tail);
    let s = per.period;
    if s == 2 && run.len() >= 2 {
        // Both phases, then interleaved at once (whole pairs through
        // `chunks_exact_mut`, which vectorises; a strided store does not).
        let outs = run.len().div_ceil(2);
        let acc = room(acc, 2 * outs);
        let (even, odd) = acc.split_at_mut(outs);
        let odd = &mut odd[..run.len() / 2];
        for (p, acc) in [(0, even), (1, odd)] {
            let (idx, w) = tx.at(per.first + p);
            let n = acc.len();
            let src = |k: usize| &line[idx[k] as usize..][..n];
            super::taps::weighted_sum_with(acc, w, src, None, vector);
        }
        let (even, odd) = acc.split_at(outs);
        let mut pairs = run.chunks_exact_mut(2);
        for ((pair, &a), &b) in pairs.by_ref().zip(even).zip(odd) {
            pair[0] = a;
            pair[1] = b;
        }
        if let [last] = pairs.into_remainder() {
            *last = even[outs - 1];
        }
        return;
    }
    for p in 0..s.min(run.len()) {
        let outs = (run.len() - p).div_ceil(s);
        let (idx, w) = tx.at(per.first + p);
        let acc = room(acc, outs);
        let src = |k: usize| &line[idx[k] as usize..][..outs];
        super::taps::weighted_sum_with(acc, w, src, None, vector);
        for (o, &a) in run[p..].iter_mut().step_by(s).zip(acc.iter()) {
            *o = a;
        }
    }
}

/// [`horizontal`]'s sums for outputs `from..from + row.len()`, each
/// gathered through its indices.
fn gather(line: &[f32], tx: &WeightTable, from: usize, row: &mut [f32]) {
    let taps = tx.taps;
    let r = from * taps..(from + row.len()) * taps;
    for ((o, idx), w) in row
        .iter_mut()
        .zip(tx.index[r.clone()].chunks_exact(taps))
        .zip(tx.weight[r].chunks_exact(taps))
    {
        let mut acc = 0f32;
        for (&i, &wk) in idx.iter().zip(w) {
            acc += wk * line[i as usize];
        }
        *o = acc;
    }
}

/// The same sums as [`horizontal`] for a table of alike outputs: the
/// clamped line is split into `stride` phases, so tap `k` of every output
/// is one contiguous slice of a phase, and the row is the weighted sum of
/// those slices ([`super::taps::weighted_sum`]; per output, the taps in
/// the same order).
fn horizontal_uniform(
    line: &[f32],
    tx: &WeightTable,
    u: Uniform,
    phases: &mut [f32],
    vector: bool,
    row: &mut [f32],
) {
    let s = u.stride;
    let len = phases.len() / s;
    let last = line.len() as i64 - 1;
    for (p, ph) in phases.chunks_exact_mut(len).enumerate() {
        // Sample j of phase p is input first + s * j + p, clamped: the
        // inputs before the line repeat its first sample, those after it
        // its last, and the rest are every s-th from the first in it.
        let start = u.first + p as i64;
        let si = s as i64;
        let j0 = if start >= 0 {
            0
        } else {
            (-start + si - 1) / si
        };
        let j0 = (j0 as usize).min(len);
        // One past the last j with start + s * j <= last.
        let j1 = if last >= start {
            ((last - start) / si + 1) as usize
        } else {
            0
        };
        let j1 = j1.clamp(j0, len);
        let (before, rest) = ph.split_at_mut(j0);
        let (mid, after) = rest.split_at_mut(j1 - j0);
        before.fill(line[0]);
        if !mid.is_empty() {
            let from = (start + si * j0 as i64) as usize;
            every_nth(&line[from..], s, mid);
        }
        after.fill(line[line.len() - 1]);
    }
    let src = |k: usize| &phases[(k % s) * len + k / s..(k % s + 1) * len];
    super::taps::weighted_sum_with(row, &tx.weight[..tx.taps], src, None, vector);
}

/// `out[j] = src[s * j]` for every `j` of `out` (`src` holds them). At
/// `s = 2` the whole pairs go through `chunks_exact`, which the compiler
/// turns into vector shuffles; a strided iterator copies one element at a
/// time.
fn every_nth(src: &[f32], s: usize, out: &mut [f32]) {
    let done = if s == 2 {
        let pairs = out.len().min(src.len() / 2);
        for (v, pair) in out[..pairs].iter_mut().zip(src.chunks_exact(2)) {
            *v = pair[0];
        }
        pairs
    } else {
        0
    };
    for (v, &x) in out[done..]
        .iter_mut()
        .zip(src[s * done..].iter().step_by(s))
    {
        *v = x;
    }
}

/// The same sums as [`horizontal`], phase by phase over an edge-padded copy
/// of the line (padding by repetition is the table's index clamping); in
/// AVX2 at x2 with `vector` (which the caller sets only where the CPU has
/// it).
#[allow(clippy::too_many_arguments)]
fn horizontal_polyphase(
    line: &[f32],
    s: usize,
    phases: &[Phase],
    pad: usize,
    padded: &mut [f32],
    acc: &mut [f32],
    vector: bool,
    row: &mut [f32],
) {
    let n = line.len();
    let (first, last) = (line[0], line[n - 1]);
    padded[..pad].fill(first);
    padded[pad..pad + n].copy_from_slice(line);
    padded[pad + n..].fill(last);
    #[cfg(target_arch = "x86_64")]
    let done = match phases {
        [p0, p1] if vector => {
            // SAFETY: the caller checked the CPU has AVX2.
            unsafe { avx2::horizontal_x2(padded, pad, p0, p1, row) }
        }
        _ => 0,
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = vector;
        0
    };
    let count = row.len().div_ceil(s);
    for (p, ph) in phases.iter().enumerate() {
        // A row shorter than the factor (the chroma of a 1-wide 4:2:0
        // frame at x4) has no output at all in its last phases.
        let outs = row.len().saturating_sub(p).div_ceil(s).min(count);
        let acc = &mut acc[..outs];
        let base = (pad as isize + ph.offset) as usize;
        let src = |k: usize| &padded[base + k + done..base + k + outs];
        super::taps::weighted_sum_with(&mut acc[done..], &ph.weight, src, None, vector);
        for (i, &a) in acc.iter().enumerate().skip(done) {
            row[i * s + p] = a;
        }
    }
}

/// The polyphase sums in AVX2, eight outputs per vector:
/// separate multiplies and adds in the portable code's order, so the
/// same bits (`vector_passes_are_the_portable_ones`).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Phase;
    use crate::ops::taps::madd;

    /// Eight sums `out[j] = sum_k w_k * p[k + j]`, from zero: `N` taps,
    /// or all of `w` for `N` 0.
    ///
    /// # Safety
    /// The CPU must have AVX2 and `p` must be valid for `w.len() + 7`
    /// reads.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn phase8<const N: usize>(p: *const f32, w: &[__m256]) -> __m256 {
        let w = &w[..if N == 0 { w.len() } else { N }];
        let mut acc = _mm256_setzero_ps();
        for (k, &wk) in w.iter().enumerate() {
            // SAFETY: k + 8 <= w.len() + 7 reads.
            acc = madd(acc, wk, unsafe { _mm256_loadu_ps(p.add(k)) });
        }
        acc
    }

    /// The x2 polyphase outputs `row[..2m]` for the largest `m`, a multiple
    /// of eight, whose reads fall in `padded`; returns `m` (the outputs of
    /// each phase done).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn horizontal_x2(
        padded: &[f32],
        pad: usize,
        p0: &Phase,
        p1: &Phase,
        row: &mut [f32],
    ) -> usize {
        const MAX: usize = 16;
        let taps = p0.weight.len();
        if taps > MAX || p1.weight.len() != taps {
            return 0;
        }
        let base = |p: &Phase| (pad as isize + p.offset) as usize;
        let (b0, b1) = (base(p0), base(p1));
        // Phase outputs i < m read up to padded[b + taps - 1 + m - 1].
        let reach = b0.max(b1) + taps;
        let by_len = padded.len().saturating_sub(reach) + 1;
        let m = (row.len() / 2).min(by_len) / 8 * 8;
        let mut w0 = [_mm256_setzero_ps(); MAX];
        let mut w1 = [_mm256_setzero_ps(); MAX];
        for k in 0..taps {
            w0[k] = _mm256_set1_ps(p0.weight[k]);
            w1[k] = _mm256_set1_ps(p1.weight[k]);
        }
        let (w0, w1) = (&w0[..taps], &w1[..taps]);
        assert!(
            m == 0 || b0.max(b1) + m + taps - 1 <= padded.len(),
            "reads in the line"
        );
        let row = &mut row[..2 * m];
        // SAFETY (each): AVX2 is enabled; the reads of output i < m end at
        // b + i + taps + 6 < padded.len() (checked above).
        match taps {
            4 => unsafe { pairs::<4>(padded, (b0, w0), (b1, w1), row) },
            6 => unsafe { pairs::<6>(padded, (b0, w0), (b1, w1), row) },
            _ => unsafe { pairs::<0>(padded, (b0, w0), (b1, w1), row) },
        }
        m
    }

    /// The two phases' outputs, interleaved into `row`: [`phase8`] with
    /// `N` taps from `padded[b..]` with weights `w`, each.
    ///
    /// # Safety
    /// The CPU must have AVX2, and `padded` must hold the reads of every
    /// output: `b + row.len() / 2 + w.len() - 1` samples for each phase.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn pairs<const N: usize>(
        padded: &[f32],
        (b0, w0): (usize, &[__m256]),
        (b1, w1): (usize, &[__m256]),
        row: &mut [f32],
    ) {
        let (p0, p1) = (
            padded.as_ptr().wrapping_add(b0),
            padded.as_ptr().wrapping_add(b1),
        );
        for (c, out) in row.chunks_exact_mut(16).enumerate() {
            let i = 8 * c;
            // SAFETY: the reads are in `padded` (the caller's promise).
            let (a, b) = unsafe { (phase8::<N>(p0.add(i), w0), phase8::<N>(p1.add(i), w1)) };
            // a0 b0 a1 b1 | a4 b4 a5 b5 and a2 b2 a3 b3 | a6 b6 a7 b7.
            let lo = _mm256_unpacklo_ps(a, b);
            let hi = _mm256_unpackhi_ps(a, b);
            // SAFETY: `out` holds sixteen samples.
            unsafe {
                _mm256_storeu_ps(out.as_mut_ptr(), _mm256_permute2f128_ps(lo, hi, 0x20));
                _mm256_storeu_ps(
                    out.as_mut_ptr().add(8),
                    _mm256_permute2f128_ps(lo, hi, 0x31),
                );
            }
        }
    }
}

/// Resamples to `width` x `height` bilinearly on the centred grid
/// (`f32` coordinates, any size ratio, per axis): the same arithmetic as
/// [`super::sample::sample_bilinear`] at each output centre. Each input
/// row an output row reads is blended along x once, into a plane of
/// `width` columns (`blend_columns`), and the output rows blend those
/// rows along y, contiguous slices that vectorise: per pixel the same
/// `a + fx (b - a)` for the two rows, then `a + fy (b - a)`, so the same
/// bits as sampling pixel by pixel. (Pixel by pixel, each output row
/// blended its two input rows along x again, through per-column indices
/// that do not vectorise: the flow's x2 upsampling in the real-time tier
/// took 5 to 6% of its CPU time.)
pub fn resize_bilinear(p: &Plane, width: usize, height: usize) -> Plane {
    let mut out = Plane::new(0, 0);
    resize_bilinear_into(p, width, height, &mut out);
    out
}

/// [`resize_bilinear`] into `out`, reshaped to `width` x `height`: a plane
/// kept from frame to frame, every sample written; the intermediate rows
/// are this thread's, kept too.
pub fn resize_bilinear_into(p: &Plane, width: usize, height: usize, out: &mut Plane) {
    let (iw, ih) = (p.width(), p.height());
    out.reshape(width, height);
    if iw == 0 || ih == 0 || width == 0 || height == 0 {
        out.data_mut().fill(0.0);
        return;
    }
    // (A resize this thread runs while it waits in this one's parallel
    // loops makes its own buffers.)
    super::local::with(&BILINEAR, |s| bilinear_with(p, out, s));
}

/// The buffers of one [`resize_bilinear_into`]: each axis's cells, which
/// input rows are read, and those rows blended along x.
#[derive(Default)]
struct Bilinear {
    cols: Vec<(usize, usize, f32)>,
    rows: Vec<(usize, usize, f32)>,
    used: Vec<bool>,
    across: Vec<f32>,
}

thread_local! {
    static BILINEAR: std::cell::Cell<Bilinear> = std::cell::Cell::default();
}

/// [`resize_bilinear_into`] of `p` into `out` (already its output size,
/// neither empty) with the buffers `s`.
fn bilinear_with(p: &Plane, out: &mut Plane, s: &mut Bilinear) {
    let (iw, ih) = (p.width(), p.height());
    let (width, height) = (out.width(), out.height());
    cells_into(iw, width, &mut s.cols);
    cells_into(ih, height, &mut s.rows);
    let Bilinear {
        cols,
        rows,
        used,
        across,
    } = s;
    let pattern = Pattern::of(cols, iw);
    used.clear();
    used.resize(ih, false);
    for &(y0, y1, _) in rows.iter() {
        used[y0] = true;
        used[y1] = true;
    }
    // Rows not read are never written, and never read.
    let across = room(across, width * ih);
    let (cols, used) = (&*cols, &*used);
    across
        .par_chunks_mut(width)
        .enumerate()
        .filter(|(y, _)| used[*y])
        .for_each(|(y, row)| blend_columns(p.row(y), cols, pattern, row));
    let across = &*across;
    out.data_mut()
        .par_chunks_mut(width)
        .zip(&*rows)
        .for_each(|(row, &(y0, y1, fy))| {
            let (a, b) = (
                &across[y0 * width..(y0 + 1) * width],
                &across[y1 * width..(y1 + 1) * width],
            );
            for ((o, &a), &b) in row.iter_mut().zip(a).zip(b) {
                *o = a + fy * (b - a);
            }
        });
}

/// [`cells_into`] in a new vector.
#[cfg(test)]
fn cells(n_in: usize, n_out: usize) -> Vec<(usize, usize, f32)> {
    let mut v = Vec::new();
    cells_into(n_in, n_out, &mut v);
    v
}

/// Along one axis of `n_in` samples resampled to `n_out`: each output's
/// two input samples and the fraction between them
/// ([`bilinear_cell`] of its centre), into `v` (its memory kept).
fn cells_into(n_in: usize, n_out: usize, v: &mut Vec<(usize, usize, f32)>) {
    let s = n_in as f32 / n_out as f32;
    v.clear();
    v.extend((0..n_out).map(|o| {
        let (i0, f) = bilinear_cell((o as f32 + 0.5) * s - 0.5, n_in);
        (i0, (i0 + 1).min(n_in - 1), f)
    }));
}

/// The column patterns [`blend_columns`] runs as contiguous loops that
/// vectorise, the two factors the pyramids and flows use most: doubling
/// (output `2k + 1` and `2k + 2` at a quarter and three quarters from
/// input `k` to `k + 1`, the ends on the edge samples) and halving
/// (output `k` halfway from `2k` to `2k + 1`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pattern {
    Doubling,
    Halving,
    Other,
}

impl Pattern {
    /// The pattern of `cols` (of [`cells`]) over `n_in` inputs: each
    /// column checked, so that the loops' bits are the general loop's.
    fn of(cols: &[(usize, usize, f32)], n_in: usize) -> Self {
        let w = cols.len();
        let doubling = w == 2 * n_in
            && n_in >= 2
            && cols[1..w - 1]
                .chunks_exact(2)
                .enumerate()
                .all(|(k, c)| c[0] == (k, k + 1, 0.25) && c[1] == (k, k + 1, 0.75));
        let halving = n_in == 2 * w
            && cols
                .iter()
                .enumerate()
                .all(|(k, &c)| c == (2 * k, 2 * k + 1, 0.5));
        match (doubling, halving) {
            (true, _) => Pattern::Doubling,
            (_, true) => Pattern::Halving,
            _ => Pattern::Other,
        }
    }
}

/// `out[x] = r[x0] + fx (r[x1] - r[x0])` for each column's `(x0, x1, fx)`,
/// the columns' [`Pattern`] in `pattern`.
fn blend_columns(r: &[f32], cols: &[(usize, usize, f32)], pattern: Pattern, out: &mut [f32]) {
    let width = out.len();
    let at = |(x0, x1, fx): (usize, usize, f32)| r[x0] + fx * (r[x1] - r[x0]);
    match pattern {
        Pattern::Doubling => {
            out[0] = at(cols[0]);
            out[width - 1] = at(cols[width - 1]);
            let pairs = out[1..width - 1].chunks_exact_mut(2);
            for ((o, &a), &b) in pairs.zip(r).zip(&r[1..]) {
                let d = b - a;
                o[0] = a + 0.25 * d;
                o[1] = a + 0.75 * d;
            }
        }
        Pattern::Halving => {
            for (o, pair) in out.iter_mut().zip(r.chunks_exact(2)) {
                *o = pair[0] + 0.5 * (pair[1] - pair[0]);
            }
        }
        Pattern::Other => {
            for (o, &c) in out.iter_mut().zip(cols) {
                *o = at(c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::kernel::keys;
    use crate::ops::sample::sample_bilinear;

    #[test]
    fn every_nth_copies_every_nth() {
        for s in 1..5 {
            for n in 0..40 {
                let src: Vec<f32> = (0..n).map(|i| i as f32 * 1.5 - 7.0).collect();
                // Every count that `src` holds, including one ending on
                // its last element (a pair cut short at s = 2).
                let most = if n == 0 { 0 } else { (n - 1) / s + 1 };
                for len in 0..=most {
                    let mut out = vec![f32::NAN; len];
                    every_nth(&src, s, &mut out);
                    let want: Vec<f32> = (0..len).map(|j| src[s * j]).collect();
                    assert_eq!(out, want, "s {s}, {n} inputs, {len} outputs");
                }
            }
        }
    }
    #[test]
    fn resize_bilinear_is_sample_bilinear_at_each_centre() {
        // Doubling and halving (the contiguous loops), either axis alone,
        // other ratios, and the degenerate sizes.
        let sizes = [
            (
                (13, 7),
                vec![(26, 14), (5, 3), (13, 7), (40, 9), (1, 1), (26, 7)],
            ),
            ((14, 8), vec![(7, 4), (7, 16), (28, 4), (2, 2)]),
            ((2, 1), vec![(4, 2), (1, 1)]),
            ((1, 3), vec![(2, 6)]),
        ];
        for ((iw, ih), outs) in sizes {
            let p = Plane::from_fn(iw, ih, |x, y| ((x * 31 + y * 17) % 23) as f32 * 0.37);
            for (w, h) in outs {
                check_resize_bilinear(&p, w, h);
            }
        }
    }

    fn check_resize_bilinear(p: &Plane, w: usize, h: usize) {
        let out = resize_bilinear(p, w, h);
        let (sx, sy) = (p.width() as f32 / w as f32, p.height() as f32 / h as f32);
        for y in 0..h {
            for x in 0..w {
                let want =
                    sample_bilinear(p, (x as f32 + 0.5) * sx - 0.5, (y as f32 + 0.5) * sy - 0.5);
                assert_eq!(
                    out.get(x, y).to_bits(),
                    want.to_bits(),
                    "{w}x{h} at {x},{y}"
                );
            }
        }
    }

    #[test]
    fn doubling_and_halving_take_the_contiguous_loops() {
        for n in [2, 3, 13, 640] {
            assert_eq!(Pattern::of(&cells(n, 2 * n), n), Pattern::Doubling, "{n}");
            assert_eq!(
                Pattern::of(&cells(2 * n, n), 2 * n),
                Pattern::Halving,
                "{n}"
            );
            assert_eq!(Pattern::of(&cells(2 * n + 1, n), 2 * n + 1), Pattern::Other);
        }
        assert_eq!(Pattern::of(&cells(1, 2), 1), Pattern::Other);
    }

    #[test]
    fn transpose_is_the_adjoint() {
        // <T a, b> == <a, T^t b> for a stretched (downscaling) table.
        let t = WeightTable::build(
            11,
            5,
            9,
            4.0,
            |o| (o as f64 + 0.5) * 2.0 - 0.5,
            |d| keys(d / 2.0, -0.5),
        );
        let tt = t.transpose(11);
        let a: Vec<f32> = (0..11).map(|i| (i * i % 7) as f32 - 3.0).collect();
        let b: Vec<f32> = (0..5).map(|i| i as f32 * 0.5 + 1.0).collect();
        let ta: Vec<f32> = (0..5)
            .map(|o| {
                t.at(o)
                    .0
                    .iter()
                    .zip(t.at(o).1)
                    .map(|(&i, &w)| w * a[i as usize])
                    .sum()
            })
            .collect();
        let ttb: Vec<f32> = (0..11)
            .map(|i| {
                tt.at(i)
                    .0
                    .iter()
                    .zip(tt.at(i).1)
                    .map(|(&o, &w)| w * b[o as usize])
                    .sum()
            })
            .collect();
        let lhs: f32 = ta.iter().zip(&b).map(|(x, y)| x * y).sum();
        let rhs: f32 = a.iter().zip(&ttb).map(|(x, y)| x * y).sum();
        assert!((lhs - rhs).abs() < 1e-4, "{lhs} vs {rhs}");
    }

    #[test]
    fn alike_outputs_take_the_contiguous_path_with_the_same_sums() {
        // Downscales by 2 and 3 with a Keys kernel (alike outputs), on a
        // plane whose edges clamp: the contiguous path must give exactly
        // the per-output gather's sums.
        let src = Plane::from_fn(23, 5, |x, y| ((x * 13 + y * 7) % 17) as f32 * 1.3 - 4.0);
        for s in [2usize, 3] {
            let sf = s as f64;
            let n_out = 23 / s;
            let t = WeightTable::build(
                23,
                n_out,
                4 * s + 1,
                2.0 * sf,
                |o| (o as f64 + 0.5) * sf - 0.5,
                |d| keys(d / sf, -0.5),
            );
            assert_eq!(t.uniform.map(|u| u.stride), Some(s));
            let ty = WeightTable::build(5, 5, 1, 0.5, |o| o as f64, |_| 1.0);
            let gather = WeightTable {
                uniform: None,
                ..t.clone()
            };
            let (a, b) = (apply(&src, &t, &ty), apply(&src, &gather, &ty));
            let bits = |p: &Plane| p.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "x{s}");
        }
        // An upscaling table's outputs are not alike.
        let up = WeightTable::build(
            5,
            10,
            4,
            2.0,
            |o| (o as f64 + 0.5) / 2.0 - 0.5,
            |d| keys(d, -0.5),
        );
        assert!(up.uniform.is_none());
    }

    /// A named kernel with its taps and radius.
    type Kernel<'a> = (&'a str, usize, f64, &'a dyn Fn(f64) -> f64);

    #[test]
    fn transposes_run_their_periodic_interior_exactly() {
        // The transposes of integer-factor downscales (the observation
        // models' adjoints: Keys, a Gaussian, a box) give the same bits
        // phase by phase as gathered output by output.
        let src = Plane::from_fn(61, 7, |x, y| ((x * 37 + y * 11) % 23) as f32 * 0.1 - 0.7);
        let bits = |p: &Plane| p.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let ty = WeightTable::build(7, 7, 1, 0.5, |o| o as f64, |_| 1.0);
        for s in [2usize, 3, 4] {
            let sf = s as f64;
            let kernels: [Kernel; 3] = [
                ("keys", 4 * s - 1, 2.0 * sf, &|d| keys(d / sf, -0.5)),
                ("gauss", 7, 3.5, &|d| (-d * d / 2.0).exp()),
                ("box", s + 1, sf / 2.0 + 0.5, &|d| {
                    if d.abs() <= sf / 2.0 { 1.0 } else { 0.0 }
                }),
            ];
            for (name, taps, radius, kernel) in kernels {
                for hr in [s * 3, 40, 61] {
                    let down = WeightTable::build(
                        hr,
                        hr / s,
                        taps,
                        radius,
                        |o| (o as f64 + 0.5) * sf - 0.5,
                        kernel,
                    );
                    let up = down.transpose(hr);
                    let lr = Plane::from_fn(hr / s, 7, |x, y| src.get(x % 61, y));
                    let gathered = WeightTable {
                        periodic: None,
                        ..up.clone()
                    };
                    let (a, b) = (apply(&lr, &up, &ty), apply(&lr, &gathered, &ty));
                    assert_eq!(bits(&a), bits(&b), "{name} x{s}, {hr}");
                    if hr >= 40 {
                        let p = up.periodic.expect("a periodic interior");
                        assert_eq!(p.period, s);
                        assert!(p.end - p.first > hr / 2, "{name} x{s}, {hr}: {p:?}");
                    }
                }
            }
        }
    }

    /// The polyphase form of an integer-factor upscale table, as
    /// `interp::separable` builds it: each phase's weights and first tap
    /// taken from an interior output.
    fn phases_of(t: &WeightTable, s: usize) -> Phases {
        let phases = (0..s)
            .map(|p| {
                let o = (t.len() / s / 2) * s + p;
                let (idx, w) = t.at(o);
                Phase {
                    offset: idx[0] as isize - (o / s) as isize,
                    weight: w.to_vec(),
                }
            })
            .collect();
        (s, phases)
    }

    /// The Lanczos-3 table of an `s`-fold upscale of `n` samples on the
    /// centred grid.
    fn lanczos_up(n: usize, s: usize) -> WeightTable {
        let sf = s as f64;
        WeightTable::build(
            n,
            n * s,
            6,
            3.0,
            |o| (o as f64 + 0.5) / sf - 0.5,
            |d| crate::ops::kernel::lanczos(d, 3.0),
        )
    }

    /// Input rows, tables, phases and clamp of one resampling.
    type Case<'a> = (
        Rows<'a>,
        &'a WeightTable,
        &'a WeightTable,
        Option<&'a Phases>,
        Option<f32>,
    );

    #[test]
    fn vector_passes_are_the_portable_ones() {
        // Upscales (polyphase at x2 and x3, with and without clamping, one
        // plane with values past the clamp and a NaN), an alike-outputs
        // downscale and its transpose, on made rows and on a plane's, at
        // widths with and without a tail: the vector sums give the same
        // bits as the portable ones. Vacuous on a CPU without AVX2.
        let bits = |p: &Plane| p.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for (w, h) in [(77, 41), (64, 16), (9, 5)] {
            let mut src = Plane::from_fn(w, h, |x, y| {
                ((x * 7919 + y * 104_729) % 331) as f32 * 0.93 - 20.0
            });
            src.data_mut()[w + 3] = f32::NAN;
            let made = |y: usize, buf: &mut [f32]| buf.copy_from_slice(src.row(y));
            for s in [2usize, 3] {
                let sf = s as f64;
                let (tx, ty) = (lanczos_up(w, s), lanczos_up(h, s));
                let ph = phases_of(&tx, s);
                let down = |n: usize| {
                    WeightTable::build(
                        n,
                        n / s,
                        4 * s + 1,
                        2.0 * sf,
                        |o| (o as f64 + 0.5) * sf - 0.5,
                        |d| keys(d / sf, -0.5),
                    )
                };
                let (dx, dy) = (down(w), down(h));
                let (dxt, dyt) = (dx.transpose(w), dy.transpose(h));
                let small = Plane::from_fn(w / s, h / s, |x, y| (x * 3 + y * 5) as f32 * 0.7);
                let cases: [Case; 5] = [
                    (Rows::Plane(&src), &tx, &ty, Some(&ph), Some(255.0)),
                    (Rows::Plane(&src), &tx, &ty, Some(&ph), None),
                    (
                        Rows::Made {
                            width: w,
                            height: h,
                            row: &made,
                        },
                        &tx,
                        &ty,
                        None,
                        None,
                    ),
                    (
                        Rows::Made {
                            width: w,
                            height: h,
                            row: &made,
                        },
                        &dx,
                        &dy,
                        None,
                        None,
                    ),
                    (Rows::Plane(&small), &dxt, &dyt, None, Some(100.0)),
                ];
                for (i, &(rows, tx, ty, ph, clamp)) in cases.iter().enumerate() {
                    let run = |vector| {
                        let mut out = Plane::new(tx.len(), ty.len());
                        apply_phased_into(
                            rows,
                            tx,
                            ty,
                            ph,
                            clamp,
                            vector,
                            Out::plane(&mut out, tx, ty),
                        );
                        out
                    };
                    let (v, p) = (run(true), run(false));
                    assert_eq!(bits(&v), bits(&p), "{w}x{h} x{s} case {i}");
                }
            }
        }
    }

    #[test]
    fn polyphase_and_banded_passes_are_the_plain_sums() {
        // Against a per-sample evaluation of Ty * src * Tx^T in the
        // tables' order: the polyphase horizontal pass, the bands and the
        // clamp change nothing.
        let (w, h) = (53, 70);
        let src = Plane::from_fn(w, h, |x, y| ((x * 31 + y * 17) % 97) as f32 * 2.9 - 10.0);
        let (tx, ty) = (lanczos_up(w, 2), lanczos_up(h, 2));
        let out = apply_phased(&src, &tx, &ty, Some(&phases_of(&tx, 2)), Some(255.0));
        for oy in 0..2 * h {
            let (iy, wy) = ty.at(oy);
            for ox in 0..2 * w {
                let (ix, wx) = tx.at(ox);
                let mut v = 0f32;
                for (&r, &a) in iy.iter().zip(wy) {
                    let mut m = 0f32;
                    for (&c, &b) in ix.iter().zip(wx) {
                        m += b * src.get(c as usize, r as usize);
                    }
                    v += a * m;
                }
                assert_eq!(
                    out.get(ox, oy).to_bits(),
                    v.clamp(0.0, 255.0).to_bits(),
                    "{ox},{oy}"
                );
            }
        }
    }

    #[test]
    fn strided_outputs_are_the_plane_in_place() {
        // The plane's rows land `stride` apart from `x0`, the same bits,
        // and nothing around them is touched.
        let (w, h) = (29, 23);
        let plane = |w, h| Plane::from_fn(w, h, |x, y| ((x * 13 + y * 7) % 41) as f32 * 5.5 - 20.0);
        for (src, tx, ty, phases, clamp) in [
            (plane(w, h), lanczos_up(w, 2), lanczos_up(h, 2), true, None),
            (
                plane(w, h),
                lanczos_up(w, 3),
                lanczos_up(h, 3),
                false,
                Some(255.0),
            ),
            // A downscale (the adjoint of an upscale).
            (
                plane(2 * w, 2 * h),
                lanczos_up(w, 2).transpose(w),
                lanczos_up(h, 2).transpose(h),
                false,
                None,
            ),
        ] {
            let ph = phases.then(|| phases_of(&tx, 2));
            let want = apply_phased(&src, &tx, &ty, ph.as_ref(), clamp);
            let (ow, oh) = (tx.len(), ty.len());
            let (stride, x0) = (ow + 7, 3);
            let mut buf = vec![-1.5f32; stride * (oh + 2)];
            let inside = &mut buf[stride..stride + (oh - 1) * stride + x0 + ow];
            apply_phased_strided(&src, &tx, &ty, ph.as_ref(), clamp, inside, stride, x0);
            for (i, &v) in buf.iter().enumerate() {
                let (y, x) = (i / stride, i % stride);
                let here = (1..=oh).contains(&y) && (x0..x0 + ow).contains(&x);
                let expect = if here { want.get(x - x0, y - 1) } else { -1.5 };
                assert_eq!(v.to_bits(), expect.to_bits(), "{ow}x{oh} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn bilinear_resize_keeps_ramps() {
        let p = Plane::from_fn(8, 6, |x, _| x as f32);
        let q = resize_bilinear(&p, 4, 3);
        // Output x sits at input 2x + 0.5.
        assert!((q.get(1, 1) - 2.5).abs() < 1e-6);
    }
}
