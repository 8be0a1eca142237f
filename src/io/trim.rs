//! Part of a stream: a start (a frame number or a time) and a frame count,
//! as ffmpeg's `-ss` and `-frames:v`.
//!
//! [`Trim`] wraps any [`Source`]: it moves past the frames before the start
//! with [`Source::skip`] (which a seekable source does without decoding
//! them) and ends the stream after the count. Frames keep their place in the
//! source (`meta.index` and pts are the source's); it is the video file
//! output that starts at 0, from the origin the FFmpeg source records as it
//! delivers the first frame after the skip (see "A start" in
//! `io::ffmpeg`), as `ffmpeg -ss` does.

use super::{Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::Frame;

/// Where a trimmed stream starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// The frame with this index (0 is the first).
    Frame(u64),
    /// The first frame at or after this time in seconds, by the stream's
    /// frame rate (frame `ceil(t x fps)`; exact for constant-rate streams).
    Seconds(f64),
}

impl Start {
    /// The frame index this start names in a stream described by `info`.
    pub fn frame(self, info: &StreamInfo) -> Result<u64> {
        match self {
            Start::Frame(n) => Ok(n),
            Start::Seconds(t) if !(t.is_finite() && t >= 0.0) => Err(Error::InvalidArgument(
                format!("start time {t} is not a time (seconds, 0 or more)"),
            )),
            Start::Seconds(t) => {
                let Some((num, den)) = info.frame_rate.filter(|r| r.0 > 0 && r.1 > 0) else {
                    return Err(Error::InvalidArgument(
                        "a start time needs the input's frame rate, which it does not state; \
                         give the start as a frame number"
                            .into(),
                    ));
                };
                // A tolerance of a millionth of a frame keeps 0.04 s at 25 fps
                // at frame 1, not 2, after rounding in the decimal input.
                let frames = t * num as f64 / den as f64;
                Ok((frames - 1e-6).ceil().max(0.0) as u64)
            }
        }
    }
}

impl std::str::FromStr for Start {
    type Err = String;

    /// `N` is a frame number; `Ns` or `N.Ns` are seconds; `[HH:]MM:SS[.mmm]`
    /// is a time as ffmpeg writes it.
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = || {
            format!(
                "{s:?} is not a start: give a frame number (250), seconds (10s, 2.5s) \
                 or a time (01:30, 1:02:03.5)"
            )
        };
        let seconds = |v: &str| -> std::result::Result<f64, String> {
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() && x >= 0.0 && !v.starts_with('+') => Ok(x),
                _ => Err(bad()),
            }
        };
        if let Some(v) = s.strip_suffix('s') {
            return seconds(v).map(Start::Seconds);
        }
        if s.contains(':') {
            let parts: Vec<&str> = s.split(':').collect();
            if parts.len() > 3 {
                return Err(bad());
            }
            let (last, rest) = parts.split_last().ok_or_else(bad)?;
            let mut total = seconds(last)?;
            if total >= 60.0 {
                return Err(bad());
            }
            for (k, p) in rest.iter().rev().enumerate() {
                let n: u64 = p.parse().map_err(|_| bad())?;
                if k == 0 && rest.len() == 2 && n >= 60 {
                    return Err(bad());
                }
                total += n as f64 * 60f64.powi(k as i32 + 1);
            }
            return Ok(Start::Seconds(total));
        }
        s.parse::<u64>().map(Start::Frame).map_err(|_| bad())
    }
}

/// A source that starts at a frame and stops after a number of frames.
pub struct Trim {
    inner: Box<dyn Source>,
    info: StreamInfo,
    /// Frames still to be returned (`None`: to the end).
    left: Option<u64>,
    /// The first frame, read by `new`.
    pending: Option<Frame>,
}

impl Trim {
    /// Moves `inner` to `start` and limits it to `frames` frames. A start at
    /// or past the end is an error (there would be nothing to process).
    pub fn new(mut inner: Box<dyn Source>, start: Start, frames: Option<u64>) -> Result<Self> {
        let first = start.frame(inner.info())?;
        let passed = inner.skip(first)?;
        // The first frame is read here, so that a start at the end is an
        // error now, not an empty output later.
        let pending = if passed < first {
            None
        } else {
            inner.read_frame()?
        };
        if pending.is_none() {
            return Err(Error::InvalidArgument(format!(
                "the start, frame {first}, is at or past the end of the input ({passed} frames)"
            )));
        }
        let mut info = inner.info().clone();
        // Known only if the source knew its length (fewer may remain).
        info.frame_count = info
            .frame_count
            .map(|n| n.saturating_sub(first).min(frames.unwrap_or(u64::MAX)));
        Ok(Trim {
            inner,
            info,
            left: frames,
            pending,
        })
    }
}

impl Source for Trim {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        self.read_frame_in(None)
    }

    fn read_frame_in(&mut self, spare: Option<Frame>) -> Result<Option<Frame>> {
        if self.left == Some(0) {
            return Ok(None);
        }
        let frame = match self.pending.take() {
            Some(f) => Some(f),
            None => self.inner.read_frame_in(spare)?,
        };
        if frame.is_some() {
            self.left = self.left.map(|n| n - 1);
        }
        Ok(frame)
    }

    fn skip(&mut self, frames: u64) -> Result<u64> {
        let mut frames = self.left.map_or(frames, |n| n.min(frames));
        let mut done = 0;
        if frames > 0 && self.pending.take().is_some() {
            frames -= 1;
            done = 1;
        }
        done += self.inner.skip(frames)?;
        self.left = self.left.map(|n| n - done);
        Ok(done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};
    use crate::io::{ColorInfo, VideoTags};

    /// Frames whose single sample is their index.
    struct Counter {
        info: StreamInfo,
        next: u64,
        len: u64,
    }

    fn counter(len: u64, known: bool) -> Box<dyn Source> {
        let format = PixelFormat::new(Chroma::Mono, 8).unwrap();
        Box::new(Counter {
            info: StreamInfo {
                width: 1,
                height: 1,
                format,
                frame_rate: Some((25, 1)),
                frame_count: known.then_some(len),
                color: ColorInfo::guess_for_video(1, None),
                y4m_tokens: Vec::new(),
                tags: VideoTags::default(),
            },
            next: 0,
            len,
        })
    }

    impl Source for Counter {
        fn info(&self) -> &StreamInfo {
            &self.info
        }
        fn read_frame(&mut self) -> Result<Option<Frame>> {
            if self.next == self.len {
                return Ok(None);
            }
            let meta = FrameMeta {
                index: self.next,
                pts: Some(self.next as i64),
            };
            let mut f = Frame::new(self.info.format, 1, 1, meta);
            f.planes[0].data_mut()[0] = self.next as f32;
            self.next += 1;
            Ok(Some(f))
        }
    }

    fn indices(mut s: Trim) -> Vec<u64> {
        std::iter::from_fn(|| s.read_frame().unwrap())
            .map(|f| f.meta.index)
            .collect()
    }

    #[test]
    fn start_and_count_select_frames_that_keep_their_index() {
        let t = Trim::new(counter(10, true), Start::Frame(3), Some(4)).unwrap();
        assert_eq!(t.info().frame_count, Some(4));
        assert_eq!(indices(t), [3, 4, 5, 6]);
        let t = Trim::new(counter(10, true), Start::Frame(8), Some(4)).unwrap();
        assert_eq!(t.info().frame_count, Some(2));
        assert_eq!(indices(t), [8, 9]);
        let t = Trim::new(counter(10, false), Start::Frame(0), Some(2)).unwrap();
        assert_eq!(t.info().frame_count, None);
        assert_eq!(indices(t), [0, 1]);
        // 0.2 s at 25 fps is frame 5; 0.21 s is the next frame at or after it.
        let t = Trim::new(counter(10, true), Start::Seconds(0.2), None).unwrap();
        assert_eq!(indices(t), [5, 6, 7, 8, 9]);
        let t = Trim::new(counter(10, true), Start::Seconds(0.21), Some(1)).unwrap();
        assert_eq!(indices(t), [6]);
        for start in [10, 11] {
            let e = Trim::new(counter(10, true), Start::Frame(start), None);
            let e = e.err().unwrap().to_string();
            assert!(e.contains("at or past the end"), "{e}");
        }
        // Skipping through a trimmed source counts the frame read ahead.
        let mut t = Trim::new(counter(10, true), Start::Frame(2), Some(5)).unwrap();
        assert_eq!(t.skip(2).unwrap(), 2);
        assert_eq!(t.skip(9).unwrap(), 3);
        assert!(t.read_frame().unwrap().is_none());
    }

    #[test]
    fn starts_parse_like_ffmpeg_times() {
        let p = |s: &str| s.parse::<Start>();
        assert_eq!(p("250"), Ok(Start::Frame(250)));
        assert_eq!(p("2.5s"), Ok(Start::Seconds(2.5)));
        assert_eq!(p("01:30"), Ok(Start::Seconds(90.0)));
        assert_eq!(p("1:02:03.5"), Ok(Start::Seconds(3723.5)));
        for bad in [
            "", "-1", "1.5", "s", "-2s", "1:60", "1:60:00", "1:2:3:4", "nans", "infs",
        ] {
            assert!(p(bad).is_err(), "{bad:?}");
        }
    }
}
