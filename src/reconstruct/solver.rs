//! The reconstruction of one HR plane as a regularised least-squares
//! problem, solved by iteratively reweighted conjugate gradients:
//!
//! ```text
//! min_x  1/2 sum_k || c_k^(1/2) (A W_k x - y_k) ||^2        data: every LR frame
//!      + 1/2 sum_j || m_j^(1/2) (x - p_j) ||^2              priors (dynamic SR, anchor)
//!      + lambda sum_i sqrt(|grad x|_i^2 + eps^2)            total variation
//! ```
//!
//! `A` is the observation model (blur + decimation), `W_k` warps the
//! current HR frame into frame k (identity for the current frame), `c_k`
//! is the per-LR-pixel confidence of frame k's registration, times a
//! Charbonnier robust weight of its residual re-estimated every outer
//! iteration (so mis-registered pixels that slipped through the
//! confidence stop pulling). TV is linearised the same way (lagged
//! diffusivity). Each outer iteration runs a few CG steps on the
//! resulting SPD system. Reductions run in fixed chunks so the result is
//! the same for any number of threads.

use rayon::prelude::*;

use crate::frame::Plane;
use crate::observe::Observation;
use crate::warp::WarpOp;

/// One observed LR frame.
pub struct Observed<'a> {
    pub y: &'a Plane,
    /// Warp from the current HR frame into this frame; `None` for the current one.
    pub warp: Option<&'a WarpOp>,
    /// Registration confidence per LR pixel, in `[0, 1]`.
    pub confidence: Plane,
}

/// A quadratic prior: a predicted HR plane and its per-pixel weight (the
/// dynamic-SR prediction, or the single-frame interpolation as an anchor).
pub struct Prior {
    pub x: Plane,
    pub weight: Plane,
}

/// Solver settings; intensities are codes of the plane's depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Outer (reweighting) iterations.
    pub outer: usize,
    /// CG steps per outer iteration.
    pub cg: usize,
    /// TV weight.
    pub tv: f32,
    /// TV smoothing (codes).
    pub tv_eps: f32,
    /// Charbonnier scale of the data residuals (codes); 0 turns it off.
    pub robust: f32,
}

/// The problem for one plane.
pub struct Problem<'a> {
    pub obs: &'a Observation,
    pub frames: Vec<Observed<'a>>,
    pub priors: Vec<Prior>,
}

const CHUNK: usize = 1 << 14;

/// Dot product with a fixed reduction order.
pub fn dot(a: &[f32], b: &[f32]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| x.iter().zip(y).map(|(&p, &q)| p as f64 * q as f64).sum())
        .collect();
    parts.iter().sum()
}

fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(y, x)| y.iter_mut().zip(x).for_each(|(y, &x)| *y += a * x));
}

fn mul(a: &Plane, b: &Plane) -> Plane {
    Plane::from_vec(
        a.width(),
        a.height(),
        a.data().iter().zip(b.data()).map(|(x, y)| x * y).collect(),
    )
}

fn add_into(acc: &mut Plane, x: &Plane) {
    axpy(acc.data_mut(), 1.0, x.data());
}

/// Lagged TV diffusivity: `lambda / sqrt(|grad x|^2 + eps^2)` per pixel,
/// forward differences (zero past the last row/column).
pub fn tv_weights(x: &Plane, lambda: f32, eps: f32) -> Plane {
    let (w, h) = (x.width(), x.height());
    let d = x.data();
    let mut out = Plane::new(w, h);
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(yy, row)| {
            for (xx, o) in row.iter_mut().enumerate() {
                let i = yy * w + xx;
                let gx = if xx + 1 < w { d[i + 1] - d[i] } else { 0.0 };
                let gy = if yy + 1 < h { d[i + w] - d[i] } else { 0.0 };
                *o = lambda / (gx * gx + gy * gy + eps * eps).sqrt();
            }
        });
    out
}

/// `grad^T (wt * grad x)`: the operator of the linearised TV term.
pub fn tv_apply(x: &Plane, wt: &Plane) -> Plane {
    let (w, h) = (x.width(), x.height());
    let d = x.data();
    let wd = wt.data();
    let mut out = Plane::new(w, h);
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(yy, row)| {
            for (xx, o) in row.iter_mut().enumerate() {
                let i = yy * w + xx;
                let mut acc = 0.0;
                // Edge to the right / below, weighted by this pixel's weight.
                if xx + 1 < w {
                    acc += wd[i] * (d[i] - d[i + 1]);
                }
                if yy + 1 < h {
                    acc += wd[i] * (d[i] - d[i + w]);
                }
                // Edges from the left / above, weighted by that pixel's weight.
                if xx > 0 {
                    acc += wd[i - 1] * (d[i] - d[i - 1]);
                }
                if yy > 0 {
                    acc += wd[i - w] * (d[i] - d[i - w]);
                }
                *o = acc;
            }
        });
    out
}

impl Problem<'_> {
    fn forward(&self, k: usize, x: &Plane) -> Plane {
        match self.frames[k].warp {
            Some(w) => self.obs.degrade(&w.apply(x)),
            None => self.obs.degrade(x),
        }
    }

    fn backward(&self, k: usize, r: &Plane) -> Plane {
        let up = self.obs.adjoint(r);
        match self.frames[k].warp {
            Some(w) => w.adjoint(&up),
            None => up,
        }
    }

    /// `H x` for the frozen weights `c` (per frame) and TV weights `wt`.
    fn normal(&self, x: &Plane, c: &[Plane], wt: Option<&Plane>) -> Plane {
        let mut acc = match wt {
            Some(wt) => tv_apply(x, wt),
            None => Plane::new(x.width(), x.height()),
        };
        for (k, ck) in c.iter().enumerate() {
            let ax = self.forward(k, x);
            add_into(&mut acc, &self.backward(k, &mul(&ax, ck)));
        }
        for p in &self.priors {
            add_into(&mut acc, &mul(x, &p.weight));
        }
        acc
    }

    fn rhs(&self, c: &[Plane]) -> Plane {
        let (w, h) = self.obs.hr_size();
        let mut acc = Plane::new(w, h);
        for (k, ck) in c.iter().enumerate() {
            add_into(&mut acc, &self.backward(k, &mul(self.frames[k].y, ck)));
        }
        for p in &self.priors {
            add_into(&mut acc, &mul(&p.x, &p.weight));
        }
        acc
    }

    /// Per-frame data weights at `x`: confidence times the robust weight.
    fn data_weights(&self, x: &Plane, robust: f32) -> Vec<Plane> {
        (0..self.frames.len())
            .map(|k| {
                let f = &self.frames[k];
                if robust <= 0.0 {
                    return f.confidence.clone();
                }
                let r = self.forward(k, x);
                let inv = 1.0 / (robust * robust);
                Plane::from_vec(
                    r.width(),
                    r.height(),
                    r.data()
                        .iter()
                        .zip(f.y.data())
                        .zip(f.confidence.data())
                        .map(|((&p, &y), &c)| {
                            let e = p - y;
                            c / (1.0 + e * e * inv).sqrt()
                        })
                        .collect(),
                )
            })
            .collect()
    }

    /// Minimises the objective from `x0`.
    pub fn solve(&self, x0: Plane, s: &Settings) -> Plane {
        let mut x = x0;
        for _ in 0..s.outer {
            let c = self.data_weights(&x, s.robust);
            let wt = (s.tv > 0.0).then(|| tv_weights(&x, s.tv, s.tv_eps));
            let b = self.rhs(&c);
            let hx = self.normal(&x, &c, wt.as_ref());
            let mut r = b;
            axpy(r.data_mut(), -1.0, hx.data());
            let mut p = r.clone();
            let mut rs = dot(r.data(), r.data());
            // Past f32 precision CG loses orthogonality and drifts: stop
            // once the residual has fallen by ten orders of magnitude.
            let stop = rs * 1e-10;
            for _ in 0..s.cg {
                if rs <= stop || rs == 0.0 {
                    break;
                }
                let hp = self.normal(&p, &c, wt.as_ref());
                let php = dot(p.data(), hp.data());
                if php <= 0.0 {
                    break;
                }
                let alpha = (rs / php) as f32;
                axpy(x.data_mut(), alpha, p.data());
                axpy(r.data_mut(), -alpha, hp.data());
                let rs_new = dot(r.data(), r.data());
                let beta = (rs_new / rs) as f32;
                rs = rs_new;
                p.data_mut()
                    .par_chunks_mut(CHUNK)
                    .zip(r.data().par_chunks(CHUNK))
                    .for_each(|(p, r)| p.iter_mut().zip(r).for_each(|(p, &r)| *p = r + beta * *p));
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::Blur;

    #[test]
    fn tv_operator_is_symmetric_and_kills_constants() {
        let x = Plane::from_fn(9, 7, |a, b| ((a * 5 + b * 3) % 7) as f32);
        let y = Plane::from_fn(9, 7, |a, b| (a as f32 - b as f32) * 0.5);
        let wt = tv_weights(&x, 1.0, 0.5);
        let lhs = dot(tv_apply(&x, &wt).data(), y.data());
        let rhs = dot(x.data(), tv_apply(&y, &wt).data());
        assert!((lhs - rhs).abs() < 1e-3, "{lhs} {rhs}");
        let c = Plane::filled(9, 7, 4.0);
        assert!(tv_apply(&c, &wt).data().iter().all(|v| v.abs() < 1e-6));
    }

    #[test]
    fn dot_is_order_stable() {
        let a: Vec<f32> = (0..100_000).map(|i| (i % 13) as f32 * 0.1).collect();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let four = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap();
        assert_eq!(one.install(|| dot(&a, &a)), four.install(|| dot(&a, &a)));
    }

    #[test]
    fn single_frame_consistency_is_reached() {
        // Without regularisation the solution reproduces the observation.
        let hr = Plane::from_fn(32, 24, |x, y| ((x * 7 + y * 11) % 23) as f32 * 10.0);
        let obs = Observation::new(32, 24, 2, Blur::Bicubic);
        let y = obs.degrade(&hr);
        let p = Problem {
            obs: &obs,
            frames: vec![Observed {
                y: &y,
                warp: None,
                confidence: Plane::filled(16, 12, 1.0),
            }],
            priors: Vec::new(),
        };
        let s = Settings {
            outer: 1,
            cg: 40,
            tv: 0.0,
            tv_eps: 1.0,
            robust: 0.0,
        };
        let x = p.solve(Plane::filled(32, 24, 100.0), &s);
        let r = obs.degrade(&x);
        let err: f32 = r
            .data()
            .iter()
            .zip(y.data())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        let xmax = x.data().iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(err < 0.5, "max LR residual {err}, max x {xmax}");
    }
}
