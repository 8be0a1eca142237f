//! Parametric global motion: one translation, similarity, affine map or
//! homography for the whole frame, fitted robustly to a dense flow.
//!
//! [`fit`] takes the correspondences `(x, x + w(x))` of a dense field on a
//! grid (every pixel on small frames, every 2nd to 4th on larger ones, at
//! most about 20 000 points), in coordinates normalised after Hartley
//! (centred on their mean, mean distance `sqrt 2`) so the normal
//! equations stay well conditioned, and then
//!
//! 1. RANSAC (a fixed-seed generator, so the fit is deterministic): 256
//!    hypotheses from minimal sets (1 to 4 points; a homography's by the
//!    4-point DLT), scored by MSAC (truncated squared transfer error,
//!    1 px) on at most 2048 of the points;
//! 2. a homography then starts from the normalised DLT of the best
//!    hypothesis' inliers;
//! 3. IRLS with Cauchy weights `1 / (1 + (r / k)^2)` on the transfer
//!    error `r = |M(x) - (x + w(x))|`, `k = 2.385 sigma` with sigma from
//!    the median residual (floored at 0.01 px), each step a Gauss-Newton
//!    step on the weighted geometric error (exact for the three linear
//!    models; with step halving for the homography), at most 20 times,
//!    until the step is below 1e-8 (normalised units).
//!
//! The small normal equations are solved through nalgebra's SVD (the
//! minimum-norm step where they are rank deficient, as on a one-row frame).
//! Too few points for a model fall back to the next simpler one, none at
//! all to the identity.
//!
//! [`flow`] is the solver form: dense DIS flow, fitted, returned as the
//! model's dense field.

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen};
use rayon::prelude::*;

use super::{Flow, dis};
use crate::frame::Plane;

/// A parametric motion model, simplest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// 2 parameters: a shift.
    Translation,
    /// 4: rotation, uniform scale and shift.
    Similarity,
    /// 6: any linear map and shift.
    Affine,
    /// 8: a projective map (a plane, or any scene under a camera rotation).
    Homography,
}

impl Model {
    /// The lowercase name (`translation`, `similarity`, `affine`, `homography`).
    pub fn name(self) -> &'static str {
        match self {
            Model::Translation => "translation",
            Model::Similarity => "similarity",
            Model::Affine => "affine",
            Model::Homography => "homography",
        }
    }

    /// The model of a name (as [`Model::name`], any case).
    pub fn parse(s: &str) -> Option<Model> {
        [
            Model::Translation,
            Model::Similarity,
            Model::Affine,
            Model::Homography,
        ]
        .into_iter()
        .find(|m| m.name().eq_ignore_ascii_case(s.trim()))
    }

    /// Number of parameters.
    fn dof(self) -> usize {
        match self {
            Model::Translation => 2,
            Model::Similarity => 4,
            Model::Affine => 6,
            Model::Homography => 8,
        }
    }

    /// Points in a minimal set.
    fn minimal(self) -> usize {
        self.dof() / 2
    }

    /// The next simpler model.
    fn simpler(self) -> Option<Model> {
        match self {
            Model::Translation => None,
            Model::Similarity => Some(Model::Translation),
            Model::Affine => Some(Model::Similarity),
            Model::Homography => Some(Model::Affine),
        }
    }
}

/// A global motion: maps a pixel x of A to its position in B (3x3
/// homogeneous matrix, row-major, acting on `(x, y, 1)`; the lower models
/// are special cases). Pixel centres are at integer coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    pub h: [[f64; 3]; 3],
}

impl Motion {
    /// The motion that leaves every pixel where it is.
    pub fn identity() -> Self {
        Motion {
            h: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }

    /// Where pixel `(x, y)` of A is in B.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let h = &self.h;
        let z = h[2][0] * x + h[2][1] * y + h[2][2];
        (
            (h[0][0] * x + h[0][1] * y + h[0][2]) / z,
            (h[1][0] * x + h[1][1] * y + h[1][2]) / z,
        )
    }

    /// The dense flow it implies on a `w` x `h` frame: `w(x) = M(x) - x`.
    pub fn to_flow(&self, w: usize, h: usize) -> Flow {
        let mut f = Flow::zero(w, h);
        if w == 0 || h == 0 {
            return f;
        }
        f.u.data_mut()
            .par_chunks_mut(w)
            .zip(f.v.data_mut().par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (ur, vr))| {
                for (x, (u, v)) in ur.iter_mut().zip(vr.iter_mut()).enumerate() {
                    let (bx, by) = self.apply(x as f64, y as f64);
                    *u = (bx - x as f64) as f32;
                    *v = (by - y as f64) as f32;
                }
            });
        f
    }

    fn from_matrix(m: &Matrix3<f64>) -> Self {
        let s = m[(2, 2)];
        let s = if s != 0.0 && s.is_finite() { s } else { 1.0 };
        Motion {
            h: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)] / s)),
        }
    }
}

/// Parameters of the [`flow`] solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// The model fitted.
    pub model: Model,
    /// The dense flow that is fitted.
    pub dense: dis::Params,
    /// Pixels this close to an edge are left out of the fit (their flow
    /// is the least reliable: content entering or leaving the frame);
    /// ignored where it would leave no pixel.
    pub border: usize,
}

impl Default for Params {
    /// A homography (exact for a planar scene, or any scene under a pure
    /// camera rotation or zoom; the lower models are its special cases),
    /// on default DIS flow, 8-pixel border left out (DIS flow shrinks
    /// towards the edges, where part of the patch leaves the view: on
    /// synth views of a 2-degree turn at 88x72 the similarity's angle is
    /// 0.09 degrees short with all pixels, 0.06 without 4 px, 0.045
    /// without 8).
    fn default() -> Self {
        Params {
            model: Model::Homography,
            dense: dis::Params::default(),
            border: 8,
        }
    }
}

/// Dense DIS flow from `a` to `b` (starting from `init` when given, as
/// [`dis::flow`]), fitted by `p.model`, returned as the model's dense field.
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let (w, h) = (a.width(), a.height());
    if w == 0 || h == 0 {
        return Flow::zero(w, h);
    }
    let dense = dis::flow(a, b, &p.dense, init);
    let weights = (p.border > 0 && w > 2 * p.border && h > 2 * p.border).then(|| {
        let bd = p.border;
        Plane::from_fn(w, h, |x, y| {
            if x < bd || y < bd || x >= w - bd || y >= h - bd {
                0.0
            } else {
                1.0
            }
        })
    });
    fit(&dense, p.model, weights.as_ref()).to_flow(w, h)
}

/// Robust fit of `model` to the dense field `f` (RANSAC, then IRLS with
/// Cauchy weights, see the module doc), optionally weighted per pixel by
/// `weights` (non-negative, e.g. a forward-backward confidence; pixels of
/// weight 0 are ignored). Deterministic. Non-finite flow vectors are
/// ignored.
pub fn fit(f: &Flow, model: Model, weights: Option<&Plane>) -> Motion {
    let (w, h) = (f.width(), f.height());
    let step = grid_step(w, h);
    let mut pts = Vec::new();
    for y in (0..h).step_by(step) {
        for x in (0..w).step_by(step) {
            let (u, v) = (f.u.get(x, y), f.v.get(x, y));
            let c = weights.map_or(1.0, |p| p.get(x, y));
            if u.is_finite() && v.is_finite() && c.is_finite() && c > 0.0 {
                pts.push(Corr {
                    p: [x as f64, y as f64],
                    q: [x as f64 + u as f64, y as f64 + v as f64],
                    c: c as f64,
                });
            }
        }
    }
    fit_points(&pts, model)
}

/// The grid step: every pixel up to about 20 000 of them, at most every 4th.
fn grid_step(w: usize, h: usize) -> usize {
    let mut s = 1;
    while s < 4 && w.div_ceil(s) * h.div_ceil(s) > 20_000 {
        s += 1;
    }
    s
}

/// A correspondence: `p` in A, `q` in B, prior weight `c`.
#[derive(Clone, Copy, Debug)]
struct Corr {
    p: [f64; 2],
    q: [f64; 2],
    c: f64,
}

/// MSAC threshold (px).
const RANSAC_T: f64 = 1.0;
const RANSAC_ITERS: usize = 256;
const RANSAC_SCORED: usize = 2048;
/// Floor of the Cauchy scale (px).
const K_MIN: f64 = 0.01;
const IRLS_ITERS: usize = 20;

fn fit_points(pts: &[Corr], model: Model) -> Motion {
    let mut model = model;
    while pts.len() < model.minimal() {
        match model.simpler() {
            Some(m) => model = m,
            None => return Motion::identity(),
        }
    }
    // Hartley normalisation, one similarity for both frames.
    let n = pts.len() as f64;
    let cx = pts.iter().map(|c| c.p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|c| c.p[1]).sum::<f64>() / n;
    let md = pts
        .iter()
        .map(|c| ((c.p[0] - cx).powi(2) + (c.p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let s = if md > 1e-12 {
        md / std::f64::consts::SQRT_2
    } else {
        1.0
    };
    let norm: Vec<Corr> = pts
        .iter()
        .map(|c| Corr {
            p: [(c.p[0] - cx) / s, (c.p[1] - cy) / s],
            q: [(c.q[0] - cx) / s, (c.q[1] - cy) / s],
            c: c.c,
        })
        .collect();
    let fitter = Fitter {
        model,
        pts: &norm,
        scale: s,
    };
    let theta = fitter.run();
    let hn = fitter.matrix(&theta);
    let t = Matrix3::new(1.0 / s, 0.0, -cx / s, 0.0, 1.0 / s, -cy / s, 0.0, 0.0, 1.0);
    let t_inv = Matrix3::new(s, 0.0, cx, 0.0, s, cy, 0.0, 0.0, 1.0);
    let m = Motion::from_matrix(&(t_inv * hn * t));
    if m.h.iter().flatten().all(|v| v.is_finite()) {
        m
    } else {
        Motion::identity()
    }
}

/// The fit of one model to normalised correspondences.
struct Fitter<'a> {
    model: Model,
    pts: &'a [Corr],
    /// Pixels per normalised unit (residuals are judged in pixels).
    scale: f64,
}

impl Fitter<'_> {
    fn identity(&self) -> Vec<f64> {
        match self.model {
            Model::Translation => vec![0.0, 0.0],
            Model::Similarity => vec![1.0, 0.0, 0.0, 0.0],
            Model::Affine => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            Model::Homography => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        }
    }

    /// The 3x3 matrix of parameters `t` (normalised coordinates).
    fn matrix(&self, t: &[f64]) -> Matrix3<f64> {
        match self.model {
            Model::Translation => Matrix3::new(1.0, 0.0, t[0], 0.0, 1.0, t[1], 0.0, 0.0, 1.0),
            Model::Similarity => Matrix3::new(t[0], -t[1], t[2], t[1], t[0], t[3], 0.0, 0.0, 1.0),
            Model::Affine => Matrix3::new(t[0], t[1], t[2], t[3], t[4], t[5], 0.0, 0.0, 1.0),
            Model::Homography => Matrix3::new(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], 1.0),
        }
    }

    /// The homography's parameters from a matrix (scaled to `h33 = 1`).
    fn params_of(m: &Matrix3<f64>) -> Option<Vec<f64>> {
        let s = m[(2, 2)];
        if s.abs() < 1e-12 || !s.is_finite() {
            return None;
        }
        let t: Vec<f64> = (0..8).map(|i| m[(i / 3, i % 3)] / s).collect();
        t.iter().all(|v| v.is_finite()).then_some(t)
    }

    /// The model at `p`, and its two Jacobian rows (`None` where a
    /// homography sends `p` to infinity).
    #[inline]
    fn eval(&self, t: &[f64], p: [f64; 2], jac: bool) -> Option<([f64; 2], [f64; 8], [f64; 8])> {
        let [x, y] = p;
        let (mut ju, mut jv) = ([0.0; 8], [0.0; 8]);
        let out = match self.model {
            Model::Translation => {
                if jac {
                    ju[0] = 1.0;
                    jv[1] = 1.0;
                }
                [x + t[0], y + t[1]]
            }
            Model::Similarity => {
                if jac {
                    ju[..4].copy_from_slice(&[x, -y, 1.0, 0.0]);
                    jv[..4].copy_from_slice(&[y, x, 0.0, 1.0]);
                }
                [t[0] * x - t[1] * y + t[2], t[1] * x + t[0] * y + t[3]]
            }
            Model::Affine => {
                if jac {
                    ju[..3].copy_from_slice(&[x, y, 1.0]);
                    jv[3..6].copy_from_slice(&[x, y, 1.0]);
                }
                [t[0] * x + t[1] * y + t[2], t[3] * x + t[4] * y + t[5]]
            }
            Model::Homography => {
                let z = t[6] * x + t[7] * y + 1.0;
                if z.abs() < 1e-9 || !z.is_finite() {
                    return None;
                }
                let u = (t[0] * x + t[1] * y + t[2]) / z;
                let v = (t[3] * x + t[4] * y + t[5]) / z;
                if jac {
                    let iz = 1.0 / z;
                    ju = [x * iz, y * iz, iz, 0.0, 0.0, 0.0, -u * x * iz, -u * y * iz];
                    jv = [0.0, 0.0, 0.0, x * iz, y * iz, iz, -v * x * iz, -v * y * iz];
                }
                [u, v]
            }
        };
        Some((out, ju, jv))
    }

    /// Transfer error of point `i` in pixels (infinite where undefined).
    #[inline]
    fn residual(&self, t: &[f64], c: &Corr) -> f64 {
        match self.eval(t, c.p, false) {
            Some((m, _, _)) => {
                self.scale * ((m[0] - c.q[0]).powi(2) + (m[1] - c.q[1]).powi(2)).sqrt()
            }
            None => f64::INFINITY,
        }
    }

    /// Weighted squared geometric error (normalised units).
    fn cost(&self, t: &[f64], idx: &[usize], w: &[f64]) -> f64 {
        idx.iter()
            .zip(w)
            .map(|(&i, &wi)| {
                let r = self.residual(t, &self.pts[i]) / self.scale;
                if r.is_finite() { wi * r * r } else { wi * 1e6 }
            })
            .sum()
    }

    /// One Gauss-Newton step on the points `idx` with weights `w`; the
    /// step and the rank of the normal matrix.
    fn gn_step(&self, t: &[f64], idx: &[usize], w: &[f64]) -> Option<(Vec<f64>, usize)> {
        let k = self.model.dof();
        // Accumulated in fixed arrays (the hot loop), solved as nalgebra matrices.
        let mut acc = [[0.0f64; 8]; 8];
        let mut grad = [0.0f64; 8];
        for (&i, &wi) in idx.iter().zip(w) {
            if wi <= 0.0 {
                continue;
            }
            let c = &self.pts[i];
            let Some((m, ju, jv)) = self.eval(t, c.p, true) else {
                continue;
            };
            let (ru, rv) = (c.q[0] - m[0], c.q[1] - m[1]);
            for r in 0..k {
                let (ur, vr) = (wi * ju[r], wi * jv[r]);
                grad[r] += ur * ru + vr * rv;
                for col in r..k {
                    acc[r][col] += ur * ju[col] + vr * jv[col];
                }
            }
        }
        let a = DMatrix::<f64>::from_fn(k, k, |r, c| acc[r.min(c)][r.max(c)]);
        let g = DVector::<f64>::from_fn(k, |r, _| grad[r]);
        let svd = a.svd(true, true);
        let smax = svd.singular_values.max();
        if !(smax > 0.0 && smax.is_finite()) {
            return None;
        }
        let tol = smax * 1e-10;
        let rank = svd.singular_values.iter().filter(|&&s| s > tol).count();
        let d = svd.solve(&g, tol).ok()?;
        d.iter()
            .all(|v| v.is_finite())
            .then(|| (d.iter().copied().collect(), rank))
    }

    /// Normalised DLT of a homography through the points `idx` (weights
    /// `w`): the eigenvector of the smallest eigenvalue of `sum w a a^T`.
    fn dlt(&self, idx: &[usize], w: &[f64]) -> Option<Vec<f64>> {
        let mut m = DMatrix::<f64>::zeros(9, 9);
        for (&i, &wi) in idx.iter().zip(w) {
            let Corr {
                p: [x, y],
                q: [u, v],
                ..
            } = self.pts[i];
            let rows = [
                [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
                [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
            ];
            for a in rows {
                for r in 0..9 {
                    for c in 0..9 {
                        m[(r, c)] += wi * a[r] * a[c];
                    }
                }
            }
        }
        let e = SymmetricEigen::new(m);
        let (imin, _) = e
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        // A unique solution needs the other eigenvalues clearly above it.
        let mut ev: Vec<f64> = e.eigenvalues.iter().copied().collect();
        ev.sort_by(f64::total_cmp);
        if ev[1].is_nan() || ev[1] <= 1e-10 * ev[8].max(1e-300) {
            return None;
        }
        let col = e.eigenvectors.column(imin);
        Self::params_of(&Matrix3::from_fn(|r, c| col[r * 3 + c]))
    }

    /// A model through a minimal set (`None` if degenerate).
    fn minimal_fit(&self, set: &[usize]) -> Option<Vec<f64>> {
        let ones = vec![1.0; set.len()];
        if self.model == Model::Homography {
            return self.dlt(set, &ones);
        }
        let t0 = self.identity();
        let (d, rank) = self.gn_step(&t0, set, &ones)?;
        (rank == self.model.dof()).then(|| t0.iter().zip(&d).map(|(a, b)| a + b).collect())
    }

    /// RANSAC over minimal sets, scored by MSAC; the best hypothesis.
    fn ransac(&self) -> Option<Vec<f64>> {
        let n = self.pts.len();
        let m = self.model.minimal();
        let stride = n.div_ceil(RANSAC_SCORED).max(1);
        let scored: Vec<usize> = (0..n).step_by(stride).collect();
        let t2 = RANSAC_T * RANSAC_T;
        let score = |t: &[f64]| -> f64 {
            scored
                .iter()
                .map(|&i| {
                    let r = self.residual(t, &self.pts[i]);
                    self.pts[i].c * (r * r).min(t2)
                })
                .sum()
        };
        let mut rng = SplitMix(0x5eed_f10b_5eed_f10b);
        let mut best: Option<(f64, Vec<f64>)> = None;
        let mut set = Vec::with_capacity(m);
        for _ in 0..RANSAC_ITERS {
            set.clear();
            let mut tries = 0;
            while set.len() < m && tries < 64 {
                tries += 1;
                let i = rng.below(n);
                if !set.contains(&i) {
                    set.push(i);
                }
            }
            if set.len() < m {
                break;
            }
            let Some(t) = self.minimal_fit(&set) else {
                continue;
            };
            let s = score(&t);
            if s.is_finite() && best.as_ref().is_none_or(|(b, _)| s < *b) {
                best = Some((s, t));
            }
        }
        best.map(|(_, t)| t)
    }

    fn run(&self) -> Vec<f64> {
        let n = self.pts.len();
        let all: Vec<usize> = (0..n).collect();
        let prior: Vec<f64> = self.pts.iter().map(|c| c.c).collect();
        let mut t = self.ransac().unwrap_or_else(|| self.identity());
        if self.model == Model::Homography {
            // The normalised DLT of the best hypothesis' inliers.
            let inl: Vec<usize> = all
                .iter()
                .copied()
                .filter(|&i| self.residual(&t, &self.pts[i]) < RANSAC_T)
                .collect();
            let w: Vec<f64> = inl.iter().map(|&i| self.pts[i].c).collect();
            if let Some(d) = (inl.len() >= 4).then(|| self.dlt(&inl, &w)).flatten() {
                t = d;
            }
        }
        let mut res = vec![0.0; n];
        let mut w = vec![0.0; n];
        for _ in 0..IRLS_ITERS {
            for (r, c) in res.iter_mut().zip(self.pts) {
                *r = self.residual(&t, c);
            }
            let mut sorted: Vec<f64> = res.iter().copied().filter(|r| r.is_finite()).collect();
            if sorted.is_empty() {
                break;
            }
            let mid = sorted.len() / 2;
            let med = *sorted.select_nth_unstable_by(mid, f64::total_cmp).1;
            let k = (2.385 * 1.4826 * med).max(K_MIN);
            for ((wi, &r), &c) in w.iter_mut().zip(&res).zip(&prior) {
                *wi = if r.is_finite() {
                    c / (1.0 + (r / k).powi(2))
                } else {
                    0.0
                };
            }
            let Some((d, _)) = self.gn_step(&t, &all, &w) else {
                break;
            };
            let mut lambda = 1.0;
            let mut next: Vec<f64> = t.iter().zip(&d).map(|(a, b)| a + b).collect();
            if self.model == Model::Homography {
                // Step halving: the weighted error must not grow.
                let c0 = self.cost(&t, &all, &w);
                while self.cost(&next, &all, &w) > c0 && lambda > 1e-3 {
                    lambda *= 0.5;
                    next = t.iter().zip(&d).map(|(a, b)| a + lambda * b).collect();
                }
            }
            let step = d.iter().map(|v| (lambda * v).abs()).fold(0.0, f64::max);
            t = next;
            if step < 1e-8 {
                break;
            }
        }
        t
    }
}

/// SplitMix64: a small fixed-seed generator for RANSAC's draws.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64 * n as f64) as usize % n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motions() -> Vec<(Model, Motion)> {
        let (c, s) = (
            3f64.to_radians().cos() * 1.02,
            3f64.to_radians().sin() * 1.02,
        );
        vec![
            (
                Model::Translation,
                Motion {
                    h: [[1.0, 0.0, 2.3], [0.0, 1.0, -1.7], [0.0, 0.0, 1.0]],
                },
            ),
            (
                Model::Similarity,
                Motion {
                    h: [[c, -s, 4.1], [s, c, -3.2], [0.0, 0.0, 1.0]],
                },
            ),
            (
                Model::Affine,
                Motion {
                    h: [[1.03, 0.04, -2.5], [-0.02, 0.97, 1.5], [0.0, 0.0, 1.0]],
                },
            ),
            (
                Model::Homography,
                Motion {
                    h: [[1.01, 0.03, -1.5], [-0.02, 0.99, 2.0], [1e-4, -5e-5, 1.0]],
                },
            ),
        ]
    }

    #[test]
    fn exact_fields_are_recovered() {
        for (w, h) in [(88, 72), (176, 144), (640, 480)] {
            for (model, m) in motions() {
                let f = m.to_flow(w, h);
                let g = fit(&f, model, None);
                let e = g.to_flow(w, h).mean_epe(&f, 0);
                let d = g.to_flow(w, h).max_diff(&f);
                println!("{} {w}x{h}: EPE {e:.2e} max {d:.2e}", model.name());
                assert!(e < 1e-6, "{} {w}x{h}: EPE {e}", model.name());
                assert!(d < 1e-5, "{} {w}x{h}: max {d}", model.name());
            }
        }
    }

    #[test]
    fn outliers_are_rejected() {
        let (w, h) = (176, 144);
        for (model, m) in motions() {
            let mut f = m.to_flow(w, h);
            // 30% of the pixels (a block and scattered ones) get wild vectors.
            let mut rng = SplitMix(7);
            for y in 0..h {
                for x in 0..w {
                    let block = x < 60 && y < 60;
                    let scatter = rng.below(100) < 17;
                    if block || scatter {
                        f.u.set(x, y, (rng.below(4000) as f32 - 2000.0) / 100.0);
                        f.v.set(x, y, (rng.below(4000) as f32 - 2000.0) / 100.0);
                    }
                }
            }
            let g = fit(&f, model, None);
            let e = g.to_flow(w, h).mean_epe(&m.to_flow(w, h), 0);
            println!("{}: EPE with outliers {e:.2e}", model.name());
            assert!(e < 1e-3, "{}: {e}", model.name());
        }
    }

    #[test]
    fn weights_select_pixels() {
        let (w, h) = (64, 48);
        let m = motions()[2].1;
        let mut f = m.to_flow(w, h);
        for y in 0..h {
            for x in 0..w / 2 {
                f.u.set(x, y, 5.0);
            }
        }
        let wt = Plane::from_fn(w, h, |x, _| if x < w / 2 { 0.0 } else { 1.0 });
        let g = fit(&f, Model::Affine, Some(&wt));
        assert!(g.to_flow(w, h).mean_epe(&m.to_flow(w, h), 0) < 1e-5);
    }

    #[test]
    fn degenerate_inputs_are_finite() {
        for (w, h) in [(0, 0), (1, 1), (2, 1), (1, 5), (3, 2), (7, 1)] {
            for (model, m) in motions() {
                let f = m.to_flow(w, h);
                let g = fit(&f, model, None);
                assert!(g.h.iter().flatten().all(|v| v.is_finite()), "{w}x{h}");
                assert!(g.to_flow(w, h).is_finite());
            }
        }
        let g = fit(&Flow::zero(30, 20), Model::Homography, None);
        assert!(g.to_flow(30, 20).mean_epe(&Flow::zero(30, 20), 0) < 1e-9);
        let zero = Plane::new(30, 20);
        assert_eq!(
            fit(&Flow::zero(30, 20), Model::Affine, Some(&zero)),
            Motion::identity()
        );
        let flat = Plane::filled(12, 9, 0.5);
        let p = Params::default();
        assert!(flow(&flat, &flat, &p, None).mean_epe(&Flow::zero(12, 9), 0) < 1e-6);
        let tiny = Plane::filled(2, 2, 0.5);
        assert!(flow(&tiny, &tiny, &p, None).is_finite());
    }

    #[test]
    fn names_round_trip() {
        for (m, _) in motions() {
            assert_eq!(Model::parse(m.name()), Some(m));
        }
        assert_eq!(Model::parse("Homography"), Some(Model::Homography));
        assert_eq!(Model::parse("perspective"), None);
    }
}
