//! Splitting one video into shards that separate runs (machines, jobs of
//! a batch engine) process, and putting them back together.
//!
//! A [`Plan`] cuts an input's frames into consecutive ranges. Each
//! [`Shard`] *owns* its range (it writes exactly those frames) and *reads*
//! a little more on each side: the frames before it that the temporal
//! window and dynamic SR need to reach the state a single run would have
//! at its first frame ([`Context::before`]), and the frames after it that
//! its last frames' window looks at ([`Context::after`]). The frames read
//! but not owned are processed and dropped ([`Keep`]).
//!
//! Where the container marks keyframes, a cut moves to the nearest one
//! within a quarter of a shard, so that each shard starts where the input
//! can be decoded from (frames are identified by number either way, so a
//! cut between keyframes is still exact, only its reading decodes a little
//! more).
//!
//! What a shard cannot reproduce exactly is dynamic SR's state: the prior
//! (the previous HR output) is rebuilt from the warm-up frames, not carried
//! over. Its influence decays geometrically; with the default warm-up
//! ([`DEFAULT_WARM_UP`]) the first frame of a shard measured within 80 dB
//! of the single run on real footage (see the README's scale-out section).
//!
//! The plan is saved as JSON ([`Plan::to_json`], [`Plan::from_json`]) for
//! `flowsr join`, which checks each shard's output against it.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::frame::{Frame, Packed};
use crate::io::Sink;

/// Frames read before a shard's first frame, beyond the window's one, by
/// default. Measured on carphone (x2, frames 30-39 of a run started `W`
/// frames early, against a single run): the first frame reaches 55 dB at
/// W = 1, 62 at 2, 72 (balanced) / 76 (realtime) at 4, 84 / identical at
/// 8 (realtime before its prior was dropped under `bi`; now it keeps no
/// state there). Eight frames are a few percent of a shard of a few
/// hundred.
pub const DEFAULT_WARM_UP: u64 = 8;

/// Version of the plan file format ([`Plan::to_json`]).
pub const PLAN_VERSION: u32 = 1;

/// How to cut the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Into this many shards of about equal length.
    Shards(u64),
    /// Into shards of about this many frames.
    Frames(u64),
}

/// Frames a shard reads beyond its own, on each side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Context {
    pub before: u64,
    pub after: u64,
}

impl Context {
    /// The context of the temporal window (one frame on each side, plus
    /// `lookahead` for a repeats rule that looks further ahead) with
    /// `warm_up` more frames before for dynamic SR.
    pub fn for_window(lookahead: u64, warm_up: u64) -> Self {
        Context {
            before: 1 + warm_up,
            after: 1 + lookahead,
        }
    }
}

/// One shard: the frames it owns and the frames it reads (both half-open
/// ranges of frame numbers, 0 being the input's first frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u64,
    /// The first frame it writes.
    pub start: u64,
    /// One past the last frame it writes.
    pub end: u64,
    /// The first frame it reads (`start` minus the context, at least 0).
    pub read_start: u64,
    /// One past the last frame it reads.
    pub read_end: u64,
    /// The pts of frame `start` in the input's time base, when the input
    /// has timestamps (`flowsr join` puts the shard's video there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_pts: Option<i64>,
}

impl Shard {
    /// Frames it writes.
    pub fn len(&self) -> u64 {
        self.end - self.start
    }

    /// True if it writes no frame (never, in a plan).
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// What a plan needs to know about its input (see `io::index`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct InputIndex {
    pub frames: u64,
    /// Frame numbers of the keyframes, ascending; empty when every frame
    /// can be decoded on its own (Y4M, images, intra-only codecs).
    pub keyframes: Vec<u64>,
    /// Each frame's pts in presentation order, when the input has them.
    pub pts: Vec<i64>,
    /// The time base of `pts` as (numerator, denominator) seconds.
    pub time_base: Option<(i32, i32)>,
    pub frame_rate: Option<(u32, u32)>,
}

/// A video cut into shards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub version: u32,
    /// The input as it was named to `flowsr plan`.
    pub input: String,
    /// The input's frames.
    pub frames: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_rate: Option<(u32, u32)>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_base: Option<(i32, i32)>,
    pub context: Context,
    pub shards: Vec<Shard>,
}

impl Plan {
    /// Cuts `index`'s frames as `split` says, each shard reading `context`
    /// more. Fewer shards than asked come out when the input has fewer
    /// frames than shards.
    pub fn new(input: &str, index: &InputIndex, split: Split, context: Context) -> Result<Plan> {
        let frames = index.frames;
        if frames == 0 {
            return Err(Error::InvalidArgument(format!(
                "{input} has no frames to split"
            )));
        }
        let cuts = cuts(frames, &index.keyframes, split)?;
        let shards = cuts
            .windows(2)
            .enumerate()
            .map(|(i, w)| Shard {
                index: i as u64,
                start: w[0],
                end: w[1],
                read_start: w[0].saturating_sub(context.before),
                read_end: w[1].saturating_add(context.after).min(frames),
                start_pts: index.pts.get(w[0] as usize).copied(),
            })
            .collect();
        Ok(Plan {
            version: PLAN_VERSION,
            input: input.to_string(),
            frames,
            frame_rate: index.frame_rate,
            time_base: index.time_base,
            context,
            shards,
        })
    }

    /// The plan as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        // A plan holds only numbers and a string: serialising cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Reads a plan written by [`Plan::to_json`], checking that its shards
    /// are consecutive, non-empty and cover its frames.
    pub fn from_json(text: &str) -> Result<Plan> {
        let plan: Plan = serde_json::from_str(text)
            .map_err(|e| Error::InvalidArgument(format!("not a flowsr plan: {e}")))?;
        if plan.version != PLAN_VERSION {
            return Err(Error::Unsupported(format!(
                "the plan is version {}, this flowsr reads version {PLAN_VERSION}",
                plan.version
            )));
        }
        let mut next = 0;
        for (i, s) in plan.shards.iter().enumerate() {
            let ok = s.index == i as u64
                && s.start == next
                && s.end > s.start
                && s.read_start <= s.start
                && s.read_end >= s.end
                && s.read_end <= plan.frames;
            if !ok {
                return Err(Error::InvalidArgument(format!(
                    "the plan's shard {i} ({}..{}) does not follow on from the one before \
                     (the plan was edited or damaged)",
                    s.start, s.end
                )));
            }
            next = s.end;
        }
        if next != plan.frames || plan.shards.is_empty() {
            return Err(Error::InvalidArgument(format!(
                "the plan's shards cover {next} of its {} frames",
                plan.frames
            )));
        }
        Ok(plan)
    }
}

/// The frame numbers where shards start, then the end: `[0, .., frames]`.
fn cuts(frames: u64, keyframes: &[u64], split: Split) -> Result<Vec<u64>> {
    let n = match split {
        Split::Shards(0) | Split::Frames(0) => {
            return Err(Error::InvalidArgument(
                "a plan needs at least one shard of at least one frame".into(),
            ));
        }
        Split::Shards(n) => n.min(frames),
        Split::Frames(k) => frames.div_ceil(k),
    };
    let ideal = |i: u64| match split {
        Split::Frames(k) => i * k,
        // Rounded to the nearest frame, so the lengths differ by at most one.
        Split::Shards(_) => ((i as u128 * frames as u128 * 2 + n as u128) / (2 * n as u128)) as u64,
    };
    let reach = frames / n / 4;
    let mut cuts = vec![0];
    for i in 1..n {
        let at = ideal(i);
        let snapped = nearest(keyframes, at)
            .filter(|&k| k.abs_diff(at) <= reach)
            .unwrap_or(at);
        if snapped > *cuts.last().unwrap_or(&0) && snapped < frames {
            cuts.push(snapped);
        }
    }
    cuts.push(frames);
    Ok(cuts)
}

/// The keyframe nearest `at` (the earlier one on a tie).
fn nearest(keyframes: &[u64], at: u64) -> Option<u64> {
    let i = keyframes.partition_point(|&k| k < at);
    let after = keyframes.get(i).copied();
    let before = i.checked_sub(1).map(|j| keyframes[j]);
    match (before, after) {
        (Some(b), Some(a)) if at - b <= a - at => Some(b),
        (_, Some(a)) => Some(a),
        (b, None) => b,
    }
}

/// A sink that writes only the frames numbered `start..end` (by
/// `meta.index`) to the sink it wraps and drops the rest: a shard's
/// context frames.
pub struct Keep<S> {
    inner: S,
    start: u64,
    end: u64,
    written: u64,
}

impl<S: Sink> Keep<S> {
    pub fn new(inner: S, start: u64, end: u64) -> Self {
        Keep {
            inner,
            start,
            end,
            written: 0,
        }
    }
}

impl<S: Sink> Sink for Keep<S> {
    fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        if (self.start..self.end).contains(&frame.meta.index) {
            self.written += 1;
            self.inner.write_frame(frame)?;
        }
        Ok(())
    }

    fn write_packed(&mut self, frame: &Packed) -> Result<()> {
        if (self.start..self.end).contains(&frame.meta.index) {
            self.written += 1;
            self.inner.write_packed(frame)?;
        }
        Ok(())
    }

    fn takes_packed(&self) -> bool {
        self.inner.takes_packed()
    }

    fn finish(&mut self) -> Result<()> {
        self.inner.finish()?;
        let wanted = self.end - self.start;
        if self.written != wanted {
            return Err(Error::InvalidArgument(format!(
                "the shard should have written frames {}..{} ({wanted}), but the input gave \
                 {} of them (is it the input the plan was made for?)",
                self.start, self.end, self.written
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(frames: u64, keyframes: &[u64]) -> InputIndex {
        InputIndex {
            frames,
            keyframes: keyframes.to_vec(),
            pts: (0..frames as i64).map(|i| 1000 + 512 * i).collect(),
            time_base: Some((1, 12800)),
            frame_rate: Some((25, 1)),
        }
    }

    fn ranges(p: &Plan) -> Vec<(u64, u64, u64, u64)> {
        p.shards
            .iter()
            .map(|s| (s.read_start, s.start, s.end, s.read_end))
            .collect()
    }

    #[test]
    fn shards_are_even_and_read_their_context() {
        let c = Context::for_window(0, 3);
        let p = Plan::new("in", &index(100, &[]), Split::Shards(4), c).unwrap();
        assert_eq!(
            ranges(&p),
            [
                (0, 0, 25, 26),
                (21, 25, 50, 51),
                (46, 50, 75, 76),
                (71, 75, 100, 100)
            ]
        );
        assert_eq!(p.shards[1].start_pts, Some(1000 + 512 * 25));
        // Lengths differ by at most one; more shards than frames give one a frame.
        let p = Plan::new("in", &index(10, &[]), Split::Shards(3), c).unwrap();
        let lens: Vec<u64> = p.shards.iter().map(Shard::len).collect();
        assert_eq!(lens, [3, 4, 3]);
        let p = Plan::new("in", &index(2, &[]), Split::Shards(5), c).unwrap();
        assert_eq!(p.shards.len(), 2);
        let p = Plan::new("in", &index(10, &[]), Split::Frames(4), c).unwrap();
        let lens: Vec<u64> = p.shards.iter().map(Shard::len).collect();
        assert_eq!(lens, [4, 4, 2]);
        assert!(Plan::new("in", &index(10, &[]), Split::Shards(0), c).is_err());
        assert!(Plan::new("in", &index(0, &[]), Split::Shards(2), c).is_err());
    }

    #[test]
    fn cuts_move_to_a_keyframe_within_a_quarter_shard() {
        let c = Context::for_window(0, 0);
        // Keyframes every 12: the ideal cuts 25, 50, 75 go to 24, 48, 72.
        let keys: Vec<u64> = (0..100).step_by(12).collect();
        let p = Plan::new("in", &index(100, &keys), Split::Shards(4), c).unwrap();
        let starts: Vec<u64> = p.shards.iter().map(|s| s.start).collect();
        assert_eq!(starts, [0, 24, 48, 72]);
        // A keyframe too far from a cut leaves it where it was.
        let p = Plan::new("in", &index(100, &[0, 60]), Split::Shards(4), c).unwrap();
        let starts: Vec<u64> = p.shards.iter().map(|s| s.start).collect();
        assert_eq!(starts, [0, 25, 50, 75]);
        assert_eq!(nearest(&[0, 10, 20], 15), Some(10));
        assert_eq!(nearest(&[0, 10, 20], 16), Some(20));
        assert_eq!(nearest(&[0, 10, 20], 99), Some(20));
        assert_eq!(nearest(&[], 3), None);
    }

    #[test]
    fn a_plan_round_trips_and_a_damaged_one_is_refused() {
        let c = Context::for_window(4, 8);
        let p = Plan::new("a b.mp4", &index(1000, &[0, 250, 500]), Split::Shards(3), c).unwrap();
        let back = Plan::from_json(&p.to_json()).unwrap();
        assert_eq!(back, p);
        let mut gap = p.clone();
        gap.shards[1].start += 1;
        assert!(Plan::from_json(&gap.to_json()).is_err());
        let mut short = p.clone();
        short.frames += 1;
        assert!(Plan::from_json(&short.to_json()).is_err());
        let mut future = p.clone();
        future.version = 99;
        let e = Plan::from_json(&future.to_json()).unwrap_err().to_string();
        assert!(e.contains("version 99"), "{e}");
        assert!(Plan::from_json("{}").is_err());
        assert!(Plan::from_json("not json").is_err());
    }

    struct Indices(Vec<u64>, bool);

    impl Sink for Indices {
        fn write_frame(&mut self, frame: &Frame) -> Result<()> {
            self.0.push(frame.meta.index);
            Ok(())
        }
        fn finish(&mut self) -> Result<()> {
            self.1 = true;
            Ok(())
        }
    }

    #[test]
    fn keep_writes_only_the_owned_frames_and_checks_their_count() {
        use crate::frame::{Chroma, FrameMeta, PixelFormat};
        let format = PixelFormat::new(Chroma::Mono, 8).unwrap();
        let frame = |index| Frame::new(format, 1, 1, FrameMeta { index, pts: None });
        let mut k = Keep::new(Indices(Vec::new(), false), 3, 6);
        for i in 1..8 {
            k.write_frame(&frame(i)).unwrap();
        }
        k.finish().unwrap();
        assert_eq!(k.inner.0, [3, 4, 5]);
        assert!(k.inner.1);
        let mut short = Keep::new(Indices(Vec::new(), false), 3, 6);
        short.write_frame(&frame(3)).unwrap();
        let e = short.finish().unwrap_err().to_string();
        assert!(e.contains("1 of them"), "{e}");
    }
}
