//! The files of sharding (see [`crate::shard`]): indexing an input for a
//! plan, and joining shard outputs into one output.
//!
//! - [`index`]: a video file's frames, keyframes and pts from its packets
//!   (`io::ffmpeg::index`); a Y4M file or image sequence by counting its
//!   frames (every frame is a keyframe).
//! - [`join`]: Y4M shards are concatenated frame by frame under one header
//!   (they must agree on size, format and rate); video file shards are
//!   stream-copied into one file with the input's other streams
//!   (`io::ffmpeg::join`). Either way nothing is re-encoded, each shard
//!   must hold exactly the frames the plan gives it, and an output that
//!   would overwrite a shard or the input is refused.

use super::{Kind, Sink, Source, check_not_overwriting, kind_of, open_source};
use crate::error::{Error, Result};
use crate::frame::Limits;
use crate::shard::{InputIndex, Plan};

/// What [`index`] needs to know about `path`.
pub fn index(path: &str, limits: Limits) -> Result<InputIndex> {
    if path == "-" {
        return Err(Error::InvalidArgument(
            "a plan needs an input file (shards read it again), not standard input".into(),
        ));
    }
    if kind_of(path)? == Kind::Video {
        return video_index(path);
    }
    let mut source = open_source(path, limits)?;
    let frames = match source.info().frame_count {
        Some(n) => n,
        None => source.skip(u64::MAX)?,
    };
    Ok(InputIndex {
        frames,
        keyframes: Vec::new(),
        pts: Vec::new(),
        time_base: None,
        frame_rate: source.info().frame_rate,
    })
}

#[cfg(feature = "ffmpeg")]
fn video_index(path: &str) -> Result<InputIndex> {
    super::ffmpeg::index::scan(path)
}

#[cfg(not(feature = "ffmpeg"))]
fn video_index(path: &str) -> Result<InputIndex> {
    Err(super::needs_ffmpeg(path))
}

/// Frames (and, for video files, copied packets) a join wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Joined {
    pub frames: u64,
    pub copied: u64,
}

/// Joins `shards` (shard i's output is `shards[i]`) into `output`,
/// copying the other streams of `original` (a video file input, normally
/// the plan's) when given. A failed join leaves no output behind.
pub fn join(
    plan: &Plan,
    shards: &[String],
    output: &str,
    original: Option<&str>,
    limits: Limits,
) -> Result<Joined> {
    if shards.len() != plan.shards.len() {
        return Err(Error::InvalidArgument(format!(
            "the plan has {} shards, but {} shard outputs were given",
            plan.shards.len(),
            shards.len()
        )));
    }
    for input in shards.iter().map(String::as_str).chain(original) {
        check_not_overwriting(input, output)?;
    }
    let kind = kind_of(output)?;
    for s in shards {
        let k = kind_of(s)?;
        if k != kind || k == Kind::Image {
            return Err(Error::InvalidArgument(format!(
                "{s}: shards join into an output of their own kind (Y4M into .y4m or -, \
                 video files into a video file), not into {output}"
            )));
        }
    }
    match kind {
        Kind::Video => join_video(plan, shards, output, original),
        _ => join_y4m(plan, shards, output, limits),
    }
}

#[cfg(feature = "ffmpeg")]
fn join_video(
    plan: &Plan,
    shards: &[String],
    output: &str,
    original: Option<&str>,
) -> Result<Joined> {
    super::ffmpeg::join::join(plan, shards, output, original)
}

#[cfg(not(feature = "ffmpeg"))]
fn join_video(
    _plan: &Plan,
    shards: &[String],
    _output: &str,
    _original: Option<&str>,
) -> Result<Joined> {
    Err(super::needs_ffmpeg(&shards[0]))
}

fn join_y4m(plan: &Plan, shards: &[String], output: &str, limits: Limits) -> Result<Joined> {
    let mut sources = Vec::with_capacity(shards.len());
    for s in shards {
        sources.push(super::y4m::Y4mReader::open(s, limits)?);
    }
    let info = sources[0].info().clone();
    for (s, src) in shards.iter().zip(&sources).skip(1) {
        let i = src.info();
        if (i.width, i.height, i.format, i.frame_rate)
            != (info.width, info.height, info.format, info.frame_rate)
        {
            return Err(Error::InvalidArgument(format!(
                "{s} is {}x{} {:?} at {:?} fps, the first shard {}x{} {:?} at {:?}: \
                 run every shard with the same flags",
                i.width,
                i.height,
                i.format,
                i.frame_rate,
                info.width,
                info.height,
                info.format,
                info.frame_rate
            )));
        }
    }
    let mut sink = super::y4m::Y4mWriter::create(output, &info)?;
    let result = (|| {
        let mut frames = 0;
        for ((path, src), shard) in shards.iter().zip(&mut sources).zip(&plan.shards) {
            let mut n = 0;
            while let Some(frame) = src.read_frame()? {
                n += 1;
                if n > shard.len() {
                    break;
                }
                sink.write_frame(&frame)?;
            }
            if n != shard.len() {
                return Err(Error::InvalidArgument(format!(
                    "{path} has {} frames, but the plan gives its shard {} \
                     (is it the right shard, and did its run finish?)",
                    if n > shard.len() {
                        "more".to_string()
                    } else {
                        n.to_string()
                    },
                    shard.len()
                )));
            }
            frames += n;
        }
        sink.finish()?;
        Ok(Joined { frames, copied: 0 })
    })();
    if result.is_err() && output != "-" {
        super::remove_failed_output(output);
    }
    result
}
