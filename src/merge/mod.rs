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
//! is the previous merged luma and the flows of the next pair, and the
//! memory of every working plane: a video's frames have one size, so once
//! the window is full a frame allocates no plane, its output included when
//! the caller gives written frames back ([`Reconstruct::recycle`]).

pub mod regress;
pub mod restore;
pub mod shape;

use std::sync::Arc;
use std::time::Instant;

use crate::error::Result;
use crate::flow::{self, Flow, Solver, consistency, dis};
use crate::frame::{Frame, Plane};
use crate::interp::{Grid, Method, resize_plane_into, separable};
use crate::observe::{Blur, psf};
use crate::strategy::{Reconstruct, StageTimes, clamp_codes};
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
    m: Measured,
}

/// A link's measurements: planes that go back to [`Buffers::measured`]
/// when the link is done with, for a later link.
#[derive(Default)]
struct Measured {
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

/// Frames a, b and the flows a -> b, b -> a (in a [`Measured`] whose
/// confidences are still to be computed).
type Pair = (Arc<Frame>, Arc<Frame>, Measured);

/// Memory kept from frame to frame: a video's frames have one size, so
/// once the window is full a frame allocates none of its working planes.
#[derive(Default)]
struct Buffers {
    /// The current frame's luma in the unit range, and a neighbour's.
    cur_unit: Plane,
    other_unit: Plane,
    /// The base estimate.
    base: Plane,
    /// The neighbours' residuals.
    residuals: [Plane; 2],
    /// Measurements of links done with.
    measured: Vec<Measured>,
}

/// What the flows measured ahead are made in, moved into that stage and
/// back each frame.
#[derive(Default)]
struct Ahead {
    search: dis::PairSearch,
    /// A unit-range luma, before its analysis.
    unit: Plane,
    /// The analysis done with, whose memory the next frame's takes.
    spare: dis::Analysis,
}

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
    ahead: Ahead,
    /// The previous merged luma (before restoration).
    prev_z: Option<Plane>,
    /// The plane before it, whose memory the next merge writes into.
    spare_z: Option<Plane>,
    restore: Restore,
    merger: Merger,
    /// The current frame's footprints, their memory kept.
    shapes: Shapes,
    buffers: Buffers,
    /// Output frames given back, to make the next ones in.
    spare_out: Vec<Frame>,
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
            ahead: Ahead::default(),
            prev_z: None,
            spare_z: None,
            restore: Restore::new(taps, p.dering),
            merger: Merger::default(),
            shapes: Shapes::default(),
            buffers: Buffers::default(),
            spare_out: Vec::new(),
            times: StageTimes::default(),
        }
    }

    fn solver(&self) -> Solver {
        Solver::Dis(self.p.flow)
    }

    /// The link between `a` and `b` (unit-range lumas `au`, `bu`), from
    /// its flows if they were measured ahead, its planes from `spare`.
    fn link(
        &self,
        (a, b): (&Arc<Frame>, &Arc<Frame>),
        (au, bu): (&Plane, &Plane),
        flows: Option<Measured>,
        spare: &mut Vec<Measured>,
    ) -> Link {
        let mut m = flows.unwrap_or_else(|| {
            let mut m = spare.pop().unwrap_or_default();
            (m.ab, m.ba) = self.solver().pair(au, bu);
            m
        });
        let sigmas = (self.p.fb_sigma, self.p.photo_sigma);
        let Measured {
            ab,
            ba,
            conf_ab,
            conf_ba,
        } = &mut m;
        let (ab, ba) = (&*ab, &*ba);
        rayon::join(
            || consistency::confidence_photometric_into(ab, ba, (au, bu), sigmas, conf_ab),
            || consistency::confidence_photometric_into(ba, ab, (bu, au), sigmas, conf_ba),
        );
        Link {
            a: a.clone(),
            b: b.clone(),
            m,
        }
    }

    /// The neighbour at the far end of a link, or `None` at a scene cut
    /// (its mean confidence towards the current frame collapses).
    fn neighbour<'a>(&self, link: &'a Link, is_prev: bool) -> Option<Motion<'a>> {
        let l = &link.m;
        let m = if is_prev {
            Motion {
                frame: &link.a,
                to_cur: &l.ab,
                conf: &l.conf_ab,
                from_cur: &l.ba,
                conf_cur: &l.conf_ba,
            }
        } else {
            Motion {
                frame: &link.b,
                to_cur: &l.ba,
                conf: &l.conf_ba,
                from_cur: &l.ab,
                conf_cur: &l.conf_ab,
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
        let mut b = std::mem::take(&mut self.buffers);
        flow::unit_into(cur.luma(), max, &mut b.cur_unit);

        // 1. Motion: the link from the previous frame (measured last time
        // unless the window looked past a repeat), the link to the next
        // (its flows measured ahead).
        // (The previous frame is needed for its samples or for the prior.)
        let want_prev = p.neighbours || p.dynamic > 0.0;
        let kept = self.next_link.take();
        let prev_link = match (w.prev.as_ref().filter(|_| want_prev), kept) {
            (Some(pf), Some(l)) if Arc::ptr_eq(&l.a, pf) && Arc::ptr_eq(&l.b, cur) => Some(l),
            (pf, kept) => {
                b.measured.extend(kept.map(|l| l.m));
                pf.map(|pf| {
                    flow::unit_into(pf.luma(), max, &mut b.other_unit);
                    let units = (&b.other_unit, &b.cur_unit);
                    self.link((pf, cur), units, None, &mut b.measured)
                })
            }
        };
        let next_link = w.next.as_ref().filter(|_| p.neighbours).map(|nf| {
            let flows = match self.ahead_pair.take() {
                Some((a, f, m)) if Arc::ptr_eq(&a, cur) && Arc::ptr_eq(&f, nf) => Some(m),
                other => {
                    b.measured.extend(other.map(|(_, _, m)| m));
                    None
                }
            };
            flow::unit_into(nf.luma(), max, &mut b.other_unit);
            let units = (&b.cur_unit, &b.other_unit);
            self.link((cur, nf), units, flows, &mut b.measured)
        });
        let prev = prev_link.as_ref().and_then(|l| self.neighbour(l, true));
        let next = next_link.as_ref().and_then(|l| self.neighbour(l, false));
        if prev.is_none() {
            self.spare_z = self.prev_z.take().or(self.spare_z.take());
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
        resize_plane_into(cur.luma(), s, (hw, hh), method, grid, &mut b.base);

        // 3. The merge.
        let g = Geometry { scale: s, grid };
        self.shapes.update(&b.cur_unit, &p.shape);
        let (lw, lh) = (cur.width, cur.height);
        let used: Vec<&Motion> = [&prev, &next]
            .into_iter()
            .flatten()
            .filter(|_| p.neighbours)
            .collect();
        for (m, r) in used.iter().zip(&mut b.residuals) {
            r.reshape(lw, lh);
            regress::residuals(m.frame.luma(), m.to_cur, &b.base, g, r);
        }
        let sources: Vec<Source> = used
            .iter()
            .zip(&b.residuals)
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
        let mut z = self.spare_z.take().unwrap_or_default();
        z.reshape(hw, hh);
        self.merger.run(
            &b.base,
            &sources,
            prior.as_ref(),
            &self.shapes,
            g,
            p.floor,
            &mut z,
        );

        // 4. The correction, then chroma.
        let t2 = Instant::now();
        let sizes = cur.format.plane_sizes(hw, hh);
        let mut planes = match self.spare_out.pop() {
            Some(f) if f.format == cur.format && (f.width, f.height) == (hw, hh) => f.planes,
            _ => Vec::new(),
        };
        planes.resize_with(sizes.len(), Plane::default);
        self.restore.apply_into(&z, &mut planes[0]);
        clamp_codes(&mut planes[0], max);
        for (pi, &(cw, ch)) in sizes.iter().enumerate().skip(1) {
            let (src, out) = (&cur.planes[pi], &mut planes[pi]);
            let m = Method::Lanczos3;
            separable::resize_into(src, s as f64, (cw, ch), m, grid, Some(max), out);
        }
        self.spare_z = self.prev_z.replace(z);
        b.measured.extend(prev_link.map(|l| l.m));
        self.next_link = next_link;
        // (At most the two links of a window are ever in use.)
        b.measured.truncate(2);
        self.buffers = b;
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

/// Output frames kept for reuse: the writer may hand back a few at once
/// after a slow write, and the next outputs take them one by one.
const SPARE_OUTPUTS: usize = 2;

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

    /// Keeps up to two frames (`SPARE_OUTPUTS`) to make the next outputs in.
    fn recycle(&mut self, frame: Frame) {
        if self.spare_out.len() < SPARE_OUTPUTS {
            self.spare_out.push(frame);
        }
    }

    /// The frame, with the flows of the next pair measured beside it.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let job = match (&w.next, &w.ahead) {
            (Some(n), Some(a)) if self.p.neighbours => Some((
                n.clone(),
                a.clone(),
                self.ahead_analysis.take(),
                std::mem::take(&mut self.ahead),
                self.buffers.measured.pop().unwrap_or_default(),
            )),
            _ => None,
        };
        let fp = self.p.flow;
        let max = w.cur.format.max_value();
        let (out, ahead) = rayon::join(
            || self.frame(w),
            move || {
                job.map(|(a, b, analysed, mut ah, mut m)| {
                    let t = Instant::now();
                    let Ahead {
                        search,
                        unit,
                        spare,
                    } = &mut ah;
                    let aa = match analysed {
                        Some((f, an)) if Arc::ptr_eq(&f, &a) => an,
                        other => {
                            let mut an = other.map(|(_, an)| an).unwrap_or_default();
                            flow::unit_into(a.luma(), max, unit);
                            an.update(unit, &fp);
                            an
                        }
                    };
                    let mut ab = std::mem::take(spare);
                    flow::unit_into(b.luma(), max, unit);
                    ab.update(unit, &fp);
                    dis::pair_into(&aa, &ab, &fp, search, (&mut m.ab, &mut m.ba));
                    *spare = aa;
                    ((a, b.clone(), m), (b, ab), ah, t.elapsed())
                })
            },
        );
        if let Some((pair, analysis, ah, t)) = ahead {
            if let Some((_, _, m)) = self.ahead_pair.replace(pair) {
                self.buffers.measured.push(m);
            }
            self.ahead_analysis = Some(analysis);
            self.ahead = ah;
            self.times.flow += t;
        }
        out
    }
}
