//! `--refine learned`: a filter set applied to the luma of a multi-frame
//! strategy's output, as its last step. The set is trained on that
//! strategy's own output paired with the truth (`flowsr train --refine
//! PRESET`), so it learns the blur and artefacts the reconstruction leaves;
//! the keys are hashed on the current LR frame, as for `--interp learned`.
//!
//! The refinement wraps the strategy and touches only what it emits: the
//! strategy's own state (the previous HR frame its dynamic prior reuses)
//! stays unrefined, as it was when the set was trained.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::Filters;
use crate::error::Result;
use crate::frame::Frame;
use crate::strategy::{Reconstruct, StageTimes};
use crate::window::Triple;

/// A strategy whose output's luma is filtered by a refinement set.
pub struct Refined {
    inner: Box<dyn Reconstruct>,
    filters: Arc<Filters>,
    time: Duration,
}

impl Refined {
    /// `inner` refined by `filters` (a set for `inner`'s scale).
    pub fn new(inner: Box<dyn Reconstruct>, filters: Arc<Filters>) -> Self {
        Refined {
            inner,
            filters,
            time: Duration::ZERO,
        }
    }

    /// `frame` (an output of the wrapped strategy for `lr`) refined.
    pub fn refine(&self, mut frame: Frame, lr: &Frame) -> Frame {
        let max = frame.format.max_value();
        frame.planes[0] = self.filters.apply(frame.luma(), lr.luma(), max);
        frame
    }
}

impl Reconstruct for Refined {
    fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
        let out = self.inner.reconstruct(w)?;
        let t = Instant::now();
        let out = self.refine(out, &w.cur);
        self.time += t.elapsed();
        Ok(out)
    }

    fn scale(&self) -> usize {
        self.inner.scale()
    }

    /// The wrapped strategy's stages, the refinement counted as post.
    fn stage_times(&self) -> StageTimes {
        let mut t = self.inner.stage_times();
        t.post += self.time;
        t
    }

    fn looks_ahead(&self) -> bool {
        self.inner.looks_ahead()
    }

    /// Passed on to the wrapped strategy, whose output this refines.
    fn recycle(&mut self, frame: Frame) {
        self.inner.recycle(frame);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::Engine;
    use crate::frame::{Chroma, FrameMeta, PixelFormat, Plane};
    use crate::interp::{Grid, Method};
    use crate::learned::{Layout, Stage};
    use crate::observe::Blur;
    use crate::strategy::SingleFrame;

    /// A refinement set whose every filter is `taps` (3 x 3).
    fn set(taps: [f32; 9]) -> Arc<Filters> {
        let layout = Layout {
            angles: 4,
            strength: vec![0.02],
            coherence: vec![0.5],
            sigma: 1.0,
        };
        let weights = taps.repeat(layout.keys() * 4);
        Arc::new(
            Filters::new(
                2,
                Blur::Bicubic,
                Stage::Refine(None),
                Method::Lanczos3,
                layout,
                3,
                weights,
            )
            .unwrap(),
        )
    }

    fn frames() -> Vec<Result<Frame>> {
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        (0..3)
            .map(|i| {
                let plane = |w: usize, h: usize| {
                    Plane::from_fn(w, h, |x, y| {
                        (128.0 + 90.0 * ((x * 7 + y * 3 + i) as f32 * 0.37).sin()).round()
                    })
                };
                let meta = FrameMeta {
                    index: i as u64,
                    pts: None,
                };
                Ok(Frame::from_planes(
                    fmt,
                    24,
                    16,
                    vec![plane(24, 16), plane(12, 8), plane(12, 8)],
                    meta,
                )
                .unwrap())
            })
            .collect()
    }

    fn run(filters: Option<Arc<Filters>>) -> Vec<Frame> {
        let inner: Box<dyn Reconstruct> =
            Box::new(SingleFrame::new(2, Method::Bicubic, Grid::Centred));
        let strategy = match filters {
            Some(f) => Box::new(Refined::new(inner, f)),
            None => inner,
        };
        Engine::new(strategy)
            .process(frames())
            .collect::<Result<_>>()
            .unwrap()
    }

    #[test]
    fn the_identity_set_changes_nothing() {
        let mut identity = [0.0; 9];
        identity[4] = 1.0;
        assert_eq!(run(Some(set(identity))), run(None));
    }

    #[test]
    fn a_set_filters_the_luma_only_and_clamps() {
        // Every filter doubles the centre: luma is doubled and clamped at
        // 255, chroma is as the strategy made it.
        let mut double = [0.0; 9];
        double[4] = 2.0;
        let (got, plain) = (run(Some(set(double))), run(None));
        for (g, p) in got.iter().zip(&plain) {
            for (a, b) in g.luma().data().iter().zip(p.luma().data()) {
                assert_eq!(*a, (2.0 * b).clamp(0.0, 255.0));
            }
            assert_eq!(g.planes[1..], p.planes[1..]);
            assert_eq!(g.meta, p.meta);
        }
    }
}
