//! The super-resolution engine: a push/pop/flush state machine that turns
//! low-resolution frames into upscaled ones, one out per frame in, in order.
//!
//! It knows nothing of threads or files: [`crate::pipeline`] drives it from
//! a thread, tests drive it directly. Frames go through the [`Window`]; each
//! [`Triple`] is handed to a [`Reconstruct`] strategy, which may keep state
//! between frames (the previous HR output, for dynamic SR).

use std::collections::VecDeque;
use std::sync::Arc;

use crate::error::{ConfigError, Error, Result};
use crate::frame::{Frame, Limits, Packed, PixelFormat};
use crate::interp::{self, Method};
use crate::io::StreamInfo;
use crate::learned::{Filters, Learned, Refined, Stage};
use crate::merge::Realtime;
use crate::observe::Blur;
pub use crate::presets::{FlowChoice, Preset, Tuning};
use crate::reconstruct::{ChromaMode, MultiFrame, Params, Upscaler};
pub use crate::strategy::{Reconstruct, SingleFrame, StageTimes};
use crate::window::{Pop, Repeats, Triple, Window};

/// What to build an engine from: the scale and, optionally, a preset, a
/// forced single-frame method, the observation model, overrides of single
/// knobs and the repeat rule. Every value is checked when the engine is
/// made ([`Config::engine`], [`Config::validate`]); a bad one is a
/// [`ConfigError`] naming it.
///
/// ```
/// use flowsr::engine::{Config, Preset, Tuning};
/// use flowsr::observe::Blur;
///
/// let cfg = Config::new(2)
///     .with_preset(Preset::Fast)
///     .with_blur(Blur::None)
///     .with_tuning(Tuning { tv: Some(0.2), ..Tuning::default() });
/// assert!(cfg.validate().is_ok());
/// let bad = Config::new(2).with_tuning(Tuning { tv: Some(-1.0), ..Tuning::default() });
/// assert_eq!(bad.validate().unwrap_err().field(), "tv");
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    scale: usize,
    preset: Preset,
    interp: Option<Method>,
    /// The learned filters of `Method::Learned` or of the refinement
    /// (`None`: the built-in set for the scale, model and stage).
    filters: Option<Arc<Filters>>,
    /// Learned refinement of the multi-frame output ([`Refined`]).
    refine: bool,
    blur: Blur,
    tuning: Tuning,
    /// Which repeated frames the window looks past for the next neighbour;
    /// `None` is [`Repeats::Off`]. Measured on six real clips shown on twos
    /// (x2 `bi`, fast, 16 frames each): looking past near repeats gained on
    /// fast motion (carphone +0.10, realshort +0.05 dB) and lost on slow
    /// motion (castel -0.05, bikes -0.09, vtest -0.02, cube -0.01), where an
    /// identical neighbour reinforces the data term more than a moving one
    /// adds: -0.004 dB in the mean, so it is not the default.
    repeats: Option<Repeats>,
}

/// The most re-registration passes of the next frame (each costs two flows).
pub const MAX_REGISTER: usize = 16;
/// The most outer (reweighting) iterations and CG steps per iteration.
pub const MAX_ITERATIONS: usize = 1000;

impl Config {
    /// Defaults for `scale`: balanced preset, bicubic observation model.
    pub fn new(scale: usize) -> Self {
        Config {
            scale,
            preset: Preset::Balanced,
            interp: None,
            filters: None,
            refine: false,
            blur: Blur::Bicubic,
            tuning: Tuning::default(),
            repeats: None,
        }
    }

    /// The multi-frame preset.
    pub fn with_preset(self, preset: Preset) -> Self {
        Config { preset, ..self }
    }

    /// Forces single-frame interpolation with `method` (`None`: multi-frame).
    pub fn with_interp(self, method: Option<Method>) -> Self {
        Config {
            interp: method,
            ..self
        }
    }

    /// The filter set `Method::Learned`, or the refinement, uses instead
    /// of the built-in one (it must be for this scale, model and stage:
    /// checked when the engine is made).
    pub fn with_filters(self, filters: Option<Arc<Filters>>) -> Self {
        Config { filters, ..self }
    }

    /// Learned refinement of the multi-frame output (`--refine learned`:
    /// [`Refined`]); not with a forced single-frame method.
    pub fn with_refine(self, refine: bool) -> Self {
        Config { refine, ..self }
    }

    /// The observation model the input was made with.
    pub fn with_blur(self, blur: Blur) -> Self {
        Config { blur, ..self }
    }

    /// Overrides of single knobs of the preset.
    pub fn with_tuning(self, tuning: Tuning) -> Self {
        Config { tuning, ..self }
    }

    /// The repeated-frame rule (`None`: [`Repeats::Off`]).
    pub fn with_repeats(self, repeats: Option<Repeats>) -> Self {
        Config { repeats, ..self }
    }

    pub fn scale(&self) -> usize {
        self.scale
    }

    pub fn preset(&self) -> Preset {
        self.preset
    }

    pub fn interp(&self) -> Option<Method> {
        self.interp
    }

    pub fn filters(&self) -> Option<&Arc<Filters>> {
        self.filters.as_ref()
    }

    pub fn refine(&self) -> bool {
        self.refine
    }

    pub fn blur(&self) -> Blur {
        self.blur
    }

    pub fn tuning(&self) -> &Tuning {
        &self.tuning
    }

    /// Checks every value; the first bad one is named.
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        if !interp::SCALES.contains(&self.scale) {
            return Err(ConfigError::new(
                "scale",
                format!(
                    "{} is not a supported factor ({} to {})",
                    self.scale,
                    interp::SCALES.start(),
                    interp::SCALES.end()
                ),
            ));
        }
        if self.refine && self.interp.is_some() {
            return Err(ConfigError::new(
                "refine",
                "the learned refinement (--refine learned) follows a multi-frame preset, not a forced single-frame method (--interp)"
                    .to_string(),
            ));
        }
        if self.interp == Some(Method::Nedi) && !interp::nedi::supports(self.scale) {
            return Err(ConfigError::new(
                "interp",
                format!(
                    "nedi doubles the size per step, so it takes scales 2, 4 and 8, not {}",
                    self.scale
                ),
            ));
        }
        if let Blur::Gaussian(sigma) = self.blur
            && !(sigma.is_finite() && sigma > 0.0 && sigma <= 16.0)
        {
            return Err(ConfigError::new(
                "blur",
                format!("Gaussian sigma {sigma} is not in (0, 16] HR pixels"),
            ));
        }
        let t = &self.tuning;
        if t.upscaler == Some(Upscaler::Learned)
            && !crate::learned::shipped::has(self.scale, self.blur, Stage::Interp)
        {
            return Err(ConfigError::new(
                "upscaler",
                format!(
                    "no built-in single-frame learned filters for x{} under --blur {} (built in: {})",
                    self.scale,
                    self.blur,
                    crate::learned::shipped::available()
                ),
            ));
        }
        for (field, v) in [
            ("tv", t.tv),
            ("robust", t.robust),
            ("dynamic", t.dynamic),
            ("anchor", t.anchor),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(ConfigError::new(
                    field,
                    format!("{v} is not a weight (a finite number, 0 or more)"),
                ));
            }
        }
        for (field, v) in [("iterations", t.outer), ("cg", t.cg)] {
            if let Some(v) = v
                && v > MAX_ITERATIONS
            {
                return Err(ConfigError::new(
                    field,
                    format!("{v} is more than {MAX_ITERATIONS}"),
                ));
            }
        }
        if let Some(n) = t.register
            && n > MAX_REGISTER
        {
            return Err(ConfigError::new(
                "register",
                format!("{n} passes is more than {MAX_REGISTER}"),
            ));
        }
        if let Some(Some(k)) = t.deblur
            && !(k.is_finite() && k > 0.0 && k <= 1.0)
        {
            return Err(ConfigError::new(
                "deblur",
                format!("noise-to-signal ratio {k} is not in (0, 1]"),
            ));
        }
        if self.preset == Preset::Realtime && self.interp.is_none() {
            // The one-pass merge has no solver, fusion or post-steps.
            let knob = |set: bool, name: &'static str| set.then_some(name);
            let unused = [
                knob(t.flow.is_some_and(|f| f != FlowChoice::Dis), "flow"),
                knob(t.fusion.is_some(), "fusion"),
                knob(t.outer.is_some(), "iterations"),
                knob(t.cg.is_some(), "cg"),
                knob(t.tv.is_some(), "tv"),
                knob(t.robust.is_some(), "robust"),
                knob(t.chroma == Some(ChromaMode::Motion), "chroma"),
                knob(t.deblur.is_some(), "deblur"),
                knob(t.denoise.is_some(), "denoise"),
                knob(t.register.is_some(), "register"),
                knob(t.anchor.is_some(), "anchor"),
                knob(t.upscaler.is_some(), "upscaler"),
            ];
            if let Some(name) = unused.into_iter().flatten().next() {
                return Err(ConfigError::new(
                    name,
                    "does not apply to the realtime preset (a one-pass merge: only \
                     --no-neighbours and --dynamic change it)"
                        .to_string(),
                ));
            }
        }
        let max_r = crate::reconstruct::post::MAX_MEDIAN_RADIUS;
        if let Some(Some(r)) = t.denoise
            && !(1..=max_r).contains(&r)
        {
            return Err(ConfigError::new(
                "denoise",
                format!("median radius {r} is not in 1..={max_r}"),
            ));
        }
        Ok(())
    }

    /// The multi-frame parameters of the preset, with the overrides applied
    /// (see [`crate::presets`]).
    pub fn params(&self) -> Params {
        crate::presets::multi_frame(self.scale, self.preset, self.blur, &self.tuning)
    }

    /// The reconstruction strategy this configuration names: single-frame
    /// interpolation when a method is forced, else multi-frame SR.
    pub fn strategy(&self) -> Result<Box<dyn Reconstruct>> {
        self.validate()?;
        let strategy: Box<dyn Reconstruct> = match self.interp {
            Some(Method::Learned) => Box::new(Learned::new(self.learned_filters(Stage::Interp)?)),
            Some(method) => Box::new(SingleFrame::new(self.scale, method, self.blur.grid())),
            None if self.preset == Preset::Realtime => Box::new(Realtime::new(
                crate::presets::realtime(self.scale, self.blur, &self.tuning),
            )),
            None => Box::new(MultiFrame::new(self.params())),
        };
        Ok(if self.refine {
            let set = self.learned_filters(Stage::Refine(Some(self.preset)))?;
            Box::new(Refined::new(strategy, set))
        } else {
            strategy
        })
    }

    /// The filters of the learned `stage`: the set given, or the built-in
    /// one, checked against the scale, model and stage.
    pub fn learned_filters(&self, stage: Stage) -> Result<Arc<Filters>> {
        let f = match &self.filters {
            Some(f) => f.clone(),
            None => crate::learned::shipped::builtin(self.scale, self.blur, stage)?,
        };
        f.check_for(self.scale, self.blur, stage)?;
        Ok(f)
    }

    /// The engine for this configuration: its [`strategy`](Config::strategy)
    /// behind a window with its repeat rule.
    pub fn engine(&self) -> Result<Engine> {
        let rule = self.repeats.unwrap_or(Repeats::Off);
        Ok(Engine::with_repeats(self.strategy()?, rule))
    }
}

/// The engine: window plus strategy. Push frames in stream order and pop
/// one output per input, in order ([`Engine::process`] does both over an
/// iterator). Every frame pushed must be well formed and match the first
/// one's size and format, within [`Limits`]; anything else is an error, and
/// the engine is unchanged by it.
pub struct Engine {
    window: Window,
    strategy: Box<dyn Reconstruct>,
    limits: Limits,
    /// Size and format of the first frame pushed.
    stream: Option<(usize, usize, PixelFormat)>,
    /// Complete windows held until the strategy's
    /// [`batch`](Reconstruct::batch) of them is.
    held: Vec<Triple>,
    /// Outputs made in a batch and not yet popped, in order.
    made: VecDeque<Result<Frame>>,
    /// Input frames no longer held by anyone ([`Engine::spent`]).
    spent: Vec<Frame>,
}

/// Spent input frames kept for the caller: beyond these they are dropped.
const SPENT: usize = 2;

impl Engine {
    /// An engine whose window takes the next frame as the next neighbour.
    pub fn new(strategy: Box<dyn Reconstruct>) -> Self {
        Self::with_repeats(strategy, Repeats::Off)
    }

    /// An engine whose window looks past repeats by `rule`.
    pub fn with_repeats(strategy: Box<dyn Reconstruct>, rule: Repeats) -> Self {
        let window = Window::with_repeats(rule);
        let window = if strategy.looks_ahead() {
            window.with_ahead()
        } else {
            window
        };
        Engine {
            window,
            strategy,
            limits: Limits::default(),
            stream: None,
            held: Vec::new(),
            spent: Vec::new(),
            made: VecDeque::new(),
        }
    }

    /// The same engine with other size limits for its frames.
    pub fn with_limits(self, limits: Limits) -> Self {
        Engine { limits, ..self }
    }

    /// The description of the output stream for an input described by
    /// `input`: the size scaled, everything else kept. An error if the
    /// output would exceed the limits.
    pub fn output_info(&self, input: &StreamInfo) -> Result<StreamInfo> {
        let s = self.strategy.scale();
        self.limits
            .check_output(input.width as u64, input.height as u64, s as u64)?;
        Ok(input.with_size(input.width * s, input.height * s))
    }

    /// Adds the next input frame. Pop until `NotYet` before pushing again.
    pub fn push(&mut self, frame: Frame) -> Result<()> {
        let this = (frame.width, frame.height, frame.format);
        match self.stream {
            Some((w, h, format)) => frame.check_fits(w, h, format)?,
            None => {
                frame.check()?;
                let (w, h) = (frame.width as u64, frame.height as u64);
                self.limits.check_input(w, h)?;
                self.limits
                    .check_output(w, h, self.strategy.scale() as u64)?;
            }
        }
        self.window.push(frame)?;
        self.stream = Some(this);
        Ok(())
    }

    /// Time the strategy has spent in each stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.strategy.stage_times()
    }

    /// Marks the end of the input.
    pub fn flush(&mut self) {
        self.window.flush();
    }

    /// An input frame pushed earlier that neither the engine nor its
    /// strategy holds any more, for the caller to read a later frame into
    /// ([`crate::io::Source::read_frame_in`], as the pipeline's reader
    /// does): with [`recycle`](Engine::recycle), a video's steady state
    /// then allocates no frame. Optional.
    pub fn spent(&mut self) -> Option<Frame> {
        self.spent.pop()
    }

    /// Gives back a frame [`pop`](Engine::pop) returned, once the caller
    /// is done with it: the strategy may make a later output in its
    /// memory (the real-time tier does), so a video's steady state need
    /// not allocate its output frames. Optional: a frame kept or dropped
    /// instead costs only an allocation.
    pub fn recycle(&mut self, frame: Frame) {
        self.strategy.recycle(frame);
    }

    /// The next output frame, if its window is complete (and, for a
    /// strategy that makes several at once, the windows of its batch or
    /// the end of the input).
    pub fn pop(&mut self) -> Result<Pop<Frame>> {
        if let Some(made) = self.made.pop_front() {
            return made.map(Pop::Ready);
        }
        let batch = self.strategy.batch().max(1);
        while self.held.len() < batch {
            match self.window.pop() {
                Pop::Ready(t) => self.held.push(t),
                Pop::NotYet => return Ok(Pop::NotYet),
                Pop::Done => break,
            }
        }
        if self.held.is_empty() {
            return Ok(Pop::Done);
        }
        self.made = self.strategy.reconstruct_all(&self.held).into();
        // (In order: a batch's second window's previous frame is the first
        // one's current.)
        let held = std::mem::take(&mut self.held);
        held.into_iter().for_each(|t| self.spend(t));
        self.pop()
    }

    /// True if the strategy makes its outputs as codes itself
    /// ([`Reconstruct::makes_packed`]): [`pop_packed`](Engine::pop_packed)
    /// is then faster than packing what [`pop`](Engine::pop) gives.
    pub fn makes_packed(&self) -> bool {
        self.strategy.makes_packed()
    }

    /// [`pop`](Engine::pop), the output given as the codes of its format
    /// ([`Packed`]): made so by a strategy that can
    /// ([`makes_packed`](Engine::makes_packed)), packed here otherwise.
    /// The same outputs in the same order; the two may be mixed.
    pub fn pop_packed(&mut self) -> Result<Pop<Packed>> {
        if !self.strategy.makes_packed() || !self.made.is_empty() || !self.held.is_empty() {
            return Ok(self.pop()?.map(|f| {
                let packed = Packed::pack(&f);
                self.recycle(f);
                packed
            }));
        }
        match self.window.pop() {
            Pop::Ready(t) => {
                let made = self.strategy.reconstruct_packed(&t);
                self.spend(t);
                made.map(Pop::Ready)
            }
            Pop::NotYet => Ok(Pop::NotYet),
            Pop::Done => Ok(Pop::Done),
        }
    }

    /// [`recycle`](Engine::recycle) for a frame
    /// [`pop_packed`](Engine::pop_packed) returned.
    pub fn recycle_packed(&mut self, frame: Packed) {
        self.strategy.recycle_packed(frame);
    }

    /// A window is made: its previous frame, once no one else holds it, is
    /// spent.
    fn spend(&mut self, t: Triple) {
        let Triple { prev, .. } = t;
        if let Some(f) = prev.and_then(|p| Arc::try_unwrap(p).ok()) {
            if self.spent.len() < SPENT {
                self.spent.push(f);
            }
        }
    }

    /// Upscales a whole stream: pushes `frames` in order, flushes at their
    /// end, and yields one output per input, in order. The first error
    /// (from the input or the engine) is yielded and ends the iteration;
    /// frames not yet made by then (one whose window waits for the next
    /// frame and, for a strategy that makes several at once, the rest of
    /// its batch) are not made. To keep them, drive the engine with
    /// [`push`](Engine::push), [`flush`](Engine::flush) and
    /// [`pop`](Engine::pop), as [`crate::pipeline`] does.
    ///
    /// ```
    /// use flowsr::engine::Config;
    /// use flowsr::{Chroma, Frame, FrameMeta, PixelFormat};
    ///
    /// let fmt = PixelFormat::new(Chroma::C420, 8)?;
    /// let frames = (0..3).map(|i| {
    ///     let meta = FrameMeta { index: i, pts: Some(i as i64) };
    ///     Ok(Frame::new(fmt, 16, 16, meta))
    /// });
    /// let engine = Config::new(2).engine()?;
    /// let out: Vec<Frame> = engine.process(frames).collect::<flowsr::Result<_>>()?;
    /// assert_eq!(out.len(), 3);
    /// assert_eq!((out[2].width, out[2].height, out[2].meta.index), (32, 32, 2));
    /// # Ok::<(), flowsr::Error>(())
    /// ```
    pub fn process<I>(self, frames: I) -> Process<I::IntoIter>
    where
        I: IntoIterator<Item = Result<Frame>>,
    {
        Process {
            engine: self,
            input: Some(frames.into_iter()),
            failed: false,
        }
    }
}

/// The iterator of [`Engine::process`].
pub struct Process<I> {
    engine: Engine,
    /// `None` once the input has ended and the engine is flushed.
    input: Option<I>,
    failed: bool,
}

impl<I> Process<I> {
    /// The engine's [`stage_times`](Engine::stage_times) so far.
    pub fn stage_times(&self) -> StageTimes {
        self.engine.stage_times()
    }
}

impl<I: Iterator<Item = Result<Frame>>> Iterator for Process<I> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Result<Frame>> {
        if self.failed {
            return None;
        }
        let out = loop {
            match self.engine.pop() {
                Ok(Pop::Ready(f)) => break Ok(f),
                Ok(Pop::Done) => return None,
                Ok(Pop::NotYet) => {}
                Err(e) => break Err(e),
            }
            match self.input.as_mut().map(Iterator::next) {
                Some(Some(Ok(frame))) => {
                    if let Err(e) = self.engine.push(frame) {
                        break Err(e);
                    }
                }
                Some(Some(Err(e))) => break Err(e),
                Some(None) => {
                    self.input = None;
                    self.engine.flush();
                }
                None => {
                    break Err(Error::InvalidArgument(
                        "the engine did not drain after the end of its input".into(),
                    ));
                }
            }
        };
        self.failed = out.is_err();
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};

    #[test]
    fn an_input_is_spent_once_the_window_has_passed_it() {
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let frame = |i| {
            let meta = FrameMeta {
                index: i,
                pts: None,
            };
            Frame::new(fmt, 4, 4, meta)
        };
        for preset in [Preset::Realtime, Preset::Fast] {
            let cfg = Config::new(2).with_preset(preset);
            let mut e = Engine::new(cfg.strategy().unwrap());
            let (mut spent, mut made) = (Vec::new(), 0u64);
            for i in 0..8 {
                e.push(frame(i)).unwrap();
                while let Pop::Ready(_) = e.pop().unwrap() {
                    made += 1;
                    while let Some(f) = e.spent() {
                        // Only a frame the window has passed: the previous
                        // frame of one already made.
                        assert!(f.meta.index + 2 <= made, "{} after {made}", f.meta.index);
                        spent.push(f.meta.index);
                    }
                }
            }
            // Each once, in order, every frame before the last two made.
            assert_eq!(spent, (0..made - 1).collect::<Vec<_>>(), "{preset:?}");
        }
    }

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

    /// Makes `batch` windows at once, recording the indices of each call;
    /// the frame `fail` fails.
    struct Batched {
        batch: usize,
        calls: Arc<std::sync::Mutex<Vec<Vec<u64>>>>,
        fail: Option<u64>,
    }

    impl Batched {
        fn new(batch: usize, fail: Option<u64>) -> (Self, Arc<std::sync::Mutex<Vec<Vec<u64>>>>) {
            let calls = Arc::default();
            let s = Batched {
                batch,
                calls: Arc::clone(&calls),
                fail,
            };
            (s, calls)
        }

        fn make(&self, w: &Triple) -> Result<Frame> {
            if Some(w.cur.meta.index) == self.fail {
                return Err(Error::InvalidArgument("failed".into()));
            }
            Ok(interp::upscale_frame(
                &w.cur,
                2,
                Method::Nearest,
                interp::Grid::Centred,
            ))
        }
    }

    impl Reconstruct for Batched {
        fn reconstruct(&mut self, w: &Triple) -> Result<Frame> {
            self.calls.lock().unwrap().push(vec![w.cur.meta.index]);
            self.make(w)
        }
        fn scale(&self) -> usize {
            2
        }
        fn stage_times(&self) -> StageTimes {
            StageTimes::default()
        }
        fn batch(&self) -> usize {
            self.batch
        }
        fn reconstruct_all(&mut self, ws: &[Triple]) -> Vec<Result<Frame>> {
            let indices = ws.iter().map(|w| w.cur.meta.index).collect();
            self.calls.lock().unwrap().push(indices);
            ws.iter().map(|w| self.make(w)).collect()
        }
    }

    fn small(i: u64) -> Frame {
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut f = Frame::new(
            fmt,
            4,
            4,
            FrameMeta {
                index: i,
                pts: None,
            },
        );
        f.planes[0].data_mut().fill(i as f32);
        f
    }

    /// Pushes `n` frames to an engine making `batch` at once, popping
    /// after each push and after the flush: the indices popped each time,
    /// and the strategy's calls.
    fn run_batched(batch: usize, n: u64) -> (Vec<Vec<u64>>, Vec<Vec<u64>>) {
        let (strategy, calls) = Batched::new(batch, None);
        let mut e = Engine::new(Box::new(strategy));
        let drain = |e: &mut Engine| {
            let mut got = Vec::new();
            while let Pop::Ready(f) = e.pop().unwrap() {
                assert_eq!(f.planes[0].get(1, 1), f.meta.index as f32);
                got.push(f.meta.index);
            }
            got
        };
        let mut popped = Vec::new();
        for i in 0..n {
            e.push(small(i)).unwrap();
            popped.push(drain(&mut e));
        }
        e.flush();
        popped.push(drain(&mut e));
        assert!(matches!(e.pop().unwrap(), Pop::Done));
        let calls = calls.lock().unwrap().clone();
        (popped, calls)
    }

    #[test]
    fn batches_are_made_together_and_popped_in_order() {
        // One at a time: frame i is out once frame i + 1 is in.
        let (popped, calls) = run_batched(1, 5);
        assert_eq!(
            popped,
            [vec![], vec![0], vec![1], vec![2], vec![3], vec![4]]
        );
        assert_eq!(calls, [[0], [1], [2], [3], [4]]);
        // Two at a time: frames 0 and 1 wait for frame 2 (frame 1's next
        // neighbour); the last frame, alone, comes at the flush.
        let (popped, calls) = run_batched(2, 5);
        assert_eq!(
            popped,
            [vec![], vec![], vec![0, 1], vec![], vec![2, 3], vec![4]]
        );
        assert_eq!(calls, [vec![0, 1], vec![2, 3], vec![4]]);
        let (popped, calls) = run_batched(2, 4);
        assert_eq!(popped, [vec![], vec![], vec![0, 1], vec![], vec![2, 3]]);
        assert_eq!(calls, [[0, 1], [2, 3]]);
        let (popped, calls) = run_batched(3, 2);
        assert_eq!(popped, [vec![], vec![], vec![0, 1]]);
        assert_eq!(calls, [[0, 1]]);
    }

    #[test]
    fn packed_outputs_are_the_outputs_packed() {
        // A strategy that makes codes itself (Lanczos), one that does not
        // (the real-time tier), and one that makes two frames at once
        // (popped packed and as frames, mixed): the same outputs, in order,
        // and every input spent as before.
        let frames = || {
            (0..6).map(|i| {
                let mut f = small(i);
                for (k, p) in f.planes.iter_mut().enumerate() {
                    let w = p.width();
                    for (j, v) in p.data_mut().iter_mut().enumerate() {
                        *v = ((j % w * 40 + j / w * 70 + k * 30 + i as usize * 9) % 256) as f32;
                    }
                }
                f
            })
        };
        let lanczos = Config::new(2).with_interp(Some(Method::Lanczos3));
        let realtime = Config::new(2).with_preset(Preset::Realtime);
        type Make<'a> = &'a dyn Fn() -> Box<dyn Reconstruct>;
        let makers: [(&str, Make); 3] = [
            ("lanczos", &|| lanczos.strategy().unwrap()),
            ("realtime", &|| realtime.strategy().unwrap()),
            ("batched", &|| Box::new(Batched::new(2, None).0)),
        ];
        // The outputs packed and the inputs spent, popping packed outputs
        // (every third one as a frame) or only frames.
        let run = |make: Make, packed: bool| {
            let mut e = Engine::new(make());
            let (mut got, mut spent) = (Vec::new(), Vec::new());
            let pop = |e: &mut Engine, got: &mut Vec<Packed>, spent: &mut Vec<u64>| {
                loop {
                    let next = match packed && got.len() % 3 != 2 {
                        true => e.pop_packed().unwrap(),
                        false => e.pop().unwrap().map(|f| Packed::pack(&f)),
                    };
                    let Pop::Ready(p) = next else { break };
                    got.push(p.clone());
                    e.recycle_packed(p);
                    while let Some(f) = e.spent() {
                        spent.push(f.meta.index);
                    }
                }
            };
            for f in frames() {
                e.push(f).unwrap();
                pop(&mut e, &mut got, &mut spent);
            }
            e.flush();
            pop(&mut e, &mut got, &mut spent);
            (got, spent)
        };
        for (name, make) in makers {
            let (want, spent) = run(make, false);
            assert_eq!(want.len(), 6, "{name}");
            assert_eq!(run(make, true), (want, spent), "{name}");
        }
    }

    #[test]
    fn a_failed_frame_of_a_batch_keeps_the_ones_before_it() {
        let (strategy, _) = Batched::new(2, Some(1));
        let frames = (0..4).map(|i| Ok(small(i)));
        let got: Vec<Result<Frame>> = Engine::new(Box::new(strategy)).process(frames).collect();
        assert_eq!(got.len(), 2, "the failure ends the stream");
        assert_eq!(got[0].as_ref().unwrap().meta.index, 0);
        assert!(got[1].is_err());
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
