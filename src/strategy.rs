//! The reconstruction strategy: how the current HR frame is made from its
//! window. [`crate::engine::Engine`] drives one; [`SingleFrame`] (here) and
//! [`crate::reconstruct::MultiFrame`] are the two flowsr has. The trait has
//! its own module so that the engine and the reconstruction each depend on
//! it and not on each other.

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
}

/// Single-frame interpolation of the current frame; neighbours unused.
#[derive(Clone, Copy, Debug)]
pub struct SingleFrame {
    pub scale: usize,
    pub method: Method,
    pub grid: Grid,
}

impl Reconstruct for SingleFrame {
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        Ok(interp::upscale_frame(
            &w.cur,
            self.scale,
            self.method,
            self.grid,
        ))
    }

    fn scale(&self) -> usize {
        self.scale
    }
}
