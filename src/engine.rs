//! The super-resolution engine: a push/pop/flush state machine that turns
//! low-resolution frames into upscaled ones, one out per frame in, in order.
//!
//! It knows nothing of threads or files: [`crate::pipeline`] drives it from
//! a thread, tests drive it directly. Frames go through the [`Window`]; each
//! [`Triple`] is handed to a [`Reconstruct`] strategy, which may keep state
//! between frames (the previous HR output, for dynamic SR).

use crate::error::Result;
use crate::flow::{Solver, dis, variational};
use crate::frame::Frame;
use crate::interp::{self, Grid, Method};
use crate::observe::Blur;
use crate::reconstruct::{ChromaMode, Fusion, MultiFrame, Params, Settings};
use crate::window::{Pop, Repeats, Triple, Window};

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

/// Which flow solver a preset or the user picks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlowChoice {
    Variational,
    Dis,
}

/// Overrides of single knobs of a preset; `None` keeps the preset's value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tuning {
    pub flow: Option<FlowChoice>,
    /// `Some(None)` disables fusion (start from the interpolated frame).
    pub fusion: Option<Option<Fusion>>,
    pub outer: Option<usize>,
    pub cg: Option<usize>,
    pub tv: Option<f32>,
    pub robust: Option<f32>,
    pub dynamic: Option<f32>,
    pub neighbours: Option<bool>,
    pub chroma: Option<ChromaMode>,
    /// `Some(None)` turns deblurring off.
    pub deblur: Option<Option<f32>>,
    pub denoise: Option<Option<usize>>,
    /// Re-registration passes of the next frame (0 turns re-registration off).
    pub register: Option<usize>,
    pub anchor: Option<f32>,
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

    /// The multi-frame parameters of the preset, with the overrides applied.
    ///
    /// All presets use DIS flow: on the shared clips (x2 `bi`, 10 frames)
    /// it matched or beat the variational solver in the reconstruction
    /// (vtest: 32.67 against 32.22 dB; its pedestrians are small, and the
    /// variational solver's median filtering and smoothness blur their
    /// motion) at a third of the time. `quality` refines each DIS level
    /// longer and solves longer; `--flow variational` is one flag away.
    pub fn params(&self) -> Params {
        let (mut outer, mut cg, mut refine) = match self.preset {
            Preset::Fast => (2, 4, 2),
            Preset::Balanced => (3, 5, 2),
            Preset::Quality => (4, 8, 4),
        };
        // (tv, anchor, dynamic, robust, re-registration passes of the next frame)
        let (mut tv, mut anchor, mut dynamic, mut robust, mut register) = (0.5, 0.0, 0.05, 6.0, 0);
        if self.blur == Blur::None {
            // Without blur the current frame pins its own samples exactly and
            // longer solves only fit the neighbours' misregistration (dec,
            // x2: quality's 4x8 lost 0.4 dB to fast's 2x4 on the shared clips),
            // and so did longer flow refinement (4 warps: -0.15 dB).
            (outer, cg, refine) = (outer.min(2), cg.min(4), refine.min(2));
            // The LR frames alias, so their flow is biased: re-registration
            // from HR estimates measured +0.34 dB (dec x2, fast, first 30
            // frames of each shared clip, mean; +0.96 on carphone). With
            // better motion a stronger dynamic prior pays (0.05 -> 0.25), less
            // TV and a light anchor to bicubic keep static regions near
            // bicubic's level (vtest), and a wider robust scale keeps more of
            // the neighbours: these four together +0.15 dB. Passes of the
            // next frame: 3 measured +0.02 dB over 1.
            (tv, anchor, dynamic, robust) = (0.1, 0.03, 0.25, 12.0);
            register = match self.preset {
                Preset::Fast => 1,
                Preset::Balanced => 2,
                Preset::Quality => 3,
            };
        }
        let t = &self.tuning;
        let flow = match t.flow.unwrap_or(FlowChoice::Dis) {
            FlowChoice::Variational => Solver::Variational(variational::Params::default()),
            FlowChoice::Dis => Solver::Dis(dis::Params {
                refine_outer: refine,
                ..dis::Params::default()
            }),
        };
        Params {
            scale: self.scale,
            blur: self.blur,
            flow,
            fusion: t.fusion.unwrap_or(Some(Fusion::Robust)),
            solver: Settings {
                outer: t.outer.unwrap_or(outer),
                cg: t.cg.unwrap_or(cg),
                tv: t.tv.unwrap_or(tv),
                tv_eps: 1.0,
                robust: t.robust.unwrap_or(robust),
            },
            neighbours: t.neighbours.unwrap_or(true),
            dynamic: t.dynamic.unwrap_or(dynamic),
            fb_sigma: 0.5,
            cut: 0.2,
            // Motion-compensated chroma measured better (carphone, bi x2,
            // balanced: U +0.19, V +0.65 dB over Lanczos) at about 1.5x the
            // time, so the quality preset pays for it.
            chroma: t.chroma.unwrap_or(if self.preset == Preset::Quality {
                ChromaMode::Motion
            } else {
                ChromaMode::Lanczos
            }),
            deblur: t.deblur.unwrap_or(None),
            denoise: t.denoise.unwrap_or(None),
            register: Some(t.register.unwrap_or(register)).filter(|&n| n > 0),
            anchor: t.anchor.unwrap_or(anchor),
        }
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
