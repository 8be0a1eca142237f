//! Integer-factor separable resampling of 8-bit codes in fixed point: the
//! single-frame upscalers' output path
//! ([`crate::interp::upscale_frame_packed`]), where the `f32` passes of
//! [`super::resample`] spent most of their time converting, summing and
//! quantising samples that start and end as bytes.
//!
//! Every product is `vpmulhrsw`'s, `mulhrs(a, b) = (a b + 2^14) >> 15`,
//! summed in 16 bits:
//! - weights are Q14 (`w * 2^14`, rounded; the largest of each phase or
//!   row takes the rounding's remainder, so that they sum to the `f32`
//!   weights' sum, rounded);
//! - the horizontal pass takes the codes times 128 and makes the sums
//!   `h = sum_k mulhrs(128 x_k, c_k)`, the code times 64;
//! - the vertical pass makes `v = sum_j mulhrs(h_j, c_j)`, the code times
//!   32, and the code `(v + 2^4) >> 5` saturated to `0..=255` (the `f32`
//!   path's clamp, then round-half-up).
//!
//! Integer arithmetic, so the AVX2 path and the portable one give the same
//! codes (`vector_codes_are_the_portable_ones`). Against the `f32` passes
//! a code differs by at most one, and only where the exact value lies
//! within about 0.08 of a half (`codes_are_the_float_passes_within_one`;
//! about 2% of the codes, on noise as on video): there the two codes are
//! about equally far from it, so against a truth the squared errors move
//! either way and the mean PSNR stays (see `README.md` for the figures).
//! [`Fixed::new`] declines weights whose sums could overflow 16 bits
//! (absolute sum 1.9 or more); the caller then takes the `f32` path.

use rayon::prelude::*;

use super::resample::{Phases, WeightTable, band_reads};
use crate::frame::{Plane, quantize};

/// The weight of one, Q14.
const ONE: f64 = (1 << 14) as f64;
/// The horizontal pass's inputs: the codes shifted by this (times 128).
const IN_SHIFT: u32 = 7;
/// The vertical pass's sums (the code times 32) are shifted by this to the
/// code.
const OUT_SHIFT: u32 = 5;
/// The largest absolute weight sum taken: sums stay below
/// `1.9 * 255 * 64 < 2^15`.
const MAX_GAIN: f64 = 1.9;

/// One horizontal phase: output `s * i + p` reads padded inputs
/// `i + offset ..` with `weight` (Q14).
#[derive(Clone, Debug)]
struct FixedPhase {
    offset: isize,
    weight: Vec<i16>,
}

/// A resize's fixed-point tables: the horizontal phases of an integer
/// factor and, per output row, its input rows and Q14 weights.
#[derive(Clone, Debug)]
pub struct Fixed {
    factor: usize,
    phases: Vec<FixedPhase>,
    /// Taps per output row.
    taps: usize,
    rows: Vec<u32>,
    row_weight: Vec<i16>,
    out_w: usize,
}

/// `w` in Q14, the largest weight taking the rounding's remainder, so the
/// sum is `sum(w)` rounded. `None` when the absolute sum reaches
/// [`MAX_GAIN`] or is not finite.
fn q14(w: &[f32]) -> Option<Vec<i16>> {
    let gain: f64 = w.iter().map(|&v| (v as f64).abs()).sum();
    if !gain.is_finite() || gain >= MAX_GAIN || w.is_empty() {
        return None;
    }
    let mut c: Vec<i32> = w.iter().map(|&v| (v as f64 * ONE).round() as i32).collect();
    let target = (w.iter().map(|&v| v as f64).sum::<f64>() * ONE).round() as i32;
    let big = (0..c.len()).max_by_key(|&k| c[k].abs()).unwrap_or(0);
    c[big] += target - c.iter().sum::<i32>();
    c.into_iter().map(|v| i16::try_from(v).ok()).collect()
}

impl Fixed {
    /// The fixed-point form of resampling by `phases` (horizontally, to
    /// `out_w` columns) and `ty` (vertically); `None` when a weight set is
    /// out of range (absolute sum 1.9 or more: sums could overflow 16 bits).
    pub fn new(phases: &Phases, out_w: usize, ty: &WeightTable) -> Option<Fixed> {
        let (factor, ref ph) = *phases;
        let phases = ph
            .iter()
            .map(|p| {
                Some(FixedPhase {
                    offset: p.offset,
                    weight: q14(&p.weight)?,
                })
            })
            .collect::<Option<Vec<_>>>()?;
        let mut row_weight = Vec::with_capacity(ty.len() * ty.taps);
        for o in 0..ty.len() {
            row_weight.extend(q14(ty.at(o).1)?);
        }
        Some(Fixed {
            factor,
            phases,
            taps: ty.taps,
            rows: ty.index.clone(),
            row_weight,
            out_w,
        })
    }

    /// Output rows.
    fn out_h(&self) -> usize {
        self.rows.len() / self.taps.max(1)
    }

    /// Output row `o`'s input rows and weights.
    fn row(&self, o: usize) -> (&[u32], &[i16]) {
        let r = o * self.taps..(o + 1) * self.taps;
        (&self.rows[r.clone()], &self.row_weight[r])
    }

    /// Padding each side of an input row: every phase's reads fall inside.
    fn pad(&self) -> usize {
        let reach = self
            .phases
            .iter()
            .map(|p| p.offset.unsigned_abs() + p.weight.len())
            .max()
            .unwrap_or(0);
        reach + 1
    }
}

/// `(a b + 2^14) >> 15`, as `vpmulhrsw`.
#[inline]
fn mulhrs(a: i16, b: i16) -> i16 {
    ((a as i32 * b as i32 + (1 << 14)) >> 15) as i16
}

/// Extra padding after an input row, so that the vector horizontal pass's
/// last block of 16 reads inside it (at most [`avx2::MAX_TAPS`] taps).
const RIGHT: usize = 32;

/// A worker's buffers for one band.
#[derive(Default)]
struct Scratch {
    /// The band's horizontal rows (input rows `lo..=hi`, output width).
    mid: Vec<i16>,
    /// Which of those rows the band's outputs read.
    read: Vec<bool>,
    /// The edge-padded input row, as codes times 128.
    line: Vec<i16>,
    /// One phase's sums (factors other than 2).
    acc: Vec<i16>,
}

thread_local! {
    static SCRATCH: std::cell::Cell<Scratch> = std::cell::Cell::default();
}
/// Resamples `src` (samples holding 8-bit codes; others are rounded and
/// clamped to `0..=255` first) by `t` into `out`, its codes row after row
/// (`out_w` x the tables' output height). In parallel over bands of rows;
/// the codes do not depend on the band size or thread count.
pub fn resample_u8(src: &Plane, t: &Fixed, out: &mut [u8]) {
    resample_u8_with(src, t, super::sample::has_avx2(), out)
}

/// [`resample_u8`], in AVX2 only with `vector` (and where the CPU has it).
fn resample_u8_with(src: &Plane, t: &Fixed, vector: bool, out: &mut [u8]) {
    let vector = vector && super::sample::has_avx2();
    let (out_w, out_h) = (t.out_w, t.out_h());
    assert_eq!(out.len(), out_w * out_h, "{out_w}x{out_h} codes");
    if out_w == 0 || out_h == 0 {
        return;
    }
    let (in_w, in_h) = (src.width(), src.height());
    if in_w == 0 || in_h == 0 {
        out.fill(0);
        return;
    }
    // Two bands a thread: the input rows a band shares with the next are
    // made twice (x2, six taps, eight bands a thread of 576 rows: 5 of
    // every 41 made; 5 of 149 with two). 300 frames of 768x576, five
    // alternated runs: 0.64 s median against 0.67 with eight.
    let band = out_h.div_ceil(2 * rayon::current_num_threads()).max(8);
    let pad = t.pad();
    out.par_chunks_mut(out_w * band)
        .enumerate()
        .for_each(|(b, rows)| {
            super::local::with(&SCRATCH, |s| {
                let y0 = b * band;
                let n = rows.len() / out_w;
                let (lo, hi) = band_reads(&t.rows[y0 * t.taps..(y0 + n) * t.taps], &mut s.read);
                // Grown, never shrunk: luma and chroma bands alternate on
                // a thread, and each growth fills (every sample read is
                // written first).
                let (m, l) = ((hi + 1 - lo) * out_w, in_w + 2 * pad + t.factor + RIGHT);
                grow(&mut s.mid, m);
                grow(&mut s.line, l);
                let Scratch {
                    mid,
                    read,
                    line,
                    acc,
                } = s;
                let (mid, line) = (&mut mid[..m], &mut line[..l]);
                for (i, m) in mid.chunks_exact_mut(out_w).enumerate() {
                    if read[i] {
                        padded_codes(src.row(lo + i), pad, vector, line);
                        horizontal(line, pad, t, vector, acc, m);
                    }
                }
                for (i, row) in rows.chunks_exact_mut(out_w).enumerate() {
                    let (idx, w) = t.row(y0 + i);
                    vertical(mid, out_w, lo, idx, w, vector, row);
                }
            })
        });
}

/// `v` at least `n` long.
fn grow(v: &mut Vec<i16>, n: usize) {
    if v.len() < n {
        v.resize(n, 0);
    }
}

/// `line`: `pad` copies of the row's first code, its codes, then copies of
/// its last to the end, each times 128.
fn padded_codes(row: &[f32], pad: usize, vector: bool, line: &mut [i16]) {
    let n = row.len();
    let (head, rest) = line.split_at_mut(pad);
    let (mid, tail) = rest.split_at_mut(n);
    #[cfg(target_arch = "x86_64")]
    let done = if vector {
        // SAFETY: the caller checked the CPU has AVX2.
        unsafe { avx2::codes(row, mid) }
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = vector;
        0
    };
    for (c, &v) in mid.iter_mut().zip(row).skip(done) {
        *c = (quantize(v, 255.0) as i16) << IN_SHIFT;
    }
    head.fill(mid[0]);
    tail.fill(mid[n - 1]);
}

/// The horizontal rows' sums: `out[s * i + p] = sum_k mulhrs(line[pad +
/// offset_p + i + k], c_k)`.
fn horizontal(
    line: &[i16],
    pad: usize,
    t: &Fixed,
    vector: bool,
    acc: &mut Vec<i16>,
    out: &mut [i16],
) {
    #[cfg(target_arch = "x86_64")]
    let done = match &t.phases[..] {
        [p0, p1] if vector && p0.weight.len() == p1.weight.len() => {
            // SAFETY: the caller checked the CPU has AVX2.
            unsafe { avx2::horizontal_x2(line, pad, p0, p1, out) }
        }
        _ => 0,
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = vector;
        0
    };
    let s = t.factor;
    let sum = |base: usize, w: &[i16], i: usize| {
        let x = &line[base + i..][..w.len()];
        (x.iter().zip(w)).fold(0i16, |a, (&v, &c)| a.wrapping_add(mulhrs(v, c)))
    };
    for (p, ph) in t.phases.iter().enumerate() {
        let base = (pad as isize + ph.offset) as usize;
        if done == 0 && vector {
            // Other factors: the phase's sums in a row of their own, in
            // AVX2 where the CPU has it, then put in place.
            let n = out.len().saturating_sub(p).div_ceil(s);
            acc.resize(n, 0);
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the caller checked the CPU has AVX2.
            let from = unsafe { avx2::phase_row(line, base, &ph.weight, acc) };
            #[cfg(not(target_arch = "x86_64"))]
            let from = 0;
            for (i, a) in acc.iter_mut().enumerate().skip(from) {
                *a = sum(base, &ph.weight, i);
            }
            for (o, &a) in out.iter_mut().skip(p).step_by(s).zip(acc.iter()) {
                *o = a;
            }
            continue;
        }
        for (i, o) in out.iter_mut().enumerate().skip(done * s + p).step_by(s) {
            *o = sum(base, &ph.weight, i / s);
        }
    }
}

/// One output row's codes: `(sum_j mulhrs(mid[idx_j - lo][x], c_j) + 2^4)
/// >> 5`, saturated to `0..=255`.
fn vertical(
    mid: &[i16],
    w: usize,
    lo: usize,
    idx: &[u32],
    c: &[i16],
    vector: bool,
    out: &mut [u8],
) {
    let src = |j: usize| &mid[(idx[j] as usize - lo) * w..][..w];
    #[cfg(target_arch = "x86_64")]
    let done = if vector {
        // SAFETY: the caller checked the CPU has AVX2.
        unsafe { avx2::vertical(&src, c, out) }
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = vector;
        0
    };
    for (x, o) in out.iter_mut().enumerate().skip(done) {
        let sum =
            (c.iter().enumerate()).fold(0i16, |a, (j, &cj)| a.wrapping_add(mulhrs(src(j)[x], cj)));
        *o = ((sum as i32 + (1 << (OUT_SHIFT - 1))) >> OUT_SHIFT).clamp(0, 255) as u8;
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{FixedPhase, IN_SHIFT, OUT_SHIFT};
    use crate::frame::avx2::codes8;

    /// Taps the vector sums take; beyond, the portable loops do it all.
    pub const MAX_TAPS: usize = 16;

    /// The padded line's codes of the first samples of `row`
    /// ([`crate::frame::quantize`]`(v, 255)`, the same comparisons in the
    /// same order, times 128), sixteen at a time; returns how many were
    /// done.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn codes(row: &[f32], out: &mut [i16]) -> usize {
        let n = row.len().min(out.len()) / 16 * 16;
        let (zero, top, half) = (
            _mm256_setzero_ps(),
            _mm256_set1_ps(255.0),
            _mm256_set1_ps(0.5),
        );
        let code = |v: __m256| codes8(v, zero, top, half);
        for (r, o) in row[..n].chunks_exact(16).zip(out[..n].chunks_exact_mut(16)) {
            // SAFETY: `r` holds 16 samples and `o` 16 codes.
            unsafe {
                let a = code(_mm256_loadu_ps(r.as_ptr()));
                let b = code(_mm256_loadu_ps(r.as_ptr().add(8)));
                let v = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(a, b));
                let v = _mm256_slli_epi16::<{ IN_SHIFT as i32 }>(v);
                _mm256_storeu_si256(o.as_mut_ptr().cast(), v);
            }
        }
        n
    }

    /// Sixteen sums of one phase, `sum_k mulhrs(p[k + j], c_k)` for `j` in
    /// `0..16`: `N` taps, or all of `w` for `N` 0.
    ///
    /// # Safety
    /// The CPU must have AVX2; `p` must be valid for `w.len() + 15` reads.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn phase16<const N: usize>(p: *const i16, w: &[__m256i]) -> __m256i {
        let w = &w[..if N == 0 { w.len() } else { N }];
        let mut sum = _mm256_setzero_si256();
        for (k, &wk) in w.iter().enumerate() {
            // SAFETY: reads k .. k + 16 <= w.len() + 15.
            let x = unsafe { _mm256_loadu_si256(p.add(k).cast()) };
            sum = _mm256_add_epi16(sum, _mm256_mulhrs_epi16(x, wk));
        }
        sum
    }

    /// `acc[i] = sum_k mulhrs(line[base + i + k], w_k)` for `i < m`, the
    /// largest multiple of 16 whose reads fall in `line`; returns `m`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn phase_row(line: &[i16], base: usize, w: &[i16], acc: &mut [i16]) -> usize {
        if w.len() > MAX_TAPS {
            return 0;
        }
        let mut ws = [_mm256_setzero_si256(); MAX_TAPS];
        for (v, &c) in ws.iter_mut().zip(w) {
            *v = _mm256_set1_epi16(c);
        }
        let ws = &ws[..w.len()];
        let room = line.len().saturating_sub(base + w.len() + 16);
        let m = acc.len().min(room + 1) / 16 * 16;
        let (l, a) = (line.as_ptr(), acc.as_mut_ptr());
        let mut i = 0;
        while i < m {
            // SAFETY: i + 16 <= m <= room + 1: the reads fall in `line`,
            // the store in `acc`.
            unsafe { _mm256_storeu_si256(a.add(i).cast(), phase16::<0>(l.add(base + i), ws)) };
            i += 16;
        }
        m
    }

    /// The x2 horizontal outputs `out[..2m]` for the largest `m`, a
    /// multiple of 16, whose reads fall in `line`; returns `m`. Both
    /// phases have the same tap count.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn horizontal_x2(
        line: &[i16],
        pad: usize,
        p0: &FixedPhase,
        p1: &FixedPhase,
        out: &mut [i16],
    ) -> usize {
        let taps = p0.weight.len();
        if taps > MAX_TAPS {
            return 0;
        }
        let mut w0 = [_mm256_setzero_si256(); MAX_TAPS];
        let mut w1 = w0;
        for (k, (&a, &b)) in p0.weight.iter().zip(&p1.weight).enumerate() {
            w0[k] = _mm256_set1_epi16(a);
            w1[k] = _mm256_set1_epi16(b);
        }
        let (w0, w1) = (&w0[..taps], &w1[..taps]);
        let b0 = (pad as isize + p0.offset) as usize;
        let b1 = (pad as isize + p1.offset) as usize;
        // SAFETY (each): AVX2 is enabled here.
        match taps {
            4 => unsafe { x2_taps::<4>(line, (b0, b1), w0, w1, out) },
            6 => unsafe { x2_taps::<6>(line, (b0, b1), w0, w1, out) },
            _ => unsafe { x2_taps::<0>(line, (b0, b1), w0, w1, out) },
        }
    }

    /// [`horizontal_x2`] with `N` taps (all of `w0`, `w1` for 0), the
    /// phases' first reads at `b0` and `b1`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn x2_taps<const N: usize>(
        line: &[i16],
        (b0, b1): (usize, usize),
        w0: &[__m256i],
        w1: &[__m256i],
        out: &mut [i16],
    ) -> usize {
        // Block j reads up to base + j + taps + 15.
        let room = line.len().saturating_sub(b0.max(b1) + w0.len() + 16);
        let m = ((out.len() / 2).min(room + 1)) / 16 * 16;
        let (l, o) = (line.as_ptr(), out.as_mut_ptr());
        let mut j = 0;
        while j < m {
            // SAFETY: j + 16 <= m <= room + 1, so every read is in `line`;
            // the stores write out[2j .. 2j + 32], 2j + 32 <= 2m <= out.len().
            unsafe {
                let e = phase16::<N>(l.add(b0 + j), w0);
                let d = phase16::<N>(l.add(b1 + j), w1);
                // Interleaved: e0 d0 .. e3 d3 | e8 d8 .. and e4 d4 .. | e12 ..
                let u0 = _mm256_unpacklo_epi16(e, d);
                let u1 = _mm256_unpackhi_epi16(e, d);
                _mm256_storeu_si256(
                    o.add(2 * j).cast(),
                    _mm256_permute2x128_si256::<0x20>(u0, u1),
                );
                _mm256_storeu_si256(
                    o.add(2 * j + 16).cast(),
                    _mm256_permute2x128_si256::<0x31>(u0, u1),
                );
            }
            j += 16;
        }
        m
    }

    /// [`super::vertical`]'s codes `out[..c]`, `c` the largest multiple of
    /// 32 in `out`; returns `c`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn vertical<'a, F: Fn(usize) -> &'a [i16]>(
        src: &F,
        c: &[i16],
        out: &mut [u8],
    ) -> usize {
        let whole = out.len() / 32 * 32;
        if c.len() > MAX_TAPS {
            return 0;
        }
        let mut rows = [(std::ptr::null(), _mm256_setzero_si256()); MAX_TAPS];
        for (j, &w) in c.iter().enumerate() {
            let r = src(j);
            assert!(r.len() >= whole, "rows of {whole}");
            rows[j] = (r.as_ptr(), _mm256_set1_epi16(w));
        }
        // SAFETY (each): AVX2 is enabled here; `rows` hold `whole` codes.
        match c.len() {
            2 => unsafe { vertical_taps::<2>(&rows[..2], out, whole) },
            4 => unsafe { vertical_taps::<4>(&rows[..4], out, whole) },
            6 => unsafe { vertical_taps::<6>(&rows[..6], out, whole) },
            8 => unsafe { vertical_taps::<8>(&rows[..8], out, whole) },
            n => unsafe { vertical_taps::<0>(&rows[..n], out, whole) },
        }
        whole
    }

    /// [`vertical`]'s codes `out[..whole]` from `N` taps (all of `rows`
    /// for `N` 0).
    ///
    /// # Safety
    /// The CPU must have AVX2; every row pointer must be valid for `whole`
    /// reads, and `whole` a multiple of 32 at most `out.len()`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn vertical_taps<const N: usize>(
        rows: &[(*const i16, __m256i)],
        out: &mut [u8],
        whole: usize,
    ) {
        let rows = &rows[..if N == 0 { rows.len() } else { N }];
        let round = _mm256_set1_epi16(1 << (OUT_SHIFT - 1));
        let codes16 = |x: usize| {
            let mut sum = _mm256_setzero_si256();
            for &(r, w) in rows {
                // SAFETY: x + 16 <= whole, which each row holds.
                let h = unsafe { _mm256_loadu_si256(r.add(x).cast()) };
                sum = _mm256_add_epi16(sum, _mm256_mulhrs_epi16(h, w));
            }
            _mm256_srai_epi16::<{ OUT_SHIFT as i32 }>(_mm256_add_epi16(sum, round))
        };
        let o = out.as_mut_ptr();
        let mut x = 0;
        while x < whole {
            // Lanes: a0..8 b0..8 | a8..16 b8..16, then the middle quarters
            // swapped.
            let bytes = _mm256_packus_epi16(codes16(x), codes16(x + 16));
            let bytes = _mm256_permute4x64_epi64::<0b11_01_10_00>(bytes);
            // SAFETY: x + 32 <= whole <= out.len().
            unsafe { _mm256_storeu_si256(o.add(x).cast(), bytes) };
            x += 32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Plane;
    use crate::interp::{Grid, Method};
    use crate::ops::resample::{Phase, apply_phased};

    /// Lanczos-3 tables of an x`s` upscale of `w` x `h`, the way
    /// [`crate::interp`] builds them.
    fn lanczos(w: usize, h: usize, s: usize, grid: Grid) -> (WeightTable, WeightTable, Phases) {
        let m = Method::Lanczos3;
        let tx = crate::interp::separable::table(w, w * s, s as f64, m, grid);
        let ty = crate::interp::separable::table(h, h * s, s as f64, m, grid);
        let n = tx.len();
        let phases = (0..s)
            .map(|p| {
                let o = (n / s / 2) * s + p;
                let (idx, wt) = tx.at(o);
                Phase {
                    offset: idx[0] as isize - (o / s) as isize,
                    weight: wt.to_vec(),
                }
            })
            .collect();
        (tx, ty, (s, phases))
    }

    fn codes(w: usize, h: usize, seed: u64) -> Plane {
        let mut r = seed;
        Plane::from_fn(w, h, |x, y| {
            r = r
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Edges, ramps and noise: overshoot both ways.
            let noise = (r >> 56) as f32;
            if (x / 5 + y / 3) % 3 == 0 {
                noise
            } else {
                ((x * 9 + y * 4) % 256) as f32
            }
        })
    }

    #[test]
    fn vector_codes_of_a_row_are_quantize() {
        let row: Vec<f32> = (0..53)
            .map(|i| match i % 7 {
                0 => f32::NAN,
                1 => -3.2,
                2 => 300.0,
                3 => 254.5,
                _ => i as f32 * 4.75 - 0.5,
            })
            .collect();
        let (mut a, mut b) = (vec![0i16; 72], vec![0i16; 72]);
        padded_codes(&row, 9, crate::ops::sample::has_avx2(), &mut a);
        padded_codes(&row, 9, false, &mut b);
        assert_eq!(a, b);
        let want: Vec<i16> = row
            .iter()
            .map(|&v| (quantize(v, 255.0) as i16) << 7)
            .collect();
        assert_eq!(&b[9..62], &want[..]);
        assert!(b[..9].iter().all(|&c| c == want[0]) && b[62..].iter().all(|&c| c == want[52]));
    }

    #[test]
    fn q14_weights_sum_to_their_sum() {
        // 1638.4, 11468.8, 3276.8: rounded 1638 + 11469 + 3277 = 16384.
        assert_eq!(q14(&[0.1, 0.7, 0.2]).unwrap(), [1638, 11469, 3277]);
        // 5461.33 each: 5461 * 3 = 16383, the largest (the last of equals) + 1.
        let third = 1.0 / 3.0;
        assert_eq!(q14(&[third; 3]).unwrap(), [5461, 5461, 5462]);
        assert!(q14(&[1.5, -0.5]).is_none(), "gain 2");
        assert!(q14(&[f32::NAN]).is_none());
    }

    #[test]
    fn vector_codes_are_the_portable_ones() {
        let sizes = [
            (37, 11, 2),
            (64, 9, 2),
            (101, 7, 3),
            (70, 5, 4),
            (5, 3, 2),
            (1, 1, 2),
            (160, 20, 2),
        ];
        for (w, h, s) in sizes {
            for grid in [Grid::Centred, Grid::Dec] {
                let (tx, ty, ph) = lanczos(w, h, s, grid);
                let t = Fixed::new(&ph, tx.len(), &ty).unwrap();
                let p = codes(w, h, (w * h) as u64);
                let mut a = vec![0u8; tx.len() * ty.len()];
                let mut b = a.clone();
                resample_u8_with(&p, &t, true, &mut a);
                resample_u8_with(&p, &t, false, &mut b);
                assert_eq!(a, b, "{w}x{h} x{s} {grid:?}");
            }
        }
    }

    #[test]
    fn codes_are_the_float_passes_within_one() {
        for (w, h, s) in [(97, 31, 2), (160, 40, 2), (33, 17, 3), (24, 24, 4)] {
            let (tx, ty, ph) = lanczos(w, h, s, Grid::Centred);
            let t = Fixed::new(&ph, tx.len(), &ty).unwrap();
            let p = codes(w, h, 7 + w as u64);
            let mut fixed = vec![0u8; tx.len() * ty.len()];
            resample_u8(&p, &t, &mut fixed);
            let float = apply_phased(&p, &tx, &ty, Some(&ph), Some(255.0));
            let mut off = 0;
            for (&c, &v) in fixed.iter().zip(float.data()) {
                let exact = quantize(v, 255.0) as i32;
                assert!((c as i32 - exact).abs() <= 1, "{c} for {v}");
                if c as i32 != exact {
                    off += 1;
                    // Only where the value is near a rounding boundary.
                    let frac = v - v.floor();
                    assert!((frac - 0.5).abs() < 0.1, "{c} for {v}");
                }
            }
            assert!(off * 25 < fixed.len(), "{off} of {} codes off", fixed.len());
        }
    }

    #[test]
    fn constants_and_samples_of_nearest_are_exact() {
        let (tx, ty, ph) = lanczos(40, 10, 2, Grid::Centred);
        let t = Fixed::new(&ph, tx.len(), &ty).unwrap();
        for v in [0.0, 1.0, 128.0, 255.0] {
            let mut out = vec![7u8; tx.len() * ty.len()];
            resample_u8(&Plane::filled(40, 10, v), &t, &mut out);
            assert!(out.iter().all(|&c| c as f32 == v), "{v}");
        }
        let m = Method::Nearest;
        let tx = crate::interp::separable::table(9, 18, 2.0, m, Grid::Centred);
        let ty = crate::interp::separable::table(4, 8, 2.0, m, Grid::Centred);
        let ph: Phases = (
            2,
            (0..2)
                .map(|p| Phase {
                    offset: 0,
                    weight: tx.at(p).1.to_vec(),
                })
                .collect(),
        );
        let t = Fixed::new(&ph, 18, &ty).unwrap();
        let p = codes(9, 4, 3);
        let mut out = vec![0u8; 18 * 8];
        resample_u8(&p, &t, &mut out);
        for (i, &c) in out.iter().enumerate() {
            assert_eq!(c as f32, p.get(i % 18 / 2, i / 18 / 2), "{i}");
        }
    }
}
