//! Coarse-to-fine variational optical flow after Brox, Bruhn, Papenberg and
//! Weickert (ECCV 2004), in the form of Ce Liu's implementation:
//!
//! `E(w) = sum Psi(|I2(x+w) - I1(x)|^2) + gamma Psi(|grad I2(x+w) - grad I1(x)|^2)
//!        + alpha Psi(|grad u|^2 + |grad v|^2)`, with `Psi(s2) = sqrt(s2 + eps^2)`
//! (Charbonnier). On each level of a pyramid (ratio ~0.75) the second image
//! is warped by the current flow, the data term is linearised around it
//! (fixed-point outer iterations), the Charbonnier weights are frozen (IRLS,
//! inner iterations) and the linear system for the increment is solved by
//! successive over-relaxation. A 5x5 median filter after each warp removes
//! outliers (Sun, Roth and Black 2010).

use rayon::prelude::*;

use super::Flow;
use super::pyramid;
use crate::frame::Plane;
use crate::ops::gradient::{dy_into, gradient_into};
use crate::ops::sample::warp_bicubic_into;

/// Solver parameters; intensities are in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Smoothness weight.
    pub alpha: f32,
    /// Weight of the gradient-constancy term.
    pub gamma: f32,
    /// Pyramid downsampling ratio.
    pub ratio: f32,
    /// Smallest pyramid side.
    pub min_size: usize,
    /// Warps (outer fixed-point iterations) per level.
    pub outer: usize,
    /// IRLS iterations per warp.
    pub inner: usize,
    /// SOR sweeps per IRLS iteration.
    pub sor: usize,
    /// SOR relaxation factor.
    pub omega: f32,
    /// 5x5 median filtering of the flow after each warp.
    pub median: bool,
}

impl Default for Params {
    fn default() -> Self {
        // Tuned on views of real frames with known flow (flow::synth): on
        // castel at 320x240 these give 0.02 px mean end-point error for a
        // global sub-pixel shift; a larger gamma or more warps did not help.
        Params {
            alpha: 0.03,
            gamma: 0.1,
            ratio: 0.75,
            min_size: 16,
            outer: 5,
            inner: 1,
            sor: 20,
            omega: 1.8,
            median: true,
        }
    }
}

const EPS2: f32 = 1e-6;

/// Flow from `a` to `b` (unit-range planes of one size).
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let levels = 64;
    let pa = pyramid::build(a, p.ratio, p.min_size, levels);
    let pb = pyramid::build(b, p.ratio, p.min_size, levels);
    pyramid::coarse_to_fine(&pa, &pb, init, |la, lb, w| refine(la, lb, w, p))
}

/// The derivatives of the first image, which stay fixed through the
/// warps: first and second order.
struct Fixed<'a> {
    ax: &'a Plane,
    ay: &'a Plane,
    axx: &'a Plane,
    axy: &'a Plane,
    ayy: &'a Plane,
}

/// The warped second image and its derivatives, remade at each warp.
#[derive(Default)]
struct Warped {
    b: Plane,
    bx: Plane,
    by: Plane,
    bxx: Plane,
    bxy: Plane,
    byy: Plane,
}

/// The buffers of [`refine_with`]: shared by the levels of a pyramid
/// (each finer one grows them), or kept from call to call at one size,
/// where a refinement then allocates nothing.
#[derive(Default)]
pub struct Scratch {
    /// The first image's derivatives, where the caller does not have
    /// its first-order ones, and its second-order ones.
    ax: Plane,
    ay: Plane,
    axx: Plane,
    axy: Plane,
    ayy: Plane,
    warped: Warped,
    du: Vec<f32>,
    dv: Vec<f32>,
    sys: System,
    /// The median filter's output, swapped with the flow's planes.
    median: Plane,
}

/// Refines `w` on one level.
pub fn refine(a: &Plane, b: &Plane, w: &mut Flow, p: &Params) {
    refine_with(a, b, w, p, None, &mut Scratch::default());
}

/// [`refine`] in the buffers `s`, with `a`'s gradient
/// ([`crate::ops::gradient::gradient`]) if the caller has it (DIS does,
/// from its search): the same bits as [`refine`].
pub fn refine_with(
    a: &Plane,
    b: &Plane,
    w: &mut Flow,
    p: &Params,
    a_gradient: Option<(&Plane, &Plane)>,
    s: &mut Scratch,
) {
    refine_on(a, b, w, p, a_gradient, s, crate::ops::sample::has_avx2());
}

/// [`refine_with`], its SOR sweeps in AVX2 if `avx2` (which the CPU has).
fn refine_on(
    a: &Plane,
    b: &Plane,
    w: &mut Flow,
    p: &Params,
    a_gradient: Option<(&Plane, &Plane)>,
    s: &mut Scratch,
    avx2: bool,
) {
    let (width, height) = (a.width(), a.height());
    let n = width * height;
    if n == 0 || p.outer == 0 {
        return;
    }
    let Scratch {
        ax: own_ax,
        ay: own_ay,
        axx,
        axy,
        ayy,
        warped: wb,
        du,
        dv,
        sys,
        median,
    } = s;
    let (ax, ay) = match a_gradient {
        Some((ax, ay)) => {
            assert!(
                (ax.width(), ax.height(), ay.width(), ay.height())
                    == (width, height, width, height),
                "the gradient of the first image"
            );
            (ax, ay)
        }
        None => {
            gradient_into(a, own_ax, own_ay);
            (&*own_ax, &*own_ay)
        }
    };
    gradient_into(ax, axx, axy);
    dy_into(ay, ayy);
    let fixed = Fixed {
        ax,
        ay,
        axx,
        axy,
        ayy,
    };
    // Every value is written before it is read: the sizes only.
    du.resize(n, 0.0);
    dv.resize(n, 0.0);
    sys.reshape(width, height, avx2);
    for _ in 0..p.outer {
        warp_bicubic_into(b, &w.u, &w.v, &mut wb.b);
        gradient_into(&wb.b, &mut wb.bx, &mut wb.by);
        gradient_into(&wb.bx, &mut wb.bxx, &mut wb.bxy);
        dy_into(&wb.by, &mut wb.byy);
        du.fill(0.0);
        dv.fill(0.0);
        for _ in 0..p.inner {
            sys.data_terms(a, &fixed, wb, du, dv, p.gamma);
            sys.smoothness(&w.u, &w.v, du, dv, p.alpha);
            sys.gather(&w.u, &w.v);
            for _ in 0..p.sor {
                sys.sweep(du, dv, p.omega);
            }
        }
        for (x, d) in w.u.data_mut().iter_mut().zip(du.iter()) {
            *x += d;
        }
        for (x, d) in w.v.data_mut().iter_mut().zip(dv.iter()) {
            *x += d;
        }
        if p.median {
            median5_into(&w.u, median);
            std::mem::swap(&mut w.u, median);
            median5_into(&w.v, median);
            std::mem::swap(&mut w.v, median);
        }
    }
}

/// The linear system of one IRLS step in the increments (du, dv), with
/// everything that stays fixed during the SOR sweeps precomputed:
/// `(a11 + sw) du = cu + sum_n w_n du_n - a12 dv` (and likewise for dv),
/// where `sw` is the sum of the pixel's edge weights and `cu` gathers the
/// current flow's smoothness pull and the data term's constant.
///
/// Each stage is a pass over rows, in parallel; only the sweeps are
/// sequential, and they run several rows at once on a wavefront.
#[derive(Default)]
struct System {
    width: usize,
    height: usize,
    /// The data term's tensor and right-hand side per pixel.
    a11: Vec<f32>,
    a12: Vec<f32>,
    a22: Vec<f32>,
    b1: Vec<f32>,
    b2: Vec<f32>,
    /// Weight of the edge to the right (0 in the last column).
    ex: Vec<f32>,
    /// Weight of the edge below (0 in the last row).
    ey: Vec<f32>,
    cu: Vec<f32>,
    cv: Vec<f32>,
    inv11: Vec<f32>,
    inv22: Vec<f32>,
    /// Whether sweeps may use AVX2 (the CPU has it).
    avx2: bool,
    /// The coefficients the vector sweep reads, as it reads them
    /// ([`System::arrange`]); empty where sweeps are scalar.
    lanes: Vec<f32>,
}

/// Rows a vector sweep updates together (on a wavefront, each a pixel
/// behind the row above): eight, the lanes of an AVX2 vector, so that a
/// step updates a whole band.
const BAND: usize = 8;
/// Rows a scalar sweep updates together on the same wavefront:
/// independent updates the processor overlaps, where one row at a time
/// waits on each pixel's predecessor. Four: bands of eight spilled their
/// registers (14 ns an update against 8.2, measured before the vector
/// path).
const SCALAR_BAND: usize = 4;
/// The coefficients [`System::arrange`] keeps for each vector step.
const LANES: usize = 7;

impl System {
    /// Makes this the system of a `width` x `height` level in the memory
    /// it holds. Its coefficients are all written by [`System::data_terms`],
    /// [`System::smoothness`] and [`System::gather`] before a sweep reads
    /// them, so only their sizes are set.
    fn reshape(&mut self, width: usize, height: usize, avx2: bool) {
        let n = width * height;
        (self.width, self.height, self.avx2) = (width, height, avx2);
        for c in [
            &mut self.a11,
            &mut self.a12,
            &mut self.a22,
            &mut self.b1,
            &mut self.b2,
            &mut self.ex,
            &mut self.ey,
            &mut self.cu,
            &mut self.cv,
            &mut self.inv11,
            &mut self.inv22,
        ] {
            c.resize(n, 0.0);
        }
    }

    /// Whether sweeps take the vector path: where AVX2 is allowed, with
    /// whole bands of interior pixels wide enough for its steps, and
    /// indices that fit its gathers.
    fn vector(&self) -> bool {
        let (w, h) = (self.width, self.height);
        cfg!(target_arch = "x86_64")
            && self.avx2
            && w >= 2 + BAND
            && h >= 2 + BAND
            && w * h < i32::MAX as usize
    }

    /// Copies what the vector sweep reads of the fixed coefficients into
    /// [`System::lanes`], for each whole band the steps its vector path
    /// makes ([`BAND`] - 1 to `width - 2`), and in each step [`LANES`]
    /// (the right and lower edge weights, `cu`, `cv`, `a12`, `inv11`,
    /// `inv22`) each as the band's rows' values at that step: read
    /// whole, where the pixels of a step are `width - 1` apart. Made once
    /// for the SOR sweeps that follow.
    fn arrange(&mut self) {
        if !self.vector() {
            self.lanes.clear();
            return;
        }
        let (w, h) = (self.width, self.height);
        let System {
            ex,
            ey,
            cu,
            cv,
            a12,
            inv11,
            inv22,
            lanes,
            ..
        } = self;
        let fields = [&*ex, &*ey, &*cu, &*cv, &*a12, &*inv11, &*inv22];
        let per_band = (w - 2 - (BAND - 1)) * LANES * BAND;
        // Every value is written below: only the size is set (in memory
        // kept from refinement to refinement).
        let len = (h - 2) / BAND * per_band;
        lanes.resize(len, 0.0);
        lanes
            .par_chunks_mut(per_band)
            .enumerate()
            .for_each(|(b, out)| {
                // Row y0 + k from column BAND - k (the first step, BAND - 1,
                // at lane k), one value a step.
                let steps = out.len() / (LANES * BAND);
                let fields: [[&[f32]; BAND]; LANES] = std::array::from_fn(|j| {
                    std::array::from_fn(|k| {
                        &fields[j][(1 + b * BAND + k) * w + BAND - k..][..steps]
                    })
                });
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `lanes` is filled only where the CPU has AVX2.
                unsafe {
                    avx2::arrange(&fields, out)
                };
                #[cfg(not(target_arch = "x86_64"))]
                unreachable!("vector sweeps on x86-64 only");
            });
    }

    /// The frozen Charbonnier weights of the data terms, and the tensor
    /// and right-hand side they weigh, linearised at `(du, dv)`.
    fn data_terms(
        &mut self,
        a: &Plane,
        f: &Fixed,
        wb: &Warped,
        du: &[f32],
        dv: &[f32],
        gamma: f32,
    ) {
        let w = self.width;
        let outs = self
            .a11
            .par_chunks_mut(w)
            .zip(self.a12.par_chunks_mut(w))
            .zip(self.a22.par_chunks_mut(w))
            .zip(self.b1.par_chunks_mut(w))
            .zip(self.b2.par_chunks_mut(w));
        outs.enumerate()
            .for_each(|(y, ((((a11, a12), a22), b1), b2))| {
                let (ax, ay, axx, axy, ayy) = (
                    f.ax.row(y),
                    f.ay.row(y),
                    f.axx.row(y),
                    f.axy.row(y),
                    f.ayy.row(y),
                );
                let (bw, bx, by, bxx, bxy, byy) = (
                    wb.b.row(y),
                    wb.bx.row(y),
                    wb.by.row(y),
                    wb.bxx.row(y),
                    wb.bxy.row(y),
                    wb.byy.row(y),
                );
                let ar = a.row(y);
                let (du, dv) = (&du[y * w..][..w], &dv[y * w..][..w]);
                // Every slice of length `w`: the loop has no bounds checks
                // and vectorises (square roots and quotients are exact).
                let (ax, ay, axx, axy, ayy) = (&ax[..w], &ay[..w], &axx[..w], &axy[..w], &ayy[..w]);
                let (bw, bx, by, bxx, bxy, byy) = (
                    &bw[..w],
                    &bx[..w],
                    &by[..w],
                    &bxx[..w],
                    &bxy[..w],
                    &byy[..w],
                );
                let (ar, a11, a12, a22, b1, b2) = (
                    &ar[..w],
                    &mut a11[..w],
                    &mut a12[..w],
                    &mut a22[..w],
                    &mut b1[..w],
                    &mut b2[..w],
                );
                for x in 0..w {
                    let ix = 0.5 * (bx[x] + ax[x]);
                    let iy = 0.5 * (by[x] + ay[x]);
                    let it = bw[x] - ar[x];
                    let ixx = 0.5 * (bxx[x] + axx[x]);
                    let ixy = 0.5 * (bxy[x] + axy[x]);
                    let iyy = 0.5 * (byy[x] + ayy[x]);
                    let ixt = bx[x] - ax[x];
                    let iyt = by[x] - ay[x];
                    let (du, dv) = (du[x], dv[x]);
                    let r = it + ix * du + iy * dv;
                    let phi_d = 0.5 / (r * r + EPS2).sqrt();
                    let rx = ixt + ixx * du + ixy * dv;
                    let ry = iyt + ixy * du + iyy * dv;
                    let phi_g = gamma * 0.5 / (rx * rx + ry * ry + EPS2).sqrt();
                    a11[x] = phi_d * ix * ix + phi_g * (ixx * ixx + ixy * ixy);
                    a12[x] = phi_d * ix * iy + phi_g * (ixx * ixy + ixy * iyy);
                    a22[x] = phi_d * iy * iy + phi_g * (ixy * ixy + iyy * iyy);
                    b1[x] = phi_d * ix * it + phi_g * (ixx * ixt + ixy * iyt);
                    b2[x] = phi_d * iy * it + phi_g * (ixy * ixt + iyy * iyt);
                }
            });
    }

    /// The smoothness weight per pixel from forward differences of
    /// `w + dw`, as the weights of the edges to the right and below it.
    fn smoothness(&mut self, u: &Plane, v: &Plane, du: &[f32], dv: &[f32], alpha: f32) {
        let (w, h) = (self.width, self.height);
        let weight = |ux: f32, uy: f32, vx: f32, vy: f32| {
            alpha * 0.5 / (ux * ux + uy * uy + vx * vx + vy * vy + EPS2).sqrt()
        };
        self.ex
            .par_chunks_mut(w)
            .zip(self.ey.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (ex, ey))| {
                fn rows(p: &[f32], y: usize, w: usize) -> (&[f32], &[f32]) {
                    let r = &p[y * w..][..w];
                    (r, &r[1..])
                }
                let row = |p, y| rows(p, y, w);
                let ((u0, u0r), (v0, v0r)) = (row(u.data(), y), row(v.data(), y));
                let ((d0, d0r), (e0, e0r)) = (row(du, y), row(dv, y));
                let last = w - 1;
                if y + 1 < h {
                    let ((u1, _), (v1, _)) = (row(u.data(), y + 1), row(v.data(), y + 1));
                    let ((d1, _), (e1, _)) = (row(du, y + 1), row(dv, y + 1));
                    let (ex, ey) = (&mut ex[..last], &mut ey[..w]);
                    let (u0r, v0r, d0r, e0r) =
                        (&u0r[..last], &v0r[..last], &d0r[..last], &e0r[..last]);
                    for x in 0..last {
                        let ux = u0r[x] + d0r[x] - u0[x] - d0[x];
                        let vx = v0r[x] + e0r[x] - v0[x] - e0[x];
                        let uy = u1[x] + d1[x] - u0[x] - d0[x];
                        let vy = v1[x] + e1[x] - v0[x] - e0[x];
                        let phi = weight(ux, uy, vx, vy);
                        ex[x] = phi;
                        ey[x] = phi;
                    }
                    let uy = u1[last] + d1[last] - u0[last] - d0[last];
                    let vy = v1[last] + e1[last] - v0[last] - e0[last];
                    ey[last] = weight(0.0, uy, 0.0, vy);
                } else {
                    for x in 0..last {
                        let ux = u0r[x] + d0r[x] - u0[x] - d0[x];
                        let vx = v0r[x] + e0r[x] - v0[x] - e0[x];
                        ex[x] = weight(ux, 0.0, vx, 0.0);
                    }
                    ey.fill(0.0);
                }
                ex[last] = 0.0;
            });
    }

    /// The current flow's smoothness pull and the diagonal, from the edge
    /// weights and the data term.
    fn gather(&mut self, u: &Plane, v: &Plane) {
        let (w, h) = (self.width, self.height);
        let (u, v) = (u.data(), v.data());
        let (ex, ey) = (&self.ex, &self.ey);
        let (a11, a22, b1, b2) = (&self.a11, &self.a22, &self.b1, &self.b2);
        self.cu
            .par_chunks_mut(w)
            .zip(self.cv.par_chunks_mut(w))
            .zip(self.inv11.par_chunks_mut(w))
            .zip(self.inv22.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (((cu, cv), inv11), inv22))| {
                // The pixel's edges in the order left, right, up, down,
                // each where it exists.
                let at =
                    |x: usize, cu: &mut [f32], cv: &mut [f32], i11: &mut [f32], i22: &mut [f32]| {
                        let i = y * w + x;
                        let (mut sw, mut su, mut sv) = (0.0f32, 0.0f32, 0.0f32);
                        let mut edge = |j: usize, wgt: f32| {
                            sw += wgt;
                            su += wgt * (u[j] - u[i]);
                            sv += wgt * (v[j] - v[i]);
                        };
                        if x > 0 {
                            edge(i - 1, ex[i - 1]);
                        }
                        if x + 1 < w {
                            edge(i + 1, ex[i]);
                        }
                        if y > 0 {
                            edge(i - w, ey[i - w]);
                        }
                        if y + 1 < h {
                            edge(i + w, ey[i]);
                        }
                        cu[x] = su - b1[i];
                        cv[x] = sv - b2[i];
                        i11[x] = 1.0 / (a11[i] + sw + 1e-12);
                        i22[x] = 1.0 / (a22[i] + sw + 1e-12);
                    };
                if y == 0 || y + 1 == h || w < 3 {
                    for x in 0..w {
                        at(x, cu, cv, inv11, inv22);
                    }
                    return;
                }
                at(0, cu, cv, inv11, inv22);
                at(w - 1, cu, cv, inv11, inv22);
                // The interior, all four edges present: the same sums in
                // the same order, as shifted slices that vectorise.
                let n = w - 2;
                let r = y * w + 1;
                fn cut(p: &[f32], o: usize, n: usize) -> &[f32] {
                    &p[o..][..n]
                }
                let s = |p, o| cut(p, o, n);
                let (el, er, eu, ed) = (s(ex, r - 1), s(ex, r), s(ey, r - w), s(ey, r));
                let (ul, uc, ur, uu, ud) =
                    (s(u, r - 1), s(u, r), s(u, r + 1), s(u, r - w), s(u, r + w));
                let (vl, vc, vr, vu, vd) =
                    (s(v, r - 1), s(v, r), s(v, r + 1), s(v, r - w), s(v, r + w));
                let (a11, a22, b1, b2) = (s(a11, r), s(a22, r), s(b1, r), s(b2, r));
                let (cu, cv) = (&mut cu[1..][..n], &mut cv[1..][..n]);
                let (inv11, inv22) = (&mut inv11[1..][..n], &mut inv22[1..][..n]);
                for x in 0..n {
                    let sw = 0.0 + el[x] + er[x] + eu[x] + ed[x];
                    let su = 0.0
                        + el[x] * (ul[x] - uc[x])
                        + er[x] * (ur[x] - uc[x])
                        + eu[x] * (uu[x] - uc[x])
                        + ed[x] * (ud[x] - uc[x]);
                    let sv = 0.0
                        + el[x] * (vl[x] - vc[x])
                        + er[x] * (vr[x] - vc[x])
                        + eu[x] * (vu[x] - vc[x])
                        + ed[x] * (vd[x] - vc[x]);
                    cu[x] = su - b1[x];
                    cv[x] = sv - b2[x];
                    inv11[x] = 1.0 / (a11[x] + sw + 1e-12);
                    inv22[x] = 1.0 / (a22[x] + sw + 1e-12);
                }
            });
        self.arrange();
    }

    /// The weighted sum of the neighbours' values of `d` at pixel `i`.
    #[inline]
    fn pull(&self, d: &[f32], x: usize, y: usize, i: usize) -> f32 {
        let w = self.width;
        let mut s = 0.0;
        if x > 0 {
            s += self.ex[i - 1] * d[i - 1];
        }
        if x + 1 < w {
            s += self.ex[i] * d[i + 1];
        }
        if y > 0 {
            s += self.ey[i - w] * d[i - w];
        }
        if y + 1 < self.height {
            s += self.ey[i] * d[i + w];
        }
        s
    }

    #[inline]
    fn update(&self, du: &mut [f32], dv: &mut [f32], i: usize, pu: f32, pv: f32, omega: f32) {
        assert!(i < self.a12.len());
        // SAFETY: `i` is a pixel (the assertion).
        (du[i], dv[i]) = unsafe { self.relax(i, (pu, pv), (du[i], dv[i]), omega) };
    }

    /// The over-relaxed update of pixel `i` from its neighbours' pulls and
    /// its old values: new `du`, then new `dv` from it. The one form of the
    /// update, for edge and interior pixels alike.
    ///
    /// # Safety
    /// `i` is a pixel of the system's planes.
    #[inline(always)]
    unsafe fn relax(
        &self,
        i: usize,
        (pu, pv): (f32, f32),
        (u0, v0): (f32, f32),
        omega: f32,
    ) -> (f32, f32) {
        // SAFETY: the caller's promise.
        let at = |p: &Vec<f32>| unsafe { *p.get_unchecked(i) };
        let a12 = at(&self.a12);
        let du_new = (at(&self.cu) + pu - a12 * v0) * at(&self.inv11);
        let u1 = u0 + omega * (du_new - u0);
        let dv_new = (at(&self.cv) + pv - a12 * u1) * at(&self.inv22);
        (u1, v0 + omega * (dv_new - v0))
    }

    /// The update of pixel `(x, y)` with its edge checks.
    #[inline]
    fn update_at(&self, du: &mut [f32], dv: &mut [f32], x: usize, y: usize, omega: f32) {
        let i = y * self.width + x;
        let (pu, pv) = (self.pull(du, x, y, i), self.pull(dv, x, y, i));
        self.update(du, dv, i, pu, pv, omega);
    }

    /// The update of interior pixel `i` (neither in the first or last row
    /// nor in the first or last column): branch-free and unchecked.
    ///
    /// # Safety
    /// `du`, `dv` and the system's planes hold `width * height` values and
    /// `i` is an interior pixel, so `i - width` and `i + width` are pixels.
    #[inline(always)]
    unsafe fn update_interior(&self, du: *mut f32, dv: *mut f32, i: usize, omega: f32) {
        let w = self.width;
        // SAFETY: the caller's promise.
        unsafe {
            let left = (*du.add(i - 1), *dv.add(i - 1));
            let up = (*du.add(i - w), *dv.add(i - w));
            self.update_from(du, dv, i, left, up, omega);
        }
    }

    /// [`System::update_interior`] with the left and upper neighbours'
    /// values (already updated) given; returns the pixel's new values.
    ///
    /// # Safety
    /// As for [`System::update_interior`].
    #[inline(always)]
    unsafe fn update_from(
        &self,
        du: *mut f32,
        dv: *mut f32,
        i: usize,
        (lu, lv): (f32, f32),
        (uu, uv): (f32, f32),
        omega: f32,
    ) -> (f32, f32) {
        let w = self.width;
        // SAFETY: every index is a pixel of planes of `width * height`
        // values (the caller's promise).
        unsafe {
            let at = |p: &Vec<f32>, j: usize| *p.get_unchecked(j);
            let (el, er, eu, ed) = (
                at(&self.ex, i - 1),
                at(&self.ex, i),
                at(&self.ey, i - w),
                at(&self.ey, i),
            );
            let d = |p: *mut f32, j: usize| *p.add(j);
            let pu = el * lu + er * d(du, i + 1) + eu * uu + ed * d(du, i + w);
            let pv = el * lv + er * d(dv, i + 1) + eu * uv + ed * d(dv, i + w);
            let (u1, v1) = self.relax(i, (pu, pv), (d(du, i), d(dv, i)), omega);
            *du.add(i) = u1;
            *dv.add(i) = v1;
            (u1, v1)
        }
    }

    /// Steps `t0..t1` of a band of `ROWS` rows from `y0` where every row
    /// is in the interior: each row's last values and the row above's
    /// stay in registers from one step to the next.
    ///
    /// # Safety
    /// As for [`System::update_interior`], for every pixel of the steps.
    unsafe fn steady<const ROWS: usize>(
        &self,
        du: *mut f32,
        dv: *mut f32,
        y0: usize,
        (t0, t1): (usize, usize),
        omega: f32,
    ) {
        let w = self.width;
        let at = |k: usize, t: usize| (y0 + k) * w + 1 + t - k;
        // SAFETY: the caller's promise.
        unsafe {
            let mut last = [(0f32, 0f32); ROWS];
            for (k, l) in last.iter_mut().enumerate() {
                let i = at(k, t0) - 1;
                *l = (*du.add(i), *dv.add(i));
            }
            for t in t0..t1 {
                // Downwards, so that row k - 1's values are still those of
                // the step before: the pixel above row k's.
                for k in (0..ROWS).rev() {
                    let i = at(k, t);
                    let up = if k == 0 {
                        (*du.add(i - w), *dv.add(i - w))
                    } else {
                        last[k - 1]
                    };
                    last[k] = self.update_from(du, dv, i, last[k], up, omega);
                }
            }
        }
    }

    /// One SOR sweep, the result of the lexicographic order in which each
    /// row updates its two edge pixels and then its interior left to
    /// right (the tests' `refine_reference`).
    ///
    /// A pixel reads its left and upper neighbours as updated and its
    /// right and lower ones as not yet, so rows may run together as long
    /// as each stays a pixel behind the row above: the same updates from
    /// the same values, in an order the processor overlaps.
    fn sweep(&self, du: &mut [f32], dv: &mut [f32], omega: f32) {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        assert!(
            du.len() == n && dv.len() == n,
            "increments of the system's size"
        );
        for p in [
            &self.ex,
            &self.ey,
            &self.cu,
            &self.cv,
            &self.a12,
            &self.inv11,
            &self.inv22,
        ] {
            assert_eq!(p.len(), n);
        }
        if w < 3 || h < 3 {
            for y in 0..h {
                for x in 0..w {
                    self.update_at(du, dv, x, y, omega);
                }
            }
            return;
        }
        for x in 0..w {
            self.update_at(du, dv, x, 0, omega);
        }
        let vector = !self.lanes.is_empty();
        let band = if vector { BAND } else { SCALAR_BAND };
        // The vector steps' values, laid out as they read them.
        let mut vals = Vec::new();
        let mut y0 = 1;
        while y0 + 1 < h {
            let rows = band.min(h - 1 - y0);
            // The edge pixels read no interior pixel of the band but their
            // row's second and second-last, not yet updated.
            for y in y0..y0 + rows {
                self.update_at(du, dv, 0, y, omega);
                self.update_at(du, dv, w - 1, y, omega);
            }
            // Step t updates column 1 + t - k of the band's row k.
            let m = w - 2;
            let (pu, pv) = (du.as_mut_ptr(), dv.as_mut_ptr());
            let steps = m + rows - 1;
            // Steps with every row of a whole band at work.
            let (s0, s1) = if rows == band && m >= band {
                (band - 1, m)
            } else {
                (steps, steps)
            };
            let step = |t: usize| {
                let first = (t + 1).saturating_sub(m);
                for k in first..=t.min(rows - 1) {
                    let i = (y0 + k) * w + 1 + t - k;
                    // SAFETY: row y0 + k is in 1..h - 1 and column
                    // 1 + t - k in 1..w - 1; the lengths were checked.
                    unsafe { self.update_interior(pu, pv, i, omega) };
                }
            };
            (0..s0).for_each(step);
            if s0 < s1 {
                // SAFETY: as in `step`, with every row present; the vector
                // path only where the CPU has AVX2 and indices fit in i32.
                unsafe {
                    #[cfg(target_arch = "x86_64")]
                    if vector {
                        let per_band = (s1 - s0) * LANES * BAND;
                        let lanes = &self.lanes[(y0 - 1) / BAND * per_band..][..per_band];
                        vals.resize(2 * BAND * (s1 - s0 + 1), 0.0);
                        avx2::steady(self, pu, pv, y0, (s0, s1), omega, lanes, &mut vals);
                    } else {
                        self.steady::<SCALAR_BAND>(pu, pv, y0, (s0, s1), omega);
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    self.steady::<SCALAR_BAND>(pu, pv, y0, (s0, s1), omega);
                }
            }
            (s1..steps).for_each(step);
            y0 += rows;
        }
        for x in 0..w {
            self.update_at(du, dv, x, h - 1, omega);
        }
    }
}

/// [`System::steady`] in AVX2.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{BAND, LANES, System};

    const _: () = assert!(BAND == 8, "a band is a vector's lanes");

    /// The 8x8 transpose: lane `i` of output `k` is lane `k` of input `i`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn transpose(r: [__m256; 8]) -> [__m256; 8] {
        let a0 = _mm256_unpacklo_ps(r[0], r[1]);
        let a1 = _mm256_unpackhi_ps(r[0], r[1]);
        let a2 = _mm256_unpacklo_ps(r[2], r[3]);
        let a3 = _mm256_unpackhi_ps(r[2], r[3]);
        let a4 = _mm256_unpacklo_ps(r[4], r[5]);
        let a5 = _mm256_unpackhi_ps(r[4], r[5]);
        let a6 = _mm256_unpacklo_ps(r[6], r[7]);
        let a7 = _mm256_unpackhi_ps(r[6], r[7]);
        let b0 = _mm256_shuffle_ps::<0x44>(a0, a2);
        let b1 = _mm256_shuffle_ps::<0xEE>(a0, a2);
        let b2 = _mm256_shuffle_ps::<0x44>(a1, a3);
        let b3 = _mm256_shuffle_ps::<0xEE>(a1, a3);
        let b4 = _mm256_shuffle_ps::<0x44>(a4, a6);
        let b5 = _mm256_shuffle_ps::<0xEE>(a4, a6);
        let b6 = _mm256_shuffle_ps::<0x44>(a5, a7);
        let b7 = _mm256_shuffle_ps::<0xEE>(a5, a7);
        [
            _mm256_permute2f128_ps::<0x20>(b0, b4),
            _mm256_permute2f128_ps::<0x20>(b1, b5),
            _mm256_permute2f128_ps::<0x20>(b2, b6),
            _mm256_permute2f128_ps::<0x20>(b3, b7),
            _mm256_permute2f128_ps::<0x31>(b0, b4),
            _mm256_permute2f128_ps::<0x31>(b1, b5),
            _mm256_permute2f128_ps::<0x31>(b2, b6),
            _mm256_permute2f128_ps::<0x31>(b3, b7),
        ]
    }

    /// The inverse of [`arrange`] of one field: `rows[k][j] = inp[8 j + k]`.
    ///
    /// # Safety
    /// The CPU has AVX2; each row holds `n` writable values and `inp` `8 n`,
    /// apart from them.
    #[target_feature(enable = "avx2")]
    unsafe fn deinterleave(inp: *const f32, n: usize, rows: [*mut f32; 8]) {
        let whole = n / 8 * 8;
        // SAFETY: the caller's promise; j + 8 <= whole <= n.
        unsafe {
            for j in (0..whole).step_by(8) {
                let r = transpose(std::array::from_fn(|i| {
                    _mm256_loadu_ps(inp.add((j + i) * 8))
                }));
                for (k, c) in r.into_iter().enumerate() {
                    _mm256_storeu_ps(rows[k].add(j), c);
                }
            }
            for j in whole..n {
                for (k, row) in rows.iter().enumerate() {
                    *row.add(j) = *inp.add(j * 8 + k);
                }
            }
        }
    }

    /// [`System::arrange`] of one band (`F` = [`LANES`] fields), or the
    /// band's values for [`steady`] (one): `out`'s step `t` holds value `t`
    /// of each of `fields`' rows, a field's rows in its lanes. Eight steps
    /// at a time as 8x8 transposes, the rest one value at a time.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn arrange<const F: usize>(fields: &[[&[f32]; BAND]; F], out: &mut [f32]) {
        let step = F * BAND;
        let steps = out.len() / step;
        assert_eq!(out.len(), steps * step);
        assert!(fields.iter().flatten().all(|r| r.len() == steps));
        let whole = steps / 8 * 8;
        for t in (0..whole).step_by(8) {
            for (j, rows) in fields.iter().enumerate() {
                // SAFETY: every row holds `steps` values and `out` `steps`
                // steps of `step` values (the assertions); t + 8 <= steps.
                unsafe {
                    let r: [__m256; 8] =
                        std::array::from_fn(|k| _mm256_loadu_ps(rows[k].as_ptr().add(t)));
                    let cols = transpose(r);
                    for (i, c) in cols.into_iter().enumerate() {
                        _mm256_storeu_ps(out.as_mut_ptr().add((t + i) * step + j * BAND), c);
                    }
                }
            }
        }
        for t in whole..steps {
            for (j, rows) in fields.iter().enumerate() {
                for (k, row) in rows.iter().enumerate() {
                    out[t * step + j * BAND + k] = row[t];
                }
            }
        }
    }

    /// [`System::steady`] with the band's rows in the lanes of a vector:
    /// each step updates its wavefront of eight pixels at once, by the same
    /// operations in the same order, so the same bits.
    ///
    /// Lane `k` of step `t` is pixel `i_k = (y0 + k) w + 1 + t - k`: the
    /// lanes are `w - 1` apart. Their coefficients are read whole from
    /// `band` (the band's part of [`System::lanes`]), and so are their
    /// values: the band's old values are first laid out the same way in
    /// `vals` ([`arrange`]), a step reads its right neighbours' there
    /// (the next step's pixels) and writes its new values over its own,
    /// and at the end they go back to their rows. The step before left in
    /// registers what the scalar steps carry: a lane's new left value and
    /// left edge weight, its own old value (the step before's right), and,
    /// one lane up, the new value and lower edge weight of the pixel
    /// above. Lane 0 reads the row above the band and lane 7 the row below
    /// it, neither of which the band writes.
    ///
    /// # Safety
    /// As for [`System::steady`]; the CPU has AVX2, the planes hold fewer
    /// than `i32::MAX` values, and `vals` holds `2 BAND (t1 - t0 + 1)`.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn steady(
        s: &System,
        du: *mut f32,
        dv: *mut f32,
        y0: usize,
        (t0, t1): (usize, usize),
        omega: f32,
        band: &[f32],
        vals: &mut [f32],
    ) {
        let w = s.width;
        assert!(t0 == BAND - 1 && band.len() == (t1 - t0) * LANES * BAND);
        // The pixels of steps t0..=t1 (the last one only read).
        let n = t1 - t0 + 1;
        let (bu, bv) = vals.split_at_mut(n * BAND);
        assert!(bv.len() == n * BAND);
        // SAFETY: every lane's index is a pixel (the caller's promise), and
        // `bu` and `bv` hold n steps of BAND lanes.
        unsafe {
            let row = |p: *mut f32, k: usize| p.add((y0 + k) * w + 1 + t0 - k);
            // Read through slices that end before the band is written.
            let rows = |p: *mut f32| -> [[&[f32]; BAND]; 1] {
                [std::array::from_fn(|k| {
                    std::slice::from_raw_parts(row(p, k), n)
                })]
            };
            arrange(&rows(du), bu);
            arrange(&rows(dv), bv);
            let (bu, bv) = (bu.as_mut_ptr(), bv.as_mut_ptr());
            let idx = _mm256_mullo_epi32(
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
                _mm256_set1_epi32((w - 1) as i32),
            );
            macro_rules! gather {
                ($p:expr, $i:expr) => {
                    _mm256_i32gather_ps::<4>(($p as *const f32).add($i), idx)
                };
            }
            // Lane k takes lane k - 1's value (lane 0 is then replaced),
            // or lane k + 1's (lane 7 replaced).
            let from_above = _mm256_setr_epi32(0, 0, 1, 2, 3, 4, 5, 6);
            let from_below = _mm256_setr_epi32(1, 2, 3, 4, 5, 6, 7, 7);
            let above = |v: __m256, first: f32| {
                _mm256_blend_ps::<1>(
                    _mm256_permutevar8x32_ps(v, from_above),
                    _mm256_set1_ps(first),
                )
            };
            let below = |v: __m256, last: f32| {
                _mm256_blend_ps::<0x80>(
                    _mm256_permutevar8x32_ps(v, from_below),
                    _mm256_set1_ps(last),
                )
            };
            let (ex, ey) = (s.ex.as_ptr(), s.ey.as_ptr());
            let at = |t: usize| y0 * w + 1 + t;
            // The step before t0 as if it had been made here.
            let i = at(t0);
            let (mut u1, mut v1) = (gather!(du, i - 1), gather!(dv, i - 1));
            let (mut er, mut ed) = (gather!(ex, i - 1), gather!(ey, i - 1));
            let (mut ru, mut rv) = (_mm256_loadu_ps(bu), _mm256_loadu_ps(bv));
            let omega = _mm256_set1_ps(omega);
            for (j, c) in band.chunks_exact(LANES * BAND).enumerate() {
                let i = at(t0 + j);
                let c = |f: usize| _mm256_loadu_ps(c[f * BAND..][..BAND].as_ptr());
                let (up, down) = (i - w, i + 7 * (w - 1) + w);
                let (lu, lv, el) = (u1, v1, er);
                let eu = above(ed, *ey.add(up));
                let (uu, uv) = (above(u1, *du.add(up)), above(v1, *dv.add(up)));
                let (u0, v0) = (ru, rv);
                er = c(0);
                ed = c(1);
                ru = _mm256_loadu_ps(bu.add((j + 1) * BAND));
                rv = _mm256_loadu_ps(bv.add((j + 1) * BAND));
                let (du_below, dv_below) = (below(ru, *du.add(down)), below(rv, *dv.add(down)));
                let pull = |l: __m256, r: __m256, u: __m256, d: __m256| {
                    let s = _mm256_add_ps(_mm256_mul_ps(el, l), _mm256_mul_ps(er, r));
                    let s = _mm256_add_ps(s, _mm256_mul_ps(eu, u));
                    _mm256_add_ps(s, _mm256_mul_ps(ed, d))
                };
                let pu = pull(lu, ru, uu, du_below);
                let pv = pull(lv, rv, uv, dv_below);
                let a = c(4);
                let relax = |c: __m256, p: __m256, other: __m256, inv: __m256, old: __m256| {
                    let new = _mm256_mul_ps(
                        _mm256_sub_ps(_mm256_add_ps(c, p), _mm256_mul_ps(a, other)),
                        inv,
                    );
                    _mm256_add_ps(old, _mm256_mul_ps(omega, _mm256_sub_ps(new, old)))
                };
                u1 = relax(c(2), pu, v0, c(5), u0);
                v1 = relax(c(3), pv, u1, c(6), v0);
                _mm256_storeu_ps(bu.add(j * BAND), u1);
                _mm256_storeu_ps(bv.add(j * BAND), v1);
            }
            // The steps' new values back to their rows (not the last
            // pixels', only read).
            deinterleave(bu, n - 1, std::array::from_fn(|k| row(du, k)));
            deinterleave(bv, n - 1, std::array::from_fn(|k| row(dv, k)));
        }
    }
}

/// 5x5 median filter, edges clamped.
///
/// Forgetful selection (Paeth): keep 14 of the 25 window values, drop the
/// smallest and largest, read the next, until three are left; the median
/// of those is the window's. Every step is an elementwise min/max over a
/// whole row, so it vectorises; no data-dependent branches.
pub fn median5(p: &Plane) -> Plane {
    let mut out = Plane::new(0, 0);
    median5_into(p, &mut out);
    out
}

/// [`median5`] into `out`, a plane kept from call to call.
pub fn median5_into(p: &Plane, out: &mut Plane) {
    let (w, h) = (p.width(), p.height());
    out.reshape(w, h);
    if w == 0 || h == 0 {
        return;
    }
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, orow)| {
            // Five edge-padded source rows.
            let pad: Vec<Vec<f32>> = (0..5)
                .map(|j| {
                    let yy = (y as isize + j as isize - 2).clamp(0, h as isize - 1) as usize;
                    let r = p.row(yy);
                    let mut v = Vec::with_capacity(w + 4);
                    v.extend([r[0], r[0]]);
                    v.extend_from_slice(r);
                    v.extend([r[w - 1], r[w - 1]]);
                    v
                })
                .collect();
            let window = |k: usize| &pad[k / 5][k % 5..k % 5 + w];
            let mut set: Vec<Vec<f32>> = (0..14).map(|k| window(k).to_vec()).collect();
            let mut len = 14;
            let mut next = 14;
            loop {
                // Smallest to set[0], largest to set[len - 1].
                for i in 1..len {
                    let (lo, hi) = set.split_at_mut(i);
                    for (a, b) in lo[0].iter_mut().zip(hi[0].iter_mut()) {
                        let (mn, mx) = (a.min(*b), a.max(*b));
                        *a = mn;
                        *b = mx;
                    }
                }
                for i in 1..len - 1 {
                    let (lo, hi) = set.split_at_mut(len - 1);
                    for (a, b) in lo[i].iter_mut().zip(hi[0].iter_mut()) {
                        let (mn, mx) = (a.min(*b), a.max(*b));
                        *a = mn;
                        *b = mx;
                    }
                }
                if next == 25 {
                    break;
                }
                set[0].copy_from_slice(window(next));
                next += 1;
                len -= 1;
            }
            // Three left, min in set[0] and max in set[2]: the median is set[1].
            orow.copy_from_slice(&set[1]);
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::gradient::gradient;
    use crate::ops::sample::warp_bicubic;

    /// The per-pixel coefficients of the linearised data term.
    struct Data {
        ix: Vec<f32>,
        iy: Vec<f32>,
        it: Vec<f32>,
        ixx: Vec<f32>,
        ixy: Vec<f32>,
        iyy: Vec<f32>,
        ixt: Vec<f32>,
        iyt: Vec<f32>,
    }

    fn data_terms(a: &Plane, b_warped: &Plane, ax: &Plane, ay: &Plane) -> Data {
        let (bx, by) = gradient(b_warped);
        let (bxx, bxy) = gradient(&bx);
        let (_, byy) = gradient(&by);
        let (axx, axy) = gradient(ax);
        let (_, ayy) = gradient(ay);
        let avg = |p: &Plane, q: &Plane| -> Vec<f32> {
            p.data()
                .iter()
                .zip(q.data())
                .map(|(x, y)| 0.5 * (x + y))
                .collect()
        };
        let diff = |p: &Plane, q: &Plane| -> Vec<f32> {
            p.data().iter().zip(q.data()).map(|(x, y)| x - y).collect()
        };
        Data {
            ix: avg(&bx, ax),
            iy: avg(&by, ay),
            it: diff(b_warped, a),
            ixx: avg(&bxx, &axx),
            ixy: avg(&bxy, &axy),
            iyy: avg(&byy, &ayy),
            ixt: diff(&bx, ax),
            iyt: diff(&by, ay),
        }
    }

    /// The plain form of [`refine`]: its reference.
    fn refine_reference(a: &Plane, b: &Plane, w: &mut Flow, p: &Params) {
        let (width, height) = (a.width(), a.height());
        let n = width * height;
        let (ax, ay) = gradient(a);
        let mut du = vec![0f32; n];
        let mut dv = vec![0f32; n];
        let mut a11 = vec![0f32; n];
        let mut a12 = vec![0f32; n];
        let mut a22 = vec![0f32; n];
        let mut b1 = vec![0f32; n];
        let mut b2 = vec![0f32; n];
        let mut phi_s = vec![0f32; n];
        for _ in 0..p.outer {
            let warped = warp_bicubic(b, &w.u, &w.v);
            let d = data_terms(a, &warped, &ax, &ay);
            du.fill(0.0);
            dv.fill(0.0);
            for _ in 0..p.inner {
                // Frozen Charbonnier weights of the data terms.
                for i in 0..n {
                    let r = d.it[i] + d.ix[i] * du[i] + d.iy[i] * dv[i];
                    let phi_d = 0.5 / (r * r + EPS2).sqrt();
                    let rx = d.ixt[i] + d.ixx[i] * du[i] + d.ixy[i] * dv[i];
                    let ry = d.iyt[i] + d.ixy[i] * du[i] + d.iyy[i] * dv[i];
                    let phi_g = p.gamma * 0.5 / (rx * rx + ry * ry + EPS2).sqrt();
                    a11[i] = phi_d * d.ix[i] * d.ix[i]
                        + phi_g * (d.ixx[i] * d.ixx[i] + d.ixy[i] * d.ixy[i]);
                    a12[i] = phi_d * d.ix[i] * d.iy[i]
                        + phi_g * (d.ixx[i] * d.ixy[i] + d.ixy[i] * d.iyy[i]);
                    a22[i] = phi_d * d.iy[i] * d.iy[i]
                        + phi_g * (d.ixy[i] * d.ixy[i] + d.iyy[i] * d.iyy[i]);
                    b1[i] = phi_d * d.ix[i] * d.it[i]
                        + phi_g * (d.ixx[i] * d.ixt[i] + d.ixy[i] * d.iyt[i]);
                    b2[i] = phi_d * d.iy[i] * d.it[i]
                        + phi_g * (d.ixy[i] * d.ixt[i] + d.iyy[i] * d.iyt[i]);
                }
                // Smoothness weight per pixel from forward differences of w + dw;
                // it weighs the edges to the right and below the pixel.
                let (u, v) = (w.u.data(), w.v.data());
                for y in 0..height {
                    for x in 0..width {
                        let i = y * width + x;
                        let (mut ux, mut uy, mut vx, mut vy) = (0.0, 0.0, 0.0, 0.0);
                        if x + 1 < width {
                            ux = u[i + 1] + du[i + 1] - u[i] - du[i];
                            vx = v[i + 1] + dv[i + 1] - v[i] - dv[i];
                        }
                        if y + 1 < height {
                            uy = u[i + width] + du[i + width] - u[i] - du[i];
                            vy = v[i + width] + dv[i + width] - v[i] - dv[i];
                        }
                        phi_s[i] =
                            p.alpha * 0.5 / (ux * ux + uy * uy + vx * vx + vy * vy + EPS2).sqrt();
                    }
                }
                let sys = System::new(width, height, u, v, &a11, &a12, &a22, &b1, &b2, &phi_s);
                for _ in 0..p.sor {
                    sys.sweep(&mut du, &mut dv, p.omega);
                }
            }
            for (x, d) in w.u.data_mut().iter_mut().zip(&du) {
                *x += d;
            }
            for (x, d) in w.v.data_mut().iter_mut().zip(&dv) {
                *x += d;
            }
            if p.median {
                w.u = median5(&w.u);
                w.v = median5(&w.v);
            }
        }
    }

    /// The linear system of one IRLS step in the increments (du, dv), with
    /// everything that stays fixed during the SOR sweeps precomputed:
    /// `(a11 + sw) du = cu + sum_n w_n du_n - a12 dv` (and likewise for dv),
    /// where `sw` is the sum of the pixel's edge weights and `cu` gathers the
    /// current flow's smoothness pull and the data term's constant.
    struct System {
        width: usize,
        height: usize,
        /// Weight of the edge to the right (0 in the last column).
        ex: Vec<f32>,
        /// Weight of the edge below (0 in the last row).
        ey: Vec<f32>,
        cu: Vec<f32>,
        cv: Vec<f32>,
        a12: Vec<f32>,
        inv11: Vec<f32>,
        inv22: Vec<f32>,
    }

    impl System {
        #[allow(clippy::too_many_arguments)]
        fn new(
            width: usize,
            height: usize,
            u: &[f32],
            v: &[f32],
            a11: &[f32],
            a12: &[f32],
            a22: &[f32],
            b1: &[f32],
            b2: &[f32],
            phi_s: &[f32],
        ) -> Self {
            let n = width * height;
            let mut ex = vec![0f32; n];
            let mut ey = vec![0f32; n];
            for y in 0..height {
                for x in 0..width {
                    let i = y * width + x;
                    if x + 1 < width {
                        ex[i] = phi_s[i];
                    }
                    if y + 1 < height {
                        ey[i] = phi_s[i];
                    }
                }
            }
            let mut cu = vec![0f32; n];
            let mut cv = vec![0f32; n];
            let mut inv11 = vec![0f32; n];
            let mut inv22 = vec![0f32; n];
            for y in 0..height {
                for x in 0..width {
                    let i = y * width + x;
                    let (mut sw, mut su, mut sv) = (0.0f32, 0.0f32, 0.0f32);
                    let mut edge = |j: usize, wgt: f32| {
                        sw += wgt;
                        su += wgt * (u[j] - u[i]);
                        sv += wgt * (v[j] - v[i]);
                    };
                    if x > 0 {
                        edge(i - 1, ex[i - 1]);
                    }
                    if x + 1 < width {
                        edge(i + 1, ex[i]);
                    }
                    if y > 0 {
                        edge(i - width, ey[i - width]);
                    }
                    if y + 1 < height {
                        edge(i + width, ey[i]);
                    }
                    cu[i] = su - b1[i];
                    cv[i] = sv - b2[i];
                    inv11[i] = 1.0 / (a11[i] + sw + 1e-12);
                    inv22[i] = 1.0 / (a22[i] + sw + 1e-12);
                }
            }
            System {
                width,
                height,
                ex,
                ey,
                cu,
                cv,
                a12: a12.to_vec(),
                inv11,
                inv22,
            }
        }

        /// The weighted sum of the neighbours' values of `d` at pixel `i`.
        #[inline]
        fn pull(&self, d: &[f32], x: usize, y: usize, i: usize) -> f32 {
            let w = self.width;
            let mut s = 0.0;
            if x > 0 {
                s += self.ex[i - 1] * d[i - 1];
            }
            if x + 1 < w {
                s += self.ex[i] * d[i + 1];
            }
            if y > 0 {
                s += self.ey[i - w] * d[i - w];
            }
            if y + 1 < self.height {
                s += self.ey[i] * d[i + w];
            }
            s
        }

        #[inline]
        fn update(&self, du: &mut [f32], dv: &mut [f32], i: usize, pu: f32, pv: f32, omega: f32) {
            let du_new = (self.cu[i] + pu - self.a12[i] * dv[i]) * self.inv11[i];
            du[i] += omega * (du_new - du[i]);
            let dv_new = (self.cv[i] + pv - self.a12[i] * du[i]) * self.inv22[i];
            dv[i] += omega * (dv_new - dv[i]);
        }

        /// One lexicographic SOR sweep; interior pixels take a branch-free path.
        fn sweep(&self, du: &mut [f32], dv: &mut [f32], omega: f32) {
            let (w, h) = (self.width, self.height);
            for y in 0..h {
                let interior_row = y > 0 && y + 1 < h && w > 2;
                if !interior_row {
                    for x in 0..w {
                        let i = y * w + x;
                        let (pu, pv) = (self.pull(du, x, y, i), self.pull(dv, x, y, i));
                        self.update(du, dv, i, pu, pv, omega);
                    }
                    continue;
                }
                let row = y * w;
                for x in [0, w - 1] {
                    let i = row + x;
                    let (pu, pv) = (self.pull(du, x, y, i), self.pull(dv, x, y, i));
                    self.update(du, dv, i, pu, pv, omega);
                }
                for i in row + 1..row + w - 1 {
                    let (el, er, eu, ed) = (self.ex[i - 1], self.ex[i], self.ey[i - w], self.ey[i]);
                    let pu = el * du[i - 1] + er * du[i + 1] + eu * du[i - w] + ed * du[i + w];
                    let pv = el * dv[i - 1] + er * dv[i + 1] + eu * dv[i - w] + ed * dv[i + w];
                    self.update(du, dv, i, pu, pv, omega);
                }
            }
        }
    }

    fn blobs(dx: f32, dy: f32) -> Plane {
        Plane::from_fn(64, 48, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            let g = |cx: f32, cy: f32, s: f32| {
                (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp()
            };
            0.2 + 0.5 * g(20.0, 20.0, 5.0) + 0.3 * g(40.0, 28.0, 7.0) - 0.2 * g(30.0, 10.0, 4.0)
        })
    }

    /// A textured plane of any size: blobs plus a seeded ripple.
    fn textured(w: usize, h: usize, dx: f32, dy: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            let g = (-((x - 0.4 * w as f32).powi(2) + (y - 0.6 * h as f32).powi(2)) / 40.0).exp();
            0.3 + 0.4 * g + 0.1 * (0.9 * x + 0.4 * y).sin() * (0.3 * x - 0.7 * y).cos()
        })
    }

    #[test]
    fn refine_is_its_reference_bit_for_bit() {
        // Sizes with and without interior rows and columns, bands of
        // every remainder, and for the vector path the narrowest and
        // shortest it takes (one band of one step), a band one step
        // wider, bands of rows just too short or too narrow for it, and
        // whole bands with none left over.
        let sizes = [
            (1, 1),
            (2, 3),
            (3, 2),
            (3, 3),
            (5, 4),
            (4, 7),
            (9, 6),
            (10, 10),
            (11, 10),
            (9, 18),
            (10, 9),
            (40, 26),
            (37, 23),
            (64, 48),
        ];
        let dis_like = Params {
            outer: 2,
            sor: 10,
            median: false,
            ..Params::default()
        };
        let longer = Params {
            inner: 2,
            outer: 2,
            sor: 7,
            ..Params::default()
        };
        let mut scratch = Scratch::default();
        // Each size after a larger and a smaller one.
        for (w, h) in sizes.into_iter().chain(sizes.into_iter().rev()) {
            let a = textured(w, h, 0.0, 0.0);
            let b = textured(w, h, 0.7, -0.4);
            let start = Flow {
                u: Plane::from_fn(w, h, |x, y| 0.3 + 0.01 * x as f32 - 0.02 * y as f32),
                v: Plane::from_fn(w, h, |x, _| -0.2 + 0.015 * x as f32),
            };
            let paths = [false, crate::ops::sample::has_avx2()];
            let runs = [dis_like, longer]
                .into_iter()
                .flat_map(|p| paths.map(|a| (p, a)));
            let (ax, ay) = gradient(&a);
            for (i, (p, avx2)) in runs.enumerate() {
                let (mut fast, mut plain) = (start.clone(), start.clone());
                // One scratch for every size and run (what it held before
                // must not matter), the gradient given every other run.
                let given = (i % 2 == 1).then_some((&ax, &ay));
                refine_on(&a, &b, &mut fast, &p, given, &mut scratch, avx2);
                refine_reference(&a, &b, &mut plain, &p);
                let bits = |f: &Flow| -> Vec<u32> {
                    f.u.data()
                        .iter()
                        .chain(f.v.data())
                        .map(|v| v.to_bits())
                        .collect()
                };
                assert_eq!(bits(&fast), bits(&plain), "{w}x{h}, avx2 {avx2}, {p:?}");
                if w * h > 1 {
                    assert_ne!(fast, start, "{w}x{h}: the refinement moved nothing");
                }
            }
        }
    }

    #[test]
    fn median5_matches_sorting() {
        for (w, h) in [(1, 1), (3, 2), (7, 5), (23, 17)] {
            let p = Plane::from_fn(w, h, |x, y| ((x * 7919 + y * 104729) % 97) as f32 - 40.0);
            let fast = median5(&p);
            for y in 0..h {
                for x in 0..w {
                    let mut v: Vec<f32> = (-2..=2isize)
                        .flat_map(|dy| (-2..=2isize).map(move |dx| (dx, dy)))
                        .map(|(dx, dy)| p.get_clamped(x as isize + dx, y as isize + dy))
                        .collect();
                    v.sort_by(f32::total_cmp);
                    assert_eq!(fast.get(x, y), v[12], "{w}x{h} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn smooth_shift_is_recovered() {
        let a = blobs(0.0, 0.0);
        let b = blobs(0.3, -0.2);
        for median in [false, true] {
            for inner in [1, 3] {
                let p = Params {
                    median,
                    inner,
                    gamma: 0.0,
                    ..Params::default()
                };
                let f = flow(&a, &b, &p, None);
                let t = Flow::constant(64, 48, 0.3, -0.2);
                let e = f.mean_epe(&t, 10);
                eprintln!("median {median} inner {inner}: {e}");
                assert!(e < 0.02, "median {median} inner {inner}: {e}");
            }
        }
    }
}
