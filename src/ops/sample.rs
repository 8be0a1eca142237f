//! Point sampling at fractional coordinates and backward warps built on
//! it. Coordinates are clamped to the plane (edge repetition).

use rayon::prelude::*;

use super::kernel::keys4;
use crate::frame::Plane;

/// The bilinear cell of coordinate `x` on an axis of `n` samples: `x`
/// clamped to `[0, n - 1]`, the left sample `i0` (at most `n - 2`, so that
/// `i0 + 1` exists when `n > 1`) and the fraction `x - i0` (0 when `n` is 1).
#[inline]
pub fn bilinear_cell(x: f32, n: usize) -> (usize, f32) {
    let x = x.clamp(0.0, (n - 1) as f32);
    // x >= 0: truncation is the floor (through u32, the cheap conversion).
    let i0 = (x as u32 as usize).min(n.saturating_sub(2));
    (i0, x - i0 as f32)
}

/// Bilinear sample at (x, y), coordinates clamped to the plane; each axis
/// as `a + f (b - a)`.
#[inline]
pub fn sample_bilinear(p: &Plane, x: f32, y: f32) -> f32 {
    BilinearCell::new(p.width(), p.height(), x, y).sample(p)
}

/// The bilinear cell of a point in a `w` x `h` plane: where
/// [`sample_bilinear`] reads and with what fractions, found once for
/// every plane of that size sampled at the point.
#[derive(Clone, Copy, Debug)]
pub struct BilinearCell {
    /// Offsets of the top-left and top-right samples, and the row step
    /// to the bottom ones (0 on a one-row plane).
    i00: usize,
    i01: usize,
    step: usize,
    fx: f32,
    fy: f32,
}

impl BilinearCell {
    #[inline]
    pub fn new(w: usize, h: usize, x: f32, y: f32) -> Self {
        let (x0, fx) = bilinear_cell(x, w);
        let (y0, fy) = bilinear_cell(y, h);
        let x1 = (x0 + 1).min(w - 1);
        let y1 = (y0 + 1).min(h - 1);
        BilinearCell {
            i00: y0 * w + x0,
            i01: y0 * w + x1,
            step: (y1 - y0) * w,
            fx,
            fy,
        }
    }

    /// The sample of `p` (of the cell's plane size) at the point.
    #[inline]
    pub fn sample(&self, p: &Plane) -> f32 {
        let d = p.data();
        let (i10, i11) = (self.i00 + self.step, self.i01 + self.step);
        let a = d[self.i00] + self.fx * (d[self.i01] - d[self.i00]);
        let b = d[i10] + self.fx * (d[i11] - d[i10]);
        a + self.fy * (b - a)
    }
}

/// Whether this CPU runs [`avx2`] (x86-64 with AVX2).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whether this CPU has AVX2 and FMA (x86-64), for the kernels whose
/// vector path uses fused multiply-adds.
pub fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// [`BilinearCell`] and its samples for eight points at once, in AVX2:
/// the same arithmetic lane by lane, so the same bits (the callers' tests
/// hold their vector rows to their portable ones).
#[cfg(target_arch = "x86_64")]
pub mod avx2 {
    use std::arch::x86_64::*;

    use crate::frame::Plane;

    /// The eight samples of `row` from `at` on (which must be in the row).
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[inline]
    #[target_feature(enable = "avx")]
    pub unsafe fn load(row: &[f32], at: usize) -> __m256 {
        assert!(
            at + 8 <= row.len(),
            "eight samples from {at} of {}",
            row.len()
        );
        // SAFETY: the eight are in the row (the assertion).
        unsafe { _mm256_loadu_ps(row.as_ptr().add(at)) }
    }

    /// The samples `d[i]` and `d[i + 1]` for each of eight indices `at`,
    /// as two vectors (a macro so that it is inlined into
    /// [`Cells::sample`], which a function built for AVX2 was not).
    macro_rules! pairs {
        ($d:expr, $at:expr) => {{
            let (d, at): (&[f32], &[i32; 8]) = ($d, $at);
            // [d[i], d[i + 1]] in the low half; each index is a cell's
            // left sample, whose right one is in the plane (`Cells::new`).
            let pair = |k: usize| {
                let i = at[k] as usize;
                assert!(i + 1 < d.len());
                // SAFETY: the two samples are in `d`; the load is unaligned.
                // (The block is needed where the macro is used outside one.)
                #[allow(unused_unsafe)]
                unsafe {
                    _mm_loadl_epi64(d.as_ptr().add(i).cast())
                }
            };
            // Lanes k and k + 1 side by side: [a_k b_k a_k+1 b_k+1].
            let two = |k: usize| _mm_castsi128_ps(_mm_unpacklo_epi64(pair(k), pair(k + 1)));
            let (lo, hi) = (
                _mm256_setr_m128(two(0), two(4)),
                _mm256_setr_m128(two(2), two(6)),
            );
            (
                _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi),
                _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi),
            )
        }};
    }

    /// Eight bilinear cells of a `w` x `h` plane (`w >= 2`, `w * h <
    /// 2^31`): the index of each point's top-left and bottom-left samples
    /// (with two columns or more the right ones follow them) and its
    /// fractions.
    pub struct Cells {
        top: [i32; 8],
        bottom: [i32; 8],
        fx: __m256,
        fy: __m256,
        len: usize,
    }

    /// One axis's cell, as [`super::bilinear_cell`]: the coordinate
    /// clamped to [0, n - 1] (`max` then `min` with the coordinate second,
    /// which keeps it where it equals a bound, as `clamp` does), the left
    /// sample at most n - 2 (and 0 for a NaN, as `as u32`), the fraction,
    /// and the right sample.
    ///
    /// # Safety
    /// The CPU must have AVX2 (a call from code not built for it is
    /// unsafe).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn axis(t: __m256, n: usize) -> (__m256i, __m256, __m256i) {
        let c = _mm256_min_ps(
            _mm256_set1_ps((n - 1) as f32),
            _mm256_max_ps(_mm256_setzero_ps(), t),
        );
        let i0 = _mm256_min_epi32(
            _mm256_max_epi32(_mm256_cvttps_epi32(c), _mm256_setzero_si256()),
            _mm256_set1_epi32(n.saturating_sub(2) as i32),
        );
        let f = _mm256_sub_ps(c, _mm256_cvtepi32_ps(i0));
        let i1 = _mm256_min_epi32(
            _mm256_add_epi32(i0, _mm256_set1_epi32(1)),
            _mm256_set1_epi32(n as i32 - 1),
        );
        (i0, f, i1)
    }

    impl Cells {
        /// The cells of the points (x, y) in a `w` x `h` plane.
        ///
        /// # Safety
        /// The CPU must have AVX2 (a call from code not built for it is
        /// unsafe).
        ///
        /// # Panics
        /// If the plane has fewer than two columns, no rows, or `2^31`
        /// samples or more.
        #[inline]
        #[target_feature(enable = "avx2")]
        pub fn new(w: usize, h: usize, x: __m256, y: __m256) -> Self {
            assert!(w >= 2 && h > 0 && w * h < i32::MAX as usize);
            // With two columns or more the right sample is the left one's
            // neighbour (`axis` keeps the left at most w - 2).
            let (x0, fx, _) = axis(x, w);
            let (y0, fy, y1) = axis(y, h);
            let wv = _mm256_set1_epi32(w as i32);
            let top = _mm256_add_epi32(_mm256_mullo_epi32(y0, wv), x0);
            let step = _mm256_mullo_epi32(_mm256_sub_epi32(y1, y0), wv);
            let (mut t, mut b) = ([0i32; 8], [0i32; 8]);
            // SAFETY: eight i32 each, written unaligned.
            unsafe {
                _mm256_storeu_si256(t.as_mut_ptr().cast(), top);
                _mm256_storeu_si256(b.as_mut_ptr().cast(), _mm256_add_epi32(top, step));
            }
            Cells {
                top: t,
                bottom: b,
                fx,
                fy,
                len: w * h,
            }
        }

        /// The samples of `p` (of the cells' plane size) at the points,
        /// as [`super::BilinearCell::sample`].
        ///
        /// Each cell's two samples of a row are read as one 8-byte load
        /// and the eight cells' pairs shuffled into left and right
        /// samples. AVX2's gathers read the same values, but were slower
        /// on the 2-core AMD EPYC VM (one thread, 640x480,
        /// `benches/merge.rs`, fastest of two interleaved runs: the flow
        /// confidence 5.20 -> 4.07 ms, the residuals 2.87 -> 1.74 ms).
        ///
        /// Not built for AVX2 itself but always inlined, into the AVX2
        /// rows that call it: built for AVX2, it stayed a call there (4 to
        /// 5% of the real-time tier's CPU time in the call and its
        /// argument passing). Safe to call: cells exist only where the
        /// CPU has AVX2 (their constructor is built for it).
        ///
        /// # Panics
        /// If `p` is not of the cells' plane size.
        #[inline(always)]
        pub fn sample(&self, p: &Plane) -> __m256 {
            assert_eq!(p.data().len(), self.len, "a plane of the cells' size");
            let d = p.data();
            // SAFETY: the CPU has AVX2 (above).
            unsafe {
                let (d00, d01) = pairs!(d, &self.top);
                let (d10, d11) = pairs!(d, &self.bottom);
                let top = _mm256_add_ps(d00, _mm256_mul_ps(self.fx, _mm256_sub_ps(d01, d00)));
                let bottom = _mm256_add_ps(d10, _mm256_mul_ps(self.fx, _mm256_sub_ps(d11, d10)));
                _mm256_add_ps(top, _mm256_mul_ps(self.fy, _mm256_sub_ps(bottom, top)))
            }
        }
    }
    /// Whether [`bicubic_row`] takes planes of `w` x `h`: four samples
    /// each way (so that some points need no clamped tap), indices that
    /// fit in `i32` and columns that are exact in `f32`.
    pub(super) fn bicubic_fits(w: usize, h: usize) -> bool {
        w >= 4 && h >= 4 && w < 1 << 24 && w * h < i32::MAX as usize
    }

    /// Row `y` of [`super::warp_bicubic`] into `out`, eight pixels at a
    /// time where all eight read no clamped tap (the point's cell at
    /// least one sample from the top and left edges and two from the
    /// others), by the operations of [`super::sample_bicubic`]'s inside
    /// case in the same order; the other pixels through it.
    ///
    /// Each of the eight points' four samples of a tap row is one 16-byte
    /// load, and two 4x4 transposes make them four vectors, a tap each.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    ///
    /// # Panics
    /// If the plane does not suit ([`bicubic_fits`]) or the rows are not
    /// of its width.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn bicubic_row(p: &Plane, y: usize, ur: &[f32], vr: &[f32], out: &mut [f32]) {
        let (w, h) = (p.width(), p.height());
        assert!(bicubic_fits(w, h) && y < h);
        assert!(ur.len() == w && vr.len() == w && out.len() == w);
        let d = p.data();
        let scalar = |x: usize| super::sample_bicubic(p, x as f32 + ur[x], y as f32 + vr[x]);
        let keys = |t: __m256| {
            // [`keys4`], each polynomial as it is written there.
            let (t2, half) = (_mm256_mul_ps(t, t), _mm256_set1_ps(0.5));
            let t3 = _mm256_mul_ps(t2, t);
            let c = _mm256_set1_ps;
            [
                _mm256_sub_ps(
                    _mm256_add_ps(_mm256_mul_ps(c(-0.5), t3), t2),
                    _mm256_mul_ps(half, t),
                ),
                _mm256_add_ps(
                    _mm256_sub_ps(_mm256_mul_ps(c(1.5), t3), _mm256_mul_ps(c(2.5), t2)),
                    c(1.0),
                ),
                _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(c(-1.5), t3), _mm256_mul_ps(c(2.0), t2)),
                    _mm256_mul_ps(half, t),
                ),
                _mm256_sub_ps(_mm256_mul_ps(half, t3), _mm256_mul_ps(half, t2)),
            ]
        };
        let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let (zero, yf) = (_mm256_setzero_ps(), _mm256_set1_ps(y as f32));
        let (maxx, maxy) = (
            _mm256_set1_ps((w - 1) as f32),
            _mm256_set1_ps((h - 1) as f32),
        );
        let whole = w / 8 * 8;
        for x in (0..whole).step_by(8) {
            // SAFETY: x + 8 <= w, the rows' length.
            let (u, v) = unsafe { (load(ur, x), load(vr, x)) };
            // The clamp keeps a NaN, whose truncation (i32::MIN) fails the
            // test below.
            let xs = _mm256_add_ps(_mm256_add_ps(_mm256_set1_ps(x as f32), lanes), u);
            let xc = _mm256_min_ps(maxx, _mm256_max_ps(zero, xs));
            let yc = _mm256_min_ps(maxy, _mm256_max_ps(zero, _mm256_add_ps(yf, v)));
            let (x0, y0) = (_mm256_cvttps_epi32(xc), _mm256_cvttps_epi32(yc));
            let inside = |i: __m256i, n: usize| {
                let low = _mm256_cmpgt_epi32(i, _mm256_setzero_si256());
                _mm256_and_si256(low, _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32 - 2), i))
            };
            let both = _mm256_and_si256(inside(x0, w), inside(y0, h));
            if _mm256_movemask_ps(_mm256_castsi256_ps(both)) != 0xFF {
                for (k, o) in out[x..x + 8].iter_mut().enumerate() {
                    *o = scalar(x + k);
                }
                continue;
            }
            let wx = keys(_mm256_sub_ps(xc, _mm256_cvtepi32_ps(x0)));
            let wy = keys(_mm256_sub_ps(yc, _mm256_cvtepi32_ps(y0)));
            let wv = _mm256_set1_epi32(w as i32);
            let first = _mm256_sub_epi32(
                _mm256_add_epi32(
                    _mm256_mullo_epi32(_mm256_sub_epi32(y0, _mm256_set1_epi32(1)), wv),
                    x0,
                ),
                _mm256_set1_epi32(1),
            );
            let mut at = [0i32; 8];
            // SAFETY: eight i32, written unaligned.
            unsafe { _mm256_storeu_si256(at.as_mut_ptr().cast(), first) };
            let mut acc = zero;
            for (j, &wyj) in wy.iter().enumerate() {
                let four = |k: usize| {
                    let i = at[k] as usize + j * w;
                    // SAFETY: the cell is inside (tested), so the four
                    // samples from its tap row's first are in the plane.
                    assert!(i + 4 <= d.len());
                    unsafe { _mm_loadu_ps(d.as_ptr().add(i)) }
                };
                // Lane k's four samples in the low half, lane k + 4's in
                // the high half; then transposed, a tap per vector.
                let q: [__m256; 4] =
                    std::array::from_fn(|k| _mm256_setr_m128(four(k), four(k + 4)));
                let (a, b) = (
                    _mm256_unpacklo_ps(q[0], q[1]),
                    _mm256_unpackhi_ps(q[0], q[1]),
                );
                let (c, e) = (
                    _mm256_unpacklo_ps(q[2], q[3]),
                    _mm256_unpackhi_ps(q[2], q[3]),
                );
                let r = [
                    _mm256_shuffle_ps::<0x44>(a, c),
                    _mm256_shuffle_ps::<0xEE>(a, c),
                    _mm256_shuffle_ps::<0x44>(b, e),
                    _mm256_shuffle_ps::<0xEE>(b, e),
                ];
                let s = _mm256_add_ps(_mm256_mul_ps(wx[0], r[0]), _mm256_mul_ps(wx[1], r[1]));
                let s = _mm256_add_ps(s, _mm256_mul_ps(wx[2], r[2]));
                let s = _mm256_add_ps(s, _mm256_mul_ps(wx[3], r[3]));
                acc = _mm256_add_ps(acc, _mm256_mul_ps(wyj, s));
            }
            // SAFETY: x + 8 <= w, the row's length.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(x), acc) };
        }
        for (x, o) in out.iter_mut().enumerate().skip(whole) {
            *o = scalar(x);
        }
    }
}

/// Keys bicubic (a = -0.5, [`keys4`]) sample at (x, y), coordinates clamped.
#[inline]
pub fn sample_bicubic(p: &Plane, x: f32, y: f32) -> f32 {
    let (w, h) = (p.width() as isize, p.height() as isize);
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    // Both are >= 0, so truncation is the floor.
    let (x0, y0) = (x as u32 as isize, y as u32 as isize);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let wx = keys4(fx);
    let wy = keys4(fy);
    let d = p.data();
    let mut acc = 0.0;
    if x0 >= 1 && y0 >= 1 && x0 + 2 < w && y0 + 2 < h {
        // Inside: no tap needs its clamp (the same sums in the same order).
        let first = ((y0 - 1) * w + x0 - 1) as usize;
        for (j, &wyj) in wy.iter().enumerate() {
            let row = &d[first + j * w as usize..][..4];
            acc += wyj * (wx[0] * row[0] + wx[1] * row[1] + wx[2] * row[2] + wx[3] * row[3]);
        }
        return acc;
    }
    for (j, &wyj) in wy.iter().enumerate() {
        let yy = (y0 + j as isize - 1).clamp(0, h - 1) as usize;
        let row = &d[yy * w as usize..(yy + 1) * w as usize];
        let mut r = 0.0;
        for (i, &wxi) in wx.iter().enumerate() {
            let xx = (x0 + i as isize - 1).clamp(0, w - 1) as usize;
            r += wxi * row[xx];
        }
        acc += wyj * r;
    }
    acc
}

/// `p(x + u(x), y + v(x))` with bicubic interpolation ([`sample_bicubic`]
/// at every pixel; in AVX2 where the CPU has it, the same bits).
pub fn warp_bicubic(p: &Plane, u: &Plane, v: &Plane) -> Plane {
    let mut out = Plane::new(0, 0);
    warp_bicubic_into(p, u, v, &mut out);
    out
}

/// [`warp_bicubic`] into `out`, a plane kept from call to call.
pub fn warp_bicubic_into(p: &Plane, u: &Plane, v: &Plane, out: &mut Plane) {
    let w = p.width();
    out.reshape(w, p.height());
    #[cfg(target_arch = "x86_64")]
    if has_avx2() && avx2::bicubic_fits(p.width(), p.height()) {
        out.data_mut()
            .par_chunks_mut(w)
            .enumerate()
            // SAFETY: the CPU has AVX2 and the plane suits the rows.
            .for_each(|(y, row)| unsafe { avx2::bicubic_row(p, y, u.row(y), v.row(y), row) });
        return;
    }
    warp_with(p, u, v, sample_bicubic, out)
}

/// Backward warping with the given point sampler (a type parameter, not
/// a function pointer, so the sampler is inlined into the row loop), into
/// `out` (of `p`'s size).
fn warp_with<S: Fn(&Plane, f32, f32) -> f32 + Sync>(
    p: &Plane,
    u: &Plane,
    v: &Plane,
    sample: S,
    out: &mut Plane,
) {
    let w = p.width();
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let (ur, vr) = (u.row(y), v.row(y));
            for (x, o) in row.iter_mut().enumerate() {
                *o = sample(p, x as f32 + ur[x], y as f32 + vr[x]);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_sampling_is_exact_on_linear_ramps() {
        let p = Plane::from_fn(9, 7, |x, y| 2.0 * x as f32 - 3.0 * y as f32);
        for &(x, y) in &[(0.5f32, 0.25f32), (7.9, 5.1), (3.0, 3.0), (8.0, 6.0)] {
            assert!((sample_bilinear(&p, x, y) - (2.0 * x - 3.0 * y)).abs() < 1e-5);
        }
        // Clamped outside.
        assert_eq!(sample_bilinear(&p, -5.0, 0.0), 0.0);
    }

    #[test]
    fn bicubic_sampling_reproduces_quadratics() {
        // Keys' kernel is exact for polynomials up to degree 2.
        let p = Plane::from_fn(12, 12, |x, y| {
            let (x, y) = (x as f32, y as f32);
            0.1 * x * x - 0.2 * x * y + 0.3 * y
        });
        for &(x, y) in &[(4.3f32, 5.6f32), (6.5, 6.5), (5.0, 4.25)] {
            let want = 0.1 * x * x - 0.2 * x * y + 0.3 * y;
            assert!((sample_bicubic(&p, x, y) - want).abs() < 1e-4, "{x} {y}");
        }
    }

    #[test]
    fn bicubic_warp_is_the_sampler_bit_for_bit() {
        // Sizes below, at and above the vector rows' minimum, widths with
        // and without a remainder of eight; flows that stay inside, reach
        // each edge and leave the plane, so that every group of eight is
        // whole, mixed or outside.
        for (w, h) in [(3, 5), (4, 4), (8, 4), (9, 7), (16, 5), (37, 23), (64, 9)] {
            let p = Plane::from_fn(w, h, |x, y| ((x * 29 + y * 13) % 31) as f32 * 0.37 - 4.0);
            for reach in [0.3f32, 1.7, 6.0] {
                let u = Plane::from_fn(w, h, |x, y| reach * ((x * 3 + y) as f32 * 0.61).sin());
                let v =
                    Plane::from_fn(w, h, |x, y| reach * ((x + 2 * y) as f32 * 0.43).cos() - 0.1);
                let got = warp_bicubic(&p, &u, &v);
                let mut want = Plane::new(w, h);
                warp_with(&p, &u, &v, sample_bicubic, &mut want);
                let bits = |q: &Plane| q.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{w}x{h}, reach {reach}");
            }
        }
    }

    #[test]
    fn cells() {
        assert_eq!(bilinear_cell(-3.0, 5), (0, 0.0));
        assert_eq!(bilinear_cell(4.0, 5), (3, 1.0));
        assert_eq!(bilinear_cell(2.25, 5), (2, 0.25));
        assert_eq!(bilinear_cell(0.7, 1), (0, 0.0));
    }
}
