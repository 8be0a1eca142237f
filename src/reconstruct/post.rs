//! Optional post-steps after reconstruction: deblurring the HR estimate with
//! the observation model's own point-spread function, and median denoising.
//!
//! - [`psf`]: the 1-D HR-grid PSF of a [`Blur`](crate::observe::Blur) (the kernel behind
//!   [`observe::table`](crate::observe::table)), centred on a sample;
//!   defined in [`crate::observe`] and re-exported here.
//! - [`wiener_deblur`] / [`Wiener`]: Wiener deconvolution with that
//!   (separable) PSF, by FFT, with mirrored borders.
//! - [`median_denoise`]: a (2r+1) x (2r+1) median filter.
//! - [`DEFAULT_K`], [`DEFAULT_MEDIAN_RADIUS`], [`MAX_MEDIAN_RADIUS`]: the
//!   defaults and bounds the CLI's `wiener[:K]` and `median[:R]` use.
//!
//! Samples are `f32` codes; outputs are not clamped (writers clamp).

use std::f64::consts::PI;
use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::frame::Plane;
pub use crate::observe::psf;

/// Default noise-to-signal ratio of [`wiener_deblur`]: a moderate
/// sharpening that leaves 8-bit rounding noise and small reconstruction
/// errors mostly unamplified (the frequencies the blur attenuates to below
/// `sqrt(0.01) = 0.1` of their amplitude are boosted by at most about 5x).
pub const DEFAULT_K: f32 = 0.01;

/// Default radius of [`median_denoise`] (a 3 x 3 window).
pub const DEFAULT_MEDIAN_RADIUS: usize = 1;

/// Largest median radius the CLI accepts (an 11 x 11 window).
pub const MAX_MEDIAN_RADIUS: usize = 5;

/// Wiener deconvolution of `p` by the separable PSF `psf` (odd length,
/// centred, e.g. from [`psf`]) with noise-to-signal ratio `k` (typically
/// 0.001 to 0.1; [`DEFAULT_K`]); see [`Wiener`]. Builds the FFT plans for
/// this size; reuse a [`Wiener`] for a stream.
pub fn wiener_deblur(p: &Plane, psf: &[f32], k: f32) -> Plane {
    Wiener::new(p.width(), p.height(), psf, k).apply(p)
}

/// A Wiener deconvolution filter for one plane size and PSF, reusable from
/// frame to frame.
///
/// In the frequency domain, with `H` the PSF's transfer function (the
/// product `Hx(u) Hy(v)` of the two 1-D ones, as the PSF is separable) and
/// `Y` the blurred plane's spectrum:
///
/// ```text
/// X = (1 + K) conj(H) Y / (|H|^2 + K)
/// ```
///
/// This is the classic `conj(H) Y / (|H|^2 + K)` scaled by `1 + K`, so that
/// the gain is exactly 1 where the blur passes everything (`H = 1`: the mean
/// and flat areas keep their level, which the unscaled filter would darken by
/// `1 / (1 + K)`). Equivalently it is a Wiener filter whose noise-to-signal
/// ratio `K (1 - |H|^2) / (1 + K)` is about `K` where the blur removes the
/// signal and falls to 0 at DC. Where `|H|^2 + K` is 0 (only if `K` is 0)
/// the gain is 0.
///
/// Borders: the plane is mirrored about its edges (half-sample symmetric:
/// `... x1 x0 | x0 x1 ...`), i.e. padded to `2w x 2h` so that its periodic
/// extension has no jumps and the FFT's wrap-around adds no ringing. That
/// padded transform is computed exactly, without building it, as a 2-D
/// DCT-II of the `w x h` plane (one `n`-point complex FFT per two lines,
/// Makhoul's reordering), in which the symmetric PSF's convolution is
/// diagonal. A plane blurred by the same PSF with the same mirrored borders
/// is thus restored everywhere (for small `K`), not only in the interior.
///
/// Lines are processed in parallel with rayon (in the current pool); each
/// line's arithmetic is the same for any thread count, so the output is too.
pub struct Wiener {
    width: usize,
    height: usize,
    k: f32,
    rows: Dct,
    cols: Dct,
    /// Transfer function along x (DCT domain), length `width`.
    hx: Vec<f32>,
    /// Transfer function along y, length `height`.
    hy: Vec<f32>,
}

impl Wiener {
    /// The filter for `width` x `height` planes.
    ///
    /// # Panics
    ///
    /// If `psf` has even length, or `k` is negative or not finite.
    pub fn new(width: usize, height: usize, psf: &[f32], k: f32) -> Self {
        assert!(psf.len() % 2 == 1, "Wiener: the PSF must have odd length");
        assert!(k >= 0.0 && k.is_finite(), "Wiener: K must be >= 0");
        let mut planner = FftPlanner::new();
        Wiener {
            width,
            height,
            k,
            rows: Dct::new(&mut planner, width),
            cols: Dct::new(&mut planner, height),
            hx: transfer(psf, width),
            hy: transfer(psf, height),
        }
    }

    /// The deblurred plane.
    ///
    /// # Panics
    ///
    /// If `p` is not the size the filter was built for.
    pub fn apply(&self, p: &Plane) -> Plane {
        let (w, h) = (self.width, self.height);
        assert_eq!((p.width(), p.height()), (w, h), "Wiener: plane size");
        if w == 0 || h == 0 {
            return p.clone();
        }
        // Rows: DCT along x.
        let mut a = vec![0f32; w * h];
        a.par_chunks_mut(2 * w)
            .zip(p.data().par_chunks(2 * w))
            .for_each_init(
                || self.rows.lines(),
                |lb, (out, inp)| self.rows.forward(inp, out, lb),
            );
        // Columns (as rows of the transpose): DCT along y, gain, inverse.
        let mut b = vec![0f32; w * h];
        transpose(&a, w, h, &mut b);
        let (hx, hy, k) = (&self.hx, &self.hy, self.k);
        b.par_chunks_mut(2 * h).enumerate().for_each_init(
            || (self.cols.lines(), vec![0f32; 2 * h]),
            |(lb, tmp), (i, cols)| {
                let tmp = &mut tmp[..cols.len()];
                self.cols.forward(cols, tmp, lb);
                for (j, line) in tmp.chunks_exact_mut(h).enumerate() {
                    let hu = hx[2 * i + j];
                    for (c, &hv) in line.iter_mut().zip(hy) {
                        *c *= gain(hu * hv, k);
                    }
                }
                self.cols.inverse(tmp, cols, lb);
            },
        );
        transpose(&b, h, w, &mut a);
        // Rows: inverse DCT along x.
        let mut out = vec![0f32; w * h];
        out.par_chunks_mut(2 * w)
            .zip(a.par_chunks(2 * w))
            .for_each_init(
                || self.rows.lines(),
                |lb, (out, inp)| self.rows.inverse(inp, out, lb),
            );
        Plane::from_vec(w, h, out)
    }
}

/// The Wiener gain for transfer value `h`, normalised to 1 at `h = 1`.
#[inline]
fn gain(h: f32, k: f32) -> f32 {
    let den = h * h + k;
    if den > 0.0 { (1.0 + k) * h / den } else { 0.0 }
}

/// The DCT-domain transfer function of the symmetric `psf` on `n` samples
/// with mirrored borders: `H(u) = sum_j psf[c + j] cos(pi u j / n)`
/// (offsets beyond the plane fold back, as the cosine's period does).
fn transfer(psf: &[f32], n: usize) -> Vec<f32> {
    let c = (psf.len() / 2) as i64;
    (0..n)
        .map(|u| {
            psf.iter()
                .enumerate()
                .map(|(i, &t)| {
                    let j = i as i64 - c;
                    t as f64 * (PI * u as f64 * j as f64 / n as f64).cos()
                })
                .sum::<f64>() as f32
        })
        .collect()
}

/// `dst` (`w` rows of `h`) = the transpose of `src` (`h` rows of `w`),
/// by 32 x 32 tiles, output tile rows in parallel.
fn transpose(src: &[f32], w: usize, h: usize, dst: &mut [f32]) {
    const B: usize = 32;
    dst.par_chunks_mut(B * h).enumerate().for_each(|(bi, blk)| {
        let x0 = bi * B;
        let nx = blk.len() / h;
        for y0 in (0..h).step_by(B) {
            let y1 = (y0 + B).min(h);
            for dx in 0..nx {
                let drow = &mut blk[dx * h..(dx + 1) * h];
                for (y, d) in (y0..y1).zip(&mut drow[y0..y1]) {
                    *d = src[y * w + x0 + dx];
                }
            }
        }
    });
}

type C32 = Complex<f32>;

/// An unnormalised DCT-II of length `n`,
/// `X[k] = sum_j x[j] cos(pi k (2j + 1) / 2n)`, and its exact inverse, each
/// through one `n`-point complex FFT (Makhoul 1980) for two real lines at a
/// time (the first as the real part, the second as the imaginary part).
struct Dct {
    n: usize,
    fwd: Arc<dyn Fft<f32>>,
    inv: Arc<dyn Fft<f32>>,
    /// `exp(-i pi k / 2n)`.
    tw: Vec<C32>,
    scratch: usize,
}

/// Per-thread buffers of a [`Dct`].
struct Lines {
    buf: Vec<C32>,
    scratch: Vec<C32>,
}

impl Dct {
    fn new(planner: &mut FftPlanner<f32>, n: usize) -> Self {
        let n = n.max(1);
        let fwd = planner.plan_fft_forward(n);
        let inv = planner.plan_fft_inverse(n);
        let tw = (0..n)
            .map(|k| {
                let a = -PI * k as f64 / (2 * n) as f64;
                C32::new(a.cos() as f32, a.sin() as f32)
            })
            .collect();
        let scratch = fwd
            .get_inplace_scratch_len()
            .max(inv.get_inplace_scratch_len());
        Dct {
            n,
            fwd,
            inv,
            tw,
            scratch,
        }
    }

    fn lines(&self) -> Lines {
        Lines {
            buf: vec![C32::default(); self.n],
            scratch: vec![C32::default(); self.scratch],
        }
    }

    /// DCT-II of one or two lines (`x.len()` is `n` or `2n`) into `out`.
    fn forward(&self, x: &[f32], out: &mut [f32], lb: &mut Lines) {
        let n = self.n;
        let (x0, x1) = x.split_at(n);
        let buf = &mut lb.buf;
        // Makhoul's order: even samples ascending, then odd ones descending.
        for (m, b) in buf.iter_mut().enumerate() {
            let j = if 2 * m < n {
                2 * m
            } else {
                2 * (n - 1 - m) + 1
            };
            *b = C32::new(x0[j], x1.get(j).copied().unwrap_or(0.0));
        }
        self.fwd.process_with_scratch(buf, &mut lb.scratch);
        let (o0, o1) = out.split_at_mut(n);
        if o1.is_empty() {
            for ((o, &z), &t) in o0.iter_mut().zip(buf.iter()).zip(&self.tw) {
                *o = (t * z).re;
            }
        } else {
            // Split the two real signals' spectra: V0 = (Z[k] + conj Z[n-k]) / 2,
            // V1 = (Z[k] - conj Z[n-k]) / 2i.
            // (At k = 0, Z[n] is Z[0] and the twiddle is 1.)
            o0[0] = buf[0].re;
            o1[0] = buf[0].im;
            for k in 1..n {
                let z = buf[k];
                let zc = buf[n - k].conj();
                let v0 = (z + zc) * 0.5;
                let v1 = (z - zc) * C32::new(0.0, -0.5);
                o0[k] = (self.tw[k] * v0).re;
                o1[k] = (self.tw[k] * v1).re;
            }
        }
    }

    /// The inverse of [`Dct::forward`], one or two lines.
    fn inverse(&self, c: &[f32], out: &mut [f32], lb: &mut Lines) {
        let n = self.n;
        let (c0, c1) = c.split_at(n);
        let buf = &mut lb.buf;
        // V[k] = exp(i pi k / 2n) (X[k] - i X[n-k]), X[n] = 0; both lines'
        // spectra are Hermitian, so the second rides as the imaginary part.
        let spec = |c: &[f32], k: usize| {
            let back = if k == 0 { 0.0 } else { c[n - k] };
            self.tw[k].conj() * C32::new(c[k], -back)
        };
        for (k, b) in buf.iter_mut().enumerate() {
            let mut v = spec(c0, k);
            if !c1.is_empty() {
                v += spec(c1, k) * C32::new(0.0, 1.0);
            }
            *b = v;
        }
        self.inv.process_with_scratch(buf, &mut lb.scratch);
        let s = 1.0 / n as f32;
        let (o0, o1) = out.split_at_mut(n);
        for (m, b) in buf.iter().enumerate() {
            let j = if 2 * m < n {
                2 * m
            } else {
                2 * (n - 1 - m) + 1
            };
            o0[j] = b.re * s;
            if let Some(o) = o1.get_mut(j) {
                *o = b.im * s;
            }
        }
    }
}

/// The (2r+1) x (2r+1) median of `p`, with coordinates clamped at the edges
/// (edge samples repeated). `radius` 0 returns `p` unchanged.
///
/// Radius 1 has a fast path (each column's three samples sorted once, then
/// the median of nine as `med3(max of lows, med3 of middles, min of highs)`);
/// larger radii slide a sorted window along each row. Rows run in parallel with
/// rayon; the output does not depend on the thread count. Samples are
/// compared as numbers (NaN is not expected: samples are codes).
pub fn median_denoise(p: &Plane, radius: usize) -> Plane {
    let (w, h) = (p.width(), p.height());
    if radius == 0 || w == 0 || h == 0 {
        return p.clone();
    }
    let mut out = vec![0f32; w * h];
    if radius == 1 {
        out.par_chunks_mut(w).enumerate().for_each_init(
            || vec![0f32; 3 * (w + 2)],
            |cols, (y, o)| median3_row(p, y, o, cols),
        );
    } else {
        out.par_chunks_mut(w).enumerate().for_each_init(
            || MedianRows::new(w, radius),
            |buf, (y, o)| median_row(p, y, radius, o, buf),
        );
    }
    Plane::from_vec(w, h, out)
}

#[inline]
fn min(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

#[inline]
fn max(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

#[inline]
fn med3(a: f32, b: f32, c: f32) -> f32 {
    max(min(a, b), min(max(a, b), c))
}

/// Row `y` of the 3 x 3 median.
fn median3_row(p: &Plane, y: usize, out: &mut [f32], cols: &mut [f32]) {
    let w = p.width();
    let above = p.row(y.saturating_sub(1));
    let here = p.row(y);
    let below = p.row((y + 1).min(p.height() - 1));
    // Each column sorted (lo, mid, hi), with one clamped column each side.
    let (lo, rest) = cols.split_at_mut(w + 2);
    let (mid, hi) = rest.split_at_mut(w + 2);
    for x in 0..w {
        let (a, b, c) = (above[x], here[x], below[x]);
        lo[x + 1] = min(min(a, b), c);
        mid[x + 1] = med3(a, b, c);
        hi[x + 1] = max(max(a, b), c);
    }
    for v in [&mut *lo, &mut *mid, &mut *hi] {
        v[0] = v[1];
        v[w + 1] = v[w];
    }
    for (x, o) in out.iter_mut().enumerate() {
        let l = max(max(lo[x], lo[x + 1]), lo[x + 2]);
        let m = med3(mid[x], mid[x + 1], mid[x + 2]);
        let u = min(min(hi[x], hi[x + 1]), hi[x + 2]);
        *o = med3(l, m, u);
    }
}

/// `f`'s bits as an `i32` ordered as [`f32::total_cmp`] orders the floats
/// (the map is its own inverse).
#[inline]
fn order_key(f: f32) -> i32 {
    let b = f.to_bits() as i32;
    b ^ ((((b >> 31) as u32) >> 1) as i32)
}

/// Buffers of [`median_row`].
struct MedianRows {
    /// Each clamped column's 2r+1 keys, sorted; columns -r..w+r.
    cols: Vec<i32>,
    /// The sorted window, and the next one.
    win: Vec<i32>,
    next: Vec<i32>,
}

impl MedianRows {
    fn new(w: usize, r: usize) -> Self {
        let n = 2 * r + 1;
        MedianRows {
            cols: vec![0; (w + 2 * r) * n],
            win: Vec::with_capacity(n * n),
            next: Vec::with_capacity(n * n),
        }
    }
}

/// Row `y` of the (2r+1) x (2r+1) median: a sorted window slides along the
/// row, each step merging out the leaving column and merging in the
/// entering one (both pre-sorted), in `O(r^2)`.
fn median_row(p: &Plane, y: usize, r: usize, out: &mut [f32], buf: &mut MedianRows) {
    let (w, h) = (p.width(), p.height());
    let n = 2 * r + 1;
    let rows: Vec<&[f32]> = (y as isize - r as isize..=(y + r) as isize)
        .map(|j| p.row(j.clamp(0, h as isize - 1) as usize))
        .collect();
    for (c, col) in buf.cols.chunks_exact_mut(n).enumerate() {
        let x = (c as isize - r as isize).clamp(0, w as isize - 1) as usize;
        for (k, row) in col.iter_mut().zip(&rows) {
            *k = order_key(row[x]);
        }
        col.sort_unstable();
    }
    let col = |c: usize| &buf.cols[c * n..(c + 1) * n];
    let win = &mut buf.win;
    win.clear();
    for c in 0..n {
        win.extend_from_slice(col(c));
    }
    win.sort_unstable();
    let half = n * n / 2;
    let next = &mut buf.next;
    for (x, o) in out.iter_mut().enumerate() {
        *o = f32::from_bits(order_key(f32::from_bits(win[half] as u32)) as u32);
        if x + 1 == w {
            break;
        }
        // Window x + 1 = window x - column x + column x + n (padded indices).
        let (leave, enter) = (col(x), col(x + n));
        next.clear();
        let (mut j, mut i) = (0, 0);
        for &v in win.iter() {
            if j < n && v == leave[j] {
                j += 1;
                continue;
            }
            while i < n && enter[i] < v {
                next.push(enter[i]);
                i += 1;
            }
            next.push(v);
        }
        next.extend_from_slice(&enter[i..]);
        std::mem::swap(win, next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::psnr;
    use crate::observe::Blur;
    use crate::ops::kernel::keys;

    fn seeded(w: usize, h: usize, levels: u64, mut s: u64) -> Plane {
        Plane::from_fn(w, h, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % levels) as f32
        })
    }

    use crate::frame::sample_luma as carphone;

    /// Index `i` reflected into `0..n` about the half-sample edges.
    fn mirror(i: i64, n: usize) -> usize {
        let p = 2 * n as i64;
        let i = i.rem_euclid(p);
        (if i < n as i64 { i } else { p - 1 - i }) as usize
    }

    /// Direct separable convolution with mirrored borders, in f64.
    fn blur_mirror(p: &Plane, h: &[f32]) -> Plane {
        let (w, ht) = (p.width(), p.height());
        let c = (h.len() / 2) as i64;
        let rows: Vec<f64> = (0..ht)
            .flat_map(|y| {
                (0..w).map(move |x| {
                    h.iter()
                        .enumerate()
                        .map(|(i, &t)| {
                            t as f64 * p.get(mirror(x as i64 + i as i64 - c, w), y) as f64
                        })
                        .sum::<f64>()
                })
            })
            .collect();
        Plane::from_fn(w, ht, |x, y| {
            h.iter()
                .enumerate()
                .map(|(i, &t)| t as f64 * rows[mirror(y as i64 + i as i64 - c, ht) * w + x])
                .sum::<f64>() as f32
        })
    }

    fn max_abs_diff(a: &Plane, b: &Plane, crop: usize) -> f32 {
        let mut m = 0f32;
        for y in crop..a.height() - crop {
            for x in crop..a.width() - crop {
                m = m.max((a.get(x, y) - b.get(x, y)).abs());
            }
        }
        m
    }

    #[test]
    fn dct_matches_the_definition_and_inverts() {
        let mut planner = FftPlanner::new();
        for n in [1, 2, 3, 4, 5, 7, 8, 9, 16, 17, 30] {
            let dct = Dct::new(&mut planner, n);
            let mut lb = dct.lines();
            let x = seeded(n, 2, 256, n as u64 + 1).into_vec();
            let naive: Vec<f64> = (0..2 * n)
                .map(|i| {
                    let (line, k) = (i / n, i % n);
                    (0..n)
                        .map(|j| {
                            x[line * n + j] as f64
                                * (PI * k as f64 * (2 * j + 1) as f64 / (2 * n) as f64).cos()
                        })
                        .sum()
                })
                .collect();
            // Two lines packed, and one alone.
            let mut two = vec![0f32; 2 * n];
            dct.forward(&x, &mut two, &mut lb);
            let mut one = vec![0f32; n];
            dct.forward(&x[n..], &mut one, &mut lb);
            let tol = 1e-3 * 256.0 * n as f64;
            for i in 0..2 * n {
                assert!((two[i] as f64 - naive[i]).abs() < tol, "n={n} i={i}");
            }
            for k in 0..n {
                assert!((one[k] as f64 - naive[n + k]).abs() < tol, "n={n} k={k}");
            }
            let mut back = vec![0f32; 2 * n];
            dct.inverse(&two, &mut back, &mut lb);
            let mut back1 = vec![0f32; n];
            dct.inverse(&one, &mut back1, &mut lb);
            for i in 0..2 * n {
                assert!((back[i] - x[i]).abs() < 1e-3, "n={n} i={i}: {}", back[i]);
            }
            for j in 0..n {
                assert!((back1[j] - x[n + j]).abs() < 1e-3, "n={n} j={j}");
            }
        }
    }

    #[test]
    fn wiener_with_small_k_undoes_the_blur() {
        let x = carphone();
        // PSFs without zeros in their transfer function: recovered to within
        // f32 round-off, to the very edges (the borders are mirrored the same
        // way as in `blur_mirror`).
        for (sigma, k, tol) in [(0.7, 1e-8, 0.01), (1.0, 1e-10, 0.1)] {
            let h = psf(Blur::Gaussian(sigma), 2);
            let y = blur_mirror(&x, &h);
            assert!(max_abs_diff(&x, &y, 8) > 30.0); // the blur is visible
            let r = wiener_deblur(&y, &h, k);
            let inner = max_abs_diff(&x, &r, 8);
            let all = max_abs_diff(&x, &r, 0);
            assert!(
                inner < tol,
                "sigma {sigma}: max error {inner} in the interior"
            );
            assert!(all < tol, "sigma {sigma}: max error {all} at the borders");
        }
        // Bicubic x2 has a high-order zero at Nyquist, where the content is
        // lost for good: the rest comes back (32 dB blurred, ~47 restored).
        let h = psf(Blur::Bicubic, 2);
        let y = blur_mirror(&x, &h);
        let before = psnr(&x, &y, 255.0, 8);
        let after = psnr(&x, &wiener_deblur(&y, &h, 1e-9), 255.0, 8);
        assert!(
            before < 33.0 && after > 45.0,
            "bicubic x2: {before} -> {after} dB"
        );
    }

    #[test]
    fn wiener_with_larger_k_lies_between() {
        let x = carphone();
        for (blur, s) in [(Blur::Bicubic, 2), (Blur::Gaussian(1.6), 4), (Blur::Box, 3)] {
            let h = psf(blur, s);
            let y = blur_mirror(&x, &h);
            let p_blur = psnr(&x, &y, 255.0, 8);
            let mut last = f64::INFINITY;
            for k in [1e-4, DEFAULT_K, 0.1] {
                let p = psnr(&x, &wiener_deblur(&y, &h, k), 255.0, 8);
                assert!(
                    p > p_blur + 0.5,
                    "{blur} x{s} k={k}: {p} vs blurred {p_blur}"
                );
                assert!(p < last, "{blur} x{s} k={k}: not below smaller k");
                assert!(p.is_finite());
                last = p;
            }
        }
    }

    #[test]
    fn wiener_keeps_a_constant_plane() {
        for (w, ht) in [(1, 1), (7, 5), (33, 17), (64, 48)] {
            for k in [1e-4, DEFAULT_K, 0.1, 1.0] {
                let p = Plane::filled(w, ht, 117.0);
                let r = wiener_deblur(&p, &psf(Blur::Bicubic, 4), k);
                let e = max_abs_diff(&p, &r, 0);
                assert!(e < 2e-3, "{w}x{ht} k={k}: {e}");
            }
        }
    }

    #[test]
    fn wiener_with_identity_psf_is_the_identity() {
        let p = seeded(37, 21, 256, 3);
        for k in [1e-4, DEFAULT_K, 0.5] {
            let r = wiener_deblur(&p, &psf(Blur::None, 2), k);
            assert!(max_abs_diff(&p, &r, 0) < 1e-3, "k={k}");
        }
        let e = Plane::new(0, 4);
        assert_eq!(wiener_deblur(&e, &[1.0], 0.1), e);
    }

    fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    /// The median by sorting each clamped window.
    fn naive_median(p: &Plane, r: usize) -> Plane {
        let r = r as isize;
        Plane::from_fn(p.width(), p.height(), |x, y| {
            let mut v: Vec<f32> = (-r..=r)
                .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
                .map(|(dx, dy)| p.get_clamped(x as isize + dx, y as isize + dy))
                .collect();
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        })
    }

    #[test]
    fn median_matches_the_sorting_reference() {
        let mut seed = 1;
        for (w, h) in [(1, 1), (2, 3), (3, 2), (1, 7), (17, 9), (65, 33)] {
            // Few levels (many ties) and many levels.
            for levels in [4, 256] {
                seed += 1;
                let p = seeded(w, h, levels, seed);
                for r in [1, 2, 3, 5] {
                    let fast = median_denoise(&p, r);
                    let slow = naive_median(&p, r);
                    assert_eq!(fast, slow, "{w}x{h} levels {levels} r={r}");
                }
            }
        }
        let p = seeded(5, 4, 256, 9);
        assert_eq!(median_denoise(&p, 0), p);
        assert_ne!(median_denoise(&p, 1), p);
        let e = Plane::new(0, 3);
        assert_eq!(median_denoise(&e, 1), e);
    }

    #[test]
    fn median_removes_salt_and_pepper() {
        let mut p = Plane::filled(40, 30, 100.0);
        let mut s = 12345u64;
        let mut count = 0;
        for y in 0..30 {
            for x in 0..40 {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // ~5% impulses, never two adjacent in a row (at most 3 in any 3x3).
                if (s >> 33) % 20 == 0 && (x == 0 || p.get(x - 1, y) == 100.0) {
                    p.set(x, y, if (s >> 20) & 1 == 0 { 0.0 } else { 255.0 });
                    count += 1;
                }
            }
        }
        assert!(count > 30, "{count} impulses");
        let worst = (0..30)
            .flat_map(|y| (0..40).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let mut n = 0;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        n += (p.get_clamped(x as isize + dx, y as isize + dy) != 100.0) as u32;
                    }
                }
                n > 4
            })
            .count();
        assert_eq!(
            worst, 0,
            "the test pattern has a window with a noisy majority"
        );
        assert_eq!(median_denoise(&p, 1), Plane::filled(40, 30, 100.0));
        assert_eq!(median_denoise(&p, 2), Plane::filled(40, 30, 100.0));
    }

    #[test]
    fn median_parallel_equals_serial() {
        let p = seeded(257, 67, 256, 5);
        for r in [1, 2] {
            let one = in_pool(1, || median_denoise(&p, r));
            let four = in_pool(4, || median_denoise(&p, r));
            assert_eq!(one, four, "r={r}");
        }
    }

    #[test]
    fn wiener_parallel_equals_serial() {
        let p = seeded(131, 97, 256, 11);
        let h = psf(Blur::Bicubic, 3);
        let one = in_pool(1, || wiener_deblur(&p, &h, DEFAULT_K));
        let four = in_pool(4, || wiener_deblur(&p, &h, DEFAULT_K));
        assert_eq!(one, four);
    }

    #[test]
    fn psf_is_odd_centred_and_sums_to_one() {
        for blur in [Blur::Bicubic, Blur::Gaussian(1.6), Blur::Box, Blur::None] {
            for s in 1..=4 {
                let h = psf(blur, s);
                assert_eq!(h.len() % 2, 1, "{blur} x{s}: {h:?}");
                let sum: f32 = h.iter().sum();
                assert!((sum - 1.0).abs() < 1e-6, "{blur} x{s}: sum {sum}");
                let n = h.len();
                for i in 0..n / 2 {
                    assert_eq!(h[i], h[n - 1 - i], "{blur} x{s}: not symmetric");
                }
            }
        }
    }

    #[test]
    fn psf_matches_the_kernels() {
        for s in [2, 3, 4] {
            let h = psf(Blur::Bicubic, s);
            assert_eq!(h.len(), 4 * s - 1);
            let c = (h.len() / 2) as i64;
            for d in -c..=c {
                let want = keys(d as f64 / s as f64, -0.5) / s as f64;
                let got = h[(c + d) as usize] as f64;
                assert!((got - want).abs() < 1e-6, "x{s} d={d}: {got} vs {want}");
            }
        }
        // x2 bicubic, by hand: keys at 0, 0.5, 1, 1.5 is 1, 0.5625, 0, -0.0625.
        let h2 = psf(Blur::Bicubic, 2);
        let want = [-0.03125, 0.0, 0.28125, 0.5, 0.28125, 0.0, -0.03125];
        for (g, w) in h2.iter().zip(want) {
            assert!((g - w).abs() < 1e-7, "{h2:?}");
        }
        let g = psf(Blur::Gaussian(1.6), 4);
        assert_eq!(g.len(), 9); // |d| <= 4.8
        for d in 0..=4usize {
            let want = (-((d * d) as f64) / (2.0 * 1.6 * 1.6)).exp();
            let got = (g[4 + d] / g[4]) as f64;
            assert!((got - want).abs() < 1e-6, "d={d}: {got} vs {want}");
        }
        assert_eq!(psf(Blur::Box, 3), vec![1.0 / 3.0; 3]);
        assert_eq!(psf(Blur::Box, 2), vec![0.25, 0.5, 0.25]);
        assert_eq!(psf(Blur::Box, 4), vec![0.125, 0.25, 0.25, 0.25, 0.125]);
    }

    #[test]
    fn psf_none_is_the_identity() {
        for s in 1..=4 {
            assert_eq!(psf(Blur::None, s), vec![1.0]);
        }
        assert_eq!(psf(Blur::Bicubic, 1), vec![1.0]);
        assert_eq!(psf(Blur::Box, 1), vec![1.0]);
    }
}
