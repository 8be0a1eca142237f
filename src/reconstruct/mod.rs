//! Multi-frame reconstruction of the current HR frame from its window.
//!
//! For each frame (the seed report's scheme, made consistent with the
//! observation model):
//! 1. dense flow between the current LR frame and each neighbour, both
//!    directions (the pair towards the next frame is kept for the next
//!    step), and a forward-backward confidence per pixel;
//! 2. an initial HR estimate: the current frame interpolated (or upscaled
//!    by the single-frame learned filters, [`Upscaler::Learned`]), fused with
//!    the neighbours upscaled the same way and warped onto it ([`fusion`]);
//! 3. reconstruction ([`solver`]): consistency with all three LR frames
//!    under the observation model, weighted by confidence and a robust
//!    residual weight, a total-variation prior, and the dynamic-SR prior —
//!    the previous HR output warped onto the current frame, weighted by its
//!    flow's confidence; a scene cut (the neighbour's confidence collapses)
//!    drops the neighbour and resets the prior; the prior and each
//!    neighbour are trusted only where they predict the current frame's own
//!    samples ([`SampleCheck`]); optionally an anchor to the single-frame
//!    interpolation;
//! 4. optionally (on by default without blur, where LR frames alias),
//!    re-registration: the flows are measured again between antialiased
//!    views of HR estimates (the previous output, the current estimate, a
//!    prediction of the next frame) and the luma is solved again;
//! 5. optional Wiener deblurring and median denoising ([`post`]).
//!
//! Chroma is either interpolated (Lanczos) or reconstructed the same way
//! with the luma motion.
//!
//! Files by job: this one holds the parameters, the state kept between
//! frames and the per-frame order of the steps; `motion.rs` steps 1 and 4
//! (flows, confidences, scene cuts, re-registration); `assembly.rs` steps 2
//! and 3 for one plane (building and solving its problem); `check.rs` the
//! check of the prior and the neighbours against the current frame;
//! `reuse.rs` the pictures and warps one frame's solve keeps for the
//! next's; [`solver`] the IRLS-CG solve itself; [`fusion`] and [`post`]
//! their steps.

mod assembly;
mod check;
pub mod fusion;
mod motion;
pub mod post;
mod reuse;
pub mod solver;

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::flow::{self, Flow, PairBuffers, Solver};
use crate::frame::Frame;
use crate::learned::{Filters, Stage, shipped};
use crate::observe::{Blur, Observation};
use crate::strategy::StageTimes;
use crate::window::Triple;

pub use check::{SampleCheck, Samples};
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

/// What the luma's single-frame pictures (the initial estimate's base,
/// each neighbour's picture on the current grid, the anchor) are made by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Upscaler {
    /// Lanczos-3 on the model's grid (bicubic on the decimation grid).
    Interp,
    /// The built-in single-frame learned filters for the scale and model
    /// (`--interp learned`); where there are none, as [`Upscaler::Interp`]
    /// (`Config::validate` refuses to ask for them there).
    Learned,
}

/// Everything the multi-frame strategy can be told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    pub scale: usize,
    pub blur: Blur,
    pub flow: Solver,
    /// Initial-estimate fusion; `None` starts from the interpolated frame.
    pub fusion: Option<Fusion>,
    /// What the single-frame pictures are made by.
    pub upscaler: Upscaler,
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
    /// The luma solve before re-registration: outer iterations and CG
    /// steps (the solve after it has [`Self::solver`]'s).
    pub register_start: (usize, usize),
    /// Weight of the anchor to the single-frame interpolation (0: off).
    pub anchor: f32,
    /// The check of the dynamic prior against the current frame's own
    /// samples ([`SampleCheck`]); `None` trusts it wherever its flow is
    /// confident.
    pub prior_check: Option<SampleCheck>,
    /// The same check of each neighbour's picture (its interpolation warped
    /// onto the current frame), applied to its data and fusion weights.
    pub neighbour_check: Option<SampleCheck>,
}

/// The state kept between frames.
pub struct MultiFrame {
    p: Params,
    /// (frame a, its next neighbour b, flow a -> b, flow b -> a): the
    /// previous pair of the following frame when that frame is b.
    next_pair: Option<(Arc<Frame>, Arc<Frame>, Flow, Flow)>,
    /// The same for the pair after it, measured while the previous frame
    /// was reconstructed: this frame's pair towards its next neighbour.
    ahead_pair: Option<(Arc<Frame>, Arc<Frame>, Flow, Flow)>,
    /// The flow solver's buffers for the pair measured ahead, and for the
    /// pairs measured in order (a frame's own, after a repeat or a cut,
    /// and re-registration's).
    ahead_buffers: PairBuffers,
    buffers: RefCell<PairBuffers>,
    /// The solver's buffers, per plane (luma, then chroma): kept from
    /// frame to frame, so the solves do not allocate and zero them anew.
    solve_buffers: Vec<solver::Buffers>,
    /// Per plane, the pictures and warps the next frame's solve may ask
    /// for again ([`reuse`]).
    reuse: Vec<reuse::Reuse>,
    /// The previous HR output.
    prev_hr: Option<Frame>,
    /// The filters of [`Upscaler::Learned`], if asked for and built in.
    learned: Option<Arc<Filters>>,
    models: HashMap<(usize, usize, usize, usize), Observation>,
    /// The antialiasing model of re-registration's views, per HR size.
    views: HashMap<(usize, usize), Observation>,
    /// Time in each stage so far; motion is timed where it is measured
    /// (from `&self` methods, hence the cell).
    flow_time: Cell<Duration>,
    times: StageTimes,
}

impl MultiFrame {
    pub fn new(p: Params) -> Self {
        MultiFrame {
            p,
            next_pair: None,
            ahead_pair: None,
            ahead_buffers: PairBuffers::default(),
            buffers: RefCell::default(),
            solve_buffers: Vec::new(),
            reuse: Vec::new(),
            prev_hr: None,
            learned: (p.upscaler == Upscaler::Learned)
                .then(|| shipped::builtin(p.scale, p.blur, Stage::Interp).ok())
                .flatten(),
            models: HashMap::new(),
            views: HashMap::new(),
            flow_time: Cell::new(Duration::ZERO),
            times: StageTimes::default(),
        }
    }

    /// Runs `f`, counting its time as motion.
    fn timed_flow<T>(&self, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        self.flow_time.set(self.flow_time.get() + t.elapsed());
        out
    }

    fn model(&mut self, hw: usize, hh: usize, lw: usize, lh: usize) -> Observation {
        let (s, b) = (self.p.scale, self.p.blur);
        self.models
            .entry((hw, hh, lw, lh))
            .or_insert_with(|| Observation::with_lr_size(hw, hh, lw, lh, s, b))
            .clone()
    }
}

impl crate::strategy::Reconstruct for MultiFrame {
    fn scale(&self) -> usize {
        self.p.scale
    }

    fn stage_times(&self) -> StageTimes {
        StageTimes {
            flow: self.flow_time.get(),
            ..self.times
        }
    }

    fn looks_ahead(&self) -> bool {
        self.p.neighbours
    }

    /// The frame, with the flows of the next pair (the next frame and the
    /// one after it, which the following frame needs and which do not
    /// depend on any HR output) measured beside it.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let start = Instant::now();
        let ahead = match (&w.next, &w.ahead) {
            (Some(n), Some(a)) if self.p.neighbours => Some((n.clone(), a.clone())),
            _ => None,
        };
        let solver = self.p.flow;
        let max = w.cur.format.max_value();
        let mut buffers = std::mem::take(&mut self.ahead_buffers);
        let (out, ahead) = rayon::join(
            || self.reconstruct_frame(w, start),
            || {
                ahead.map(|(a, b)| {
                    let t = Instant::now();
                    let (au, bu) = (flow::unit(a.luma(), max), flow::unit(b.luma(), max));
                    let (ab, ba) = solver.pair_with(&au, &bu, &mut buffers);
                    (a, b, ab, ba, t.elapsed())
                })
            },
        );
        self.ahead_buffers = buffers;
        if let Some((a, b, ab, ba, t)) = ahead {
            self.ahead_pair = Some((a, b, ab, ba));
            self.flow_time.set(self.flow_time.get() + t);
        }
        out
    }
}

impl MultiFrame {
    fn reconstruct_frame(&mut self, w: &Triple, start: Instant) -> Result<Frame> {
        let flow_before = self.flow_time.get();
        let cur = &w.cur;
        let p = self.p;
        let s = p.scale;
        let max = cur.format.max_value();
        let unit = |f: &Frame| flow::unit(f.luma(), max);
        let cur_unit = unit(cur);

        // 1. Motion towards each neighbour.
        let (mut neighbours, prev_idx) = self.motion(w, &cur_unit);

        // 2-4. Luma, re-registered and solved again if asked, then chroma.
        // (Before re-registration the estimate only makes the views it
        // measures, and the start of the solve after it.)
        let first = match p.register {
            Some(_) => Settings {
                outer: p.register_start.0,
                cg: p.register_start.1,
                ..p.solver
            },
            None => p.solver,
        };
        let mut luma = self.solve_plane(0, cur, &neighbours, prev_idx, None, first);
        if let Some(next_passes) = p.register {
            luma = self.reregister(cur, &mut neighbours, prev_idx, luma, next_passes);
        }
        let mut planes = vec![luma];
        for pi in 1..cur.planes.len() {
            planes.push(self.solve_plane(pi, cur, &neighbours, prev_idx, None, p.solver));
        }
        // 5. Post-steps.
        let post_start = Instant::now();
        for x in &mut planes {
            if let Some(k) = p.deblur {
                *x = post::wiener_deblur(x, &post::psf(p.blur, s), k);
            }
            if let Some(r) = p.denoise {
                *x = post::median_denoise(x, r);
            }
            crate::strategy::clamp_codes(x, max);
        }
        let out = Frame {
            format: cur.format,
            width: cur.width * s,
            height: cur.height * s,
            planes,
            meta: cur.meta,
        };
        let post = post_start.elapsed();
        self.prev_hr = Some(out.clone());
        let flow = self.flow_time.get() - flow_before;
        self.times.post += post;
        self.times.reconstruct += start.elapsed().saturating_sub(flow + post);
        Ok(out)
    }
}
