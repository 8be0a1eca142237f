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
//!    drops the neighbour and resets the prior;
//! 4. optional Wiener deblurring and median denoising ([`post`]).
//!
//! Chroma is either interpolated (Lanczos) or reconstructed the same way
//! with the luma motion.

pub mod fusion;
pub mod post;
pub mod solver;

use std::collections::HashMap;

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
    /// A neighbour whose mean confidence falls below this is a scene cut.
    pub cut: f32,
    pub chroma: ChromaMode,
    /// Wiener deblurring with this noise-to-signal ratio.
    pub deblur: Option<f32>,
    /// Median denoising with this radius.
    pub denoise: Option<usize>,
}

/// Tolerance of the photometric check in the flow confidence (unit range:
/// about 15 codes at 8 bit, above the aliasing a correct match leaves).
const PHOTO_SIGMA: f32 = 0.06;

/// The state kept between frames.
pub struct MultiFrame {
    p: Params,
    /// (index of frame a, flow a -> a+1, flow a+1 -> a).
    next_pair: Option<(u64, Flow, Flow)>,
    /// The previous HR output.
    prev_hr: Option<Frame>,
    models: HashMap<(usize, usize, usize, usize), Observation>,
}

impl MultiFrame {
    pub fn new(p: Params) -> Self {
        MultiFrame {
            p,
            next_pair: None,
            prev_hr: None,
            models: HashMap::new(),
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
        let solver = self.p.flow;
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
        flow::pyramid::resize_bilinear(c, w, h)
    }
}

fn resize_flow(f: &Flow, w: usize, h: usize) -> Flow {
    if (f.width(), f.height()) == (w, h) {
        f.clone()
    } else {
        f.resized(w, h)
    }
}

impl crate::engine::Reconstruct for MultiFrame {
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let cur = &w.cur;
        let p = self.p;
        let s = p.scale;
        let max = cur.format.max_value();
        let grid = p.blur.grid();
        let unit = |f: &Frame| flow::unit(f.luma(), max);
        let cur_unit = unit(cur);
        let prev_unit = w.prev.as_deref().map(unit);

        // 1. Motion towards each neighbour.
        let mut neighbours = Vec::new();
        let prev_pair = match (&w.prev, self.next_pair.take()) {
            (Some(prev), Some((idx, a_to_b, b_to_a))) if idx == prev.meta.index => {
                Some((a_to_b, b_to_a))
            }
            (Some(_), _) if p.neighbours || p.dynamic > 0.0 => {
                prev_unit.as_ref().map(|pu| self.flow_pair(pu, &cur_unit))
            }
            _ => None,
        };
        let conf_pair = |a: &Plane, b: &Plane, a_to_b: &Flow, b_to_a: &Flow| {
            (
                consistency::confidence_photometric(a_to_b, b_to_a, a, b, p.fb_sigma, PHOTO_SIGMA),
                consistency::confidence_photometric(b_to_a, a_to_b, b, a, p.fb_sigma, PHOTO_SIGMA),
            )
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
                self.next_pair = Some((cur.meta.index, from_cur.clone(), to_cur.clone()));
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
        let prev_nb = neighbours.iter().find(|n| n.is_prev);

        // 2-4. Each plane.
        let (hw, hh) = (cur.width * s, cur.height * s);
        let sizes = cur.format.plane_sizes(hw, hh);
        let mut planes = Vec::with_capacity(cur.planes.len());
        for (pi, (phw, phh)) in sizes.into_iter().enumerate() {
            let y_cur = &cur.planes[pi];
            let (lw, lh) = (y_cur.width(), y_cur.height());
            if pi > 0 && p.chroma == ChromaMode::Lanczos {
                let mut c = resize_plane(y_cur, s, phw, phh, Method::Lanczos3, grid);
                c.data_mut().iter_mut().for_each(|v| *v = v.clamp(0.0, max));
                planes.push(c);
                continue;
            }
            let obs = self.model(phw, phh, lw, lh);
            let interp_method = if grid == Grid::Dec {
                Method::Bicubic
            } else {
                Method::Lanczos3
            };
            let interp = |pl: &Plane| resize_plane(pl, s, phw, phh, interp_method, grid);
            let x_cur = interp(y_cur);

            // Per-neighbour operators on this plane's grids.
            struct PlaneNb {
                warp: WarpOp,
                conf: Plane,
                est: Option<(Plane, Plane)>,
            }
            let mut nbs = Vec::new();
            for n in &neighbours {
                let to_cur = resize_flow(&n.to_cur, lw, lh);
                let hr_to_cur = upscale_flow(&to_cur, s, grid, phw, phh);
                let warp = WarpOp::new(&hr_to_cur, phw, phh);
                let conf = resize_conf(&n.conf, lw, lh);
                let est = p.fusion.map(|_| {
                    let from_cur = resize_flow(&n.from_cur, lw, lh);
                    let hr_from_cur = upscale_flow(&from_cur, s, grid, phw, phh);
                    let back = WarpOp::new(&hr_from_cur, phw, phh);
                    let c = resize_conf(&n.conf_cur, lw, lh);
                    let c_hr = upscale_plain(&c, s, phw, phh, grid);
                    let valid = back.valid();
                    let c_hr = Plane::from_vec(
                        phw,
                        phh,
                        c_hr.data()
                            .iter()
                            .zip(valid.data())
                            .map(|(a, b)| a * b)
                            .collect(),
                    );
                    (back.apply(&interp(&n.frame.planes[pi])), c_hr)
                });
                nbs.push(PlaneNb { warp, conf, est });
            }

            let x0 = match p.fusion {
                Some(mode) => {
                    let others: Vec<(Plane, Plane)> =
                        nbs.iter_mut().filter_map(|n| n.est.take()).collect();
                    fusion::fuse(&x_cur, &others, mode, max)
                }
                None => x_cur,
            };

            // Dynamic prior: the previous output warped onto this frame.
            let prior = match (&self.prev_hr, prev_nb) {
                (Some(prev_hr), Some(n)) if p.dynamic > 0.0 => {
                    let from_cur = resize_flow(&n.from_cur, lw, lh);
                    let hr = upscale_flow(&from_cur, s, grid, phw, phh);
                    let back = WarpOp::new(&hr, phw, phh);
                    let c = upscale_plain(&resize_conf(&n.conf_cur, lw, lh), s, phw, phh, grid);
                    let valid = back.valid();
                    let weight = Plane::from_vec(
                        phw,
                        phh,
                        c.data()
                            .iter()
                            .zip(valid.data())
                            .map(|(a, b)| p.dynamic * a * b)
                            .collect(),
                    );
                    Some(solver::Prior {
                        x: back.apply(&prev_hr.planes[pi]),
                        weight,
                    })
                }
                _ => None,
            };

            let mut frames = vec![solver::Observed {
                y: y_cur,
                warp: None,
                confidence: Plane::filled(lw, lh, 1.0),
            }];
            if p.neighbours {
                for (n, nb) in neighbours.iter().zip(&nbs) {
                    frames.push(solver::Observed {
                        y: &n.frame.planes[pi],
                        warp: Some(&nb.warp),
                        confidence: nb.conf.clone(),
                    });
                }
            }
            let problem = solver::Problem {
                obs: &obs,
                frames,
                prior,
            };
            let mut x = problem.solve(x0, &scaled(p.solver, max));
            if let Some(k) = p.deblur {
                x = post::wiener_deblur(&x, &post::psf(p.blur, s), k);
            }
            if let Some(r) = p.denoise {
                x = post::median_denoise(&x, r);
            }
            x.data_mut().iter_mut().for_each(|v| *v = v.clamp(0.0, max));
            planes.push(x);
        }
        let out = Frame {
            format: cur.format,
            width: hw,
            height: hh,
            planes,
            meta: cur.meta,
        };
        self.prev_hr = Some(out.clone());
        Ok(out)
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
