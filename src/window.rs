//! The sliding three-frame window: previous, current, next.
//!
//! A push/pop/flush state machine (after gifski's `denoise.rs`): push frames
//! in stream order, pop a [`Triple`] for every frame once its successor has
//! arrived (or the stream has ended), and the window emits exactly one
//! triple per pushed frame, in order, whatever the clip's length. It holds
//! at most three frames; frames are shared (`Arc`) so a frame appears in up
//! to three triples without copies.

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

/// The window state machine.
#[derive(Debug, Default)]
pub struct Window {
    prev: Option<Arc<Frame>>,
    /// Frames pushed but not yet emitted as current: at most two.
    pending: VecDeque<Arc<Frame>>,
    flushed: bool,
}

impl Window {
    pub fn new() -> Self {
        Self::default()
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
        if self.pending.len() >= 2 {
            return Err(Error::InvalidArgument(
                "window is full: pop before pushing more".into(),
            ));
        }
        self.pending.push_back(Arc::new(frame));
        Ok(())
    }

    /// Marks the end of the stream; the last frame is then emitted without
    /// a next neighbour.
    pub fn flush(&mut self) {
        self.flushed = true;
    }

    /// The next triple, if it is complete.
    pub fn pop(&mut self) -> Pop<Triple> {
        let ready = self.pending.len() >= 2 || (self.flushed && !self.pending.is_empty());
        if !ready {
            return if self.flushed { Pop::Done } else { Pop::NotYet };
        }
        let cur = self.pending.pop_front().expect("checked non-empty");
        let next = self.pending.front().cloned();
        let prev = self.prev.replace(cur.clone());
        Pop::Ready(Triple { prev, cur, next })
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
