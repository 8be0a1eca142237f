//! What a shard plan needs from a video file, read from its packets
//! without decoding: the video stream's frame count, its keyframes and
//! each frame's pts.
//!
//! Frames are numbered as [`FfmpegSource`](super::FfmpegSource) numbers
//! them: by presentation order, which a skip finds by time (frame `n` is at
//! the stream's start plus `n` frame durations). A shard is named by frame
//! numbers, so the numbers must mean the same in every run: a stream whose
//! frames are not at those times (variable frame rate, gaps) is refused
//! with a message, rather than cut into shards that overlap or miss frames.

use ff::format::context::Input;
use ffmpeg_next as ff;

use super::demux::{frame_time, video_stream};
use super::{av_error, init};
use crate::error::{Error, Result};
use crate::shard::InputIndex;

/// Reads `path`'s packets and indexes its video stream.
pub fn scan(path: &str) -> Result<InputIndex> {
    init()?;
    let mut input: Input =
        ff::format::input(path).map_err(|e| av_error(format!("cannot open {path}"), e))?;
    let (video, tb, rate, start_ts) = video_stream(&input, path)?;
    let Some(rate) = rate else {
        return Err(Error::Unsupported(format!(
            "{path}: the video stream states no frame rate; sharding needs one \
             (convert it to a constant rate first, e.g. ffmpeg -i IN -r 25 OUT)"
        )));
    };
    // (pts, keyframe) of each video packet, in decode order.
    let mut packets: Vec<(i64, bool)> = Vec::new();
    let mut missing = 0u64;
    for (stream, packet) in input.packets() {
        if stream.index() != video {
            continue;
        }
        match packet.pts().or(packet.dts()) {
            Some(t) => packets.push((t, packet.is_key())),
            None => missing += 1,
        }
    }
    if missing > 0 {
        return Err(Error::Unsupported(format!(
            "{path}: {missing} video packets have no timestamp; sharding needs them \
             (remux it first, e.g. ffmpeg -i IN -c copy OUT.mkv)"
        )));
    }
    packets.sort_by_key(|p| p.0);
    let frames = packets.len() as u64;
    // A frame more than half a frame from where a skip would look for it
    // breaks the numbering.
    let half = frame_time(0, tb, rate, 1).unwrap_or(1).max(1) / 2;
    for (n, &(t, _)) in packets.iter().enumerate() {
        let expected = frame_time(start_ts, tb, rate, n as u64).unwrap_or(t);
        if t.abs_diff(expected) > half as u64 {
            return Err(Error::Unsupported(format!(
                "{path}: frame {n} is at {:.3} s, not at {:.3} s as a constant {}/{} fps \
                 stream has it; sharding needs a constant frame rate (convert first, \
                 e.g. ffmpeg -i IN -fps_mode cfr -r {}/{} OUT)",
                seconds(t - start_ts, tb),
                seconds(expected - start_ts, tb),
                rate.numerator(),
                rate.denominator(),
                rate.numerator(),
                rate.denominator(),
            )));
        }
    }
    let keyframes: Vec<u64> = packets
        .iter()
        .enumerate()
        .filter(|(_, p)| p.1)
        .map(|(n, _)| n as u64)
        .collect();
    // Every frame a keyframe: no cut needs moving.
    let keyframes = if keyframes.len() as u64 == frames {
        Vec::new()
    } else {
        keyframes
    };
    Ok(InputIndex {
        frames,
        keyframes,
        pts: packets.into_iter().map(|p| p.0).collect(),
        time_base: Some((tb.numerator(), tb.denominator())),
        frame_rate: Some((rate.numerator() as u32, rate.denominator() as u32)),
    })
}

fn seconds(t: i64, tb: ff::Rational) -> f64 {
    t as f64 * tb.numerator() as f64 / tb.denominator() as f64
}
