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
use crate::ops::gradient::gradient;
use crate::ops::sample::warp_bicubic;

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

/// Refines `w` on one level.
pub fn refine(a: &Plane, b: &Plane, w: &mut Flow, p: &Params) {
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
                a11[i] =
                    phi_d * d.ix[i] * d.ix[i] + phi_g * (d.ixx[i] * d.ixx[i] + d.ixy[i] * d.ixy[i]);
                a12[i] =
                    phi_d * d.ix[i] * d.iy[i] + phi_g * (d.ixx[i] * d.ixy[i] + d.ixy[i] * d.iyy[i]);
                a22[i] =
                    phi_d * d.iy[i] * d.iy[i] + phi_g * (d.ixy[i] * d.ixy[i] + d.iyy[i] * d.iyy[i]);
                b1[i] =
                    phi_d * d.ix[i] * d.it[i] + phi_g * (d.ixx[i] * d.ixt[i] + d.ixy[i] * d.iyt[i]);
                b2[i] =
                    phi_d * d.iy[i] * d.it[i] + phi_g * (d.ixy[i] * d.ixt[i] + d.iyy[i] * d.iyt[i]);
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

/// 5x5 median filter, edges clamped.
///
/// Forgetful selection (Paeth): keep 14 of the 25 window values, drop the
/// smallest and largest, read the next, until three are left; the median
/// of those is the window's. Every step is an elementwise min/max over a
/// whole row, so it vectorises; no data-dependent branches.
pub fn median5(p: &Plane) -> Plane {
    let (w, h) = (p.width(), p.height());
    let mut out = Plane::new(w, h);
    if w == 0 || h == 0 {
        return out;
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
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blobs(dx: f32, dy: f32) -> Plane {
        Plane::from_fn(64, 48, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            let g = |cx: f32, cy: f32, s: f32| {
                (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp()
            };
            0.2 + 0.5 * g(20.0, 20.0, 5.0) + 0.3 * g(40.0, 28.0, 7.0) - 0.2 * g(30.0, 10.0, 4.0)
        })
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
