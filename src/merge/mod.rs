//! The real-time tier (`--preset realtime`): multi-frame SR in one pass,
//! no iterative solve.
//!
//! For each frame, after Wronski et al., "Handheld Multi-Frame
//! Super-Resolution" (SIGGRAPH 2019), reduced to a three-frame window:
//! 1. motion: DIS flow at a fast operating point between the current
//!    frame and each neighbour, both directions (the pair towards the next
//!    frame is measured ahead, beside the previous frame's merge, and kept
//!    for the next step), with the forward-backward/photometric
//!    confidence; a neighbour whose mean confidence collapses is a scene
//!    cut (dropped, and the dynamic prior reset);
//! 2. a base estimate: the current frame interpolated on the model's grid
//!    (Lanczos-3 centred, bicubic on the decimation grid);
//! 3. the merge ([`regress`]): every LR sample of the three frames,
//!    compared with the base where the flow puts it on the HR grid, and
//!    the previous merged frame warped onto this one (dynamic SR), enter one
//!    normalised kernel regression of corrections to the base, with
//!    footprints shaped by the current frame's local structure
//!    ([`shape`]) and weighted by the flow confidence;
//! 4. one correction ([`restore`]): a fixed Wiener restoration filter of
//!    the model's blur (none under decimation), de-ringed under the
//!    bicubic model (clamped to the merged plane's 3 x 3 range).
//!
//! Chroma is Lanczos-3 on the model's grid. The state kept between frames
//! is the previous merged luma and the flows of the next pair.

pub mod regress;
pub mod restore;
pub mod shape;

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

use crate::error::Result;
use crate::flow::{self, Flow, Solver, consistency, dis};
use crate::frame::{Frame, Plane};
use crate::interp::{Grid, Method, resize_plane};
use crate::observe::{Blur, psf};
use crate::strategy::{Reconstruct, StageTimes};
use crate::window::Triple;
use regress::{Geometry, Merger, Prior, Source};
use restore::Restore;
use shape::{ShapeParams, Shapes};

/// Everything the real-time strategy can be told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub scale: usize,
    pub blur: Blur,
    pub flow: dis::Params,
    pub shape: ShapeParams,
    /// The merge's weight floor: how strongly a pixel stays at the base
    /// against the samples near it.
    pub floor: f32,
    /// Use the previous and next frames' samples.
    pub neighbours: bool,
    /// Weight of the dynamic prior (0 turns it off).
    pub dynamic: f32,
    /// Forward-backward tolerance (LR pixels) of the flow confidence.
    pub fb_sigma: f32,
    /// Photometric tolerance (unit range) of the flow confidence.
    pub photo_sigma: f32,
    /// A neighbour whose mean confidence falls below this is a scene cut.
    pub cut: f32,
    /// Taps each side of the restoration filter.
    pub restore_radius: usize,
    /// Its noise-to-signal ratio.
    pub restore_k: f32,
    /// Clamp the restored pixels to the merged plane's local range
    /// ([`restore`]).
    pub dering: bool,
}

/// The measured motion between consecutive frames `a` and `b`: the flows
/// both ways and each one's confidence on its own grid. The link towards
/// the next frame is this frame's link from its previous one next time.
struct Link {
    a: Arc<Frame>,
    b: Arc<Frame>,
    ab: Flow,
    ba: Flow,
    conf_ab: Plane,
    conf_ba: Plane,
}

/// A neighbour as the merge sees it.
struct Motion<'a> {
    frame: &'a Arc<Frame>,
    /// Neighbour -> current, on the neighbour's grid, and its confidence.
    to_cur: &'a Flow,
    conf: &'a Plane,
    /// Current -> neighbour, on the current grid, and its confidence.
    from_cur: &'a Flow,
    conf_cur: &'a Plane,
}

/// Frames a, b and the flows a -> b, b -> a.
type Pair = (Arc<Frame>, Arc<Frame>, Flow, Flow);

/// The state kept between frames.
pub struct Realtime {
    p: Params,
    /// The link (current, next) of this frame: the next frame's link from
    /// its previous one.
    next_link: Option<Link>,
    /// The flows after it, measured ahead beside this frame's merge.
    ahead_pair: Option<Pair>,
    /// The DIS analysis of that pair's second frame, the first frame of
    /// the pair measured ahead next time.
    ahead_analysis: Option<(Arc<Frame>, dis::Analysis)>,
    /// The previous merged luma (before restoration).
    prev_z: Option<Plane>,
    /// The plane before it, whose memory the next merge writes into (a
    /// video's frames have one size: no fresh plane per frame).
    spare_z: Option<Plane>,
    restore: Restore,
    merger: Merger,
    /// The current frame's footprints, their memory kept.
    shapes: Shapes,
    times: StageTimes,
}

impl Realtime {
    pub fn new(p: Params) -> Self {
        let taps =
            restore::inverse_taps(&psf(p.blur, p.scale), p.restore_radius, p.restore_k as f64);
        Realtime {
            p,
            next_link: None,
            ahead_pair: None,
            ahead_analysis: None,
            prev_z: None,
            spare_z: None,
            restore: Restore::new(taps, p.dering),
            merger: Merger::default(),
            shapes: Shapes::default(),
            times: StageTimes::default(),
        }
    }

    fn solver(&self) -> Solver {
        Solver::Dis(self.p.flow)
    }

    /// The link between `a` and `b` (unit-range lumas `au`, `bu`), from
    /// its flows if they were measured ahead.
    fn link(
        &self,
        a: &Arc<Frame>,
        b: &Arc<Frame>,
        au: &Plane,
        bu: &Plane,
        flows: Option<(Flow, Flow)>,
    ) -> Link {
        let (ab, ba) = flows.unwrap_or_else(|| self.solver().pair(au, bu));
        let (fb, ph) = (self.p.fb_sigma, self.p.photo_sigma);
        let (conf_ab, conf_ba) = rayon::join(
            || consistency::confidence_photometric(&ab, &ba, au, bu, fb, ph),
            || consistency::confidence_photometric(&ba, &ab, bu, au, fb, ph),
        );
        Link {
            a: a.clone(),
            b: b.clone(),
            ab,
            ba,
            conf_ab,
            conf_ba,
        }
    }

    /// The neighbour at the far end of a link, or `None` at a scene cut
    /// (its mean confidence towards the current frame collapses).
    fn neighbour<'a>(&self, link: &'a Link, is_prev: bool) -> Option<Motion<'a>> {
        let m = if is_prev {
            Motion {
                frame: &link.a,
                to_cur: &link.ab,
                conf: &link.conf_ab,
                from_cur: &link.ba,
                conf_cur: &link.conf_ba,
            }
        } else {
            Motion {
                frame: &link.b,
                to_cur: &link.ba,
                conf: &link.conf_ba,
                from_cur: &link.ab,
                conf_cur: &link.conf_ab,
            }
        };
        let n = m.conf.data().len().max(1) as f64;
        let mean = m.conf.data().iter().map(|&v| v as f64).sum::<f64>() / n;
        (mean >= self.p.cut as f64).then_some(m)
    }

    fn frame(&mut self, w: &Triple) -> Result<Frame> {
        let t0 = Instant::now();
        let p = self.p;
        let cur = &w.cur;
        let max = cur.format.max_value();
        let cur_unit = flow::unit(cur.luma(), max);

        // 1. Motion: the link from the previous frame (measured last time
        // unless the window looked past a repeat), the link to the next
        // (its flows measured ahead).
        // (The previous frame is needed for its samples or for the prior.)
        let want_prev = p.neighbours || p.dynamic > 0.0;
        let prev_link =
            w.prev
                .as_ref()
                .filter(|_| want_prev)
                .map(|pf| match self.next_link.take() {
                    Some(l) if Arc::ptr_eq(&l.a, pf) && Arc::ptr_eq(&l.b, cur) => l,
                    _ => self.link(pf, cur, &flow::unit(pf.luma(), max), &cur_unit, None),
                });
        let next_link = w.next.as_ref().filter(|_| p.neighbours).map(|nf| {
            let flows = match self.ahead_pair.take() {
                Some((a, b, ab, ba)) if Arc::ptr_eq(&a, cur) && Arc::ptr_eq(&b, nf) => {
                    Some((ab, ba))
                }
                _ => None,
            };
            self.link(cur, nf, &cur_unit, &flow::unit(nf.luma(), max), flows)
        });
        let prev = prev_link.as_ref().and_then(|l| self.neighbour(l, true));
        let next = next_link.as_ref().and_then(|l| self.neighbour(l, false));
        if prev.is_none() {
            self.prev_z = None;
        }
        let t1 = Instant::now();

        // 2. The base.
        let s = p.scale;
        let grid = p.blur.grid();
        let (hw, hh) = (cur.width * s, cur.height * s);
        let method = if grid == Grid::Dec {
            Method::Bicubic
        } else {
            Method::Lanczos3
        };
        let base = resize_plane(cur.luma(), s, hw, hh, method, grid);

        // 3. The merge.
        let g = Geometry { scale: s, grid };
        self.shapes.update(&cur_unit, &p.shape);
        let shapes = &self.shapes;
        let (lw, lh) = (cur.width, cur.height);
        let used: Vec<&Motion> = [&prev, &next]
            .into_iter()
            .flatten()
            .filter(|_| p.neighbours)
            .collect();
        let rs: Vec<Plane> = used
            .iter()
            .map(|m| {
                let mut r = Plane::new(lw, lh);
                regress::residuals(m.frame.luma(), m.to_cur, &base, g, &mut r);
                r
            })
            .collect();
        let sources: Vec<Source> = used
            .iter()
            .zip(&rs)
            .map(|(m, r)| Source {
                residual: r,
                weight: m.conf,
                flow: m.from_cur,
            })
            .collect();
        let prior = match (&self.prev_z, &prev) {
            (Some(z), Some(m)) if p.dynamic > 0.0 => Some(Prior {
                z,
                flow: m.from_cur,
                confidence: m.conf_cur,
                weight: p.dynamic,
            }),
            _ => None,
        };
        let mut z = match self.spare_z.take() {
            Some(z) if (z.width(), z.height()) == (hw, hh) => z,
            _ => Plane::new(hw, hh),
        };
        self.merger
            .run(&base, &sources, prior.as_ref(), shapes, g, p.floor, &mut z);

        // 4. The correction, then chroma.
        let t2 = Instant::now();
        let mut luma = self.restore.apply(&z);
        clamp_codes(&mut luma, max);
        self.spare_z = self.prev_z.replace(z);
        self.next_link = next_link;
        let mut planes = vec![luma];
        let sizes = cur.format.plane_sizes(hw, hh);
        for (pi, &(cw, ch)) in sizes.iter().enumerate().skip(1) {
            let mut c = resize_plane(&cur.planes[pi], s, cw, ch, Method::Lanczos3, grid);
            clamp_codes(&mut c, max);
            planes.push(c);
        }
        let t3 = Instant::now();
        self.times.flow += t1 - t0;
        self.times.reconstruct += t2 - t1;
        self.times.post += t3 - t2;
        Ok(Frame {
            format: cur.format,
            width: hw,
            height: hh,
            planes,
            meta: cur.meta,
        })
    }
}

/// Every sample of `p` clamped to the code range `[0, max]`, in parallel.
fn clamp_codes(p: &mut Plane, max: f32) {
    p.data_mut()
        .par_chunks_mut(1 << 14)
        .for_each(|c| c.iter_mut().for_each(|v| *v = v.clamp(0.0, max)));
}

impl Reconstruct for Realtime {
    fn scale(&self) -> usize {
        self.p.scale
    }

    fn stage_times(&self) -> StageTimes {
        self.times
    }

    fn looks_ahead(&self) -> bool {
        self.p.neighbours
    }

    /// The frame, with the flows of the next pair measured beside it.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let ahead = match (&w.next, &w.ahead) {
            (Some(n), Some(a)) if self.p.neighbours => Some((n.clone(), a.clone())),
            _ => None,
        };
        let fp = self.p.flow;
        let max = w.cur.format.max_value();
        let analysed = self.ahead_analysis.take();
        let (out, ahead) = rayon::join(
            || self.frame(w),
            move || {
                ahead.map(|(a, b)| {
                    let t = Instant::now();
                    let analyse = |f: &Frame| dis::Analysis::new(&flow::unit(f.luma(), max), &fp);
                    let (aa, ab) = match analysed {
                        Some((f, an)) if Arc::ptr_eq(&f, &a) => (an, analyse(&b)),
                        _ => rayon::join(|| analyse(&a), || analyse(&b)),
                    };
                    let (fab, fba) = dis::pair_of(&aa, &ab, &fp);
                    ((a, b.clone(), fab, fba), (b, ab), t.elapsed())
                })
            },
        );
        if let Some((pair, analysis, t)) = ahead {
            self.ahead_pair = Some(pair);
            self.ahead_analysis = Some(analysis);
            self.times.flow += t;
        }
        out
    }
}
