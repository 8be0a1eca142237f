//! Multi-frame reconstruction of the current HR frame from its window.
//!
//! For each frame (the seed report's scheme, made consistent with the
//! observation model):
//! 1. dense flow between the current LR frame and each neighbour, both
//!    directions (the pair towards the next frame is kept for the next
//!    step), and a forward-backward confidence per pixel;
//! 2. an initial HR estimate: the current frame interpolated, fused with the
//!    neighbours interpolated and warped onto it ([`fusion`]);
//! 3. reconstruction ([`solver`]): consistency with all three LR frames
//!    under the observation model, weighted by confidence and a robust
//!    residual weight, a total-variation prior, and the dynamic-SR prior —
//!    the previous HR output warped onto the current frame, weighted by its
//!    flow's confidence; a scene cut (the neighbour's confidence collapses)
//!    drops the neighbour and resets the prior; optionally an anchor to the
//!    single-frame interpolation for pixels no frame constrains;
//! 4. optionally (on by default without blur, where LR frames alias),
//!    re-registration: the flows are measured again between antialiased
//!    views of HR estimates (the previous output, the current estimate, a
//!    prediction of the next frame) and the luma is solved again;
//! 5. optional Wiener deblurring and median denoising ([`post`]).
//!
//! Chroma is either interpolated (Lanczos) or reconstructed the same way
//! with the luma motion.

pub mod fusion;
pub mod post;
pub mod solver;

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::Result;
use crate::flow::{self, Flow, Solver, consistency};
use crate::frame::{Frame, Plane};
use crate::interp::{Grid, Method, resize_plane};
use crate::observe::{Blur, Observation};
use crate::warp::{WarpOp, upscale_flow};
use crate::window::Triple;

pub use fusion::Fusion;
pub use solver::Settings;

/// How chroma planes are upscaled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ChromaMode {
    /// Single-frame Lanczos-3 on the model's grid.
    Lanczos,
    /// The same multi-frame reconstruction, with the luma motion.
    Motion,
}

/// Everything the multi-frame strategy can be told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub scale: usize,
    pub blur: Blur,
    pub flow: Solver,
    /// Initial-estimate fusion; `None` starts from the interpolated frame.
    pub fusion: Option<Fusion>,
    pub solver: Settings,
    /// Use the previous and next frames in the data term.
    pub neighbours: bool,
    /// Weight of the dynamic-SR prior (0 turns it off).
    pub dynamic: f32,
    /// Forward-backward tolerance (LR pixels) of the flow confidence.
    pub fb_sigma: f32,
    /// Tolerance (unit range) of the photometric check in the flow
    /// confidence.
    pub photo_sigma: f32,
    /// Scale (codes at 8 bit) of the robust fusion's similarity weight.
    pub fusion_sigma: f32,
    /// The flow solver of re-registration's antialiased views.
    pub register_flow: Solver,
    /// A neighbour whose mean confidence falls below this is a scene cut.
    pub cut: f32,
    pub chroma: ChromaMode,
    /// Wiener deblurring with this noise-to-signal ratio.
    pub deblur: Option<f32>,
    /// Median denoising with this radius.
    pub denoise: Option<usize>,
    /// Re-register the neighbours from the first HR estimate and solve the
    /// luma again (chroma reuses the motion): `Some(n)` refines the next
    /// frame's motion `n` times; `None` skips it.
    pub register: Option<usize>,
    /// Weight of the anchor to the single-frame interpolation (0: off).
    pub anchor: f32,
}

/// The state kept between frames.
pub struct MultiFrame {
    p: Params,
    /// (frame a, its next neighbour b, flow a -> b, flow b -> a): the
    /// previous pair of the following frame when that frame is b.
    next_pair: Option<(Arc<Frame>, Arc<Frame>, Flow, Flow)>,
    /// The previous HR output.
    prev_hr: Option<Frame>,
    models: HashMap<(usize, usize, usize, usize), Observation>,
    /// The antialiasing model of re-registration's views, per HR size.
    views: HashMap<(usize, usize), Observation>,
}

impl MultiFrame {
    pub fn new(p: Params) -> Self {
        MultiFrame {
            p,
            next_pair: None,
            prev_hr: None,
            models: HashMap::new(),
            views: HashMap::new(),
        }
    }

    fn model(&mut self, hw: usize, hh: usize, lw: usize, lh: usize) -> Observation {
        let (s, b) = (self.p.scale, self.p.blur);
        self.models
            .entry((hw, hh, lw, lh))
            .or_insert_with(|| Observation::with_lr_size(hw, hh, lw, lh, s, b))
            .clone()
    }

    /// Flows (a -> b, b -> a) between two unit-range luma planes.
    fn flow_pair(&self, a: &Plane, b: &Plane) -> (Flow, Flow) {
        self.flow_pair_with(self.p.flow, a, b)
    }

    fn flow_pair_with(&self, solver: Solver, a: &Plane, b: &Plane) -> (Flow, Flow) {
        rayon::join(
            || solver.estimate(a, b, None),
            || solver.estimate(b, a, None),
        )
    }
}

/// Mean of a plane.
fn mean(p: &Plane) -> f32 {
    let n = p.data().len().max(1);
    (p.data().iter().map(|&v| v as f64).sum::<f64>() / n as f64) as f32
}

/// Confidences of the flows `a -> b` (on `a`'s grid) and `b -> a` (on `b`'s).
fn confidences(a: &Plane, b: &Plane, a_to_b: &Flow, b_to_a: &Flow, p: &Params) -> (Plane, Plane) {
    let (fb, photo) = (p.fb_sigma, p.photo_sigma);
    (
        consistency::confidence_photometric(a_to_b, b_to_a, a, b, fb, photo),
        consistency::confidence_photometric(b_to_a, a_to_b, b, a, fb, photo),
    )
}

/// A neighbour as the reconstruction sees it (LR grid of the luma).
struct Neighbour {
    frame: std::sync::Arc<Frame>,
    /// The previous frame (else the next).
    is_prev: bool,
    /// Flow neighbour -> current.
    to_cur: Flow,
    /// Flow current -> neighbour.
    from_cur: Flow,
    /// Confidence of `to_cur` on the neighbour's grid.
    conf: Plane,
    /// Confidence of `from_cur` on the current grid.
    conf_cur: Plane,
}

fn resize_conf(c: &Plane, w: usize, h: usize) -> Plane {
    if (c.width(), c.height()) == (w, h) {
        c.clone()
    } else {
        crate::ops::resample::resize_bilinear(c, w, h)
    }
}

fn resize_flow(f: &Flow, w: usize, h: usize) -> Flow {
    if (f.width(), f.height()) == (w, h) {
        f.clone()
    } else {
        f.resized(w, h)
    }
}

impl crate::strategy::Reconstruct for MultiFrame {
    fn scale(&self) -> usize {
        self.p.scale
    }

    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let cur = &w.cur;
        let p = self.p;
        let s = p.scale;
        let max = cur.format.max_value();
        let unit = |f: &Frame| flow::unit(f.luma(), max);
        let cur_unit = unit(cur);
        let prev_unit = w.prev.as_deref().map(unit);

        // 1. Motion towards each neighbour.
        let mut neighbours = Vec::new();
        let prev_pair = match (&w.prev, self.next_pair.take()) {
            // The pair measured last time is this one only if its next
            // neighbour was this frame (not when it looked past a repeat).
            (Some(prev), Some((a, b, a_to_b, b_to_a)))
                if Arc::ptr_eq(&a, prev) && Arc::ptr_eq(&b, cur) =>
            {
                Some((a_to_b, b_to_a))
            }
            (Some(_), _) if p.neighbours || p.dynamic > 0.0 => {
                prev_unit.as_ref().map(|pu| self.flow_pair(pu, &cur_unit))
            }
            _ => None,
        };
        let conf_pair = |a: &Plane, b: &Plane, a_to_b: &Flow, b_to_a: &Flow| {
            confidences(a, b, a_to_b, b_to_a, &p)
        };
        if let (Some(prev), Some(pu), Some((to_cur, from_cur))) = (&w.prev, &prev_unit, prev_pair) {
            let (conf, conf_cur) = conf_pair(pu, &cur_unit, &to_cur, &from_cur);
            if mean(&conf) >= p.cut {
                neighbours.push(Neighbour {
                    frame: prev.clone(),
                    is_prev: true,
                    to_cur,
                    from_cur,
                    conf,
                    conf_cur,
                });
            } else {
                // A scene cut: what came before says nothing about this frame.
                self.prev_hr = None;
            }
        }
        if let Some(next) = &w.next {
            if p.neighbours {
                let next_unit = unit(next);
                let (from_cur, to_cur) = self.flow_pair(&cur_unit, &next_unit);
                let (a, b) = (cur.clone(), next.clone());
                self.next_pair = Some((a, b, from_cur.clone(), to_cur.clone()));
                let (conf, conf_cur) = conf_pair(&next_unit, &cur_unit, &to_cur, &from_cur);
                if mean(&conf) >= p.cut {
                    neighbours.push(Neighbour {
                        frame: next.clone(),
                        is_prev: false,
                        to_cur,
                        from_cur,
                        conf,
                        conf_cur,
                    });
                }
            }
        }
        // The dynamic prior needs the previous frame's motion (absent after a cut).
        let prev_idx = neighbours.iter().position(|n| n.is_prev);

        // 2-4. Luma, re-registered and solved again if asked, then chroma.
        let mut luma = self.solve_plane(0, cur, &neighbours, prev_idx, None);
        if let Some(next_passes) = p.register {
            luma = self.reregister(cur, &mut neighbours, prev_idx, luma, next_passes);
        }
        let mut planes = vec![luma];
        for pi in 1..cur.planes.len() {
            planes.push(self.solve_plane(pi, cur, &neighbours, prev_idx, None));
        }
        // 5. Post-steps.
        for x in &mut planes {
            if let Some(k) = p.deblur {
                *x = post::wiener_deblur(x, &post::psf(p.blur, s), k);
            }
            if let Some(r) = p.denoise {
                *x = post::median_denoise(x, r);
            }
            x.data_mut().iter_mut().for_each(|v| *v = v.clamp(0.0, max));
        }
        let out = Frame {
            format: cur.format,
            width: cur.width * s,
            height: cur.height * s,
            planes,
            meta: cur.meta,
        };
        self.prev_hr = Some(out.clone());
        Ok(out)
    }
}

impl MultiFrame {
    /// Re-registers the neighbours from HR estimates seen through an
    /// antialiasing model, then solves the luma again from `luma`.
    ///
    /// LR frames alias differently (each samples the scene at its own
    /// phase), which biases the flow between them. Their HR estimates do
    /// not alias, and neither do their antialiased LR views, so the flow
    /// between those views is not biased: the previous frame is seen
    /// through its HR output, the next one through a prediction (`luma`
    /// warped onto it, corrected by back-projection of its own samples),
    /// refined `next_passes` times.
    fn reregister(
        &mut self,
        cur: &Frame,
        neighbours: &mut [Neighbour],
        prev_idx: Option<usize>,
        luma: Plane,
        next_passes: usize,
    ) -> Plane {
        let p = self.p;
        let s = p.scale;
        let max = cur.format.max_value();
        let grid = p.blur.grid();
        let (lw, lh) = (cur.width, cur.height);
        let (hw, hh) = (luma.width(), luma.height());
        let aa = self
            .views
            .entry((hw, hh))
            .or_insert_with(|| Observation::new(hw, hh, s, Blur::Bicubic))
            .clone();
        let obs = self.model(hw, hh, lw, lh);
        let view = |x: &Plane| flow::unit(&aa.degrade(x), max);
        let solver = p.register_flow;
        let b = view(&luma);
        let mut changed = false;
        let set = |this: &Self, n: &mut Neighbour, a: &Plane| {
            let (to_cur, from_cur) = this.flow_pair_with(solver, a, &b);
            let (to_cur, from_cur) = (resize_flow(&to_cur, lw, lh), resize_flow(&from_cur, lw, lh));
            let (conf, conf_cur) = confidences(a, &b, &to_cur, &from_cur, &p);
            n.conf = resize_conf(&conf, lw, lh);
            n.conf_cur = resize_conf(&conf_cur, lw, lh);
            n.to_cur = to_cur;
            n.from_cur = from_cur;
        };
        if let (Some(i), Some(prev_hr)) = (prev_idx, &self.prev_hr) {
            let a = view(prev_hr.luma());
            set(self, &mut neighbours[i], &a);
            changed = true;
        }
        for n in neighbours.iter_mut().filter(|n| !n.is_prev) {
            for _ in 0..next_passes {
                let warp = WarpOp::new(&upscale_flow(&n.to_cur, s, grid, hw, hh), hw, hh);
                let valid = warp.valid();
                let fill = resize_plane(n.frame.luma(), s, hw, hh, Method::Bicubic, grid);
                let warped = warp.apply(&luma);
                let mut pred = Plane::from_vec(
                    hw,
                    hh,
                    warped
                        .data()
                        .iter()
                        .zip(valid.data())
                        .zip(fill.data())
                        .map(|((w, v), f)| w * v + f * (1.0 - v))
                        .collect(),
                );
                let mut r = obs.degrade(&pred);
                r.data_mut()
                    .iter_mut()
                    .zip(n.frame.luma().data())
                    .for_each(|(r, y)| *r = y - *r);
                let up = obs.adjoint(&r);
                pred.data_mut()
                    .iter_mut()
                    .zip(up.data())
                    .for_each(|(x, u)| *x += u);
                let a = view(&pred);
                set(self, n, &a);
                changed = true;
            }
        }
        if changed {
            self.solve_plane(0, cur, neighbours, prev_idx, Some(luma))
        } else {
            luma
        }
    }

    /// Plane `pi` of the current HR frame, before the post-steps; `start`
    /// replaces the fused initial estimate.
    fn solve_plane(
        &mut self,
        pi: usize,
        cur: &Frame,
        neighbours: &[Neighbour],
        prev_idx: Option<usize>,
        start: Option<Plane>,
    ) -> Plane {
        let p = self.p;
        let s = p.scale;
        let max = cur.format.max_value();
        let grid = p.blur.grid();
        let (phw, phh) = cur.format.plane_sizes(cur.width * s, cur.height * s)[pi];
        let y_cur = &cur.planes[pi];
        let (lw, lh) = (y_cur.width(), y_cur.height());
        if pi > 0 && p.chroma == ChromaMode::Lanczos {
            let mut c = resize_plane(y_cur, s, phw, phh, Method::Lanczos3, grid);
            c.data_mut().iter_mut().for_each(|v| *v = v.clamp(0.0, max));
            return c;
        }
        let obs = self.model(phw, phh, lw, lh);
        let interp_method = if grid == Grid::Dec {
            Method::Bicubic
        } else {
            Method::Lanczos3
        };
        let interp = |pl: &Plane| resize_plane(pl, s, phw, phh, interp_method, grid);
        // A weight plane on the LR grid, upscaled and masked by a warp's validity.
        let hr_weight = |c: &Plane, back: &WarpOp, k: f32| {
            let c = upscale_plain(&resize_conf(c, lw, lh), s, phw, phh, grid);
            let valid = back.valid();
            Plane::from_vec(
                phw,
                phh,
                c.data()
                    .iter()
                    .zip(valid.data())
                    .map(|(a, b)| k * a * b)
                    .collect(),
            )
        };
        let back_warp = |n: &Neighbour| {
            let from_cur = resize_flow(&n.from_cur, lw, lh);
            WarpOp::new(&upscale_flow(&from_cur, s, grid, phw, phh), phw, phh)
        };

        // The data term's warps (current HR -> neighbour) and confidences.
        let warps: Vec<WarpOp> = neighbours
            .iter()
            .map(|n| {
                let to_cur = resize_flow(&n.to_cur, lw, lh);
                WarpOp::new(&upscale_flow(&to_cur, s, grid, phw, phh), phw, phh)
            })
            .collect();
        let confs: Vec<Plane> = neighbours
            .iter()
            .map(|n| resize_conf(&n.conf, lw, lh))
            .collect();

        let x0 = match (start, p.fusion) {
            (Some(x), _) => x,
            (None, Some(mode)) => {
                let others: Vec<(Plane, Plane)> = neighbours
                    .iter()
                    .map(|n| {
                        let back = back_warp(n);
                        let c = hr_weight(&n.conf_cur, &back, 1.0);
                        (back.apply(&interp(&n.frame.planes[pi])), c)
                    })
                    .collect();
                fusion::fuse(&interp(y_cur), &others, mode, max, p.fusion_sigma)
            }
            (None, None) => interp(y_cur),
        };

        // Dynamic prior: the previous output warped onto this frame.
        let mut priors = Vec::new();
        if let (Some(prev_hr), Some(n)) = (&self.prev_hr, prev_idx.map(|i| &neighbours[i])) {
            if p.dynamic > 0.0 {
                let back = back_warp(n);
                priors.push(solver::Prior {
                    x: back.apply(&prev_hr.planes[pi]),
                    weight: hr_weight(&n.conf_cur, &back, p.dynamic),
                });
            }
        }
        // Anchor: where no frame constrains a pixel, stay near the
        // single-frame interpolation rather than wherever TV drifts.
        if p.anchor > 0.0 {
            priors.push(solver::Prior {
                x: interp(y_cur),
                weight: Plane::filled(phw, phh, p.anchor),
            });
        }

        let mut frames = vec![solver::Observed {
            y: y_cur,
            warp: None,
            confidence: Plane::filled(lw, lh, 1.0),
        }];
        if p.neighbours {
            for ((n, w), c) in neighbours.iter().zip(&warps).zip(&confs) {
                frames.push(solver::Observed {
                    y: &n.frame.planes[pi],
                    warp: Some(w),
                    confidence: c.clone(),
                });
            }
        }
        let problem = solver::Problem {
            obs: &obs,
            frames,
            priors,
        };
        problem.solve(x0, &scaled(p.solver, max))
    }
}

/// Solver settings (given for 8-bit codes) for a depth whose peak is `max`.
fn scaled(s: Settings, max: f32) -> Settings {
    let k = max / 255.0;
    // Data and prior terms are quadratic in the codes, TV is linear.
    Settings {
        tv: s.tv * k,
        tv_eps: s.tv_eps * k,
        robust: s.robust * k,
        ..s
    }
}

/// Bilinear upscaling of a weight plane.
fn upscale_plain(c: &Plane, s: usize, w: usize, h: usize, grid: Grid) -> Plane {
    resize_plane(c, s, w, h, Method::Bilinear, grid)
}
