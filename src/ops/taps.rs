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

    use crate::ops::sample::avx2::load;

    /// `acc + w * v`, rounded twice as the portable `acc += w * v`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn madd(acc: __m256, w: __m256, v: __m256) -> __m256 {
        _mm256_add_ps(acc, _mm256_mul_ps(w, v))
    }

    /// [`super::weighted_sum`] of the outputs `..c`, `c` the largest
    /// multiple of eight in `out`; returns `c`.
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
        let zero = _mm256_setzero_ps();
        // max(0, a) then min(max, _) keeps a NaN, as `f32::clamp` does.
        let end = |a: __m256| match clamp {
            Some(max) => _mm256_min_ps(_mm256_set1_ps(max), _mm256_max_ps(zero, a)),
            None => a,
        };
        let whole = out.len() / 8 * 8;
        let mut x = 0;
        while x + 32 <= whole {
            let mut acc = [zero; 4];
            for (j, &wj) in w.iter().enumerate() {
                let (s, wv) = (src(j), _mm256_set1_ps(wj));
                for (l, a) in acc.iter_mut().enumerate() {
                    // SAFETY: AVX2 is enabled here.
                    *a = madd(*a, wv, unsafe { load(s, x + 8 * l) });
                }
            }
            for (l, a) in acc.into_iter().enumerate() {
                // SAFETY: x + 32 <= whole <= out.len().
                unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(x + 8 * l), end(a)) };
            }
            x += 32;
        }
        while x < whole {
            let mut a = zero;
            for (j, &wj) in w.iter().enumerate() {
                // SAFETY: AVX2 is enabled here.
                a = madd(a, _mm256_set1_ps(wj), unsafe { load(src(j), x) });
            }
            // SAFETY: x + 8 <= whole <= out.len().
            unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(x), end(a)) };
            x += 8;
        }
        whole
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::madd;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_sums_are_the_portable_ones() {
        // Lengths with and without a tail, taps past one and up to
        // nineteen, values past the clamp, a NaN and signed zeros: the
        // same bits both ways, and each the plain sum in tap order.
        let rows: Vec<Vec<f32>> = (0..19)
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
        let w: Vec<f32> = (0..19)
            .map(|j| ((j * 13) % 7) as f32 * 0.11 - 0.2)
            .collect();
        for taps in [1, 2, 6, 19] {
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
