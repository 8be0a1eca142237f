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
//! resulting SPD system, preconditioned by the inverse of an approximate
//! diagonal of it (Jacobi: TV's weight varies by two orders of magnitude
//! between flat and textured regions, the data terms' with the
//! confidences). Reductions run in fixed chunks so the result is the
//! same for any number of threads.
//!
//! Each operator pass over a warped frame costs about as much as a CG
//! step's vector updates together, so the solve spends as few as it can:
//! an outer iteration's residual `b - H x` is one backward pass per frame
//! of the weighted prediction error, and the predictions `A W_k x` follow
//! `x` through the CG steps (each step's operator makes `A W_k p`), so
//! only the first outer iteration runs a forward pass of its own. The
//! preconditioner's data part takes one backward pass per frame a solve.
//!
//! With [`Settings::commute`] the CG steps' operator reads every frame
//! from `B' x` instead, blur and warp commuted ([`crate::observe`]): one
//! HR blur a pass and each frame's warp at its LR samples only. That
//! operator is exact for translations only, so it steers the steps while
//! each outer iteration's residual, and the predictions it weighs, stay
//! exact (one more forward pass an outer iteration).

use rayon::prelude::*;

use crate::frame::Plane;
use crate::observe::Observation;
use crate::ops::resample::Rows;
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
    /// The CG steps use the commuted operator (needs [`Problem::sampled`]).
    pub commute: bool,
}

/// The problem for one plane.
pub struct Problem<'a> {
    pub obs: &'a Observation,
    pub frames: Vec<Observed<'a>>,
    pub priors: Vec<Prior>,
    /// For [`Settings::commute`]: each frame's LR samples on the HR grid
    /// ([`WarpOp::sampling`] at the scale), in frame order; `None` for a
    /// frame read at `s i` itself (the current one). Empty, the CG steps
    /// use the exact operator.
    pub sampled: Vec<Option<&'a WarpOp>>,
}

const CHUNK: usize = 1 << 14;

/// Dot product with a fixed reduction order: per chunk of `CHUNK`
/// elements (`chunk_dot`), then the chunks' sums in order. A pass that
/// makes one of the operands can fuse the dot into itself with the same
/// two steps and get the same bits.
pub fn dot(a: &[f32], b: &[f32]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| chunk_dot(x, y))
        .collect();
    parts.iter().sum()
}

/// One chunk's part of [`dot`]: element `i` into running sum `i % 8`
/// (then the eight in order, then the remainder's sum), so that the
/// additions of a vector's lanes overlap where one sum would wait on each.
/// The products are exact in `f64`.
fn chunk_dot(a: &[f32], b: &[f32]) -> f64 {
    chunk_sum(a, b, |p, q| p as f64 * q as f64)
}

/// `sum_i term(a_i, b_i)` of one chunk in [`chunk_dot`]'s order.
#[inline(always)]
fn chunk_sum(a: &[f32], b: &[f32], term: impl Fn(f32, f32) -> f64) -> f64 {
    let (a8, b8) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let rest: f64 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .map(|(&p, &q)| term(p, q))
        .sum();
    let mut sums = [0f64; LANES];
    for (p, q) in a8.zip(b8) {
        for ((s, &p), &q) in sums.iter_mut().zip(p).zip(q) {
            *s += term(p, q);
        }
    }
    sums.iter().sum::<f64>() + rest
}

/// The running sums of [`chunk_dot`].
const LANES: usize = 8;

/// The CG update `x += alpha p`, `r -= alpha hp`, in one pass, and from
/// the same pass `dot(r, r)` and `dot(r, m r)` of the new residual `r`
/// (`m` the inverse diagonal).
fn cg_update(
    x: &mut [f32],
    r: &mut [f32],
    (p, hp): (&[f32], &[f32]),
    m: &[f32],
    alpha: f32,
) -> (f64, f64) {
    let parts: Vec<(f64, f64)> = x
        .par_chunks_mut(CHUNK)
        .zip(r.par_chunks_mut(CHUNK))
        .zip(p.par_chunks(CHUNK).zip(hp.par_chunks(CHUNK)))
        .zip(m.par_chunks(CHUNK))
        .map(|(((x, r), (p, hp)), m)| {
            x.iter_mut().zip(p).for_each(|(x, &p)| *x += alpha * p);
            r.iter_mut().zip(hp).for_each(|(r, &h)| *r += -alpha * h);
            (chunk_dot(r, r), chunk_scaled_dot(r, m))
        })
        .collect();
    parts
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x, b + y))
}

/// `dot(r, m r)` of one chunk, `m r` rounded to `f32` first (as the
/// search direction stores it), in [`chunk_dot`]'s order.
fn chunk_scaled_dot(r: &[f32], m: &[f32]) -> f64 {
    chunk_sum(r, m, |r, m| r as f64 * (m * r) as f64)
}

/// The new search direction `p = m r + beta p`.
fn next_direction(p: &mut [f32], r: &[f32], m: &[f32], beta: f32) {
    p.par_chunks_mut(CHUNK)
        .zip(r.par_chunks(CHUNK).zip(m.par_chunks(CHUNK)))
        .for_each(|(p, (r, m))| {
            for ((p, &r), &m) in p.iter_mut().zip(r).zip(m) {
                *p = m * r + beta * *p;
            }
        });
}

fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(y, x)| y.iter_mut().zip(x).for_each(|(y, &x)| *y += a * x));
}

/// `out = a * b`, elementwise.
pub(super) fn product(out: &mut [f32], a: &[f32], b: &[f32]) {
    out.par_chunks_mut(CHUNK)
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .for_each(|(o, (a, b))| {
            for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                *o = a * b;
            }
        });
}

/// Lagged TV diffusivity: `lambda / sqrt(|grad x|^2 + eps^2)` per pixel,
/// forward differences (zero past the last row/column).
pub fn tv_weights(x: &Plane, lambda: f32, eps: f32) -> Plane {
    let mut out = Plane::new(x.width(), x.height());
    tv_weights_into(x, lambda, eps, &mut out);
    out
}

fn tv_weights_into(x: &Plane, lambda: f32, eps: f32, out: &mut Plane) {
    let (w, h) = (x.width(), x.height());
    let d = x.data();
    let e2 = eps * eps;
    let weight = |gx: f32, gy: f32| lambda / (gx * gx + gy * gy + e2).sqrt();
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(yy, row)| {
            let cur = &d[yy * w..(yy + 1) * w];
            let Some(last) = w.checked_sub(1) else { return };
            match (yy + 1 < h).then(|| &d[(yy + 1) * w..(yy + 2) * w]) {
                // Branch-free over the row (it vectorises), the last
                // column without its right neighbour.
                Some(below) => {
                    for (xx, o) in row[..last].iter_mut().enumerate() {
                        *o = weight(cur[xx + 1] - cur[xx], below[xx] - cur[xx]);
                    }
                    row[last] = weight(0.0, below[last] - cur[last]);
                }
                None => {
                    for (xx, o) in row[..last].iter_mut().enumerate() {
                        *o = weight(cur[xx + 1] - cur[xx], 0.0);
                    }
                    row[last] = weight(0.0, 0.0);
                }
            }
        });
}

/// `grad^T (wt * grad x)`: the operator of the linearised TV term.
pub fn tv_apply(x: &Plane, wt: &Plane) -> Plane {
    let mut out = Plane::new(x.width(), x.height());
    tv_apply_into(x, wt, &mut out);
    out
}

fn tv_apply_into(x: &Plane, wt: &Plane, out: &mut Plane) {
    let (w, h) = (x.width(), x.height());
    let d = x.data();
    let wd = wt.data();
    // Pixel i with its edges to the right and below (weighted by its own
    // weight) and from the left and above (weighted by theirs), each term
    // only where the edge exists, summed in that order.
    let general = |xx: usize, yy: usize| {
        let i = yy * w + xx;
        let mut acc = 0.0;
        if xx + 1 < w {
            acc += wd[i] * (d[i] - d[i + 1]);
        }
        if yy + 1 < h {
            acc += wd[i] * (d[i] - d[i + w]);
        }
        if xx > 0 {
            acc += wd[i - 1] * (d[i] - d[i - 1]);
        }
        if yy > 0 {
            acc += wd[i - w] * (d[i] - d[i - w]);
        }
        acc
    };
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(yy, row)| {
            if yy == 0 || yy + 1 >= h || w < 3 {
                for (xx, o) in row.iter_mut().enumerate() {
                    *o = general(xx, yy);
                }
                return;
            }
            // Interior rows: every edge exists between the first and last
            // columns, so the same sums run branch-free (and vectorise).
            let r = yy * w..(yy + 1) * w;
            let (up, cur, down) = (
                &d[r.start - w..r.end - w],
                &d[r.clone()],
                &d[r.start + w..r.end + w],
            );
            let (wup, wcur) = (&wd[r.start - w..r.end - w], &wd[r]);
            for xx in 1..w - 1 {
                let c = cur[xx];
                let mut acc = 0.0;
                acc += wcur[xx] * (c - cur[xx + 1]);
                acc += wcur[xx] * (c - down[xx]);
                acc += wcur[xx - 1] * (c - cur[xx - 1]);
                acc += wup[xx] * (c - up[xx]);
                row[xx] = acc;
            }
            row[0] = general(0, yy);
            row[w - 1] = general(w - 1, yy);
        });
}

/// `out` = the TV operator of the weights `wt` at `x` (zero without TV),
/// made beside `frame(k, works[k])` for every frame, all in parallel.
fn tv_beside_frames(
    x: &Plane,
    wt: Option<&Plane>,
    works: &mut [Work],
    out: &mut Plane,
    frame: impl Fn(usize, &mut Work) + Sync,
) {
    rayon::join(
        || match wt {
            Some(wt) => tv_apply_into(x, wt, out),
            None => out.data_mut().fill(0.0),
        },
        || {
            works
                .par_iter_mut()
                .enumerate()
                .for_each(|(k, work)| frame(k, work))
        },
    );
}

/// `o += p[r]` for each of `parts` in order: one chunk's share of the
/// frames' backward results.
fn add_parts(o: &mut [f32], parts: &[&[f32]], r: std::ops::Range<usize>) {
    for p in parts {
        for (o, &v) in o.iter_mut().zip(&p[r.clone()]) {
            *o += v;
        }
    }
}

/// A frame's operator buffers: the operators write into them, so the CG
/// loop allocates nothing.
#[derive(Default)]
struct Work {
    /// HR: the observation adjoint's output and the warp adjoint's output
    /// (the forward warp feeds the degrade's rows directly).
    up: Plane,
    back: Plane,
    /// LR: a weighted residual on its way back.
    lr: Plane,
    /// LR: `A W_k p` of the CG step's direction, before its weights (the
    /// prediction `A W_k x` follows `x` by it).
    fp: Plane,
}

impl Work {
    /// Where [`Problem::backward`] left its result.
    fn result(&self, warped: bool) -> &Plane {
        if warped { &self.back } else { &self.up }
    }

    #[cfg(test)]
    fn new(obs: &Observation) -> Self {
        let ((hw, hh), (lw, lh)) = (obs.hr_size(), obs.lr_size());
        Work {
            up: Plane::new(hw, hh),
            back: Plane::new(hw, hh),
            lr: Plane::new(lw, lh),
            fp: Plane::new(lw, lh),
        }
    }
}

/// The buffers of [`Problem::solve_with`], shaped by each solve.
#[derive(Default)]
pub struct Buffers {
    /// Per frame: its operators' buffers, its predictions `A W_k x` and
    /// its data weights.
    works: Vec<Work>,
    fx: Vec<Plane>,
    c: Vec<Plane>,
    /// TV weights.
    wt: Plane,
    /// The commuted operator's blurred operand and gathered adjoint.
    hr: [Plane; 2],
    /// The data terms' scaled column sums (the preconditioner's share).
    cols: Plane,
    /// CG's residual, direction, `H p` and inverse diagonal.
    cg: [Plane; 4],
}

impl Buffers {
    /// At least `n` frames' buffers, each the size a solve writes: `hr`
    /// the HR size (`wt` only with TV, `hr` only `commute`d), `lr` the LR
    /// size. Unchanged sizes keep their contents (nothing is zeroed).
    fn shape(&mut self, n: usize, hr: (usize, usize), lr: (usize, usize), tv: bool, commute: bool) {
        let ((hw, hh), (lw, lh)) = (hr, lr);
        if self.works.len() < n {
            self.works.resize_with(n, Work::default);
            self.fx.resize_with(n, Plane::default);
            self.c.resize_with(n, Plane::default);
        }
        for ((w, f), c) in self
            .works
            .iter_mut()
            .zip(&mut self.fx)
            .zip(&mut self.c)
            .take(n)
        {
            w.up.reshape(hw, hh);
            w.back.reshape(hw, hh);
            w.lr.reshape(lw, lh);
            w.fp.reshape(lw, lh);
            f.reshape(lw, lh);
            c.reshape(lw, lh);
        }
        if tv {
            self.wt.reshape(hw, hh);
        }
        if commute {
            self.hr.iter_mut().for_each(|p| p.reshape(hw, hh));
        }
        self.cols.reshape(hw, hh);
        self.cg.iter_mut().for_each(|p| p.reshape(hw, hh));
    }
}

impl Problem<'_> {
    /// `A W_k x` into `out`; `commuted`, frame k's samples of `x = B' x`.
    fn forward(&self, k: usize, x: &Plane, out: &mut Plane, commuted: bool) {
        if commuted {
            return match self.sampled[k] {
                Some(w) => w.apply_into(x, out),
                None => self.pick(x, out),
            };
        }
        match self.frames[k].warp {
            Some(w) => self.obs.degrade_warped_into(w, x, out),
            None => self.obs.degrade_into(x, out),
        }
    }

    /// `W_k^T A^T work.lr`, left in `work` ([`Work::result`]); `commuted`,
    /// frame k's samples spread back onto the HR grid, in `work.up`.
    fn backward(&self, k: usize, work: &mut Work, commuted: bool) {
        if commuted {
            // (A frame read at `s i` is put back there by `results`.)
            if let Some(w) = self.sampled[k] {
                w.adjoint_into(&work.lr, &mut work.up);
            }
            return;
        }
        match self.frames[k].warp {
            Some(w) => self
                .obs
                .adjoint_warped_into(w, &work.lr, &mut work.up, &mut work.back),
            None => self.obs.adjoint_into(&work.lr, &mut work.up),
        }
    }

    /// The samples of `z` at `s i` (0 past its edge), into `out` (LR size).
    fn pick(&self, z: &Plane, out: &mut Plane) {
        let (s, (hw, hh)) = (self.obs.scale, self.obs.hr_size());
        let w = out.width().max(1);
        out.data_mut()
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(j, o)| match (s * j < hh).then(|| z.row(s * j)) {
                Some(row) => o.iter_mut().enumerate().for_each(|(i, o)| {
                    *o = if s * i < hw { row[s * i] } else { 0.0 };
                }),
                None => o.fill(0.0),
            });
    }

    /// The operand of the frames' forward passes: `x`, or `B' x` in `z`.
    fn operand<'z>(&self, x: &'z Plane, z: &'z mut Plane, commuted: bool) -> &'z Plane {
        if !commuted {
            return x;
        }
        self.obs.prefilter_into(x, z);
        z
    }

    /// Each frame's backward result ([`Work::result`]), in frame order;
    /// `commuted`, their sum (in frame order) through `B'^T`, made in `t`.
    fn results<'w>(&self, works: &'w [Work], t: &'w mut Plane, commuted: bool) -> Vec<&'w [f32]> {
        if commuted {
            let s = self.obs.scale;
            let row = |y: usize, buf: &mut [f32]| {
                buf.fill(0.0);
                for (w, sampled) in works.iter().zip(&self.sampled) {
                    match sampled {
                        Some(_) => buf.iter_mut().zip(w.up.row(y)).for_each(|(b, &v)| *b += v),
                        // Put back at `s i`, where `pick` read it.
                        None if y % s == 0 && y / s < w.lr.height() => {
                            let lr = w.lr.row(y / s);
                            buf.iter_mut()
                                .step_by(s)
                                .zip(lr)
                                .for_each(|(b, &v)| *b += v);
                        }
                        None => {}
                    }
                }
            };
            let (width, height) = (t.width(), t.height());
            let rows = Rows::Made {
                width,
                height,
                row: &row,
            };
            self.obs.prefilter_adjoint_into(rows, t);
            return vec![t.data()];
        }
        works
            .iter()
            .enumerate()
            .map(|(k, w)| w.result(self.frames[k].warp.is_some()).data())
            .collect()
    }

    /// `out += sum_k` (frame k's backward result, in order) `+ sum_j a_j b_j`,
    /// one pass, each element summed in the order of separate passes;
    /// returns `dot(dot_with, out)` of the result, made in the same pass.
    fn accumulate(
        &self,
        works: &[Work],
        products: &[(&Plane, &Plane)],
        out: &mut Plane,
        dot_with: &Plane,
        (t, commuted): (&mut Plane, bool),
    ) -> f64 {
        let parts = self.results(works, t, commuted);
        let sums: Vec<f64> = out
            .data_mut()
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(i, o)| {
                let r = i * CHUNK..i * CHUNK + o.len();
                add_parts(o, &parts, r.clone());
                for (a, b) in products {
                    let (a, b) = (&a.data()[r.clone()], &b.data()[r.clone()]);
                    for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                        *o += a * b;
                    }
                }
                chunk_dot(&dot_with.data()[r], o)
            })
            .collect();
        sums.iter().sum()
    }

    /// `H x` into `out` for the frozen weights `c` (per frame) and TV
    /// weights `wt`, and `A W_k x` left in each `works[k].fp`. The frames
    /// run in parallel, each in its own `works[k]`. Returns `dot(x, H x)`,
    /// made in the last pass. `commuted` (the commuted operator) works in
    /// `hr`'s two planes.
    fn normal(
        &self,
        x: &Plane,
        c: &[Plane],
        wt: Option<&Plane>,
        works: &mut [Work],
        out: &mut Plane,
        (hr, commuted): (&mut [Plane; 2], bool),
    ) -> f64 {
        let [z, t] = hr;
        let z = self.operand(x, z, commuted);
        tv_beside_frames(x, wt, works, out, |k, work| {
            self.forward(k, z, &mut work.fp, commuted);
            product(work.lr.data_mut(), work.fp.data(), c[k].data());
            self.backward(k, work, commuted);
        });
        let products: Vec<(&Plane, &Plane)> = self.priors.iter().map(|p| (x, &p.weight)).collect();
        self.accumulate(works, &products, out, x, (t, commuted))
    }

    /// The residual `b - H x` of the weights `c` and TV weights `wt` at `x`
    /// (whose predictions `A W_k x` are `fx`), into `out`: one backward
    /// pass per frame of the weighted prediction error `c_k (y_k - fx_k)`,
    /// where the right-hand side and `H x` took one each.
    fn residual(
        &self,
        x: &Plane,
        fx: &[Plane],
        c: &[Plane],
        wt: Option<&Plane>,
        works: &mut [Work],
        out: &mut Plane,
    ) {
        tv_beside_frames(x, wt, works, out, |k, work| {
            let y = self.frames[k].y.data();
            work.lr
                .data_mut()
                .par_chunks_mut(CHUNK)
                .zip(y.par_chunks(CHUNK))
                .zip(
                    fx[k]
                        .data()
                        .par_chunks(CHUNK)
                        .zip(c[k].data().par_chunks(CHUNK)),
                )
                .for_each(|((l, y), (f, c))| {
                    for (((l, &y), &f), &c) in l.iter_mut().zip(y).zip(f).zip(c) {
                        *l = c * (y - f);
                    }
                });
            self.backward(k, work, false);
        });
        // out = sum_k backward_k + sum_j m_j (p_j - x) - TV x, in one pass.
        let mut unused = Plane::new(0, 0);
        let parts = self.results(works, &mut unused, false);
        let xd = x.data();
        out.data_mut()
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(i, o)| {
                let r = i * CHUNK..i * CHUNK + o.len();
                o.iter_mut().for_each(|o| *o = -*o);
                add_parts(o, &parts, r.clone());
                for prior in &self.priors {
                    let (px, m) = (&prior.x.data()[r.clone()], &prior.weight.data()[r.clone()]);
                    for (((o, &px), &m), &x) in o.iter_mut().zip(px).zip(m).zip(&xd[r.clone()]) {
                        *o += m * (px - x);
                    }
                }
            });
    }

    /// Per-frame data weights at the prediction `fx` of the current
    /// estimate: confidence times the robust weight, into `c`.
    fn data_weights(&self, fx: &[Plane], robust: f32, c: &mut [Plane]) {
        for ((f, p), c) in self.frames.iter().zip(fx).zip(c) {
            if robust <= 0.0 {
                c.data_mut().copy_from_slice(f.confidence.data());
                continue;
            }
            let inv = 1.0 / (robust * robust);
            c.data_mut()
                .par_chunks_mut(CHUNK)
                .zip(p.data().par_chunks(CHUNK))
                .zip(
                    f.y.data()
                        .par_chunks(CHUNK)
                        .zip(f.confidence.data().par_chunks(CHUNK)),
                )
                .for_each(|((c, p), (y, conf))| {
                    for (((c, &p), &y), &conf) in c.iter_mut().zip(p).zip(y).zip(conf) {
                        let e = p - y;
                        *c = conf / (1.0 + e * e * inv).sqrt();
                    }
                });
        }
    }

    /// The data terms' column sums `sum_k W_k^T A^T conf_k` into `out`,
    /// times the model's square ratio ([`Observation::square_ratio`]), in
    /// `works` (each frame's backward pass of its confidences): the data
    /// part of [`Self::inverse_diagonal`], made once a solve.
    fn column_sums(&self, works: &mut [Work], out: &mut Plane) {
        works.par_iter_mut().enumerate().for_each(|(k, work)| {
            work.lr
                .data_mut()
                .copy_from_slice(self.frames[k].confidence.data());
            self.backward(k, work, false);
        });
        let mut unused = Plane::new(0, 0);
        let parts = self.results(works, &mut unused, false);
        let kappa = self.obs.square_ratio();
        out.data_mut()
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(i, o)| {
                o.fill(0.0);
                add_parts(o, &parts, i * CHUNK..i * CHUNK + o.len());
                o.iter_mut().for_each(|v| *v *= kappa);
            });
    }

    /// `m` = the inverse of an approximate diagonal of `H` for the TV
    /// weights `wt`, from the data terms' scaled column sums `cols`
    /// ([`Self::column_sums`]):
    /// - the data terms' `sum_k diag(W_k^T A^T c_k A W_k)`, taken as
    ///   `kappa sum_k W_k^T A^T conf_k`: each column's squares as the
    ///   model's mean share of its sum ([`Observation::square_ratio`]),
    ///   and the registration confidences without the robust weights of
    ///   the outer iteration (which only lower the diagonal: an outlier's
    ///   steps come out shorter), so one backward pass a frame serves the
    ///   whole solve;
    /// - the priors' weights;
    /// - the TV operator's diagonal, the weights of the pixel's edges.
    ///
    /// A constant factor would not change the iterates; only the balance
    /// between the terms, and across the plane, matters.
    fn inverse_diagonal(&self, cols: &Plane, wt: Option<&Plane>, m: &mut Plane) {
        let (w, h) = (m.width(), m.height());
        let weights: Vec<&[f32]> = self.priors.iter().map(|p| p.weight.data()).collect();
        let (cols, wt) = (cols.data(), wt.map(Plane::data));
        m.data_mut()
            .par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(yy, row)| {
                let r = yy * w..(yy + 1) * w;
                row.copy_from_slice(&cols[r.clone()]);
                for pw in &weights {
                    row.iter_mut()
                        .zip(&pw[r.clone()])
                        .for_each(|(o, &v)| *o += v);
                }
                if let Some(wt) = wt {
                    // Edges right and below (the pixel's own weight, twice
                    // where both exist), left and above (the neighbours').
                    let cur = &wt[r.clone()];
                    for (xx, o) in row.iter_mut().enumerate() {
                        let own = usize::from(xx + 1 < w) + usize::from(yy + 1 < h);
                        *o += own as f32 * cur[xx];
                    }
                    for (o, &v) in row[1..].iter_mut().zip(cur) {
                        *o += v;
                    }
                    if yy > 0 {
                        let up = &wt[r.start - w..r.end - w];
                        row.iter_mut().zip(up).for_each(|(o, &v)| *o += v);
                    }
                }
                row.iter_mut()
                    .for_each(|o| *o = if *o > 0.0 { 1.0 / *o } else { 0.0 });
            });
    }

    /// Minimises the objective from `x0`.
    pub fn solve(&self, x0: Plane, s: &Settings) -> Plane {
        self.solve_with(x0, s, &mut Buffers::default())
    }

    /// [`solve`](Self::solve) in the buffers `b`: the same bits. Kept from
    /// solve to solve at one size, they are not allocated (nor zeroed)
    /// again: every element a step reads, an earlier step of the same
    /// solve wrote.
    pub fn solve_with(&self, x0: Plane, s: &Settings, b: &mut Buffers) -> Plane {
        let mut x = x0;
        if s.outer == 0 {
            return x;
        }
        let (hw, hh) = (x.width(), x.height());
        let (lw, lh) = self.obs.lr_size();
        let n = self.frames.len();
        let commute = s.commute && !self.sampled.is_empty();
        assert!(
            !commute || self.sampled.len() == n,
            "one sampling warp a frame"
        );
        b.shape(n, (hw, hh), (lw, lh), s.tv > 0.0, commute);
        let Buffers {
            works,
            fx,
            c,
            wt,
            hr,
            cols,
            cg: [r, p, hp, m],
        } = b;
        let (works, fx, c) = (&mut works[..n], &mut fx[..n], &mut c[..n]);
        let mut wt = (s.tv > 0.0).then_some(wt);
        let predict = |x: &Plane, fx: &mut [Plane]| {
            fx.par_iter_mut()
                .enumerate()
                .for_each(|(k, fk)| self.forward(k, x, fk, false))
        };
        // The predictions `A W_k x` of the first estimate; later ones follow
        // each CG step's update of `x` (`fx += alpha A W_k p`, which the
        // step's operator made), so an outer iteration needs no forward
        // pass of its own. The commuted steps' `A W_k p` are not exact:
        // then each outer iteration predicts anew.
        predict(&x, fx);
        self.column_sums(works, cols);
        for outer in 0..s.outer {
            let last = outer + 1 == s.outer;
            if commute && outer > 0 {
                predict(&x, fx);
            }
            self.data_weights(fx, s.robust, c);
            if let Some(wt) = wt.as_mut() {
                tv_weights_into(&x, s.tv, s.tv_eps, wt);
            }
            let wt = wt.as_deref();
            self.residual(&x, fx, c, wt, works, r);
            self.inverse_diagonal(cols, wt, m);
            product(p.data_mut(), m.data(), r.data());
            let mut rs = dot(r.data(), r.data());
            let mut rz = dot(r.data(), p.data());
            // Past f32 precision CG loses orthogonality and drifts: stop
            // once the residual has fallen by ten orders of magnitude.
            let stop = rs * 1e-10;
            for _ in 0..s.cg {
                if rs <= stop || rz <= 0.0 {
                    break;
                }
                let php = self.normal(p, c, wt, works, hp, (hr, commute));
                if php <= 0.0 {
                    break;
                }
                let alpha = (rz / php) as f32;
                let (rs_new, rz_new) = cg_update(
                    x.data_mut(),
                    r.data_mut(),
                    (p.data(), hp.data()),
                    m.data(),
                    alpha,
                );
                if !last && !commute {
                    fx.par_iter_mut()
                        .zip(&*works)
                        .for_each(|(f, w)| axpy(f.data_mut(), alpha, w.fp.data()));
                }
                let beta = (rz_new / rz) as f32;
                (rs, rz) = (rs_new, rz_new);
                next_direction(p.data_mut(), r.data(), m.data(), beta);
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::Blur;

    /// The current frame `ys[0]` and a neighbour `ys[1]` seen through
    /// `warp` with confidences that vary, and a prior towards `hr` whose
    /// weight varies (HR size).
    fn frame_and_neighbour<'a>(
        obs: &'a Observation,
        ys: [&'a Plane; 2],
        warp: &'a WarpOp,
        hr: &Plane,
        sampled: Vec<Option<&'a WarpOp>>,
    ) -> Problem<'a> {
        let ((w, h), (lw, lh)) = (obs.hr_size(), obs.lr_size());
        Problem {
            obs,
            frames: vec![
                Observed {
                    y: ys[0],
                    warp: None,
                    confidence: Plane::filled(lw, lh, 1.0),
                },
                Observed {
                    y: ys[1],
                    warp: Some(warp),
                    confidence: Plane::from_fn(lw, lh, |x, y| 0.2 + 0.1 * ((x + y) % 5) as f32),
                },
            ],
            priors: vec![Prior {
                x: hr.clone(),
                weight: Plane::from_fn(w, h, |x, _| 0.05 * (x % 3) as f32),
            }],
            sampled,
        }
    }

    fn no_hr() -> [Plane; 2] {
        [Plane::new(0, 0), Plane::new(0, 0)]
    }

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
    fn tv_kernels_match_the_per_pixel_definition() {
        // The definitions, pixel by pixel with every edge test: the
        // row-sliced kernels must give exactly the same sums.
        for (w, h) in [(9, 7), (2, 5), (1, 1), (33, 2)] {
            let x = Plane::from_fn(w, h, |a, b| ((a * 37 + b * 11) % 23) as f32 * 1.7 - 9.0);
            let (lambda, eps) = (0.7, 1.3);
            let wt = tv_weights(&x, lambda, eps);
            let d = x.data();
            for yy in 0..h {
                for xx in 0..w {
                    let i = yy * w + xx;
                    let gx = if xx + 1 < w { d[i + 1] - d[i] } else { 0.0 };
                    let gy = if yy + 1 < h { d[i + w] - d[i] } else { 0.0 };
                    let want = lambda / (gx * gx + gy * gy + eps * eps).sqrt();
                    assert_eq!(
                        wt.get(xx, yy).to_bits(),
                        want.to_bits(),
                        "weight at {xx},{yy}"
                    );
                }
            }
            let out = tv_apply(&x, &wt);
            let wd = wt.data();
            for yy in 0..h {
                for xx in 0..w {
                    let i = yy * w + xx;
                    let mut acc = 0.0;
                    if xx + 1 < w {
                        acc += wd[i] * (d[i] - d[i + 1]);
                    }
                    if yy + 1 < h {
                        acc += wd[i] * (d[i] - d[i + w]);
                    }
                    if xx > 0 {
                        acc += wd[i - 1] * (d[i] - d[i - 1]);
                    }
                    if yy > 0 {
                        acc += wd[i - w] * (d[i] - d[i - w]);
                    }
                    assert_eq!(
                        out.get(xx, yy).to_bits(),
                        acc.to_bits(),
                        "operator at {xx},{yy}"
                    );
                }
            }
        }
    }

    #[test]
    fn chunk_dot_is_the_dot_product() {
        // Exact in f64 for these (small integers): every length's
        // remainder, and the lanes' sums in their place.
        for n in [0, 1, 7, 8, 9, 23, 64, 1001] {
            let a: Vec<f32> = (0..n).map(|i| (i % 11) as f32 - 4.0).collect();
            let b: Vec<f32> = (0..n).map(|i| (i * 7 % 5) as f32 + 1.0).collect();
            let want: f64 = a.iter().zip(&b).map(|(&p, &q)| (p * q) as f64).sum();
            assert_eq!(chunk_dot(&a, &b), want, "{n}");
        }
        // Rounding: lane 0 cancels before the ones of the other lanes are
        // added to it (one running sum would lose the first seven ones to
        // 1e17 and give 10).
        let mut a = [1f32; 17];
        (a[0], a[8], a[16]) = (1e17, -1e17, 3.0);
        assert_eq!(chunk_dot(&a, &[1.0; 17]), 17.0);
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
    fn fused_passes_are_the_separate_passes_bit_for_bit() {
        // Three chunks and a remainder.
        let n = 3 * CHUNK + 17;
        let wave = |k: f32| -> Vec<f32> { (0..n).map(|i| (i as f32 * k).sin() * 40.0).collect() };
        let (p, hp) = (wave(0.37), wave(0.011));
        let (mut x, mut r) = (wave(0.05), wave(0.21));
        let (mut x2, mut r2) = (x.clone(), r.clone());
        let alpha = 0.37;
        let m: Vec<f32> = wave(0.13).iter().map(|v| v.abs() + 0.5).collect();
        let (rs, rz) = cg_update(&mut x, &mut r, (&p, &hp), &m, alpha);
        axpy(&mut x2, alpha, &p);
        axpy(&mut r2, -alpha, &hp);
        assert_eq!(x, x2);
        assert_eq!(r, r2);
        assert_eq!(rs.to_bits(), dot(&r2, &r2).to_bits());
        // dot(r, m r) is the dot with the stored direction `m r`.
        let mut z = vec![0.0; n];
        product(&mut z, &m, &r2);
        assert_eq!(rz.to_bits(), dot(&r2, &z).to_bits());
        let mut p2 = p.clone();
        next_direction(&mut p2, &r2, &m, 0.25);
        for ((&p2, &z), &p) in p2.iter().zip(&z).zip(&p) {
            assert_eq!(p2.to_bits(), (z + 0.25 * p).to_bits());
        }

        // The CG step's operator returns dot(p, H p) of the plane it made.
        let (w, h) = (CHUNK / 64 + 3, 130);
        let hr = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 11) % 23) as f32 * 10.0);
        let obs = Observation::new(w, h, 2, Blur::Bicubic);
        let y = obs.degrade(&hr);
        let (lw, lh) = obs.lr_size();
        let prior = Prior {
            x: hr.clone(),
            weight: Plane::from_fn(w, h, |x, _| 0.01 * (x % 5) as f32),
        };
        let problem = Problem {
            obs: &obs,
            frames: vec![Observed {
                y: &y,
                warp: None,
                confidence: Plane::filled(lw, lh, 1.0),
            }],
            priors: vec![prior],
            sampled: Vec::new(),
        };
        let mut works = vec![Work::new(&obs)];
        let c = vec![Plane::from_fn(lw, lh, |x, y| {
            0.5 + 0.1 * ((x + y) % 4) as f32
        })];
        let wt = tv_weights(&hr, 0.5, 1.0);
        let pl = Plane::from_fn(w, h, |x, y| (x as f32 * 0.3).cos() * 9.0 + y as f32 * 0.1);
        let mut out = Plane::new(w, h);
        let php = problem.normal(
            &pl,
            &c,
            Some(&wt),
            &mut works,
            &mut out,
            (&mut no_hr(), false),
        );
        assert!(out.data().len() > 2 * CHUNK);
        assert_eq!(php.to_bits(), dot(pl.data(), out.data()).to_bits());
        assert_ne!(php, 0.0);
    }

    #[test]
    fn the_preconditioner_inverts_the_operators_diagonal() {
        // H's diagonal, entry by entry from H e_p, against 1 / m: exact
        // for the TV and prior terms (no data: zero confidence); for the
        // data term equal in its sum over the interior (the model's square
        // ratio) and within the phases' spread pixel by pixel, warped or
        // not; exact for decimation under integer shifts.
        let (w, h) = (24, 20);
        let hr = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 11) % 23) as f32 * 10.0);
        let wt = tv_weights(&hr, 0.5, 1.0);
        let flow = |u, v| crate::flow::Flow {
            u: Plane::filled(w, h, u),
            v: Plane::filled(w, h, v),
        };
        // (H's diagonal, m) for one frame read through `warp` with the
        // confidences `conf`, the prior's weight `prior` and TV `wt`.
        let diagonal = |blur,
                        warp: Option<&WarpOp>,
                        conf: &dyn Fn(usize, usize) -> f32,
                        prior: f32,
                        wt: Option<&Plane>| {
            let obs = Observation::new(w, h, 2, blur);
            let (lw, lh) = obs.lr_size();
            let y = obs.degrade(&hr);
            let problem = Problem {
                obs: &obs,
                frames: vec![Observed {
                    y: &y,
                    warp,
                    confidence: Plane::from_fn(lw, lh, conf),
                }],
                priors: vec![Prior {
                    x: hr.clone(),
                    weight: Plane::from_fn(w, h, |x, _| prior * (x % 5) as f32),
                }],
                sampled: Vec::new(),
            };
            let c = [problem.frames[0].confidence.clone()];
            let mut works = vec![Work::new(&obs)];
            let (mut out, mut d, mut m) = (Plane::new(w, h), Plane::new(w, h), Plane::new(w, h));
            for i in 0..w * h {
                let mut e = Plane::new(w, h);
                e.data_mut()[i] = 1.0;
                problem.normal(&e, &c, wt, &mut works, &mut out, (&mut no_hr(), false));
                d.data_mut()[i] = out.data()[i];
            }
            let mut cols = Plane::new(w, h);
            problem.column_sums(&mut works, &mut cols);
            problem.inverse_diagonal(&cols, wt, &mut m);
            (d, m)
        };
        let (d, m) = diagonal(Blur::Bicubic, None, &|_, _| 0.0, 0.01, Some(&wt));
        for (&d, &m) in d.data().iter().zip(m.data()) {
            assert!(d > 0.0);
            assert!((d * m - 1.0).abs() < 1e-5, "diagonal {d}, inverse {m}");
        }
        let conf = |x: usize, y: usize| 0.5 + 0.1 * ((x + y) % 4) as f32;
        let shifted = WarpOp::new(&flow(0.3, -0.6), w, h);
        for warp in [None, Some(&shifted)] {
            let (d, m) = diagonal(Blur::Bicubic, warp, &conf, 0.0, None);
            // In the interior (at the edges the clamped taps merge, and
            // their squares add up to more).
            let (mut exact, mut approx) = (0f64, 0f64);
            for yy in 0..h {
                for xx in 0..w {
                    let ratio = d.get(xx, yy) * m.get(xx, yy);
                    let interior = (4..w - 4).contains(&xx) && (4..h - 4).contains(&yy);
                    if interior {
                        exact += d.get(xx, yy) as f64;
                        approx += 1.0 / m.get(xx, yy) as f64;
                    }
                    let range = match (interior, warp) {
                        (false, _) => 0.3..3.0,
                        (true, None) => 0.7..1.4,
                        (true, Some(_)) => 0.5..1.05,
                    };
                    assert!(range.contains(&ratio), "{xx},{yy}: {ratio}");
                }
            }
            // A warp's bilinear weights make the diagonal smaller than its
            // column sums say (here 0.74 of them; the cross terms of the
            // blur's overlapping taps keep most of it).
            let range = if warp.is_some() { 0.6..0.9 } else { 0.98..1.02 };
            assert!(range.contains(&(exact / approx)), "{exact} {approx}");
        }
        // Decimation, the frame one HR pixel to the right: each pixel but
        // the first column's is one sample's, at weight 1.
        let right = WarpOp::new(&flow(1.0, 0.0), w, h);
        let (d, m) = diagonal(Blur::None, Some(&right), &|_, _| 1.0, 0.0, None);
        for (&d, &m) in d.data().iter().zip(m.data()) {
            assert_eq!(d, m * d * d, "diagonal {d}, inverse {m}");
        }
    }

    #[test]
    fn the_residual_is_the_right_hand_side_less_the_operator() {
        // One backward pass of c (y - A W x) per frame, against the long
        // way: b = sum W^T A^T (c y) + sum m p, less H x.
        let (w, h) = (40, 30);
        let hr = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 11) % 23) as f32 * 10.0);
        let obs = Observation::new(w, h, 2, Blur::Bicubic);
        let (lw, lh) = obs.lr_size();
        let flow = crate::flow::Flow {
            u: Plane::from_fn(w, h, |x, _| 0.6 + 0.01 * x as f32),
            v: Plane::from_fn(w, h, |_, y| -0.4 + 0.02 * y as f32),
        };
        let warp = WarpOp::new(&flow, w, h);
        let (y0, y1) = (obs.degrade(&hr), obs.degrade(&warp.apply(&hr)));
        let problem = frame_and_neighbour(&obs, [&y0, &y1], &warp, &hr, Vec::new());
        let x = Plane::from_fn(w, h, |a, b| (a as f32 * 0.4).sin() * 30.0 + b as f32);
        let c: Vec<Plane> = problem
            .frames
            .iter()
            .map(|f| f.confidence.clone())
            .collect();
        let fx: Vec<Plane> = (0..2)
            .map(|k| {
                let mut out = Plane::new(lw, lh);
                problem.forward(k, &x, &mut out, false);
                out
            })
            .collect();
        let wt = tv_weights(&x, 0.5, 1.0);
        let mut works: Vec<Work> = (0..2).map(|_| Work::new(&obs)).collect();
        let mut r = Plane::new(w, h);
        problem.residual(&x, &fx, &c, Some(&wt), &mut works, &mut r);

        let mut want: Vec<f64> = problem.priors[0]
            .x
            .data()
            .iter()
            .zip(problem.priors[0].weight.data())
            .map(|(&p, &m)| (p * m) as f64)
            .collect();
        for (k, work) in works.iter_mut().enumerate() {
            product(work.lr.data_mut(), problem.frames[k].y.data(), c[k].data());
            problem.backward(k, work, false);
            let back = work.result(k == 1);
            want.iter_mut()
                .zip(back.data())
                .for_each(|(o, &v)| *o += v as f64);
        }
        let mut hx = Plane::new(w, h);
        problem.normal(
            &x,
            &c,
            Some(&wt),
            &mut works,
            &mut hx,
            (&mut no_hr(), false),
        );
        want.iter_mut()
            .zip(hx.data())
            .for_each(|(o, &v)| *o -= v as f64);
        let scale = want.iter().fold(0f64, |m, v| m.max(v.abs()));
        assert!(scale > 1.0, "a residual worth testing: {scale}");
        for (i, (&got, &want)) in r.data().iter().zip(&want).enumerate() {
            assert!(
                (got as f64 - want).abs() < 1e-4 * scale,
                "pixel {i}: {got} against {want}"
            );
        }
        // And `normal` left A W_k x in each frame's `fp`.
        for (k, work) in works.iter().enumerate() {
            assert_eq!(work.fp, fx[k], "frame {k}'s prediction");
        }
    }

    #[test]
    fn buffers_kept_from_solve_to_solve_give_the_fresh_solves() {
        // One set of buffers through solves of two sizes, with and without
        // TV and the commuted operator, each run twice (the second time on
        // the first one's leftovers): each must be the fresh solve's bits.
        let mut kept = Buffers::default();
        for (w, h, tv, commute) in [
            (48, 40, 0.5, false),
            (48, 40, 0.5, true),
            (30, 22, 0.0, false),
            (48, 40, 0.0, true),
            (48, 40, 0.5, false),
        ] {
            let obs = Observation::new(w, h, 2, Blur::Bicubic);
            let (lw, lh) = obs.lr_size();
            let (du, dv) = (0.6, -1.4);
            let warp = WarpOp::new(&crate::flow::Flow::constant(w, h, du, dv), w, h);
            let other = WarpOp::sampling(&crate::flow::Flow::constant(lw, lh, du, dv), w, h, 2);
            let hr = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 11) % 23) as f32 * 10.0);
            let (y0, y1) = (obs.degrade(&hr), obs.degrade(&warp.apply(&hr)));
            let sampled = if commute {
                vec![None, Some(&other)]
            } else {
                Vec::new()
            };
            let problem = frame_and_neighbour(&obs, [&y0, &y1], &warp, &hr, sampled);
            let s = Settings {
                outer: 2,
                cg: 3,
                tv,
                tv_eps: 1.0,
                robust: 6.0,
                commute,
            };
            let x0 = Plane::from_fn(w, h, |a, b| (a as f32 * 0.4).sin() * 30.0 + b as f32);
            let fresh = problem.solve(x0.clone(), &s);
            for _ in 0..2 {
                let x = problem.solve_with(x0.clone(), &s, &mut kept);
                assert!(
                    x.data()
                        .iter()
                        .zip(fresh.data())
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{w}x{h} tv {tv} commute {commute}"
                );
            }
        }
    }

    #[test]
    fn the_commuted_operator_is_symmetric_and_exact_for_a_shift() {
        let (w, h) = (48, 40);
        let obs = Observation::new(w, h, 2, Blur::Bicubic);
        let (lw, lh) = obs.lr_size();
        let (du, dv) = (0.6, -1.4);
        let warp = WarpOp::new(&crate::flow::Flow::constant(w, h, du, dv), w, h);
        let cur = WarpOp::sampling(&crate::flow::Flow::zero(lw, lh), w, h, 2);
        let other = WarpOp::sampling(&crate::flow::Flow::constant(lw, lh, du, dv), w, h, 2);
        let y = Plane::new(lw, lh);
        let conf = |k: usize| Plane::from_fn(lw, lh, |x, y| 0.2 + 0.1 * ((x + y + k) % 5) as f32);
        let make = |sampled| Problem {
            obs: &obs,
            frames: vec![
                Observed {
                    y: &y,
                    warp: None,
                    confidence: conf(0),
                },
                Observed {
                    y: &y,
                    warp: Some(&warp),
                    confidence: conf(1),
                },
            ],
            priors: Vec::new(),
            sampled,
        };
        let problem = make(vec![None, Some(&other)]);
        let c = vec![conf(0), conf(1)];
        let p = Plane::from_fn(w, h, |a, b| (a as f32 * 0.4).sin() * 30.0 + b as f32);
        let q = Plane::from_fn(w, h, |a, b| ((a * 5 + b * 3) % 11) as f32 - 5.0);
        let wt = tv_weights(&p, 0.5, 1.0);
        let mut works: Vec<Work> = (0..2).map(|_| Work::new(&obs)).collect();
        let mut hr = [Plane::new(w, h), Plane::new(w, h)];
        let (mut hp, mut hq) = (Plane::new(w, h), Plane::new(w, h));
        problem.normal(&p, &c, Some(&wt), &mut works, &mut hp, (&mut hr, true));
        let predictions: Vec<Plane> = works.iter().map(|w| w.fp.clone()).collect();
        problem.normal(&q, &c, Some(&wt), &mut works, &mut hq, (&mut hr, true));
        let (lhs, rhs) = (dot(hp.data(), q.data()), dot(p.data(), hq.data()));
        assert!((lhs - rhs).abs() < 1e-4 * lhs.abs(), "{lhs} against {rhs}");
        // The current frame read at `s i` directly gives what its zero-flow
        // sampling warp gives.
        let mut hz = Plane::new(w, h);
        let zero_flow = make(vec![Some(&cur), Some(&other)]);
        zero_flow.normal(&p, &c, Some(&wt), &mut works, &mut hz, (&mut hr, true));
        assert_eq!(hz, hp, "the current frame's samples");
        // Away from the borders its predictions are the exact ones.
        for (k, got) in predictions.iter().enumerate() {
            let mut want = Plane::new(lw, lh);
            problem.forward(k, &p, &mut want, false);
            for j in 3..lh - 3 {
                for i in 3..lw - 3 {
                    let (g, e) = (got.get(i, j), want.get(i, j));
                    assert!(
                        (g - e).abs() < 1e-3,
                        "frame {k} at ({i}, {j}): {g} against {e}"
                    );
                }
            }
        }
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
            sampled: Vec::new(),
        };
        let s = Settings {
            outer: 1,
            cg: 40,
            tv: 0.0,
            tv_eps: 1.0,
            robust: 0.0,
            commute: false,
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
