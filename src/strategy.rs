//! The reconstruction strategy: how the current HR frame is made from its
//! window. [`crate::engine::Engine`] drives one; [`SingleFrame`] (here) and
//! [`crate::reconstruct::MultiFrame`] are the two flowsr has. The trait has
//! its own module so that the engine and the reconstruction each depend on
//! it and not on each other.

use std::time::Duration;

use crate::error::Result;
use crate::frame::Frame;
use crate::interp::{self, Grid, Method};
use crate::window::Triple;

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

    /// True if the strategy uses [`Triple::ahead`] (the engine's window
    /// then waits for it: one frame more of latency and memory).
    fn looks_ahead(&self) -> bool {
        false
    }
}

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
#[derive(Clone, Copy, Debug)]
pub struct SingleFrame {
    pub scale: usize,
    pub method: Method,
    pub grid: Grid,
    time: Duration,
}

impl SingleFrame {
    pub fn new(scale: usize, method: Method, grid: Grid) -> Self {
        SingleFrame {
            scale,
            method,
            grid,
            time: Duration::ZERO,
        }
    }
}

impl Reconstruct for SingleFrame {
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let t = std::time::Instant::now();
        let out = interp::upscale_frame(&w.cur, self.scale, self.method, self.grid);
        self.time += t.elapsed();
        Ok(out)
    }

    fn scale(&self) -> usize {
        self.scale
    }

    fn stage_times(&self) -> StageTimes {
        StageTimes {
            reconstruct: self.time,
            ..StageTimes::default()
        }
    }
}
