//! The reconstruction strategy: how the current HR frame is made from its
//! window. [`crate::engine::Engine`] drives one; [`SingleFrame`] (here) and
//! [`crate::reconstruct::MultiFrame`] are the two flowsr has. The trait has
//! its own module so that the engine and the reconstruction each depend on
//! it and not on each other.

use std::time::Duration;

use crate::error::Result;
use crate::frame::{Frame, Packed};
use crate::interp::{self, Grid, Method};
use crate::window::Triple;

/// Every sample of `p` clamped to the code range `[0, max]`, in parallel:
/// each strategy's last step on its output planes.
pub(crate) fn clamp_codes(p: &mut crate::frame::Plane, max: f32) {
    use rayon::prelude::*;
    p.data_mut()
        .par_chunks_mut(1 << 14)
        .for_each(|c| c.iter_mut().for_each(|v| *v = v.clamp(0.0, max)));
}

/// How the current HR frame is made from its window.
pub trait Reconstruct: Send {
    /// The upscaled version of `w.cur`, carrying `w.cur.meta`.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame>;

    /// The upscaling factor.
    fn scale(&self) -> usize;

    /// Time spent so far in each stage, summed over the frames (for
    /// `flowsr bench`); a strategy without stages counts it all as
    /// reconstruction.
    fn stage_times(&self) -> StageTimes;

    /// Takes back an output frame the caller is done with (written, say),
    /// whose memory later outputs may reuse; by default it is dropped.
    fn recycle(&mut self, frame: Frame) {
        drop(frame);
    }

    /// True if the strategy uses [`Triple::ahead`] (the engine's window
    /// then waits for it: one frame more of latency and memory).
    fn looks_ahead(&self) -> bool {
        false
    }

    /// How many consecutive windows the strategy makes at once
    /// ([`Reconstruct::reconstruct_all`]). More than one suits a strategy
    /// whose output depends on its window alone (no state from frame to
    /// frame): two frames at once keep both cores busy where one frame's
    /// parallel loops wait for their slowest part. The engine then holds
    /// windows back until it has this many (or the input ends): that many
    /// frames less one of latency and memory.
    fn batch(&self) -> usize {
        1
    }

    /// The outputs of consecutive windows `ws` (at most
    /// [`Reconstruct::batch`] of them), in order; by default one after the
    /// other. Each is what [`Reconstruct::reconstruct`] gives for its
    /// window.
    fn reconstruct_all(&mut self, ws: &[Triple]) -> Vec<Result<Frame>> {
        ws.iter().map(|w| self.reconstruct(w)).collect()
    }

    /// True if [`Reconstruct::reconstruct_packed`] is the strategy's own
    /// path, making the codes without the output's `f32` frame (for a
    /// sink that writes codes, [`crate::io::Sink::takes_packed`], it is
    /// then the faster way). Such a strategy makes one window at a time.
    fn makes_packed(&self) -> bool {
        false
    }

    /// The output of `w` as the codes of its format: by default the frame
    /// [`Reconstruct::reconstruct`] makes, packed.
    fn reconstruct_packed(&mut self, w: &Triple) -> Result<Packed> {
        let frame = self.reconstruct(w)?;
        let packed = Packed::pack(&frame);
        self.recycle(frame);
        Ok(packed)
    }

    /// [`Reconstruct::recycle`] for a packed output.
    fn recycle_packed(&mut self, frame: Packed) {
        drop(frame);
    }
}

/// Two frames at once for a strategy without state between frames (see
/// [`Reconstruct::batch`]).
pub const INDEPENDENT_BATCH: usize = 2;

/// Wall time a strategy spent in each of its stages, summed over frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Motion: flows between the frames and their confidences.
    pub flow: Duration,
    /// Building and solving the HR planes (all the rest).
    pub reconstruct: Duration,
    /// The post-steps (deblurring, denoising, clamping).
    pub post: Duration,
}

/// Single-frame interpolation of the current frame; neighbours unused.
/// One frame at a time ([`Reconstruct::batch`] 1): these passes are bound
/// by memory, and two frames at once measured slower (300 frames of
/// 768x576 at x2, `--interp lanczos`, file to file, eight interleaved
/// runs: 1.185 s median against 1.005 s one at a time).
#[derive(Clone, Debug)]
pub struct SingleFrame {
    pub scale: usize,
    pub method: Method,
    pub grid: Grid,
    time: Duration,
    /// An output given back, to make the next one in.
    spare: Option<Frame>,
    /// A packed output given back.
    spare_packed: Option<Packed>,
}

impl SingleFrame {
    pub fn new(scale: usize, method: Method, grid: Grid) -> Self {
        SingleFrame {
            scale,
            method,
            grid,
            time: Duration::ZERO,
            spare: None,
            spare_packed: None,
        }
    }
}

impl SingleFrame {
    /// `make`'s output, its time counted.
    fn timed<T>(&mut self, make: impl FnOnce(&mut Self) -> T) -> T {
        let t = std::time::Instant::now();
        let out = make(self);
        self.time += t.elapsed();
        out
    }
}

impl Reconstruct for SingleFrame {
    /// The separable methods' frame is their packed output's codes (the
    /// fixed-point passes at 8 bits: [`interp::upscale_frame_packed`]), so
    /// what is scored is what is written.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        if self.makes_packed() {
            let packed = self.reconstruct_packed(w)?;
            let frame = packed.unpack_in(self.spare.take());
            self.recycle_packed(packed);
            return Ok(frame);
        }
        Ok(self.timed(|s| {
            let spare = s.spare.take();
            interp::upscale_frame_in(&w.cur, s.scale, s.method, s.grid, spare)
        }))
    }

    fn scale(&self) -> usize {
        self.scale
    }

    /// Keeps the frame to make the next output in.
    fn recycle(&mut self, frame: Frame) {
        self.spare = Some(frame);
    }

    fn stage_times(&self) -> StageTimes {
        StageTimes {
            reconstruct: self.time,
            ..StageTimes::default()
        }
    }

    /// The separable methods pack each output row as it is made (NEDI
    /// makes its frame and packs it).
    fn makes_packed(&self) -> bool {
        self.method != Method::Nedi
    }

    fn reconstruct_packed(&mut self, w: &Triple) -> Result<Packed> {
        Ok(self.timed(|s| {
            let spare = s.spare_packed.take();
            interp::upscale_frame_packed(&w.cur, s.scale, s.method, s.grid, spare)
        }))
    }

    fn recycle_packed(&mut self, frame: Packed) {
        self.spare_packed = Some(frame);
    }
}
