//! The sliding three-frame window: previous, current, next.
//!
//! A push/pop/flush state machine (after gifski's `denoise.rs`): push frames
//! in stream order, pop a [`Triple`] for every frame once its successor has
//! arrived (or the stream has ended), and the window emits exactly one
//! triple per pushed frame, in order, whatever the clip's length. It holds
//! at most three frames (four with [`Window::with_ahead`], more only while
//! it looks past repeats); frames are shared (`Arc`) so a frame appears in
//! up to three triples without copies.

use std::collections::VecDeque;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::frame::Frame;

/// The current frame with its neighbours, when they exist.
#[derive(Clone, Debug)]
pub struct Triple {
    pub prev: Option<Arc<Frame>>,
    pub cur: Arc<Frame>,
    pub next: Option<Arc<Frame>>,
    /// The next frame's own next neighbour, from a window built
    /// [`with_ahead`](Window::with_ahead): a strategy may start on the
    /// pair (next, ahead) while it works on this frame.
    pub ahead: Option<Arc<Frame>>,
}

/// Which consecutive frames count as repeats of the one before. A variable
/// frame rate source through a constant-rate muxer (ffmpeg's Y4M output)
/// arrives padded with duplicates, and animation drawn on twos holds each
/// drawing for two frames: the next frame then carries nothing new. A
/// window that knows repeats gives each frame as its next neighbour the
/// first later frame that is not a repeat (at most [`MAX_LOOKAHEAD`] ahead).
/// The previous neighbour stays the frame before, whose output the dynamic
/// prior reuses (for a repeat, that is a second pass over the same picture).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum Repeats {
    /// The next neighbour is always the next frame.
    #[default]
    Off,
    /// Bit-identical frames are repeats.
    Exact,
    /// Frames within [`NEAR_REPEAT_MSE`] of the previous one (a repeat
    /// re-encoded by a lossy codec) are repeats too.
    Near,
}

/// The largest mean squared difference, over all planes in 8-bit codes
/// (scaled by depth), of a near repeat: half a code RMS, 54 dB. Sensor noise
/// between two real frames of a still scene is several codes RMS.
pub const NEAR_REPEAT_MSE: f64 = 0.25;

/// How many frames past the current one the window may hold while it looks
/// for one that is not a repeat: runs of up to this many repeats (animation
/// on twos to fours, the padding of a 24 -> 60 fps conversion) are looked
/// past, and the window's memory stays bounded in a still of any length.
pub const MAX_LOOKAHEAD: usize = 4;

impl Repeats {
    /// True if `b` repeats `a` under this rule.
    pub fn matches(self, a: &Frame, b: &Frame) -> bool {
        if self == Repeats::Off
            || (a.width, a.height, a.format) != (b.width, b.height, b.format)
            || a.planes.len() != b.planes.len()
        {
            return false;
        }
        let pairs = a.planes.iter().zip(&b.planes);
        if self == Repeats::Exact {
            return pairs.into_iter().all(|(p, q)| p.data() == q.data());
        }
        let to8 = 255.0 / a.format.max_value() as f64;
        let total: usize = a.planes.iter().map(|p| p.data().len()).sum();
        let budget = NEAR_REPEAT_MSE * total as f64 / (to8 * to8);
        let mut sum = 0.0f64;
        for (p, q) in pairs {
            for (rp, rq) in p.data().chunks(4096).zip(q.data().chunks(4096)) {
                sum += rp
                    .iter()
                    .zip(rq)
                    .map(|(&x, &y)| {
                        let d = (x - y) as f64;
                        d * d
                    })
                    .sum::<f64>();
                if sum > budget {
                    return false;
                }
            }
        }
        true
    }
}

/// A frame waiting in the window.
#[derive(Debug)]
struct Entry {
    frame: Arc<Frame>,
    /// It repeats the frame pushed before it.
    repeat: bool,
}

/// What [`Window::pop`] has.
#[derive(Debug)]
pub enum Pop<T> {
    /// Push more frames (or flush) first.
    NotYet,
    /// The next item, in order.
    Ready(T),
    /// Flushed and drained: nothing more will come.
    Done,
}

impl<T> Pop<T> {
    /// The same answer, a ready item mapped by `f`.
    pub fn map<U>(self, f: impl FnOnce(T) -> U) -> Pop<U> {
        match self {
            Pop::Ready(t) => Pop::Ready(f(t)),
            Pop::NotYet => Pop::NotYet,
            Pop::Done => Pop::Done,
        }
    }
}

/// The window state machine.
#[derive(Debug, Default)]
pub struct Window {
    prev: Option<Arc<Frame>>,
    /// Frames pushed but not yet emitted as current: at most two, or
    /// `MAX_LOOKAHEAD + 1` while the ones after the first are repeats.
    pending: VecDeque<Entry>,
    flushed: bool,
    repeats: Repeats,
    /// Wait for the next neighbour's next neighbour too.
    ahead: bool,
}

impl Window {
    /// A window whose next neighbour is always the next frame.
    pub fn new() -> Self {
        Self::with_repeats(Repeats::Off)
    }

    /// A window that looks past repeats by `rule` for the next neighbour.
    pub fn with_repeats(rule: Repeats) -> Self {
        Window {
            repeats: rule,
            ..Self::default()
        }
    }

    /// The same window, whose triples also carry the frame after the next
    /// neighbour ([`Triple::ahead`]): each triple then waits for one frame
    /// more (one frame of latency, one frame of memory).
    pub fn with_ahead(self) -> Self {
        Window {
            ahead: true,
            ..self
        }
    }

    /// The most frames the window holds before a triple must be popped.
    fn capacity(&self) -> usize {
        if self.ahead {
            2 * MAX_LOOKAHEAD + 2
        } else {
            MAX_LOOKAHEAD + 1
        }
    }

    /// Adds the next frame. Pop until `NotYet` after each push; a window
    /// that already holds a frame waiting to be popped refuses more, so its
    /// memory stays bounded.
    pub fn push(&mut self, frame: Frame) -> Result<()> {
        if self.flushed {
            return Err(Error::InvalidArgument(
                "frame pushed after the end of the stream".into(),
            ));
        }
        if self.complete().is_some() || self.pending.len() >= self.capacity() {
            return Err(Error::InvalidArgument(
                "window is full: pop before pushing more".into(),
            ));
        }
        let last = self.pending.back().map(|e| &e.frame).or(self.prev.as_ref());
        let repeat = last.is_some_and(|l| self.repeats.matches(l, &frame));
        self.pending.push_back(Entry {
            frame: Arc::new(frame),
            repeat,
        });
        Ok(())
    }

    /// Marks the end of the stream; the last frame is then emitted without
    /// a next neighbour.
    pub fn flush(&mut self) {
        self.flushed = true;
    }

    /// Where in `pending` the next neighbour of the frame at `at` is, once
    /// known: the first later frame that is not a repeat, or the frame
    /// right after it when the look-ahead is full of repeats.
    fn next_after(&self, at: usize) -> Option<usize> {
        let found = (at + 1..self.pending.len()).find(|&i| !self.pending[i].repeat);
        found.or((self.pending.len() > at + MAX_LOOKAHEAD).then_some(at + 1))
    }

    /// The indices of the current frame's next neighbour and of the frame
    /// ahead (when the window looks ahead), once all it waits for is known.
    fn complete(&self) -> Option<(usize, Option<usize>)> {
        let next = self.next_after(0)?;
        if !self.ahead {
            return Some((next, None));
        }
        Some((next, Some(self.next_after(next)?)))
    }

    /// The next triple, if it is complete.
    pub fn pop(&mut self) -> Pop<Triple> {
        let at = |i: Option<usize>| i.map(|i| self.pending[i].frame.clone());
        let (next, ahead) = match self.complete() {
            Some((next, ahead)) => (at(Some(next)), at(ahead)),
            // At the end, whatever is known.
            None if self.flushed && !self.pending.is_empty() => {
                let next = self.next_after(0);
                (at(next), at(next.and_then(|n| self.next_after(n))))
            }
            None if self.flushed => return Pop::Done,
            None => return Pop::NotYet,
        };
        let cur = self.pending.pop_front().expect("checked non-empty").frame;
        let prev = self.prev.replace(cur.clone());
        Pop::Ready(Triple {
            prev,
            cur,
            next,
            ahead,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};

    fn frame(i: u64) -> Frame {
        let f = PixelFormat::new(Chroma::Mono, 8).unwrap();
        Frame::new(
            f,
            1,
            1,
            FrameMeta {
                index: i,
                pts: Some(i as i64 * 10),
            },
        )
    }

    /// Pushes `n` frames, popping eagerly, and returns (prev, cur, next) indices.
    fn run(n: u64) -> Vec<(Option<u64>, u64, Option<u64>)> {
        let mut w = Window::new();
        let mut out = Vec::new();
        let drain = |w: &mut Window, out: &mut Vec<_>| {
            loop {
                match w.pop() {
                    Pop::Ready(t) => out.push((
                        t.prev.map(|f| f.meta.index),
                        t.cur.meta.index,
                        t.next.map(|f| f.meta.index),
                    )),
                    Pop::NotYet => return false,
                    Pop::Done => return true,
                }
            }
        };
        for i in 0..n {
            w.push(frame(i)).unwrap();
            assert!(!drain(&mut w, &mut out));
        }
        w.flush();
        assert!(drain(&mut w, &mut out));
        out
    }

    #[test]
    fn one_output_per_input_in_order() {
        assert_eq!(run(0), vec![]);
        assert_eq!(run(1), vec![(None, 0, None)]);
        assert_eq!(run(2), vec![(None, 0, Some(1)), (Some(0), 1, None)]);
        assert_eq!(
            run(3),
            vec![
                (None, 0, Some(1)),
                (Some(0), 1, Some(2)),
                (Some(1), 2, None)
            ]
        );
        let thirty = run(30);
        assert_eq!(thirty.len(), 30);
        for (k, &(p, c, n)) in thirty.iter().enumerate() {
            let k = k as u64;
            assert_eq!(c, k);
            assert_eq!(p, k.checked_sub(1));
            assert_eq!(n, (k < 29).then_some(k + 1));
        }
    }

    #[test]
    fn refuses_unbounded_growth_and_late_pushes() {
        let mut w = Window::new();
        w.push(frame(0)).unwrap();
        w.push(frame(1)).unwrap();
        assert!(w.push(frame(2)).is_err());
        assert!(matches!(w.pop(), Pop::Ready(_)));
        w.push(frame(2)).unwrap();
        w.flush();
        assert!(w.push(frame(3)).is_err());
    }

    fn valued(i: u64, v: f32) -> Frame {
        let mut f = frame(i);
        f.planes[0].data_mut()[0] = v;
        f
    }

    /// Pushes frames with these values, popping eagerly, and returns (prev,
    /// cur, next) indices of each triple.
    fn run_values(rule: Repeats, values: &[f32]) -> Vec<(Option<u64>, u64, Option<u64>)> {
        let mut w = Window::with_repeats(rule);
        let mut out = Vec::new();
        let mut drain = |w: &mut Window| {
            while let Pop::Ready(t) = w.pop() {
                out.push((
                    t.prev.map(|f| f.meta.index),
                    t.cur.meta.index,
                    t.next.map(|f| f.meta.index),
                ));
            }
        };
        for (i, &v) in values.iter().enumerate() {
            w.push(valued(i as u64, v)).unwrap();
            drain(&mut w);
        }
        w.flush();
        drain(&mut w);
        out
    }

    #[test]
    fn the_next_neighbour_looks_past_repeats() {
        let vals = [1.0, 1.0, 1.0, 5.0, 5.0, 9.0, 9.0];
        assert_eq!(
            run_values(Repeats::Exact, &vals),
            vec![
                (None, 0, Some(3)),
                (Some(0), 1, Some(3)),
                (Some(1), 2, Some(3)),
                (Some(2), 3, Some(5)),
                (Some(3), 4, Some(5)),
                // Only repeats are left: no neighbour with motion.
                (Some(4), 5, None),
                (Some(5), 6, None),
            ]
        );
        // Off: the next frame, as always.
        let off = run_values(Repeats::Off, &vals);
        assert!(off.iter().all(|&(_, c, n)| n == (c < 6).then_some(c + 1)));
        // Exact ignores a change of 0.4 codes; near takes it as a repeat
        // (below half a code RMS), but not a change of one code.
        let vals = [1.0, 1.4, 9.0];
        assert_eq!(run_values(Repeats::Exact, &vals)[0], (None, 0, Some(1)));
        assert_eq!(run_values(Repeats::Near, &vals)[0], (None, 0, Some(2)));
        assert_eq!(
            run_values(Repeats::Near, &[1.0, 2.0])[0],
            (None, 0, Some(1))
        );
    }

    #[test]
    fn a_long_still_keeps_the_window_bounded() {
        let still = [3.0; 3 * MAX_LOOKAHEAD + 2];
        let mut w = Window::with_repeats(Repeats::Exact);
        let mut seen = Vec::new();
        for (i, &v) in still.iter().enumerate() {
            w.push(valued(i as u64, v)).unwrap();
            assert!(w.pending.len() <= MAX_LOOKAHEAD + 1);
            while let Pop::Ready(t) = w.pop() {
                seen.push((t.cur.meta.index, t.next.map(|f| f.meta.index)));
            }
        }
        w.flush();
        while let Pop::Ready(t) = w.pop() {
            seen.push((t.cur.meta.index, t.next.map(|f| f.meta.index)));
        }
        // Every frame once, in order; past the look-ahead the next frame.
        assert_eq!(seen.len(), still.len());
        for (k, &(c, n)) in seen.iter().enumerate() {
            assert_eq!(c, k as u64);
            if k + MAX_LOOKAHEAD < still.len() {
                assert_eq!(n, Some(k as u64 + 1));
            }
        }
    }

    /// (cur, next, ahead) of each triple of a window looking ahead.
    fn run_ahead(rule: Repeats, values: &[f32]) -> Vec<(u64, Option<u64>, Option<u64>)> {
        let mut w = Window::with_repeats(rule).with_ahead();
        let mut out = Vec::new();
        let mut drain = |w: &mut Window| {
            while let Pop::Ready(t) = w.pop() {
                let idx = |f: Option<Arc<Frame>>| f.map(|f| f.meta.index);
                out.push((t.cur.meta.index, idx(t.next), idx(t.ahead)));
            }
        };
        for (i, &v) in values.iter().enumerate() {
            w.push(valued(i as u64, v)).unwrap();
            assert!(w.pending.len() <= 2 * MAX_LOOKAHEAD + 2);
            drain(&mut w);
        }
        w.flush();
        drain(&mut w);
        out
    }

    #[test]
    fn looking_ahead_gives_the_next_frames_neighbour() {
        let vals = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(
            run_ahead(Repeats::Off, &vals),
            vec![
                (0, Some(1), Some(2)),
                (1, Some(2), Some(3)),
                (2, Some(3), None),
                (3, None, None)
            ]
        );
        assert_eq!(run_ahead(Repeats::Off, &[1.0]), vec![(0, None, None)]);
        // The frame ahead is the next neighbour's own next neighbour, past
        // repeats; the triples are otherwise those of a plain window.
        let vals = [1.0, 1.0, 5.0, 5.0, 9.0, 9.0, 9.0, 2.0];
        let ahead = run_ahead(Repeats::Exact, &vals);
        assert_eq!(ahead[0], (0, Some(2), Some(4)));
        assert_eq!(ahead[2], (2, Some(4), Some(7)));
        assert_eq!(ahead[4], (4, Some(7), None));
        let plain = run_values(Repeats::Exact, &vals);
        assert_eq!(ahead.len(), plain.len());
        for (a, p) in ahead.iter().zip(&plain) {
            assert_eq!((a.0, a.1), (p.1, p.2));
        }
        // A long still stays bounded (checked on every push) and complete.
        let still = [3.0; 3 * MAX_LOOKAHEAD + 2];
        assert_eq!(run_ahead(Repeats::Exact, &still).len(), still.len());
    }

    #[test]
    fn near_repeats_are_measured_in_8_bit_codes() {
        let fmt = PixelFormat::new(Chroma::Mono, 10).unwrap();
        let a = Frame::new(fmt, 4, 4, FrameMeta::default());
        let mut b = a.clone();
        // RMS 0.5 (8-bit) at 10 bits is 2 codes: all 16 samples off by 2.
        b.planes[0].data_mut().fill(2.0);
        assert!(Repeats::Near.matches(&a, &b));
        b.planes[0].data_mut()[0] = 3.0;
        assert!(!Repeats::Near.matches(&a, &b));
        assert!(!Repeats::Exact.matches(&a, &b));
        assert!(Repeats::Exact.matches(&a, &a.clone()));
        let small = Frame::new(fmt, 2, 2, FrameMeta::default());
        assert!(!Repeats::Near.matches(&a, &small));
    }

    #[test]
    fn metadata_stays_with_its_frame() {
        let mut w = Window::new();
        w.push(frame(7)).unwrap();
        w.flush();
        match w.pop() {
            Pop::Ready(t) => assert_eq!(t.cur.meta.pts, Some(70)),
            other => panic!("{other:?}"),
        }
        assert!(matches!(w.pop(), Pop::Done));
    }
}
