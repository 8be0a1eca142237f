//! Assembly: each plane's reconstruction problem (the data terms of the
//! current frame and its warped neighbours, the initial estimate, the
//! dynamic prior and the anchor) built and solved.

use std::sync::Arc;

use rayon::prelude::*;

use super::check::Samples;
use super::motion::{Neighbour, resize_conf, resize_flow};
use super::reuse::Reuse;
use super::{ChromaMode, MultiFrame, Settings, fusion, solver};
use crate::flow::Flow;
use crate::frame::{Frame, Plane};
use crate::interp::{Grid, Method, resize_plane};
use crate::warp::{WarpOp, upscale_flow};

impl MultiFrame {
    /// Plane `pi` of the current HR frame, before the post-steps, solved
    /// with `settings`; `start` replaces the fused initial estimate.
    pub(super) fn solve_plane(
        &mut self,
        pi: usize,
        cur: &Frame,
        neighbours: &[Neighbour],
        prev_idx: Option<usize>,
        start: Option<Plane>,
        settings: Settings,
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
        // The luma's single-frame pictures: learned filters or interpolation.
        // Each frame's is made once for the three windows it is in, and
        // the pair's HR warps once for the two frames that share it
        // ([`super::reuse`]).
        let filters = self.learned.clone().filter(|_| pi == 0);
        if self.reuse.len() <= pi {
            self.reuse.resize_with(pi + 1, Default::default);
        }
        let mut reuse = std::mem::take(&mut self.reuse[pi]);
        let interp = |reuse: &mut Reuse, pl: &Plane| {
            reuse.picture(pl, (phw, phh), || match &filters {
                Some(f) => f.upscale(pl, max, &mut Vec::new()),
                None => resize_plane(pl, s, phw, phh, interp_method, grid),
            })
        };
        // A weight plane on the LR grid, upscaled and masked by a warp's validity.
        let hr_weight = |c: &Plane, back: &WarpOp, k: f32| {
            let c = upscale_plain(&resize_conf(c, lw, lh), s, phw, phh, grid);
            let valid = back.valid();
            Plane::from_vec(
                phw,
                phh,
                c.data()
                    .par_iter()
                    .zip(valid.data())
                    .map(|(a, b)| k * a * b)
                    .collect(),
            )
        };
        let hr_warp = |flow: &Flow| WarpOp::new(&upscale_flow(flow, s, grid, phw, phh), phw, phh);

        // Each neighbour's flow from the current frame on this plane's LR
        // grid: the data term's, its confidences' and the commuted steps'.
        let to_curs: Vec<_> = neighbours
            .iter()
            .map(|n| resize_flow(&n.to_cur, lw, lh))
            .collect();
        // The data term's warps (current HR -> neighbour) and confidences.
        let warps: Vec<Arc<WarpOp>> = to_curs
            .iter()
            .map(|to_cur| reuse.warp(to_cur, (phw, phh), || hr_warp(to_cur)))
            .collect();
        // The backward warps (neighbour HR -> current), each built once for
        // the fusion, the neighbours' check and the dynamic prior.
        let dynamic = p.dynamic > 0.0 && self.prev_hr.is_some();
        let fuse = start.is_none() && p.fusion.is_some();
        let check = p.neighbour_check.filter(|_| p.neighbours || fuse);
        let pictures = fuse || check.is_some();
        let samples =
            (check.is_some() || (dynamic && p.prior_check.is_some())).then(|| Samples::new(y_cur));
        let backs: Vec<Option<Arc<WarpOp>>> = neighbours
            .iter()
            .enumerate()
            .map(|(i, n)| {
                (pictures || (dynamic && prev_idx == Some(i))).then(|| {
                    let from_cur = resize_flow(&n.from_cur, lw, lh);
                    reuse.warp(&from_cur, (phw, phh), || hr_warp(&from_cur))
                })
            })
            .collect();
        // Each neighbour's picture on the current grid, and how far it
        // predicts the current frame's own samples there.
        let warped: Vec<Option<Plane>> = neighbours
            .iter()
            .zip(&backs)
            .map(|(n, back)| {
                let back = back.as_ref().filter(|_| pictures)?;
                Some(back.apply(&interp(&mut reuse, &n.frame.planes[pi])))
            })
            .collect();
        let trusts: Vec<Option<Plane>> = warped
            .iter()
            .map(|w| Some(check?.trust(&obs, w.as_ref()?, samples.as_ref()?, max / 255.0)))
            .collect();
        // The data term's confidences (on each neighbour's grid), with the
        // trust carried there by its flow.
        let confs: Vec<Plane> = neighbours
            .iter()
            .zip(&trusts)
            .zip(&to_curs)
            .map(|((n, t), to_cur)| {
                let c = resize_conf(&n.conf, lw, lh);
                match t {
                    Some(t) => times(&c, &WarpOp::new(to_cur, lw, lh).apply(t)),
                    None => c,
                }
            })
            .collect();
        // The single-frame interpolation, for the fusion and the anchor.
        let mut cur_interp = (start.is_none() || p.anchor > 0.0).then(|| interp(&mut reuse, y_cur));

        let x0 = match (start, p.fusion) {
            (Some(x), _) => x,
            (None, Some(mode)) => {
                let others: Vec<(Plane, Plane)> = neighbours
                    .iter()
                    .zip(&backs)
                    .zip(warped.into_iter().zip(&trusts))
                    .map(|((n, back), (picture, trust))| {
                        let back = back.as_ref().expect("built for the fusion");
                        let conf = match trust {
                            Some(t) => times(&resize_conf(&n.conf_cur, lw, lh), t),
                            None => n.conf_cur.clone(),
                        };
                        let c = hr_weight(&conf, back, 1.0);
                        (picture.expect("built for the fusion"), c)
                    })
                    .collect();
                let base = cur_interp.as_ref().expect("built without a start");
                fusion::fuse(base, &others, mode, max, p.fusion_sigma)
            }
            (None, None) => Plane::clone(cur_interp.as_ref().expect("built without a start")),
        };

        // Dynamic prior: the previous output warped onto this frame.
        let mut priors = Vec::new();
        if let (Some(prev_hr), Some(i)) = (&self.prev_hr, prev_idx) {
            if p.dynamic > 0.0 {
                let back = backs[i].as_ref().expect("built for the prior");
                let x = back.apply(&prev_hr.planes[pi]);
                let mut weight = hr_weight(&neighbours[i].conf_cur, back, p.dynamic);
                if let (Some(check), Some(samples)) = (p.prior_check, &samples) {
                    let v = check.trust(&obs, &x, samples, max / 255.0);
                    weight = times(&weight, &upscale_plain(&v, s, phw, phh, grid));
                }
                priors.push(solver::Prior { x, weight });
            }
        }
        drop(backs);
        // Anchor: where no frame constrains a pixel, stay near the
        // single-frame interpolation rather than wherever TV drifts.
        if p.anchor > 0.0 {
            priors.push(solver::Prior {
                x: Arc::unwrap_or_clone(cur_interp.take().expect("built for the anchor")),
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
        // The commuted operator's sampling warps: each neighbour's LR
        // samples on the HR grid, moved by its flow in HR pixels (the
        // current frame's are read at `s i` itself).
        let sampled: Vec<WarpOp> = if settings.commute {
            let used = if p.neighbours { &to_curs[..] } else { &[] };
            used.iter()
                .map(|to_cur| {
                    let mut f = to_cur.clone();
                    for c in [&mut f.u, &mut f.v] {
                        c.data_mut().iter_mut().for_each(|v| *v *= s as f32);
                    }
                    WarpOp::sampling(&f, phw, phh, s)
                })
                .collect()
        } else {
            Vec::new()
        };
        let problem = solver::Problem {
            obs: &obs,
            frames,
            priors,
            sampled: if settings.commute {
                std::iter::once(None)
                    .chain(sampled.iter().map(Some))
                    .collect()
            } else {
                Vec::new()
            },
        };
        self.reuse[pi] = reuse;
        if self.solve_buffers.len() <= pi {
            self.solve_buffers.resize_with(pi + 1, Default::default);
        }
        problem.solve_with(x0, &scaled(settings, max), &mut self.solve_buffers[pi])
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

/// `a * b`, elementwise (planes of one size).
fn times(a: &Plane, b: &Plane) -> Plane {
    let mut out = Plane::new(a.width(), a.height());
    solver::product(out.data_mut(), a.data(), b.data());
    out
}

/// Bilinear upscaling of a weight plane.
fn upscale_plain(c: &Plane, s: usize, w: usize, h: usize, grid: Grid) -> Plane {
    resize_plane(c, s, w, h, Method::Bilinear, grid)
}
