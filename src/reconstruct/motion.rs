//! Motion of the window: flows between the current frame and each
//! neighbour (both directions, the pair towards the next frame kept for the
//! next step), their confidences, scene cuts, and re-registration from HR
//! estimates.

use std::sync::Arc;

use rayon::prelude::*;

use super::{MultiFrame, Params};
use crate::flow::{self, Flow, Solver, consistency};
use crate::frame::{Frame, Plane};
use crate::interp::{Method, resize_plane};
use crate::observe::{Blur, Observation};
use crate::warp::{WarpOp, upscale_flow};
use crate::window::Triple;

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
pub(super) struct Neighbour {
    pub(super) frame: std::sync::Arc<Frame>,
    /// The previous frame (else the next).
    pub(super) is_prev: bool,
    /// Flow neighbour -> current.
    pub(super) to_cur: Flow,
    /// Flow current -> neighbour.
    pub(super) from_cur: Flow,
    /// Confidence of `to_cur` on the neighbour's grid.
    pub(super) conf: Plane,
    /// Confidence of `from_cur` on the current grid.
    pub(super) conf_cur: Plane,
}

pub(super) fn resize_conf(c: &Plane, w: usize, h: usize) -> Plane {
    if (c.width(), c.height()) == (w, h) {
        c.clone()
    } else {
        crate::ops::resample::resize_bilinear(c, w, h)
    }
}

pub(super) fn resize_flow(f: &Flow, w: usize, h: usize) -> Flow {
    if (f.width(), f.height()) == (w, h) {
        f.clone()
    } else {
        f.resized(w, h)
    }
}

impl MultiFrame {
    /// Flows (a -> b, b -> a) between two unit-range luma planes.
    fn flow_pair(&self, a: &Plane, b: &Plane) -> (Flow, Flow) {
        self.flow_pair_with(self.p.flow, a, b)
    }

    fn flow_pair_with(&self, solver: Solver, a: &Plane, b: &Plane) -> (Flow, Flow) {
        self.timed_flow(|| solver.pair_with(a, b, &mut self.buffers.borrow_mut()))
    }

    /// The neighbours of `w.cur` whose motion is trusted (a scene cut drops
    /// the previous one and resets the dynamic prior), and which of them is
    /// the previous frame.
    pub(super) fn motion(
        &mut self,
        w: &Triple,
        cur_unit: &Plane,
    ) -> (Vec<Neighbour>, Option<usize>) {
        let cur = &w.cur;
        let p = self.p;
        let max = cur.format.max_value();
        let unit = |f: &Frame| flow::unit(f.luma(), max);
        let prev_unit = w.prev.as_deref().map(unit);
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
                prev_unit.as_ref().map(|pu| self.flow_pair(pu, cur_unit))
            }
            _ => None,
        };
        let conf_pair = |this: &Self, a: &Plane, b: &Plane, a_to_b: &Flow, b_to_a: &Flow| {
            this.timed_flow(|| confidences(a, b, a_to_b, b_to_a, &p))
        };
        if let (Some(prev), Some(pu), Some((to_cur, from_cur))) = (&w.prev, &prev_unit, prev_pair) {
            let (conf, conf_cur) = conf_pair(self, pu, cur_unit, &to_cur, &from_cur);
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
                // Measured ahead, while the previous frame was reconstructed?
                let (from_cur, to_cur) = match self.ahead_pair.take() {
                    Some((a, b, a_to_b, b_to_a))
                        if Arc::ptr_eq(&a, cur) && Arc::ptr_eq(&b, next) =>
                    {
                        (a_to_b, b_to_a)
                    }
                    _ => self.flow_pair(cur_unit, &next_unit),
                };
                let (a, b) = (cur.clone(), next.clone());
                self.next_pair = Some((a, b, from_cur.clone(), to_cur.clone()));
                let (conf, conf_cur) = conf_pair(self, &next_unit, cur_unit, &to_cur, &from_cur);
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
        (neighbours, prev_idx)
    }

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
    pub(super) fn reregister(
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
            let (conf, conf_cur) = this.timed_flow(|| confidences(a, &b, &to_cur, &from_cur, &p));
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
        for n in neighbours
            .iter_mut()
            .filter(|n| !n.is_prev && next_passes > 0)
        {
            // Where the warped estimate reads outside it, the frame's own
            // picture.
            let fill = resize_plane(n.frame.luma(), s, hw, hh, Method::Bicubic, grid);
            for _ in 0..next_passes {
                let warp = WarpOp::new(&upscale_flow(&n.to_cur, s, grid, hw, hh), hw, hh);
                let valid = warp.valid();
                let warped = warp.apply(&luma);
                let mut pred = Plane::from_vec(
                    hw,
                    hh,
                    warped
                        .data()
                        .par_iter()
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
                    .par_iter_mut()
                    .zip(up.data())
                    .for_each(|(x, u)| *x += u);
                let a = view(&pred);
                set(self, n, &a);
                changed = true;
            }
        }
        if changed {
            self.solve_plane(0, cur, neighbours, prev_idx, Some(luma), p.solver)
        } else {
            luma
        }
    }
}
