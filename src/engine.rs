//! The super-resolution engine: a push/pop/flush state machine that turns
//! low-resolution frames into upscaled ones, one out per frame in, in order.
//!
//! It knows nothing of threads or files: [`crate::pipeline`] drives it from
//! a thread, tests drive it directly. Frames go through the [`Window`]; each
//! [`Triple`] is handed to a [`Reconstruct`] strategy, which may keep state
//! between frames (the previous HR output, for dynamic SR).

use crate::error::Result;
use crate::frame::Frame;
use crate::interp::{self, Grid, Method};
use crate::observe::Blur;
use crate::window::{Pop, Triple, Window};

/// How the current HR frame is made from its window.
pub trait Reconstruct: Send {
    /// The upscaled version of `w.cur`, carrying `w.cur.meta`.
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame>;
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
}

/// Quality/speed trade-off chosen on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Fast,
    Balanced,
    Quality,
}

/// What to build an engine from.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    pub scale: usize,
    pub preset: Preset,
    /// Forces single-frame interpolation with this method.
    pub interp: Option<Method>,
    /// The observation model the input was made with.
    pub blur: Blur,
}

impl Config {
    /// Defaults for `scale`: balanced preset, bicubic observation model.
    pub fn new(scale: usize) -> Self {
        Config {
            scale,
            preset: Preset::Balanced,
            interp: None,
            blur: Blur::Bicubic,
        }
    }
}

impl Config {
    /// The reconstruction strategy this configuration names. Until the
    /// multi-frame core lands, every preset interpolates with Lanczos-3.
    pub fn strategy(&self) -> Result<Box<dyn Reconstruct>> {
        interp::check_scale(self.scale)?;
        let method = self.interp.unwrap_or(match self.preset {
            Preset::Fast | Preset::Balanced | Preset::Quality => Method::Lanczos3,
        });
        Ok(Box::new(SingleFrame {
            scale: self.scale,
            method,
            grid: self.blur.grid(),
        }))
    }
}

/// The engine: window plus strategy.
pub struct Engine {
    window: Window,
    strategy: Box<dyn Reconstruct>,
}

impl Engine {
    pub fn new(strategy: Box<dyn Reconstruct>) -> Self {
        Engine {
            window: Window::new(),
            strategy,
        }
    }

    /// Adds the next input frame. Pop until `NotYet` before pushing again.
    pub fn push(&mut self, frame: Frame) -> Result<()> {
        self.window.push(frame)
    }

    /// Marks the end of the input.
    pub fn flush(&mut self) {
        self.window.flush();
    }

    /// The next output frame, if its window is complete.
    pub fn pop(&mut self) -> Result<Pop<Frame>> {
        Ok(match self.window.pop() {
            Pop::Ready(t) => Pop::Ready(self.strategy.reconstruct(&t)?),
            Pop::NotYet => Pop::NotYet,
            Pop::Done => Pop::Done,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};

    #[test]
    fn engine_upscales_every_frame_in_order() {
        let cfg = Config::new(2);
        let mut e = Engine::new(cfg.strategy().unwrap());
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut out = Vec::new();
        for i in 0..5 {
            let mut f = Frame::new(
                fmt,
                3,
                3,
                FrameMeta {
                    index: i,
                    pts: Some(100 + i as i64),
                },
            );
            f.planes[0].data_mut().fill(i as f32);
            e.push(f).unwrap();
            while let Pop::Ready(f) = e.pop().unwrap() {
                out.push(f);
            }
        }
        e.flush();
        loop {
            match e.pop().unwrap() {
                Pop::Ready(f) => out.push(f),
                Pop::Done => break,
                Pop::NotYet => panic!("flushed engine said NotYet"),
            }
        }
        assert_eq!(out.len(), 5);
        for (i, f) in out.iter().enumerate() {
            assert_eq!(f.meta.index, i as u64);
            assert_eq!(f.meta.pts, Some(100 + i as i64));
            assert_eq!((f.width, f.height), (6, 6));
            assert!((f.planes[0].get(3, 3) - i as f32).abs() < 1e-4);
        }
    }

    #[test]
    fn bad_scale_is_refused() {
        let cfg = Config {
            preset: Preset::Fast,
            ..Config::new(1)
        };
        assert!(cfg.strategy().is_err());
    }
}
