//! The super-resolution engine: a push/pop/flush state machine that turns
//! low-resolution frames into upscaled ones, one out per frame in, in order.
//!
//! It knows nothing of threads or files: [`crate::pipeline`] drives it from
//! a thread, tests drive it directly. Frames go through the [`Window`]; each
//! [`Triple`](crate::window::Triple) is handed to a [`Reconstruct`] strategy, which may keep state
//! between frames (the previous HR output, for dynamic SR).

use crate::error::Result;
use crate::frame::Frame;
use crate::interp::{self, Method};
use crate::observe::Blur;
pub use crate::presets::{FlowChoice, Preset, Tuning};
use crate::reconstruct::{MultiFrame, Params};
pub use crate::strategy::{Reconstruct, SingleFrame};
use crate::window::{Pop, Repeats, Window};

/// What to build an engine from.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    pub scale: usize,
    pub preset: Preset,
    /// Forces single-frame interpolation with this method.
    pub interp: Option<Method>,
    /// The observation model the input was made with.
    pub blur: Blur,
    pub tuning: Tuning,
    /// Which repeated frames the window looks past for the next neighbour;
    /// `None` is [`Repeats::Off`]. Measured on six real clips shown on twos
    /// (x2 `bi`, fast, 16 frames each): looking past near repeats gained on
    /// fast motion (carphone +0.10, realshort +0.05 dB) and lost on slow
    /// motion (castel -0.05, bikes -0.09, vtest -0.02, cube -0.01), where an
    /// identical neighbour reinforces the data term more than a moving one
    /// adds: -0.004 dB in the mean, so it is not the default.
    pub repeats: Option<Repeats>,
}

impl Config {
    /// Defaults for `scale`: balanced preset, bicubic observation model.
    pub fn new(scale: usize) -> Self {
        Config {
            scale,
            preset: Preset::Balanced,
            interp: None,
            blur: Blur::Bicubic,
            tuning: Tuning::default(),
            repeats: None,
        }
    }

    /// The multi-frame parameters of the preset, with the overrides applied
    /// (see [`crate::presets`]).
    pub fn params(&self) -> Params {
        crate::presets::multi_frame(self.scale, self.preset, self.blur, &self.tuning)
    }
}

impl Config {
    /// The reconstruction strategy this configuration names: single-frame
    /// interpolation when a method is forced, else multi-frame SR.
    pub fn strategy(&self) -> Result<Box<dyn Reconstruct>> {
        interp::check_scale(self.scale)?;
        Ok(match self.interp {
            Some(method) => Box::new(SingleFrame {
                scale: self.scale,
                method,
                grid: self.blur.grid(),
            }),
            None => Box::new(MultiFrame::new(self.params())),
        })
    }
}

impl Config {
    /// The engine for this configuration: its [`strategy`](Config::strategy)
    /// behind a window with its repeat rule.
    pub fn engine(&self) -> Result<Engine> {
        let rule = self.repeats.unwrap_or(Repeats::Off);
        Ok(Engine::with_repeats(self.strategy()?, rule))
    }
}

/// The engine: window plus strategy.
pub struct Engine {
    window: Window,
    strategy: Box<dyn Reconstruct>,
}

impl Engine {
    /// An engine whose window takes the next frame as the next neighbour.
    pub fn new(strategy: Box<dyn Reconstruct>) -> Self {
        Self::with_repeats(strategy, Repeats::Off)
    }

    /// An engine whose window looks past repeats by `rule`.
    pub fn with_repeats(strategy: Box<dyn Reconstruct>, rule: Repeats) -> Self {
        Engine {
            window: Window::with_repeats(rule),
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
        let cfg = Config {
            interp: Some(Method::Lanczos3),
            ..Config::new(2)
        };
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
    fn multi_frame_engine_emits_every_frame() {
        let mut e = Engine::new(Config::new(2).strategy().unwrap());
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut n = 0;
        for i in 0..4u64 {
            let mut f = Frame::new(
                fmt,
                24,
                16,
                FrameMeta {
                    index: i,
                    pts: None,
                },
            );
            f.planes[0]
                .data_mut()
                .iter_mut()
                .enumerate()
                .for_each(|(k, v)| *v = ((k * 7 + i as usize) % 50) as f32 + 100.0);
            e.push(f).unwrap();
            while let Pop::Ready(out) = e.pop().unwrap() {
                assert_eq!(out.meta.index, n);
                assert!(
                    out.planes
                        .iter()
                        .all(|p| p.data().iter().all(|v| v.is_finite()))
                );
                n += 1;
            }
        }
        e.flush();
        while let Pop::Ready(out) = e.pop().unwrap() {
            assert_eq!(out.meta.index, n);
            n += 1;
        }
        assert_eq!(n, 4);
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
