//! Weighted sums of rows, the inner loop of every separable pass:
//! `out[x] = sum_j w[j] * src(j)[x]`, the taps in order from a zero sum,
//! each product rounded and then added (no fused multiply-add), so the
//! result is the same on every CPU. The vertical passes of
//! [`super::resample`] and [`super::blur`] and the blur's horizontal pass
//! (shifted slices of one row) run here.
//!
//! Outputs are held in registers across the taps, one store per output.
//! Where the CPU has AVX2 they go eight lanes at a time (32 outputs per
//! step), the same operations lane by lane, so the same bits
//! (`vector_sums_are_the_portable_ones`).

/// Outputs of a portable step, held in registers across the taps.
const LANES: usize = 16;

/// `out[x] = sum_j w[j] * src(j)[x]` for every `x`, then clamped to
/// `[0, max]` with `clamp` (`f32::clamp`: a NaN stays NaN). `src(j)` must
/// be at least as long as `out`.
#[inline]
pub fn weighted_sum<'a>(
    out: &mut [f32],
    w: &[f32],
    src: impl Fn(usize) -> &'a [f32],
    clamp: Option<f32>,
) {
    weighted_sum_with(out, w, src, clamp, true)
}

/// [`weighted_sum`], in AVX2 only with `vector` (and where the CPU has
/// it); the tests compare both.
#[inline]
pub(crate) fn weighted_sum_with<'a>(
    out: &mut [f32],
    w: &[f32],
    src: impl Fn(usize) -> &'a [f32],
    clamp: Option<f32>,
    vector: bool,
) {
    #[cfg(target_arch = "x86_64")]
    let done = if vector && super::sample::has_avx2() {
        // SAFETY: the CPU has AVX2.
        unsafe { avx2::weighted_sum(out, w, &src, clamp) }
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = {
        let _ = vector;
        0
    };
    let end = |a: f32| match clamp {
        Some(max) => a.clamp(0.0, max),
        None => a,
    };
    let n = out.len();
    let whole = done + (n - done) / LANES * LANES;
    for (c, o) in out[done..whole].chunks_exact_mut(LANES).enumerate() {
        let x = done + c * LANES;
        let mut acc = [0f32; LANES];
        for (j, &wj) in w.iter().enumerate() {
            let s: &[f32; LANES] = src(j)[x..x + LANES].try_into().expect("LANES samples");
            for (a, &v) in acc.iter_mut().zip(s) {
                *a += wj * v;
            }
        }
        for (o, a) in o.iter_mut().zip(acc) {
            *o = end(a);
        }
    }
    for (x, o) in out.iter_mut().enumerate().skip(whole) {
        let mut a = 0f32;
        for (j, &wj) in w.iter().enumerate() {
            a += wj * src(j)[x];
        }
        *o = end(a);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// `acc + w * v`, rounded twice as the portable `acc += w * v`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn madd(acc: __m256, w: __m256, v: __m256) -> __m256 {
        _mm256_add_ps(acc, _mm256_mul_ps(w, v))
    }

    /// Taps the vector sums take: beyond, the portable loop does it all.
    const MAX_TAPS: usize = 64;

    /// [`super::weighted_sum`] of the outputs `..c`, `c` the largest
    /// multiple of eight in `out`; returns `c` (0 with more than
    /// [`MAX_TAPS`] taps). Each tap's row is looked up once and its
    /// length checked once; the common tap counts have their own loops,
    /// unrolled.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn weighted_sum<'a, F: Fn(usize) -> &'a [f32]>(
        out: &mut [f32],
        w: &[f32],
        src: &F,
        clamp: Option<f32>,
    ) -> usize {
        // SAFETY (each): AVX2 is enabled here.
        match w.len() {
            2 => unsafe { taps::<2, _>(out, w, src, clamp) },
            4 => unsafe { taps::<4, _>(out, w, src, clamp) },
            6 => unsafe { taps::<6, _>(out, w, src, clamp) },
            8 => unsafe { taps::<8, _>(out, w, src, clamp) },
            n if n <= MAX_TAPS => unsafe { taps::<MAX_TAPS, _>(out, w, src, clamp) },
            _ => 0,
        }
    }

    /// [`weighted_sum`] with at most `N` taps (exactly `N` for the
    /// unrolled loops).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn taps<'a, const N: usize, F: Fn(usize) -> &'a [f32]>(
        out: &mut [f32],
        w: &[f32],
        src: &F,
        clamp: Option<f32>,
    ) -> usize {
        use std::mem::MaybeUninit;
        let whole = out.len() / 8 * 8;
        // (Uninitialised: only the taps' entries are written and read; a
        // zeroed table of 64 was a 2.5 KiB memset a call.)
        let mut rows = [MaybeUninit::<*const f32>::uninit(); N];
        let mut ws = [MaybeUninit::<__m256>::uninit(); N];
        let n = w.len();
        assert!(n <= N, "{n} taps");
        for (j, &wj) in w.iter().enumerate() {
            let s = src(j);
            assert!(s.len() >= whole, "tap {j}: {} samples for {whole}", s.len());
            rows[j].write(s.as_ptr());
            ws[j].write(_mm256_set1_ps(wj));
        }
        // SAFETY: the first `n` entries are written (above).
        let (rows, ws) = unsafe {
            (
                std::slice::from_raw_parts(rows.as_ptr().cast::<*const f32>(), n),
                std::slice::from_raw_parts(ws.as_ptr().cast::<__m256>(), n),
            )
        };
        // SAFETY: every row holds `whole` samples (checked above).
        unsafe { sums::<N>(&mut out[..whole], rows, ws, clamp) };
        whole
    }

    /// The sums of `out` (a multiple of eight long) from `rows` (each at
    /// least as long) weighted by `ws`: `N` taps, or fewer for `N`
    /// [`MAX_TAPS`].
    ///
    /// # Safety
    /// The CPU must have AVX2; every row pointer must be valid for
    /// `out.len()` reads.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn sums<const N: usize>(
        out: &mut [f32],
        rows: &[*const f32],
        ws: &[__m256],
        clamp: Option<f32>,
    ) {
        let zero = _mm256_setzero_ps();
        // max(0, a) then min(max, _) keeps a NaN, as `f32::clamp` does.
        let end = |a: __m256| match clamp {
            Some(max) => _mm256_min_ps(_mm256_set1_ps(max), _mm256_max_ps(zero, a)),
            None => a,
        };
        let taps = if N == MAX_TAPS { rows.len() } else { N };
        let (rows, ws) = (&rows[..taps], &ws[..taps]);
        let whole = out.len();
        let o = out.as_mut_ptr();
        let mut x = 0;
        while x + 32 <= whole {
            let mut acc = [zero; 4];
            for (&r, &wv) in rows.iter().zip(ws) {
                for (l, a) in acc.iter_mut().enumerate() {
                    // SAFETY: x + 32 <= whole, which each row holds.
                    *a = madd(*a, wv, unsafe { _mm256_loadu_ps(r.add(x + 8 * l)) });
                }
            }
            for (l, a) in acc.into_iter().enumerate() {
                // SAFETY: x + 32 <= whole = out.len().
                unsafe { _mm256_storeu_ps(o.add(x + 8 * l), end(a)) };
            }
            x += 32;
        }
        while x < whole {
            let mut a = zero;
            for (&r, &wv) in rows.iter().zip(ws) {
                // SAFETY: x + 8 <= whole, which each row holds.
                a = madd(a, wv, unsafe { _mm256_loadu_ps(r.add(x)) });
            }
            // SAFETY: x + 8 <= whole = out.len().
            unsafe { _mm256_storeu_ps(o.add(x), end(a)) };
            x += 8;
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::madd;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_sums_are_the_portable_ones() {
        // Lengths with and without a tail; every tap count with its own
        // vector loop, others, the most the vector sums take and one more;
        // values past the clamp, a NaN and signed zeros: the same bits
        // both ways, and each the plain sum in tap order.
        let rows: Vec<Vec<f32>> = (0..65)
            .map(|j| {
                (0..206)
                    .map(|x| match (x * 31 + j * 7) % 97 {
                        0 => f32::NAN,
                        1 => -0.0,
                        v => (v as f32 - 30.0) * 3.7,
                    })
                    .collect()
            })
            .collect();
        let w: Vec<f32> = (0..65)
            .map(|j| ((j * 13) % 7) as f32 * 0.11 - 0.2)
            .collect();
        for taps in [1, 2, 3, 4, 6, 8, 19, 64, 65] {
            for n in [203, 96, 40, 7, 0] {
                for clamp in [None, Some(255.0)] {
                    let run = |vector| {
                        let mut out = vec![1.5f32; n];
                        weighted_sum_with(&mut out, &w[..taps], |j| &rows[j][3..], clamp, vector);
                        out.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                    };
                    let want: Vec<u32> = (0..n)
                        .map(|x| {
                            let mut a = 0f32;
                            for j in 0..taps {
                                a += w[j] * rows[j][3 + x];
                            }
                            clamp.map_or(a, |m| a.clamp(0.0, m)).to_bits()
                        })
                        .collect();
                    assert_eq!(run(false), want, "{taps} taps, {n} long, {clamp:?}");
                    assert_eq!(run(true), want, "{taps} taps, {n} long, {clamp:?}");
                }
            }
        }
    }
}
