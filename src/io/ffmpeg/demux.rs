//! Reading a video file: demux, decode the best video stream, convert.
//!
//! Timestamps: each frame's `pts` is FFmpeg's best-effort timestamp (the
//! frame's pts, or its packet's dts where the container has only those, as
//! AVI does), in the video stream's time base. Frames with none, or with
//! one not after the previous frame's, get the previous one plus a frame
//! duration (at least one tick), so pts always increase.
//!
//! Damage: every frame that can be decoded is returned; a read error, a
//! decode error or fewer frames than the container states makes the
//! source end with an error after them (the CLI then says how many frames
//! were written and exits non-zero). Fewer frames are fine when the last
//! one reaches the stream's stated end: an AVI index counts the frames a
//! variable-rate stream drops (empty entries, which the demuxer skips).
//!
//! Skipping (`--start`): [`Source::skip`] seeks to the keyframe at or before
//! the target's time (frame `n` is at the stream's start plus `n` frame
//! durations), then decodes and drops the frames before it; frames keep
//! their pts, and `meta.index` counts from the time. Without a frame rate
//! or a seekable input it reads and drops.
//!
//! A skip before the first frame makes the first frame delivered after it
//! the output's origin: the source records that frame's pts in the shared
//! muxer's state (for the sink) and from then on drops the copied packets
//! before it and shifts the others; the packets it reads while it skips
//! are held until then (see "A start" in the docs of [`super`]).

use std::sync::Arc;

use ff::format::Pixel;
use ff::media::Type;
use ff::software::scaling;
use ff::util::frame::video::Video as AvFrame;
use ffmpeg_next as ff;

use super::convert::{av_format, flowsr_format, is_direct, to_frame};
use super::{
    CopyRoute, Origin, RestOfInput, SharedMuxer, av_error, init, matrix_code, primaries_code,
    transfer_code, write_copied,
};
use crate::error::{Error, Result};
use crate::frame::{Frame, FrameMeta, Limits};
use crate::io::{ColorInfo, ColorRange, Matrix, Source, StreamInfo, VideoTags};

/// The copied packets and a start (`--start`; see the module docs).
enum Rebase {
    /// No skip before the first frame: packets are copied as they are.
    Off,
    /// Skipped; the origin is the next frame delivered. The copied packets
    /// read until then wait here.
    Holding(Vec<ff::Packet>),
    /// The origin, in the video stream's time base.
    At(i64),
}

/// Decodes the best video stream of a file.
pub struct FfmpegSource {
    /// `None` only once handed to the muxer, as the source is dropped.
    input: Option<ff::format::context::Input>,
    path: String,
    decoder: ff::decoder::Video,
    stream: usize,
    /// Ticks of one frame in the time base (for synthesised pts).
    frame_ticks: i64,
    time_base: ff::Rational,
    rate: Option<ff::Rational>,
    /// The stream's first pts (0 if not stated).
    start_ts: i64,
    /// The stream's start plus its stated duration, in the time base.
    stated_end: Option<i64>,
    /// A frame decoded by `skip`, returned by the next read.
    pending: Option<Frame>,
    info: StreamInfo,
    av_target: Pixel,
    scaler: Option<Scaler>,
    decoded: AvFrame,
    converted: AvFrame,
    next_index: u64,
    last_pts: Option<i64>,
    /// Copied streams: input stream index -> route.
    routes: Vec<Option<CopyRoute>>,
    muxer: Option<Arc<SharedMuxer>>,
    /// True once a frame was delivered by `read_frame`.
    started: bool,
    /// Where the copied packets stand with respect to a start.
    rebase: Rebase,
    sent_eof: bool,
    done: bool,
    damage: Vec<String>,
}

impl std::fmt::Debug for FfmpegSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FfmpegSource")
            .field("path", &self.path)
            .field("info", &self.info)
            .field("next_index", &self.next_index)
            .finish()
    }
}

fn rational(r: ff::Rational) -> Option<(i32, i32)> {
    (r.numerator() > 0 && r.denominator() > 0).then(|| (r.numerator(), r.denominator()))
}

impl FfmpegSource {
    /// Opens `path`, finds its best video stream and opens a decoder for it.
    pub fn open(path: &str, limits: Limits) -> Result<Self> {
        init()?;
        let input =
            ff::format::input(path).map_err(|e| av_error(format!("cannot open {path}"), e))?;
        let (index, time_base, rate, start_ts) = video_stream(&input, path)?;
        let stream = input.stream(index).ok_or_else(|| {
            Error::Unsupported(format!("{path}: no video stream (flowsr upscales video)"))
        })?;
        let frames = stream.frames();
        let stated_end = (stream.duration() > 0).then(|| start_ts + stream.duration());
        let mut ctx =
            ff::codec::context::Context::from_parameters(stream.parameters()).map_err(|e| {
                av_error(
                    format!("{path}: cannot read the video stream's parameters"),
                    e,
                )
            })?;
        ctx.set_threading(ff::threading::Config {
            kind: ff::threading::Type::Frame,
            count: 0,
            ..Default::default()
        });
        let mut dec = ctx.decoder();
        dec.set_packet_time_base(time_base);
        let decoder = dec.video().map_err(|e| {
            av_error(
                format!("{path}: cannot open a decoder for the video stream"),
                e,
            )
        })?;
        let (w, h) = (decoder.width() as u64, decoder.height() as u64);
        if w == 0 || h == 0 {
            return Err(Error::Unsupported(format!(
                "{path}: the video stream has no picture size"
            )));
        }
        limits.check_input(w, h)?;
        let format = flowsr_format(decoder.format())?;
        let range = match decoder.color_range() {
            ff::color::Range::JPEG => Some(ColorRange::Full),
            ff::color::Range::MPEG => Some(ColorRange::Limited),
            _ if matches!(
                decoder.format(),
                Pixel::YUVJ420P | Pixel::YUVJ422P | Pixel::YUVJ444P
            ) =>
            {
                Some(ColorRange::Full)
            }
            _ => None,
        };
        let rgb = super::convert::layout(decoder.format()).is_some_and(|l| l.rgb);
        let mut matrix = matrix_code(decoder.color_space());
        if rgb {
            // swscale converts RGB with BT.601 coefficients, limited range.
            matrix = Some(6);
        }
        let mut color = ColorInfo::guess_for_video(h as usize, if rgb { None } else { range });
        match matrix {
            Some(1) => color.matrix = Matrix::Bt709,
            Some(5 | 6) => color.matrix = Matrix::Bt601,
            _ => {}
        }
        let sar = decoder.aspect_ratio();
        let frame_rate = rate.and_then(rational).map(|(n, d)| (n as u32, d as u32));
        let frame_ticks = match rate {
            Some(r) => {
                let t = (time_base.denominator() as i64 * r.denominator() as i64)
                    / (time_base.numerator() as i64 * r.numerator() as i64).max(1);
                t.max(1)
            }
            None => 1,
        };
        let info = StreamInfo {
            width: w as usize,
            height: h as usize,
            format,
            frame_rate,
            frame_count: (frames > 0).then_some(frames as u64),
            color,
            y4m_tokens: Vec::new(),
            tags: VideoTags {
                time_base: rational(time_base),
                sample_aspect: rational(sar),
                primaries: primaries_code(decoder.color_primaries()),
                transfer: transfer_code(decoder.color_transfer_characteristic()),
                matrix,
                range_stated: range.is_some() && !rgb,
            },
        };
        let routes = vec![None; input.nb_streams() as usize];
        Ok(FfmpegSource {
            input: Some(input),
            path: path.to_string(),
            decoder,
            stream: index,
            frame_ticks,
            time_base,
            rate: rate.filter(|r| rational(*r).is_some()),
            start_ts,
            stated_end,
            pending: None,
            av_target: av_format(format)?,
            info,
            scaler: None,
            decoded: AvFrame::empty(),
            converted: AvFrame::empty(),
            next_index: 0,
            last_pts: None,
            routes,
            muxer: None,
            started: false,
            rebase: Rebase::Off,
            sent_eof: false,
            done: false,
            damage: Vec::new(),
        })
    }

    /// The demuxer, for a sink that copies its streams and chapters.
    pub(crate) fn input(&self) -> Option<(&ff::format::context::Input, usize)> {
        self.input.as_ref().map(|i| (i, self.stream))
    }

    /// Sends the packets of the routed streams to `muxer` from now on.
    pub(crate) fn copy_to(&mut self, muxer: Arc<SharedMuxer>, routes: Vec<(usize, CopyRoute)>) {
        for (i, r) in routes {
            if let Some(slot) = self.routes.get_mut(i) {
                *slot = Some(r);
            }
        }
        muxer.lock().source_attached = true;
        self.muxer = Some(muxer);
    }

    fn copy_packet(&mut self, packet: ff::Packet) -> Result<()> {
        let (Some(route), Some(muxer)) = (
            self.routes.get(packet.stream()).copied().flatten(),
            self.muxer.as_ref(),
        ) else {
            return Ok(());
        };
        let packet = match &mut self.rebase {
            Rebase::Off => packet,
            Rebase::Holding(held) => {
                held.push(packet);
                return Ok(());
            }
            Rebase::At(ts) => {
                let origin = Origin {
                    ts: *ts,
                    tb: self.time_base,
                };
                match origin.rebase(packet, route.in_tb) {
                    Some(p) => p,
                    None => return Ok(()),
                }
            }
        };
        let mut m = muxer.lock();
        if m.finished {
            return Ok(());
        }
        write_copied(&mut m.octx, route, packet)
    }

    /// While skipping, a frame at `ts` was decoded: the origin is after it,
    /// so the held packets before it will be dropped anyway; drop them now.
    fn prune_held(&mut self, ts: i64) {
        let Rebase::Holding(held) = &mut self.rebase else {
            return;
        };
        let bound = Origin {
            ts,
            tb: self.time_base,
        };
        let routes = &self.routes;
        held.retain(|p| {
            let tb = routes.get(p.stream()).copied().flatten().map(|r| r.in_tb);
            match (p.pts().or(p.dts()), tb) {
                (Some(t), Some(tb)) => bound.is_after(t, tb),
                _ => true,
            }
        });
    }

    /// `frame` is about to be delivered. If it is the first after a skip,
    /// it is the origin: recorded for the sink, and the held packets are
    /// copied (those at or after it, shifted).
    fn deliver(&mut self, frame: &Frame) -> Result<()> {
        self.started = true;
        if !matches!(self.rebase, Rebase::Holding(_)) {
            return Ok(());
        }
        let ts = frame.meta.pts.unwrap_or(self.start_ts);
        let Rebase::Holding(held) = std::mem::replace(&mut self.rebase, Rebase::At(ts)) else {
            return Ok(());
        };
        if let Some(muxer) = self.muxer.as_ref() {
            muxer.lock().origin = Some(Origin {
                ts,
                tb: self.time_base,
            });
        }
        for packet in held {
            self.copy_packet(packet)?;
        }
        Ok(())
    }

    fn make_frame(&mut self) -> Result<Frame> {
        let (w, h) = (self.decoded.width(), self.decoded.height());
        if w as usize != self.info.width || h as usize != self.info.height {
            return Err(Error::FrameChange {
                index: self.next_index,
                reason: format!(
                    "the video changes size from {}x{} to {w}x{h} (flowsr needs one size)",
                    self.info.width, self.info.height
                ),
            });
        }
        let pts = match self.decoded.timestamp() {
            Some(p) if self.last_pts.is_none_or(|l| p > l) => p,
            _ => self.last_pts.map_or(0, |l| l + self.frame_ticks),
        };
        self.last_pts = Some(pts);
        let meta = FrameMeta {
            index: self.next_index,
            pts: Some(pts),
        };
        self.next_index += 1;
        let src_format = self.decoded.format();
        if is_direct(src_format, self.av_target) {
            return to_frame(&self.decoded, self.info.format, meta);
        }
        if self.scaler.is_none() {
            let s = scaling::Context::get(
                src_format,
                w,
                h,
                self.av_target,
                w,
                h,
                scaling::Flags::BICUBIC
                    | scaling::Flags::ACCURATE_RND
                    | scaling::Flags::FULL_CHR_H_INT,
            )
            .map_err(|e| {
                av_error(
                    format!("cannot convert {src_format:?} to {:?}", self.av_target),
                    e,
                )
            })?;
            self.scaler = Some(Scaler(s));
        }
        if let Some(s) = self.scaler.as_mut() {
            s.0.run(&self.decoded, &mut self.converted).map_err(|e| {
                av_error(
                    format!("cannot convert frame {} from {src_format:?}", meta.index),
                    e,
                )
            })?;
        }
        to_frame(&self.converted, self.info.format, meta)
    }

    fn finish_error(&self) -> Option<Error> {
        let mut why = self.damage.clone();
        // The frames decoded reach the stated end: the missing ones were
        // never there (an AVI index's empty entries).
        let reaches_end = match (self.stated_end, self.last_pts) {
            (Some(end), Some(last)) => last + self.frame_ticks >= end,
            _ => false,
        };
        if let Some(n) = self.info.frame_count
            && self.next_index < n
            && !reaches_end
        {
            why.push(format!("the container states {n} frames"));
        }
        if why.is_empty() {
            return None;
        }
        Some(Error::Io {
            context: format!(
                "{}: the input is damaged or truncated: {} frames decoded ({})",
                self.path,
                self.next_index,
                why.join("; ")
            ),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, "damaged input"),
        })
    }
}

impl FfmpegSource {
    /// Decodes the next picture into `self.decoded`. False at the end of
    /// the input (then `done` is set).
    fn decode_next(&mut self) -> Result<bool> {
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return Ok(true),
                Err(ff::Error::Eof) => {
                    self.done = true;
                    return Ok(false);
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(e) => {
                    // A damaged picture: note it and go on with more input.
                    if self.damage.len() < 8 {
                        self.damage.push(format!("frame {}: {e}", self.next_index));
                    }
                }
            }
            if self.sent_eof {
                // The decoder wants input after EOF: nothing more will come.
                self.done = true;
                return Ok(false);
            }
            let Some(input) = self.input.as_mut() else {
                self.done = true;
                return Ok(false);
            };
            let mut packet = ff::Packet::empty();
            match packet.read(input) {
                Ok(()) => {
                    if packet.stream() == self.stream {
                        if let Err(e) = self.decoder.send_packet(&packet) {
                            if self.damage.len() < 8 {
                                self.damage
                                    .push(format!("packet at dts {:?}: {e}", packet.dts()));
                            }
                        }
                    } else {
                        self.copy_packet(packet)?;
                    }
                }
                Err(ff::Error::Eof) => {
                    self.sent_eof = true;
                    self.decoder.send_eof().map_err(|e| {
                        av_error(format!("{}: cannot flush the decoder", self.path), e)
                    })?;
                }
                Err(e) => {
                    // A read error mid-file: decode what was read, then fail.
                    self.damage.push(format!("read error: {e}"));
                    self.sent_eof = true;
                    let _ = self.decoder.send_eof();
                }
            }
        }
    }

    /// The time of frame `n` by the frame rate, in the time base.
    fn frame_ts(&self, n: u64) -> Option<i64> {
        frame_time(self.start_ts, self.time_base, self.rate?, n)
    }

    /// The frame number of time `ts` by the frame rate (rounded).
    fn index_at(&self, ts: i64) -> Option<u64> {
        let r = self.rate?;
        let tb = self.time_base;
        let num =
            (ts as i128 - self.start_ts as i128) * tb.numerator() as i128 * r.numerator() as i128;
        let den = tb.denominator() as i128 * r.denominator() as i128;
        if den <= 0 {
            return None;
        }
        u64::try_from((num + den / 2).max(0) / den).ok()
    }

    /// True if the input can seek (a file, not a pipe).
    fn seekable(&self) -> bool {
        self.input.as_ref().is_some_and(|i| {
            // SAFETY: reads the seekable flag of the context's AVIOContext,
            // which lives as long as the context; null for formats that do
            // their own I/O.
            unsafe {
                let pb = (*i.as_ptr()).pb;
                !pb.is_null() && (*pb).seekable & ff::ffi::AVIO_SEEKABLE_NORMAL != 0
            }
        })
    }

    /// Seeks to frame `next_index + frames` (see the module docs). `None`
    /// if this input cannot seek there; then nothing was read.
    fn seek_skip(&mut self, frames: u64) -> Result<Option<u64>> {
        let from = self.next_index;
        let target_index = from.saturating_add(frames);
        let (Some(target), Some(before)) = (
            self.frame_ts(target_index),
            self.frame_ts(target_index.saturating_sub(1)),
        ) else {
            return Ok(None);
        };
        if self.done || self.sent_eof || !self.seekable() {
            return Ok(None);
        }
        let Some(input) = self.input.as_mut() else {
            return Ok(None);
        };
        // SAFETY: seeks the context this source owns, in its video
        // stream's time base.
        let ret = unsafe {
            ff::ffi::av_seek_frame(
                input.as_mut_ptr(),
                self.stream as i32,
                target,
                ff::ffi::AVSEEK_FLAG_BACKWARD,
            )
        };
        if ret < 0 {
            return Ok(None);
        }
        self.decoder.flush();
        // Frames from half a frame before the target on are kept.
        let keep_from = target - (target - before) / 2;
        let mut last_seen = None;
        while self.decode_next()? {
            match self.decoded.timestamp() {
                Some(p) if p < keep_from => {
                    last_seen = Some(p);
                    self.prune_held(p);
                }
                p => {
                    let at = p.and_then(|p| self.index_at(p)).unwrap_or(target_index);
                    self.next_index = at.max(from);
                    self.last_pts = None;
                    let frame = self.make_frame()?;
                    let passed = frame.meta.index - from;
                    self.pending = Some(frame);
                    return Ok(Some(passed));
                }
            }
        }
        // The input ended before the target.
        if let Some(last) = last_seen {
            self.last_pts = Some(last);
            self.next_index = self
                .index_at(last)
                .map_or(from, |i| (i + 1).max(from))
                .min(target_index);
        }
        match self.finish_error() {
            Some(e) => Err(e),
            None => Ok(Some(self.next_index - from)),
        }
    }
}

impl Source for FfmpegSource {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        let frame = self.next_frame()?;
        if let Some(f) = &frame {
            self.deliver(f)?;
        }
        Ok(frame)
    }

    fn skip(&mut self, frames: u64) -> Result<u64> {
        if frames > 0 && !self.started && matches!(self.rebase, Rebase::Off) {
            self.rebase = Rebase::Holding(Vec::new());
        }
        let mut passed = 0;
        if frames > 0 && self.pending.take().is_some() {
            passed = 1;
        }
        if frames == passed {
            return Ok(passed);
        }
        if let Some(n) = self.seek_skip(frames - passed)? {
            return Ok(passed + n);
        }
        for done in passed..frames {
            match self.next_frame()? {
                Some(f) => self.prune_held(f.meta.pts.unwrap_or(self.start_ts)),
                None => return Ok(done),
            }
        }
        Ok(frames)
    }
}

impl FfmpegSource {
    /// The next frame, whether it is delivered or skipped.
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        if let Some(f) = self.pending.take() {
            return Ok(Some(f));
        }
        if self.done {
            return Ok(None);
        }
        if self.decode_next()? {
            return self.make_frame().map(Some);
        }
        self.finish_error().map_or(Ok(None), Err)
    }
}

impl Drop for FfmpegSource {
    /// Hands an input not read to its end to the muxer, whose sink copies
    /// the rest of the copied streams as it finishes (see the module docs
    /// of [`super`]).
    fn drop(&mut self) {
        let Some(muxer) = self.muxer.take() else {
            return;
        };
        let rest = match self.input.take() {
            Some(input) if !self.sent_eof && self.routes.iter().any(Option::is_some) => {
                Some(RestOfInput {
                    input,
                    video: self.stream,
                    routes: std::mem::take(&mut self.routes),
                })
            }
            _ => None,
        };
        muxer.release(rest);
    }
}

/// The time of frame `n` of a constant-rate stream that starts at
/// `start_ts`, in its time base `tb` (rounded to the nearest tick): where
/// a skip seeks to, and what `io::index` checks each frame against.
pub(crate) fn frame_time(
    start_ts: i64,
    tb: ff::Rational,
    rate: ff::Rational,
    n: u64,
) -> Option<i64> {
    let num = n as i128 * tb.denominator() as i128 * rate.denominator() as i128;
    let den = tb.numerator() as i128 * rate.numerator() as i128;
    if den <= 0 {
        return None;
    }
    i64::try_from(start_ts as i128 + (num + den / 2) / den).ok()
}

/// The stream FfmpegSource decodes, its frame rate and its first pts.
pub(crate) fn video_stream(
    input: &ff::format::context::Input,
    path: &str,
) -> Result<(usize, ff::Rational, Option<ff::Rational>, i64)> {
    let stream = input.streams().best(Type::Video).ok_or_else(|| {
        Error::Unsupported(format!("{path}: no video stream (flowsr upscales video)"))
    })?;
    let rate = [stream.avg_frame_rate(), stream.rate()]
        .into_iter()
        .find(|r| rational(*r).is_some());
    let start_ts = Some(stream.start_time())
        .filter(|&t| t != ff::ffi::AV_NOPTS_VALUE)
        .unwrap_or(0);
    Ok((stream.index(), stream.time_base(), rate, start_ts))
}

/// A swscale context that can move to the reader thread.
struct Scaler(scaling::Context);

// SAFETY: an SwsContext holds no thread-local state; it is owned by one
// source and used by one thread at a time (`&mut self`), never shared.
unsafe impl Send for Scaler {}
