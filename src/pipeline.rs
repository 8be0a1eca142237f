//! Threads and bounded channels around the engine.
//!
//! ```text
//!  reader thread --bounded(k)--> sr thread (Engine, rayon pool) --bounded(k)--> writer (caller)
//!        ^---bounded(k), spent inputs---'    ^------bounded(k), written frames------'
//! ```
//!
//! The outputs cross as frames, or as their codes where both ends can
//! (a single-frame upscale to Y4M: the `f32` output is never held whole).
//! The writer hands each frame it has written back to the sr stage
//! ([`Engine::recycle`]), which may make a later output in its memory, and
//! the sr stage hands each input frame it is done with back to the reader
//! ([`Engine::spent`]), which reads a later frame into it.
//!
//! Dropping a sender is the end of the stream. Memory is bounded by the
//! channel capacities plus the engine's window, not by the video's length.
//! When a stage fails the others stop; the first real error is returned,
//! never the secondary "a stage stopped early" ones. If the input fails
//! part way (a truncated frame), the frames read before it are still
//! processed and written, and then the input's error is returned, so the
//! caller can report it and exit non-zero.
//!
//! A run can be stopped from outside (a signal handler, a UI) through
//! [`Options::stop`]: the reader stops between frames, the frames already
//! read are processed and written, the sink is finished, and the
//! [`Outcome`] says it was stopped. A reader blocked on an input that sends
//! nothing more is given [`STOP_GRACE`] and then left behind.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, bounded};

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::frame::{Frame, FrameMeta, Packed};
use crate::io::{Sink, Source};
use crate::window::Pop;

/// How to run the pipeline.
pub struct Options {
    /// Frames queued on each channel.
    pub capacity: usize,
    /// Rayon pool for the processing stage (the global pool if `None`).
    pub pool: Option<Arc<rayon::ThreadPool>>,
    /// Set to stop the run early but cleanly (see the module docs).
    pub stop: Option<Arc<AtomicBool>>,
}

/// How long, after a stop, the processing stage waits for a frame the reader
/// may still be reading before it takes the input as ended.
pub const STOP_GRACE: Duration = Duration::from_millis(250);
/// How often the processing stage looks at the stop flag while it waits.
const STOP_POLL: Duration = Duration::from_millis(20);

impl Default for Options {
    fn default() -> Self {
        Options {
            capacity: 2,
            pool: None,
            stop: None,
        }
    }
}

/// What a run did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[non_exhaustive]
pub struct Stats {
    pub frames_read: u64,
    pub frames_written: u64,
    pub elapsed: Duration,
}

/// The outcome of a run: what was done, and the error that stopped it, if
/// any (after the frames before it were written and the sink finished).
#[derive(Debug)]
#[non_exhaustive]
pub struct Outcome {
    pub stats: Stats,
    pub error: Option<Error>,
    /// The run ended early because [`Options::stop`] was set.
    pub stopped: bool,
}

impl Outcome {
    /// The stats, or the error.
    pub fn into_result(self) -> Result<Stats> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.stats),
        }
    }
}

fn is_set(stop: &Option<Arc<AtomicBool>>) -> bool {
    stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst))
}

fn read_stage(
    mut source: Box<dyn Source>,
    (tx, spent): (Sender<Frame>, Receiver<Frame>),
    stop: Option<Arc<AtomicBool>>,
) -> (u64, Result<()>) {
    let mut n = 0;
    loop {
        if is_set(&stop) {
            return (n, Ok(()));
        }
        match source.read_frame_in(spent.try_recv().ok()) {
            Ok(Some(f)) => {
                if tx.send(f).is_err() {
                    return (n, Err(Error::Aborted));
                }
                n += 1;
            }
            Ok(None) => return (n, Ok(())),
            Err(e) => return (n, Err(e)),
        }
    }
}

/// The next input frame, or `None` at the end of the input. Once `stop` is
/// set, frames still arriving within [`STOP_GRACE`] of each other are taken
/// and then the input counts as ended, even if the reader is still blocked.
fn next_frame(rx: &Receiver<Frame>, stop: &Option<Arc<AtomicBool>>) -> Option<Frame> {
    if stop.is_none() {
        return rx.recv().ok();
    }
    loop {
        let wait = if is_set(stop) { STOP_GRACE } else { STOP_POLL };
        match rx.recv_timeout(wait) {
            Ok(f) => return Some(f),
            Err(RecvTimeoutError::Disconnected) => return None,
            Err(RecvTimeoutError::Timeout) if is_set(stop) && wait == STOP_GRACE => return None,
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
}

/// An output on its way to the writer: a frame, or its codes when the
/// sink writes codes and the engine makes them ([`Engine::pop_packed`]).
enum Made {
    Frame(Frame),
    Packed(Packed),
}

impl Made {
    fn meta(&self) -> &FrameMeta {
        match self {
            Made::Frame(f) => &f.meta,
            Made::Packed(p) => &p.meta,
        }
    }
}

/// The sr stage's channels: frames in, outputs out, written outputs back,
/// spent input frames back to the reader; and whether to make the outputs
/// packed.
struct Channels {
    rx: Receiver<Frame>,
    tx: Sender<Made>,
    back: Receiver<Made>,
    spent: Sender<Frame>,
    packed: bool,
}

fn process_stage(
    mut engine: Engine,
    ch: Channels,
    stop: Option<Arc<AtomicBool>>,
) -> (u64, Result<()>) {
    let mut n = 0;
    let result = process_frames(&mut engine, &ch, &stop, &mut n);
    (n, result)
}

fn process_frames(
    engine: &mut Engine,
    Channels {
        rx,
        tx,
        back,
        spent,
        packed,
    }: &Channels,
    stop: &Option<Arc<AtomicBool>>,
    n: &mut u64,
) -> Result<()> {
    let drain = |engine: &mut Engine| -> Result<bool> {
        loop {
            back.try_iter().for_each(|m| match m {
                Made::Frame(f) => engine.recycle(f),
                Made::Packed(p) => engine.recycle_packed(p),
            });
            // (A full channel means the reader has frames enough to reuse.)
            while let Some(f) = engine.spent() {
                let _ = spent.try_send(f);
            }
            let made = if *packed {
                engine.pop_packed()?.map(Made::Packed)
            } else {
                engine.pop()?.map(Made::Frame)
            };
            match made {
                Pop::Ready(m) => tx.send(m).map_err(|_| Error::Aborted)?,
                Pop::NotYet => return Ok(false),
                Pop::Done => return Ok(true),
            }
        }
    };
    while let Some(frame) = next_frame(rx, stop) {
        *n += 1;
        engine.push(frame)?;
        drain(engine)?;
    }
    engine.flush();
    drain(engine)?;
    Ok(())
}

/// Runs `source -> engine -> sink`, calling `on_frame` with each frame's
/// metadata once it is written. Where the sink writes codes
/// ([`Sink::takes_packed`]) and the engine makes them
/// ([`Engine::makes_packed`]), the frames cross as codes
/// ([`Engine::pop_packed`], [`Sink::write_packed`]). The sink is finished
/// (flushed) whenever the writer itself did not fail, so the frames
/// written form a valid stream.
pub fn run(
    source: Box<dyn Source>,
    mut sink: Box<dyn Sink>,
    engine: Engine,
    opts: Options,
    on_frame: &mut dyn FnMut(&FrameMeta),
) -> Outcome {
    let start = Instant::now();
    let cap = opts.capacity.max(1);
    let packed = sink.takes_packed() && engine.makes_packed();
    let (in_tx, in_rx) = bounded::<Frame>(cap);
    let (out_tx, out_rx) = bounded::<Made>(cap);
    let (back_tx, back_rx) = bounded::<Made>(cap);
    let (spent_tx, spent_rx) = bounded::<Frame>(cap);

    let stop = opts.stop.clone();
    let reader = thread::Builder::new()
        .name("flowsr-read".into())
        .spawn(move || read_stage(source, (in_tx, spent_rx), stop));
    let pool = opts.pool.clone();
    let stop = opts.stop.clone();
    let ch = Channels {
        rx: in_rx,
        tx: out_tx,
        back: back_rx,
        spent: spent_tx,
        packed,
    };
    let sr = thread::Builder::new()
        .name("flowsr-sr".into())
        .spawn(move || match pool {
            Some(p) => p.install(|| process_stage(engine, ch, stop)),
            None => process_stage(engine, ch, stop),
        });

    let mut written = 0;
    let mut write_result = Ok(());
    for made in out_rx.iter() {
        let wrote = match &made {
            Made::Frame(f) => sink.write_frame(f),
            Made::Packed(p) => sink.write_packed(p),
        };
        if let Err(e) = wrote {
            write_result = Err(e);
            break;
        }
        written += 1;
        on_frame(made.meta());
        // (A full channel means the sr stage has frames enough to reuse.)
        let _ = back_tx.try_send(made);
    }
    // Unblocks the sr stage if the writer stopped early.
    drop(out_rx);

    let (frames_taken, sr_result) = match sr {
        Ok(h) => h
            .join()
            .unwrap_or_else(|_| (0, Err(panic_error("processing")))),
        Err(e) => (0, Err(Error::io("cannot start the processing thread", e))),
    };
    let stopped = is_set(&opts.stop);
    let (frames_read, read_result) = match reader {
        // A stopped reader may be blocked on its input for good: leave it.
        Ok(h) if stopped && !h.is_finished() => (frames_taken, Ok(())),
        Ok(h) => h.join().unwrap_or_else(|_| (0, Err(panic_error("reader")))),
        Err(e) => (0, Err(Error::io("cannot start the reader thread", e))),
    };
    if write_result.is_ok() {
        write_result = sink.finish();
    }
    let mut error = first_real_error([read_result, sr_result, write_result]);
    if stopped && matches!(error, Some(Error::Aborted)) {
        // The reader found the processing stage gone after the stop.
        error = None;
    }
    Outcome {
        stats: Stats {
            frames_read,
            frames_written: written,
            elapsed: start.elapsed(),
        },
        error,
        stopped,
    }
}

fn panic_error(stage: &str) -> Error {
    Error::Unsupported(format!(
        "internal error: the {stage} stage panicked (please report this)"
    ))
}

/// The first error that is not a consequence of another stage stopping.
fn first_real_error<const N: usize>(results: [Result<()>; N]) -> Option<Error> {
    let mut aborted = None;
    for r in results {
        match r {
            Err(Error::Aborted) => aborted = Some(Error::Aborted),
            Err(e) => return Some(e),
            Ok(()) => {}
        }
    }
    aborted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{Config, Preset};
    use crate::frame::{Chroma, FrameMeta, PixelFormat};
    use crate::io::{ColorInfo, StreamInfo};
    use std::sync::Mutex;

    fn info() -> StreamInfo {
        StreamInfo {
            width: 4,
            height: 2,
            format: PixelFormat::new(Chroma::Mono, 8).unwrap(),
            frame_rate: None,
            frame_count: None,
            color: ColorInfo::guess_for_video(2, None),
            y4m_tokens: vec![],
            tags: Default::default(),
        }
    }

    /// Yields `n` frames, then optionally fails.
    struct VecSource {
        info: StreamInfo,
        next: u64,
        n: u64,
        fail_at_end: bool,
    }

    impl Source for VecSource {
        fn info(&self) -> &StreamInfo {
            &self.info
        }
        fn read_frame(&mut self) -> Result<Option<Frame>> {
            if self.next == self.n {
                return if self.fail_at_end {
                    Err(Error::TruncatedFrame {
                        index: self.n,
                        expected: 8,
                        got: 3,
                    })
                } else {
                    Ok(None)
                };
            }
            let meta = FrameMeta {
                index: self.next,
                pts: Some(self.next as i64),
            };
            self.next += 1;
            Ok(Some(Frame::new(self.info.format, 4, 2, meta)))
        }
    }

    struct VecSink {
        got: Arc<Mutex<Vec<u64>>>,
        fail_after: Option<usize>,
        finished: Arc<Mutex<bool>>,
    }

    impl Sink for VecSink {
        fn write_frame(&mut self, f: &Frame) -> Result<()> {
            let mut g = self.got.lock().unwrap();
            if Some(g.len()) == self.fail_after {
                return Err(Error::io(
                    "cannot write to test",
                    std::io::Error::from(std::io::ErrorKind::BrokenPipe),
                ));
            }
            g.push(f.meta.index);
            Ok(())
        }
        fn finish(&mut self) -> Result<()> {
            *self.finished.lock().unwrap() = true;
            Ok(())
        }
    }

    fn go(n: u64, fail_at_end: bool, fail_after: Option<usize>) -> (Outcome, Vec<u64>, bool) {
        let got = Arc::new(Mutex::new(Vec::new()));
        let finished = Arc::new(Mutex::new(false));
        let src = VecSource {
            info: info(),
            next: 0,
            n,
            fail_at_end,
        };
        let sink = VecSink {
            got: got.clone(),
            fail_after,
            finished: finished.clone(),
        };
        let cfg = Config::new(2).with_preset(Preset::Fast);
        let engine = Engine::new(cfg.strategy().unwrap());
        let out = run(
            Box::new(src),
            Box::new(sink),
            engine,
            Options::default(),
            &mut |_| {},
        );
        let g = got.lock().unwrap().clone();
        let fin = *finished.lock().unwrap();
        (out, g, fin)
    }

    #[test]
    fn all_frames_in_order() {
        for n in [0, 1, 2, 3, 30] {
            let (out, got, fin) = go(n, false, None);
            assert!(out.error.is_none());
            assert_eq!(got, (0..n).collect::<Vec<_>>());
            assert_eq!(out.stats.frames_written, n);
            assert!(fin);
        }
    }

    #[test]
    fn input_error_after_frames_written() {
        let (out, got, fin) = go(5, true, None);
        assert!(matches!(
            out.error,
            Some(Error::TruncatedFrame { index: 5, .. })
        ));
        assert_eq!(got, vec![0, 1, 2, 3, 4]);
        assert!(fin, "frames before the error form a finished stream");
    }

    /// Sets `stop` when it hands out frame `at`; blocks for good after `n`.
    struct StoppingSource {
        info: StreamInfo,
        next: u64,
        n: u64,
        at: u64,
        stop: Arc<AtomicBool>,
    }

    impl Source for StoppingSource {
        fn info(&self) -> &StreamInfo {
            &self.info
        }
        fn read_frame(&mut self) -> Result<Option<Frame>> {
            if self.next == self.at {
                self.stop.store(true, Ordering::SeqCst);
            }
            if self.next == self.n {
                // An input that stays open and sends nothing.
                loop {
                    thread::park();
                }
            }
            let meta = FrameMeta {
                index: self.next,
                pts: None,
            };
            self.next += 1;
            Ok(Some(Frame::new(self.info.format, 4, 2, meta)))
        }
    }

    fn stopped_run(n: u64, at: u64) -> (Outcome, Vec<u64>, bool) {
        let stop = Arc::new(AtomicBool::new(false));
        let got = Arc::new(Mutex::new(Vec::new()));
        let finished = Arc::new(Mutex::new(false));
        let src = StoppingSource {
            info: info(),
            next: 0,
            n,
            at,
            stop: stop.clone(),
        };
        let sink = VecSink {
            got: got.clone(),
            fail_after: None,
            finished: finished.clone(),
        };
        let cfg = Config::new(2).with_preset(Preset::Fast);
        let opts = Options {
            stop: Some(stop),
            ..Options::default()
        };
        let engine = Engine::new(cfg.strategy().unwrap());
        let out = run(Box::new(src), Box::new(sink), engine, opts, &mut |_| {});
        let g = got.lock().unwrap().clone();
        let fin = *finished.lock().unwrap();
        (out, g, fin)
    }

    #[test]
    fn stop_ends_reading_and_writes_what_was_read() {
        let (out, got, fin) = stopped_run(50, 4);
        assert!(out.stopped && out.error.is_none(), "{:?}", out.error);
        assert_eq!(
            got,
            vec![0, 1, 2, 3, 4],
            "frame 4 was read, so it is written"
        );
        assert_eq!(out.stats.frames_read, 5);
        assert!(fin, "the sink is finished");
    }

    #[test]
    fn stop_does_not_wait_for_a_silent_input() {
        // Three frames, then the reader blocks; the stop comes as it blocks.
        let (out, got, fin) = stopped_run(3, 3);
        assert!(out.stopped && out.error.is_none(), "{:?}", out.error);
        assert_eq!(got, vec![0, 1, 2]);
        assert!(fin);
    }

    #[test]
    fn no_stop_flag_is_not_stopped() {
        let (out, _, _) = go(3, false, None);
        assert!(!out.stopped);
    }

    #[test]
    fn writer_error_wins_over_aborted_stages() {
        let (out, got, fin) = go(50, false, Some(3));
        let e = out.error.expect("an error");
        assert!(e.is_broken_pipe(), "{e}");
        assert_eq!(got, vec![0, 1, 2]);
        assert!(!fin);
    }
}
