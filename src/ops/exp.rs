//! The exponential of a row of `f32`, in place, eight lanes at a time
//! where the machine has them.
//!
//! [`exp_in_place`] gives the bits of `f32::exp` on every element. On
//! x86-64 with AVX2 and FMA it computes them itself, four lanes of `f64`
//! at a time, by the algorithm of glibc's `expf` (from Arm's optimized
//! routines; glibc 2.36 on this project's machines, its FMA build): `x`
//! in double, `x N / ln 2 = k + r` with `N = 32` rounded by the shift
//! trick, `2^(k/N)` from a 32-entry table with the exponent added to its
//! bits, and `2^(r/N)` as a cubic, with the same fused multiply-adds in
//! the same places; lanes with `|x| >= 88` (overflow, underflow, `inf`,
//! NaN) and the row's tail go to `f32::exp`. Elsewhere everything goes to
//! `f32::exp`. Called one element at a time, `expf` cost about 9 ns an
//! element here (a call each, no vectors): half of the flow confidence's
//! time.
//!
//! With another C library (`musl`, macOS) the vector path still gives
//! glibc's bits, which may differ from that library's in the last place;
//! the output stays deterministic on each machine.

/// Every element of `v` replaced by its exponential (see the module docs).
pub fn exp_in_place(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if crate::ops::sample::has_fma() {
        // SAFETY: the CPU has AVX2 and FMA.
        unsafe { exp_avx2(v) };
        return;
    }
    v.iter_mut().for_each(|x| *x = x.exp());
}

/// `2^(i/32)` for `i` in `0..32`, each as its bits minus `i << 47` (so
/// that adding `k << 47` for any `k` with `k % 32 == i` gives the bits of
/// `2^(k/32)`).
#[cfg(target_arch = "x86_64")]
const TABLE: [u64; 32] = [
    0x3ff0000000000000,
    0x3fefd9b0d3158574,
    0x3fefb5586cf9890f,
    0x3fef9301d0125b51,
    0x3fef72b83c7d517b,
    0x3fef54873168b9aa,
    0x3fef387a6e756238,
    0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715,
    0x3feef1a7373aa9cb,
    0x3feedea64c123422,
    0x3feece086061892d,
    0x3feebfdad5362a27,
    0x3feeb42b569d4f82,
    0x3feeab07dd485429,
    0x3feea47eb03a5585,
    0x3feea09e667f3bcd,
    0x3fee9f75e8ec5f74,
    0x3feea11473eb0187,
    0x3feea589994cce13,
    0x3feeace5422aa0db,
    0x3feeb737b0cdc5e5,
    0x3feec49182a3f090,
    0x3feed503b23e255d,
    0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47,
    0x3fef199bdd85529c,
    0x3fef3720dcef9069,
    0x3fef5818dcfba487,
    0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da,
    0x3fefd0765b6e4540,
];

/// `N / ln 2` (N = 32), the rounding shift `1.5 * 2^52`, and the cubic's
/// coefficients (of `r^3`, `r^2` and `r`, scaled by `N`).
#[cfg(target_arch = "x86_64")]
const INV_LN2_N: f64 = f64::from_bits(0x40471547652b82fe);
#[cfg(target_arch = "x86_64")]
const SHIFT: f64 = f64::from_bits(0x4338000000000000);
#[cfg(target_arch = "x86_64")]
const POLY: [f64; 3] = [
    f64::from_bits(0x3ebc6af84b912394),
    f64::from_bits(0x3f2ebfce50fac4f3),
    f64::from_bits(0x3f962e42ff0c52d6),
];

/// [`exp_in_place`] with AVX2 and FMA.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_avx2(v: &mut [f32]) {
    use std::arch::x86_64::*;
    let inv_ln2_n = _mm256_set1_pd(INV_LN2_N);
    let shift = _mm256_set1_pd(SHIFT);
    let (c0, c1, c2) = (
        _mm256_set1_pd(POLY[0]),
        _mm256_set1_pd(POLY[1]),
        _mm256_set1_pd(POLY[2]),
    );
    let one = _mm256_set1_pd(1.0);
    let mask = _mm256_set1_epi64x(31);
    // The top 12 bits of 88.0f32 without the sign: from there on the
    // special cases.
    let big = _mm_set1_epi32(0x429);
    let mut chunks = v.chunks_exact_mut(4);
    for c in chunks.by_ref() {
        // SAFETY: four f32, read and written unaligned.
        let x = unsafe { _mm_loadu_ps(c.as_ptr()) };
        let top = _mm_and_si128(
            _mm_srli_epi32::<20>(_mm_castps_si128(x)),
            _mm_set1_epi32(0x7ff),
        );
        if _mm_movemask_epi8(_mm_cmpgt_epi32(top, big)) != 0 {
            c.iter_mut().for_each(|x| *x = x.exp());
            continue;
        }
        let xd = _mm256_cvtps_pd(x);
        let kd = _mm256_fmadd_pd(inv_ln2_n, xd, shift);
        let ki = _mm256_castpd_si256(kd);
        let kd = _mm256_sub_pd(kd, shift);
        let r = _mm256_fmsub_pd(inv_ln2_n, xd, kd);
        // SAFETY: the indices are masked to the table's 32 entries.
        let t = unsafe {
            _mm256_i64gather_epi64::<8>(TABLE.as_ptr() as *const i64, _mm256_and_si256(ki, mask))
        };
        let s = _mm256_castsi256_pd(_mm256_add_epi64(t, _mm256_slli_epi64::<47>(ki)));
        let z = _mm256_fmadd_pd(c0, r, c1);
        let r2 = _mm256_mul_pd(r, r);
        let y = _mm256_fmadd_pd(c2, r, one);
        let y = _mm256_mul_pd(_mm256_fmadd_pd(z, r2, y), s);
        // SAFETY: as the load.
        unsafe { _mm_storeu_ps(c.as_mut_ptr(), _mm256_cvtpd_ps(y)) };
    }
    chunks
        .into_remainder()
        .iter_mut()
        .for_each(|x| *x = x.exp());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_constants_are_what_they_say() {
        for (i, &t) in TABLE.iter().enumerate() {
            let v = f64::from_bits(t + ((i as u64) << 47));
            let want = (i as f64 / 32.0).exp2();
            assert!((v - want).abs() <= f64::EPSILON * want, "{i}: {v} {want}");
        }
        assert!((INV_LN2_N - 32.0 / std::f64::consts::LN_2).abs() < 1e-14);
        assert_eq!(SHIFT, 1.5 * (1u64 << 52) as f64);
        // The cubic's coefficients: (ln 2 / N)^k / k! for k = 3, 2, 1,
        // to within the minimax adjustment.
        let l = std::f64::consts::LN_2 / 32.0;
        for (c, want) in POLY.iter().zip([l * l * l / 6.0, l * l / 2.0, l]) {
            assert!((c / want - 1.0).abs() < 1e-4, "{c} {want}");
        }
    }

    /// Every 61st float from -120 to 90 (about 40 million), the special
    /// values, and rows of every length up to 9 (the tails). (With AVX2
    /// and FMA on another C library than glibc the bits are glibc's, not
    /// that `f32::exp`'s: see the module docs.)
    #[cfg(any(not(target_arch = "x86_64"), target_env = "gnu"))]
    #[test]
    fn each_element_is_f32_exp_to_the_bit() {
        let (lo, hi) = ((-120f32).to_bits(), 90f32.to_bits());
        // Negative floats' bits grow away from zero: -120..-0, then 0..90.
        let mut xs: Vec<f32> = (0x8000_0000..=lo)
            .step_by(61)
            .chain((0..=hi).step_by(61))
            .map(f32::from_bits)
            .collect();
        xs.extend([
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -88.0,
            88.0,
            -87.99,
            -103.97208,
            -103.97207,
            -104.0,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
        ]);
        let mut got = xs.clone();
        exp_in_place(&mut got);
        for (x, g) in xs.iter().zip(&got) {
            let want = x.exp();
            assert!(
                g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan()),
                "exp({x:e}) = {g:e}, f32::exp {want:e}"
            );
        }
        for n in 0..10 {
            let row: Vec<f32> = (0..n).map(|i| -0.37 * i as f32).collect();
            let mut got = row.clone();
            exp_in_place(&mut got);
            let want: Vec<u32> = row.iter().map(|x| x.exp().to_bits()).collect();
            assert_eq!(got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want);
        }
    }
}
