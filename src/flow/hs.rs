//! Horn-Schunck optical flow (Horn and Schunck 1981), coarse to fine with
//! warping.
//!
//! The energy is the classic quadratic one,
//! `E(w) = sum (B(x + w) - A(x))^2 + alpha^2 (|grad u|^2 + |grad v|^2)`,
//! with the smoothness term on the 4-neighbour differences (free, Neumann,
//! borders). On each level of a pyramid (ratio [`Params::ratio`]),
//! coarsest first, [`Params::warps`] times: B is warped by the current
//! flow ([`warp_bicubic`]), the data term is linearised there
//! (`I_t + I_x du + I_y dv`, the spatial derivatives averaged over A and
//! the warped B), and the resulting linear system for the flow is solved
//! by [`Params::iterations`] red-black block SOR sweeps (each pixel's 2x2
//! system solved exactly, then over-relaxed). Optionally a 5x5 median
//! filter ([`median5`]) follows each warp (Sun, Roth and Black 2010).
//!
//! Red-black ordering: a pixel's four neighbours all have the other
//! colour, so each half sweep updates one colour from the other's values
//! only. The flow is kept in two packed half-planes, one per colour, and
//! each half sweep runs over rows in parallel; every update reads the same
//! values whatever the thread count, so the result does not depend on it.

use rayon::prelude::*;

use super::Flow;
use super::pyramid;
use super::variational::median5;
use crate::frame::Plane;
use crate::ops::gradient::gradient;
use crate::ops::sample::warp_bicubic;

/// Horn-Schunck parameters; intensities are in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Smoothness weight: the energy's smoothness term is `alpha^2` times
    /// the squared flow gradient.
    pub alpha: f32,
    /// Pyramid downsampling ratio.
    pub ratio: f32,
    /// Smallest pyramid side.
    pub min_size: usize,
    /// Warps (re-linearisations) per level.
    pub warps: usize,
    /// Red-black SOR sweeps per warp.
    pub iterations: usize,
    /// SOR relaxation factor (in (0, 2); 1 is Gauss-Seidel).
    pub omega: f32,
    /// 5x5 median filtering of the flow after each warp.
    pub median: bool,
}

impl Default for Params {
    fn default() -> Self {
        // Tuned on flow::synth views (scale 2) of carphone (88x72) and
        // castel (320x240): alpha 0.02 -> 0.05 takes the carphone shifts
        // from 0.10 to 0.06 px (0.08 is better still on shifts, worse on
        // the non-rigid warp); 20 sweeps are converged (60 give the same),
        // a third warp or a 0.75 pyramid did not help; without the median
        // the error is about 30% higher.
        Params {
            alpha: 0.05,
            ratio: 0.5,
            min_size: 16,
            warps: 2,
            iterations: 20,
            omega: 1.9,
            median: true,
        }
    }
}

/// Flow from `a` to `b` (unit-range planes of one size), optionally
/// starting from `init` (a full-resolution flow, resized to the coarsest
/// level).
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let (width, height) = (a.width(), a.height());
    if width == 0 || height == 0 {
        return Flow::zero(width, height);
    }
    let min = p.min_size.max(1).min(width).min(height);
    let pa = pyramid::build(a, p.ratio, min, 64);
    let pb = pyramid::build(b, p.ratio, min, 64);
    pyramid::coarse_to_fine(&pa, &pb, init, |la, lb, w| refine(la, lb, w, p))
}

/// A plane split by colour: colour `c` of row `y` holds the pixels
/// `x = 2 k + ((c + y) & 1)` at `k`, `y * stride + k`.
struct Packed {
    width: usize,
    height: usize,
    /// `(width + 1) / 2`: the longest packed row.
    stride: usize,
    data: [Vec<f32>; 2],
}

impl Packed {
    fn new(width: usize, height: usize) -> Self {
        let stride = width.div_ceil(2);
        Packed {
            width,
            height,
            stride,
            data: [vec![0.0; stride * height], vec![0.0; stride * height]],
        }
    }

    /// The column of the first pixel of colour `c` in row `y`, and how
    /// many pixels of that colour the row has.
    #[inline]
    fn row_span(&self, c: usize, y: usize) -> (usize, usize) {
        let off = (c + y) & 1;
        (off, (self.width + 1).saturating_sub(off) / 2)
    }

    fn pack(&mut self, p: &Plane) {
        let (w, s) = (self.width, self.stride);
        for c in 0..2 {
            let span = |y| self.row_span(c, y);
            let spans: Vec<(usize, usize)> = (0..self.height).map(span).collect();
            self.data[c]
                .par_chunks_mut(s)
                .zip(p.data().par_chunks(w))
                .zip(spans)
                .for_each(|((o, src), (off, n))| {
                    for (k, o) in o[..n].iter_mut().enumerate() {
                        *o = src[2 * k + off];
                    }
                });
        }
    }

    fn unpack(&self, p: &mut Plane) {
        let (w, s) = (self.width, self.stride);
        p.data_mut()
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(y, row)| {
                for c in 0..2 {
                    let (off, n) = self.row_span(c, y);
                    let src = &self.data[c][y * s..y * s + n];
                    for (k, &v) in src.iter().enumerate() {
                        row[2 * k + off] = v;
                    }
                }
            });
    }
}

/// The per-pixel constants of one warp's linear system, packed by colour:
/// `(J + alpha^2 N I) w = alpha^2 sum_n w_n + c`, where `J` is the data
/// term's 2x2 matrix, `N` the number of neighbours, `c` the data term's
/// constant; `m` holds the inverse of the left-hand matrix.
struct Coefs {
    m11: Packed,
    m12: Packed,
    m22: Packed,
    cu: Packed,
    cv: Packed,
}

impl Coefs {
    fn new(width: usize, height: usize) -> Self {
        Coefs {
            m11: Packed::new(width, height),
            m12: Packed::new(width, height),
            m22: Packed::new(width, height),
            cu: Packed::new(width, height),
            cv: Packed::new(width, height),
        }
    }

    /// Fills the constants for the data term linearised at `w`.
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &mut self,
        a: &Plane,
        warped: &Plane,
        ax: &Plane,
        ay: &Plane,
        bx: &Plane,
        by: &Plane,
        w: &Flow,
        alpha2: f32,
    ) {
        let (width, height) = (a.width(), a.height());
        let s = self.m11.stride;
        for c in 0..2 {
            let spans: Vec<(usize, usize)> = (0..height).map(|y| self.m11.row_span(c, y)).collect();
            self.m11.data[c]
                .par_chunks_mut(s)
                .zip(self.m12.data[c].par_chunks_mut(s))
                .zip(self.m22.data[c].par_chunks_mut(s))
                .zip(self.cu.data[c].par_chunks_mut(s))
                .zip(self.cv.data[c].par_chunks_mut(s))
                .enumerate()
                .for_each(|(y, ((((m11, m12), m22), cu), cv))| {
                    let (off, n) = spans[y];
                    let ny = (y > 0) as u32 + (y + 1 < height) as u32;
                    let (ar, br) = (a.row(y), warped.row(y));
                    let (axr, ayr, bxr, byr) = (ax.row(y), ay.row(y), bx.row(y), by.row(y));
                    let (ur, vr) = (w.u.row(y), w.v.row(y));
                    for k in 0..n {
                        let x = 2 * k + off;
                        let nx = (x > 0) as u32 + (x + 1 < width) as u32;
                        let sw = alpha2 * (nx + ny) as f32 + 1e-9;
                        let ix = 0.5 * (axr[x] + bxr[x]);
                        let iy = 0.5 * (ayr[x] + byr[x]);
                        let it = br[x] - ar[x];
                        let (j11, j12, j22) = (ix * ix, ix * iy, iy * iy);
                        let (a11, a22) = (j11 + sw, j22 + sw);
                        let det = a11 * a22 - j12 * j12;
                        let inv = 1.0 / det;
                        m11[k] = a22 * inv;
                        m12[k] = -j12 * inv;
                        m22[k] = a11 * inv;
                        cu[k] = j11 * ur[x] + j12 * vr[x] - ix * it;
                        cv[k] = j12 * ur[x] + j22 * vr[x] - iy * it;
                    }
                });
        }
    }
}

/// One half sweep: the pixels of colour `c` of (`u`, `v`) from their
/// neighbours (all of the other colour).
fn half_sweep(u: &mut Packed, v: &mut Packed, k: &Coefs, c: usize, alpha2: f32, omega: f32) {
    let (width, height, s) = (u.width, u.height, u.stride);
    let [u0, u1] = &mut u.data;
    let [v0, v1] = &mut v.data;
    let (own_u, oth_u, own_v, oth_v) = if c == 0 {
        (u0, &*u1, v0, &*v1)
    } else {
        (u1, &*u0, v1, &*v0)
    };
    let (m11, m12, m22) = (&k.m11.data[c], &k.m12.data[c], &k.m22.data[c]);
    let (cu, cv) = (&k.cu.data[c], &k.cv.data[c]);
    own_u
        .par_chunks_mut(s)
        .zip(own_v.par_chunks_mut(s))
        .enumerate()
        .for_each(|(y, (ou, ov))| {
            let off = (c + y) & 1;
            let n = (width + 1).saturating_sub(off) / 2;
            let row = |yy: usize| yy * s..(yy + 1) * s;
            let (su, sv) = (&oth_u[row(y)], &oth_v[row(y)]);
            let up = (y > 0).then(|| (&oth_u[row(y - 1)], &oth_v[row(y - 1)]));
            let dn = (y + 1 < height).then(|| (&oth_u[row(y + 1)], &oth_v[row(y + 1)]));
            let (m11, m12, m22) = (&m11[row(y)], &m12[row(y)], &m22[row(y)]);
            let (cu, cv) = (&cu[row(y)], &cv[row(y)]);
            let update = |k: usize, pu: f32, pv: f32, ou: &mut [f32], ov: &mut [f32]| {
                let ru = alpha2 * pu + cu[k];
                let rv = alpha2 * pv + cv[k];
                let un = m11[k] * ru + m12[k] * rv;
                let vn = m12[k] * ru + m22[k] * rv;
                ou[k] += omega * (un - ou[k]);
                ov[k] += omega * (vn - ov[k]);
            };
            // The neighbours' sum at packed index k (column 2k + off).
            let general = |k: usize| -> (f32, f32) {
                let x = 2 * k + off;
                let (mut pu, mut pv) = (0.0, 0.0);
                if x > 0 {
                    pu += su[k + off - 1];
                    pv += sv[k + off - 1];
                }
                if x + 1 < width {
                    pu += su[k + off];
                    pv += sv[k + off];
                }
                if let Some((a, b)) = up {
                    pu += a[k];
                    pv += b[k];
                }
                if let Some((a, b)) = dn {
                    pu += a[k];
                    pv += b[k];
                }
                (pu, pv)
            };
            // Interior: both horizontal neighbours and both rows exist.
            let (k0, k1) = match (up, dn) {
                (Some(_), Some(_)) if width >= 2 + off => (1 - off, (width - 2 - off) / 2 + 1),
                _ => (n, n),
            };
            for k in (0..k0).chain(k1..n) {
                let (pu, pv) = general(k);
                update(k, pu, pv, ou, ov);
            }
            if let (Some((uu, uv)), Some((du, dv))) = (up, dn) {
                for k in k0..k1 {
                    let pu = su[k + off - 1] + su[k + off] + uu[k] + du[k];
                    let pv = sv[k + off - 1] + sv[k + off] + uv[k] + dv[k];
                    update(k, pu, pv, ou, ov);
                }
            }
        });
}

/// Refines `w` on one level.
fn refine(a: &Plane, b: &Plane, w: &mut Flow, p: &Params) {
    let (width, height) = (a.width(), a.height());
    let alpha2 = p.alpha * p.alpha;
    let (ax, ay) = gradient(a);
    let mut coefs = Coefs::new(width, height);
    let mut u = Packed::new(width, height);
    let mut v = Packed::new(width, height);
    for _ in 0..p.warps {
        let warped = warp_bicubic(b, &w.u, &w.v);
        let (bx, by) = gradient(&warped);
        coefs.fill(a, &warped, &ax, &ay, &bx, &by, w, alpha2);
        u.pack(&w.u);
        v.pack(&w.v);
        for _ in 0..p.iterations {
            half_sweep(&mut u, &mut v, &coefs, 0, alpha2, p.omega);
            half_sweep(&mut u, &mut v, &coefs, 1, alpha2, p.omega);
        }
        u.unpack(&mut w.u);
        v.unpack(&mut w.v);
        if p.median {
            w.u = median5(&w.u);
            w.v = median5(&w.v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Smooth texture everywhere: a few plane waves, shifted by (dx, dy).
    fn waves(w: usize, h: usize, dx: f32, dy: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            0.5 + 0.2 * (0.7 * x + 0.3 * y).sin()
                + 0.15 * (0.4 * x - 0.9 * y).sin()
                + 0.1 * (0.25 * x + 0.55 * y + 1.0).cos()
        })
    }

    #[test]
    fn packing_round_trips() {
        for (w, h) in [(1, 1), (1, 4), (5, 3), (6, 4), (7, 1)] {
            let p = Plane::from_fn(w, h, |x, y| (x * 10 + y) as f32);
            let mut k = Packed::new(w, h);
            k.pack(&p);
            let mut q = Plane::new(w, h);
            k.unpack(&mut q);
            assert_eq!(p, q, "{w}x{h}");
        }
    }

    /// Red-black sweeps against a plain per-pixel implementation of the
    /// same updates (colour 0 first, then colour 1).
    #[test]
    fn sweeps_match_a_direct_implementation() {
        for (w, h) in [(1, 1), (2, 3), (7, 5), (10, 6)] {
            let a = waves(w, h, 0.0, 0.0);
            let b = waves(w, h, 0.3, -0.2);
            let flow0 = Flow::constant(w, h, 0.1, 0.05);
            let (alpha2, omega) = (0.02f32, 1.7f32);
            let warped = warp_bicubic(&b, &flow0.u, &flow0.v);
            let (ax, ay) = gradient(&a);
            let (bx, by) = gradient(&warped);
            let mut coefs = Coefs::new(w, h);
            coefs.fill(&a, &warped, &ax, &ay, &bx, &by, &flow0, alpha2);
            let (mut u, mut v) = (Packed::new(w, h), Packed::new(w, h));
            u.pack(&flow0.u);
            v.pack(&flow0.v);
            for _ in 0..3 {
                half_sweep(&mut u, &mut v, &coefs, 0, alpha2, omega);
                half_sweep(&mut u, &mut v, &coefs, 1, alpha2, omega);
            }
            let mut got = Flow::zero(w, h);
            u.unpack(&mut got.u);
            v.unpack(&mut got.v);
            // Direct.
            let mut f = flow0.clone();
            for _ in 0..3 {
                for c in 0..2 {
                    for y in 0..h {
                        for x in 0..w {
                            if (x + y) & 1 != c {
                                continue;
                            }
                            let (mut pu, mut pv, mut n) = (0.0, 0.0, 0.0);
                            for (dx, dy) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                                let (xx, yy) = (x as isize + dx, y as isize + dy);
                                if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                                    pu += f.u.get(xx as usize, yy as usize);
                                    pv += f.v.get(xx as usize, yy as usize);
                                    n += 1.0;
                                }
                            }
                            let ix = 0.5 * (ax.get(x, y) + bx.get(x, y));
                            let iy = 0.5 * (ay.get(x, y) + by.get(x, y));
                            let it = warped.get(x, y) - a.get(x, y);
                            let sw = alpha2 * n + 1e-9;
                            let (a11, a12, a22) = (ix * ix + sw, ix * iy, iy * iy + sw);
                            let ru = alpha2 * pu + ix * ix * 0.1 + ix * iy * 0.05 - ix * it;
                            let rv = alpha2 * pv + ix * iy * 0.1 + iy * iy * 0.05 - iy * it;
                            let det = a11 * a22 - a12 * a12;
                            let un = (a22 * ru - a12 * rv) / det;
                            let vn = (a11 * rv - a12 * ru) / det;
                            let (u0, v0) = (f.u.get(x, y), f.v.get(x, y));
                            f.u.set(x, y, u0 + omega * (un - u0));
                            f.v.set(x, y, v0 + omega * (vn - v0));
                        }
                    }
                }
            }
            let e = got.mean_epe(&f, 0);
            assert!(e < 1e-5, "{w}x{h}: {e}");
        }
    }

    #[test]
    fn smooth_shift_is_recovered() {
        let a = waves(64, 48, 0.0, 0.0);
        for (dx, dy) in [(0.4, -0.3), (1.3, 0.9)] {
            let b = waves(64, 48, dx, dy);
            let f = flow(&a, &b, &Params::default(), None);
            assert!(f.is_finite());
            let e = f.mean_epe(&Flow::constant(64, 48, dx, dy), 8);
            assert!(e < 0.02, "({dx}, {dy}): {e}");
        }
    }

    #[test]
    fn flat_frames_keep_the_guess() {
        let a = Plane::filled(20, 16, 0.5);
        let guess = Flow::constant(20, 16, 0.75, -0.5);
        let f = flow(&a, &a, &Params::default(), Some(&guess));
        assert!(f.is_finite());
        let e = f.mean_epe(&guess, 0);
        // Only f32 rounding in the sweeps moves it.
        assert!(e < 1e-3, "{e}");
        let z = flow(&a, &a, &Params::default(), None);
        assert_eq!(z, Flow::zero(20, 16));
    }

    #[test]
    fn tiny_and_empty_frames() {
        for (w, h) in [(0, 0), (1, 1), (3, 2), (9, 1)] {
            let a = Plane::from_fn(w, h, |x, y| (x + 2 * y) as f32 * 0.1);
            let f = flow(&a, &a, &Params::default(), None);
            assert_eq!((f.width(), f.height()), (w, h));
            assert!(f.is_finite());
        }
    }

    #[test]
    fn thread_count_does_not_matter() {
        let a = waves(64, 48, 0.0, 0.0);
        let b = waves(64, 48, 0.7, 0.2);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| flow(&a, &b, &Params::default(), None))
        };
        assert_eq!(run(1), run(3));
    }
}
