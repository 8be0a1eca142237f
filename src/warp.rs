//! Backward warping on the HR grid as a linear operator, with its exact
//! adjoint, and the upscaling of LR flow fields to HR.
//!
//! `WarpOp` built from a flow `w` (target grid -> source grid) computes
//! `(W x)(q) = x(q + w(q))` by bilinear interpolation; `adjoint` spreads a
//! target-grid plane back with the same weights, so `<W x, y> = <x, W^T y>`
//! exactly. Target pixels whose source position falls outside the source
//! frame are invalid: they read 0 and are reported by [`WarpOp::valid`].

use rayon::prelude::*;

use crate::flow::Flow;
use crate::frame::Plane;
use crate::interp::{Grid, Method, resize_plane};
use crate::ops::kernel::linear2;
use crate::ops::sample::bilinear_cell;

/// A bilinear backward warp as a sparse operator.
///
/// Each target pixel keeps its footprint's top-left index and its two
/// fractions (12 bytes); the four weights are formed from them where they
/// are used, with the same arithmetic as a stored table. The solver applies
/// a warp and its adjoint some twenty times per frame and is bound by
/// memory traffic, so the operator is kept small.
#[derive(Clone, Debug)]
pub struct WarpOp {
    src: (usize, usize),
    dst: (usize, usize),
    /// Top-left source index of each target pixel's 2x2 footprint;
    /// [`INVALID`] where the pixel reads outside the source.
    base: Vec<u32>,
    /// The bilinear fractions (x, y) within the footprint.
    frac: Vec<[f32; 2]>,
}

/// The base of a target pixel that reads outside the source.
const INVALID: u32 = u32::MAX;

/// The bilinear weights (top-left, top-right, bottom-left, bottom-right)
/// of the fractions `f`.
#[inline]
fn weights(f: [f32; 2]) -> [f32; 4] {
    let ([ax, bx], [ay, by]) = (linear2(f[0]), linear2(f[1]));
    [ax * ay, bx * ay, ax * by, bx * by]
}

impl WarpOp {
    /// The warp reading a `src_w` x `src_h` plane at `q + flow(q)` for every
    /// pixel `q` of the flow's grid.
    pub fn new(flow: &Flow, src_w: usize, src_h: usize) -> Self {
        Self::sampling(flow, src_w, src_h, 1)
    }

    /// The warp reading a `src_w` x `src_h` plane at `step q + flow(q)` for
    /// every pixel `q` of the flow's grid: with `step` the scale, an LR
    /// frame's samples read from the HR grid (the flow in HR pixels).
    pub fn sampling(flow: &Flow, src_w: usize, src_h: usize, step: usize) -> Self {
        Self::new_on(flow, src_w, src_h, step, crate::ops::sample::has_avx2())
    }

    /// [`WarpOp::sampling`], its rows in AVX2 if `avx2` (which the CPU has).
    fn new_on(flow: &Flow, src_w: usize, src_h: usize, step: usize, avx2: bool) -> Self {
        let (w, h) = (flow.width(), flow.height());
        let n = w * h;
        assert!(src_w * src_h < INVALID as usize, "warp source too large");
        // Zeroed memory, written below in full (a fill with INVALID would
        // write it twice).
        let mut base = vec![0u32; n];
        let mut frac = vec![[0f32; 2]; n];
        let rows = w.max(1);
        // The vector rows' indices are i32 and their columns exact in f32.
        let avx2 = avx2 && src_w * src_h < i32::MAX as usize && w * step < 1 << 24;
        base.par_chunks_mut(rows)
            .zip(frac.par_chunks_mut(rows))
            .zip(
                flow.u
                    .data()
                    .par_chunks(rows)
                    .zip(flow.v.data().par_chunks(rows)),
            )
            .enumerate()
            .for_each(|(y, ((brow, frow), (ur, vr)))| {
                let mut from = 0;
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: the CPU has AVX2 and the sizes suit (above).
                    from = unsafe { avx2::cells(y, step, ur, vr, (src_w, src_h), brow, frow) };
                }
                let sy = (y * step) as f32;
                for x in from..ur.len() {
                    let c = cell((x * step) as f32 + ur[x], sy + vr[x], src_w, src_h);
                    (brow[x], frow[x]) = c.unwrap_or((INVALID, [0.0; 2]));
                }
            });
        WarpOp {
            src: (src_w, src_h),
            dst: (w, h),
            base,
            frac,
        }
    }

    /// Offsets of the 2x2 footprint, collapsed on 1-pixel-wide sources.
    ///
    /// Every valid base `b` has `b + offsets()[3] < src_w * src_h`: the
    /// footprint's top-left corner is at most column `src_w - 2` and row
    /// `src_h - 2` ([`bilinear_cell`]), or 0 on an axis of one sample,
    /// whose offset is 0. The kernels index the source unchecked on that
    /// ground.
    fn offsets(&self) -> [usize; 4] {
        let dx = usize::from(self.src.0 > 1);
        let dy = if self.src.1 > 1 { self.src.0 } else { 0 };
        [0, dx, dy, dy + dx]
    }

    /// 1 where the target pixel reads inside the source, else 0.
    pub fn valid(&self) -> Plane {
        let data = self
            .base
            .par_iter()
            .map(|&b| if b == INVALID { 0.0 } else { 1.0 })
            .collect();
        Plane::from_vec(self.dst.0, self.dst.1, data)
    }

    /// `W x`.
    pub fn apply(&self, x: &Plane) -> Plane {
        let mut out = Plane::new(self.dst.0, self.dst.1);
        self.apply_into(x, &mut out);
        out
    }

    /// `W x` into `out` (the target size); invalid pixels read 0.
    pub fn apply_into(&self, x: &Plane, out: &mut Plane) {
        assert_eq!((out.width(), out.height()), self.dst, "warp target size");
        let rows = self.dst.0.max(1);
        out.data_mut()
            .par_chunks_mut(rows)
            .enumerate()
            .for_each(|(y, o)| self.apply_row(x, y, o));
    }

    /// Row `y` of `W x` into `out` (one target row).
    pub fn apply_row(&self, x: &Plane, y: usize, out: &mut [f32]) {
        assert_eq!((x.width(), x.height()), self.src, "warp source size");
        let off = self.offsets();
        let src = x.data();
        let r = y * self.dst.0..(y + 1) * self.dst.0;
        let (b, f) = (&self.base[r.clone()], &self.frac[r]);
        for ((o, &b), &f) in out.iter_mut().zip(b).zip(f) {
            if b == INVALID {
                *o = 0.0;
                continue;
            }
            let (b, w) = (b as usize, weights(f));
            // SAFETY: `b + off[k] < src.len()` for every valid base
            // ([`Self::offsets`]), and `src` has the source size (asserted).
            let at = |k: usize| unsafe { *src.get_unchecked(b + off[k]) };
            *o = w[0] * at(0) + w[1] * at(1) + w[2] * at(2) + w[3] * at(3);
        }
    }

    /// `(W x)` at target pixels `(c, y)` for each column `c` of `cols`,
    /// into `out` (one per column): [`Self::apply_row`]'s values there.
    pub fn apply_at(&self, x: &Plane, y: usize, cols: &[u32], out: &mut [f32]) {
        assert_eq!((x.width(), x.height()), self.src, "warp source size");
        let off = self.offsets();
        let src = x.data();
        let (b, f) = (&self.base[y * self.dst.0..], &self.frac[y * self.dst.0..]);
        for (o, &c) in out.iter_mut().zip(cols) {
            let (b, f) = (b[c as usize], f[c as usize]);
            if b == INVALID {
                *o = 0.0;
                continue;
            }
            let (b, w) = (b as usize, weights(f));
            // SAFETY: as in `apply_row`.
            let at = |k: usize| unsafe { *src.get_unchecked(b + off[k]) };
            *o = w[0] * at(0) + w[1] * at(1) + w[2] * at(2) + w[3] * at(3);
        }
    }

    /// `W^T r'` into `out` (the source size, overwritten), where `r'` is
    /// the target-size plane holding `r[j][i]` at `(cols[i], rows[j])` and
    /// zero elsewhere (both strictly increasing): [`Self::adjoint_into`]
    /// of `r'`, the same sums in the same order, without making `r'`.
    pub fn adjoint_at_into(&self, r: &Plane, cols: &[u32], rows: &[u32], out: &mut Plane) {
        assert_eq!(
            (r.width(), r.height()),
            (cols.len(), rows.len()),
            "one sample a place"
        );
        assert!(
            cols.last().is_none_or(|&c| (c as usize) < self.dst.0)
                && rows.last().is_none_or(|&y| (y as usize) < self.dst.1),
            "places inside the warp's target"
        );
        assert_eq!((out.width(), out.height()), self.src, "warp source size");
        let off = self.offsets();
        let o = out.data_mut();
        o.fill(0.0);
        for (&y, rr) in rows.iter().zip(r.data().chunks_exact(cols.len().max(1))) {
            let (b, f) = (
                &self.base[y as usize * self.dst.0..],
                &self.frac[y as usize * self.dst.0..],
            );
            for (&c, &v) in cols.iter().zip(rr) {
                let (b, f) = (b[c as usize], f[c as usize]);
                if b == INVALID || v == 0.0 {
                    continue;
                }
                let (b, w) = (b as usize, weights(f));
                for k in 0..4 {
                    // SAFETY: as in `adjoint_into`.
                    unsafe { *o.get_unchecked_mut(b + off[k]) += w[k] * v };
                }
            }
        }
    }

    /// The target size.
    pub fn target_size(&self) -> (usize, usize) {
        self.dst
    }

    /// `W^T r`: spreads `r` back onto the source grid.
    pub fn adjoint(&self, r: &Plane) -> Plane {
        let mut out = Plane::new(self.src.0, self.src.1);
        self.adjoint_into(r, &mut out);
        out
    }

    /// `W^T r` into `out` (the source size), overwriting it.
    pub fn adjoint_into(&self, r: &Plane, out: &mut Plane) {
        assert_eq!((r.width(), r.height()), self.dst, "warp target size");
        assert_eq!((out.width(), out.height()), self.src, "warp source size");
        let off = self.offsets();
        let o = out.data_mut();
        o.fill(0.0);
        let targets = self.base.iter().zip(&self.frac).zip(r.data());
        if off[1] != 1 || off[2] < 2 {
            // A source one sample wide or high: footprints collapse.
            for ((&b, &f), &v) in targets {
                // A zero spreads nothing (the adjoint of decimation is
                // zero at three HR samples in four).
                if b == INVALID || v == 0.0 {
                    continue;
                }
                let (b, w) = (b as usize, weights(f));
                for k in 0..4 {
                    // SAFETY: `b + off[k] < o.len()` for every valid base
                    // ([`Self::offsets`]), and `out` has the source size
                    // (asserted). Unchecked, the adjoint took 0.94-0.98x
                    // the time.
                    unsafe { *o.get_unchecked_mut(b + off[k]) += w[k] * v };
                }
            }
            return;
        }
        // Under a smooth flow the next target's footprint starts where
        // this one's right column is, so each sum would wait on the store
        // of the one before it. That column's two sums are held instead
        // (`held`: its top index and both values) and become the next
        // footprint's left column when it starts there; any other
        // footprint first stores them. Each sample gets the same
        // additions in the same order: the same bits.
        let row = off[2];
        let mut held: Option<(usize, f32, f32)> = None;
        // SAFETY (every access below): as in the loop above; the held
        // column is a valid footprint's right column.
        let at = |o: &[f32], i: usize| unsafe { *o.get_unchecked(i) };
        let put = |o: &mut [f32], i: usize, v: f32| unsafe { *o.get_unchecked_mut(i) = v };
        for ((&b, &f), &v) in targets {
            if b == INVALID || v == 0.0 {
                continue;
            }
            let (b, w) = (b as usize, weights(f));
            let (top, bottom) = match held {
                Some((i, top, bottom)) if i == b => (top, bottom),
                other => {
                    if let Some((i, top, bottom)) = other {
                        put(o, i, top);
                        put(o, i + row, bottom);
                    }
                    (at(o, b), at(o, b + row))
                }
            };
            put(o, b, top + w[0] * v);
            put(o, b + row, bottom + w[2] * v);
            held = Some((
                b + 1,
                at(o, b + 1) + w[1] * v,
                at(o, b + row + 1) + w[3] * v,
            ));
        }
        if let Some((i, top, bottom)) = held {
            put(o, i, top);
            put(o, i + row, bottom);
        }
    }
}

/// The footprint of the source position (sx, sy) in a `w` x `h` source:
/// its top-left index and fractions, or `None` more than half a pixel
/// outside the source (or at a NaN). Half a pixel of tolerance at the
/// edges, clamped there.
#[inline]
fn cell(sx: f32, sy: f32, w: usize, h: usize) -> Option<(u32, [f32; 2])> {
    let (maxx, maxy) = (w as f32 - 1.0, h as f32 - 1.0);
    if !(sx >= -0.5 && sy >= -0.5 && sx <= maxx + 0.5 && sy <= maxy + 0.5) {
        return None;
    }
    let (x0, fx) = bilinear_cell(sx, w);
    let (y0, fy) = bilinear_cell(sy, h);
    Some(((y0 * w + x0) as u32, [fx, fy]))
}

/// [`WarpOp::new`]'s rows in AVX2.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::INVALID;
    use crate::ops::sample::avx2::axis;

    /// Row `y`'s footprints eight at a time (target `x` reading the source
    /// at `step x + u`, `step y + v`), as [`super::cell`] makes them lane
    /// by lane (the same comparisons, the same clamps and truncations: the
    /// same bits); returns where the scalar rest begins.
    /// Lanes outside the source are written as [`INVALID`] and zero
    /// fractions, as the scalar rest writes them.
    ///
    /// # Safety
    /// The CPU must have AVX2; the source has fewer than `i32::MAX`
    /// samples and the row times `step` is below `2^24`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn cells(
        y: usize,
        step: usize,
        ur: &[f32],
        vr: &[f32],
        (w, h): (usize, usize),
        base: &mut [u32],
        frac: &mut [[f32; 2]],
    ) -> usize {
        let n = ur.len();
        assert!(vr.len() == n && base.len() == n && frac.len() == n);
        let whole = n / 8 * 8;
        let st = step as f32;
        let lanes = _mm256_setr_ps(
            0.0,
            st,
            2.0 * st,
            3.0 * st,
            4.0 * st,
            5.0 * st,
            6.0 * st,
            7.0 * st,
        );
        let yf = _mm256_set1_ps((y * step) as f32);
        let (lo, hix, hiy) = (
            _mm256_set1_ps(-0.5),
            _mm256_set1_ps((w as f32 - 1.0) + 0.5),
            _mm256_set1_ps((h as f32 - 1.0) + 0.5),
        );
        let wv = _mm256_set1_epi32(w as i32);
        for x in (0..whole).step_by(8) {
            // SAFETY: x + 8 <= n, the length of every row (asserted).
            unsafe {
                let sx = _mm256_add_ps(
                    _mm256_add_ps(_mm256_set1_ps((x * step) as f32), lanes),
                    _mm256_loadu_ps(ur.as_ptr().add(x)),
                );
                let sy = _mm256_add_ps(yf, _mm256_loadu_ps(vr.as_ptr().add(x)));
                // Ordered comparisons: false at a NaN, as in `cell`.
                let inside = _mm256_and_ps(
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_GE_OQ>(sx, lo),
                        _mm256_cmp_ps::<_CMP_GE_OQ>(sy, lo),
                    ),
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_LE_OQ>(sx, hix),
                        _mm256_cmp_ps::<_CMP_LE_OQ>(sy, hiy),
                    ),
                );
                let (x0, fx, _) = axis(sx, w);
                let (y0, fy, _) = axis(sy, h);
                let b = _mm256_add_epi32(_mm256_mullo_epi32(y0, wv), x0);
                let b = _mm256_blendv_epi8(
                    _mm256_set1_epi32(INVALID as i32),
                    b,
                    _mm256_castps_si256(inside),
                );
                _mm256_storeu_si256(base.as_mut_ptr().add(x).cast(), b);
                let (fx, fy) = (_mm256_and_ps(fx, inside), _mm256_and_ps(fy, inside));
                // [fx, fy] pairs: lanes 0-1 and 4-5, then 2-3 and 6-7.
                let (a, c) = (_mm256_unpacklo_ps(fx, fy), _mm256_unpackhi_ps(fx, fy));
                let out = frac.as_mut_ptr().add(x).cast::<f32>();
                _mm256_storeu_ps(out, _mm256_permute2f128_ps::<0x20>(a, c));
                _mm256_storeu_ps(out.add(8), _mm256_permute2f128_ps::<0x31>(a, c));
            }
        }
        whole
    }
}

/// The HR version of an LR flow: each component interpolated to
/// `out_w` x `out_h` on the observation model's grid and scaled by `scale`.
pub fn upscale_flow(f: &Flow, scale: usize, grid: Grid, out_w: usize, out_h: usize) -> Flow {
    let up = |p: &Plane| {
        let mut q = resize_plane(p, scale, out_w, out_h, Method::Bilinear, grid);
        let k = scale as f32;
        q.data_mut()
            .par_chunks_mut(1 << 14)
            .for_each(|c| c.iter_mut().for_each(|v| *v *= k));
        q
    };
    Flow {
        u: up(&f.u),
        v: up(&f.v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| ((x * 13 + y * 7) % 17) as f32 + 0.1 * x as f32)
    }

    #[test]
    fn integer_shift_moves_samples() {
        let x = pattern(12, 9);
        let op = WarpOp::new(&Flow::constant(12, 9, 2.0, -1.0), 12, 9);
        let y = op.apply(&x);
        assert_eq!(y.get(3, 4), x.get(5, 3));
        let valid = op.valid();
        assert_eq!(valid.get(3, 4), 1.0);
        assert_eq!(valid.get(11, 4), 0.0, "reads past the right edge");
        assert_eq!(valid.get(3, 0), 0.0, "reads above the top edge");
    }

    #[test]
    fn adjoint_identity() {
        let f = Flow {
            u: Plane::from_fn(15, 11, |x, y| 0.3 * (x as f32 * 0.7).sin() + 0.1 * y as f32),
            v: Plane::from_fn(15, 11, |x, y| -0.6 + 0.05 * (x + y) as f32),
        };
        let op = WarpOp::new(&f, 15, 11);
        let x = pattern(15, 11);
        let r = Plane::from_fn(15, 11, |x, y| (x as f32 - 7.0) * 0.3 + (y % 3) as f32);
        let lhs: f64 = op
            .apply(&x)
            .data()
            .iter()
            .zip(r.data())
            .map(|(&a, &b)| a as f64 * b as f64)
            .sum();
        let rhs: f64 = x
            .data()
            .iter()
            .zip(op.adjoint(&r).data())
            .map(|(&a, &b)| a as f64 * b as f64)
            .sum();
        assert!((lhs - rhs).abs() < 1e-3 * lhs.abs(), "{lhs} vs {rhs}");
    }

    #[test]
    fn warp_and_adjoint_match_a_checked_reference() {
        // Per pixel, with checked indexing: the cell and weights of each
        // target pixel, its sum, and its spread, in target order. Sources
        // of one row or column, flows reaching past every edge.
        // Smooth flows too, whose footprints overlap their neighbours'
        // along long runs (as on real video; the adjoint holds the shared
        // column's sums across them), broken by a jump, invalid pixels and
        // zero residuals; and contracting ones, where neighbours share a
        // footprint or step back.
        let sizes = [(1, 1), (1, 5), (6, 1), (2, 2), (9, 7), (16, 3), (40, 9)];
        for ((w, h), kind) in sizes.into_iter().flat_map(|s| [(s, 0), (s, 1), (s, 2)]) {
            let f = if kind == 1 {
                Flow {
                    u: Plane::from_fn(w, h, |x, y| {
                        0.4 + 0.02 * x as f32 + if x == 17 && y == 4 { 3.0 } else { 0.0 }
                    }),
                    v: Plane::from_fn(w, h, |x, y| -0.3 + 0.05 * y as f32 + 0.01 * x as f32),
                }
            } else if kind == 2 {
                Flow {
                    u: Plane::from_fn(w, h, |x, y| {
                        0.3 - 0.45 * x as f32 + if (x + y) % 5 == 0 { -1.2 } else { 0.0 }
                    }),
                    v: Plane::from_fn(w, h, |x, y| 0.2 - 0.1 * y as f32 + 0.03 * x as f32),
                }
            } else {
                Flow {
                    u: Plane::from_fn(w, h, |x, y| 1.7 * ((x * 3 + y) as f32 * 0.9).sin() - 0.2),
                    v: Plane::from_fn(w, h, |x, y| 1.3 * ((x + 2 * y) as f32 * 0.7).cos() + 0.1),
                }
            };
            let op = WarpOp::new(&f, w, h);
            let (x, r) = (
                pattern(w, h),
                Plane::from_fn(w, h, |a, b| {
                    if (a + 3 * b) % 7 == 0 {
                        0.0
                    } else {
                        (a * 5 + b) as f32 * 0.37 - 3.0
                    }
                }),
            );
            let mut fwd = Plane::new(w, h);
            let mut adj = Plane::new(w, h);
            for ty in 0..h {
                for tx in 0..w {
                    let (sx, sy) = (tx as f32 + f.u.get(tx, ty), ty as f32 + f.v.get(tx, ty));
                    let inside = (-0.5..=w as f32 - 0.5).contains(&sx)
                        && (-0.5..=h as f32 - 0.5).contains(&sy);
                    if !inside {
                        continue;
                    }
                    let ((x0, fx), (y0, fy)) = (bilinear_cell(sx, w), bilinear_cell(sy, h));
                    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                    let wt = weights([fx, fy]);
                    let taps = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)];
                    let mut sum = 0.0;
                    for (k, &(a, b)) in taps.iter().enumerate() {
                        sum = if k == 0 {
                            wt[0] * x.get(a, b)
                        } else {
                            sum + wt[k] * x.get(a, b)
                        };
                        if r.get(tx, ty) != 0.0 {
                            let d = adj.get(a, b) + wt[k] * r.get(tx, ty);
                            adj.set(a, b, d);
                        }
                    }
                    fwd.set(tx, ty, sum);
                }
            }
            assert_eq!(op.apply(&x), fwd, "{w}x{h} warp");
            assert_eq!(op.adjoint(&r), adj, "{w}x{h} adjoint");
        }
    }

    #[test]
    fn vector_tables_are_the_scalar_tables() {
        // Widths with and without a remainder of eight, sources of one
        // column or row and of other sizes than the target, flows inside,
        // at the half-pixel tolerance and past it, and NaNs.
        let cases = [
            (8, 3, 8, 3),
            (17, 5, 17, 5),
            (37, 9, 20, 12),
            (16, 4, 1, 4),
            (24, 2, 24, 1),
        ];
        for ((w, h, sw, sh), step) in cases.into_iter().flat_map(|c| [(c, 1), (c, 2), (c, 3)]) {
            for reach in [0.2f32, 2.0, 9.0] {
                let mut f = Flow {
                    u: Plane::from_fn(w, h, |x, y| reach * ((x * 5 + y) as f32 * 0.77).sin()),
                    v: Plane::from_fn(w, h, |x, y| reach * ((x + 3 * y) as f32 * 0.53).cos()),
                };
                f.u.set(3, 1, f32::NAN);
                f.v.set(w - 1, h - 1, f32::NAN);
                f.u.set(5, 0, -0.5);
                f.u.set(6, 0, sw as f32 - 6.5);
                let vector = WarpOp::new_on(&f, sw, sh, step, crate::ops::sample::has_avx2());
                let scalar = WarpOp::new_on(&f, sw, sh, step, false);
                let case = format!("{w}x{h} from {sw}x{sh}, {reach}, step {step}");
                assert_eq!(vector.base, scalar.base, "{case}");
                let bits = |op: &WarpOp| -> Vec<[u32; 2]> {
                    op.frac.iter().map(|f| f.map(f32::to_bits)).collect()
                };
                assert_eq!(bits(&vector), bits(&scalar), "{case}");
                assert!(scalar.base.contains(&INVALID), "{case}");
                // (Larger steps may leave a one-sample axis nothing valid.)
                let any = scalar.base.iter().any(|&b| b != INVALID);
                assert!(any || step > 1, "{case}");
            }
        }
    }

    #[test]
    fn sampling_reads_where_the_full_warp_reads_at_the_steps() {
        // A warp sampled every `s` pixels is the full warp's table at those
        // targets, bit for bit, for the flow taken there.
        let (w, h, s) = (40, 22, 2);
        let full = Flow {
            u: Plane::from_fn(w, h, |x, y| 3.0 * ((x * 3 + y) as f32 * 0.41).sin()),
            v: Plane::from_fn(w, h, |x, y| 2.0 * ((x + 2 * y) as f32 * 0.37).cos()),
        };
        let (lw, lh) = (w / s, h / s);
        let at = Flow {
            u: Plane::from_fn(lw, lh, |i, j| full.u.get(s * i, s * j)),
            v: Plane::from_fn(lw, lh, |i, j| full.v.get(s * i, s * j)),
        };
        let (a, b) = (WarpOp::new(&full, w, h), WarpOp::sampling(&at, w, h, s));
        assert_eq!(b.target_size(), (lw, lh));
        for j in 0..lh {
            for i in 0..lw {
                let (q, o) = (s * j * w + s * i, j * lw + i);
                assert_eq!(a.base[q], b.base[o], "({i}, {j})");
                assert_eq!(a.frac[q].map(f32::to_bits), b.frac[o].map(f32::to_bits));
            }
        }
        let x = pattern(w, h);
        let got = b.apply(&x);
        let want = a.apply(&x);
        for j in 0..lh {
            for i in 0..lw {
                assert_eq!(got.get(i, j).to_bits(), want.get(s * i, s * j).to_bits());
            }
        }
    }

    #[test]
    fn flow_upscaling_scales_vectors() {
        let f = Flow::constant(8, 6, 0.5, -0.25);
        let up = upscale_flow(&f, 2, Grid::Centred, 16, 12);
        assert!((up.u.get(7, 5) - 1.0).abs() < 1e-6);
        assert!((up.v.get(0, 11) + 0.5).abs() < 1e-6);
    }
}
