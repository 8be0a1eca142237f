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
//! were written and exits non-zero).

use std::sync::Arc;

use ff::format::Pixel;
use ff::media::Type;
use ff::software::scaling;
use ff::util::frame::video::Video as AvFrame;
use ffmpeg_next as ff;

use super::convert::{av_format, flowsr_format, is_direct, to_frame};
use super::{CopyRoute, SharedMuxer, av_error, init, matrix_code, primaries_code, transfer_code};
use crate::error::{Error, Result};
use crate::frame::{Frame, FrameMeta, Limits};
use crate::io::{ColorInfo, ColorRange, Matrix, Source, StreamInfo, VideoTags};

/// Decodes the best video stream of a file.
pub struct FfmpegSource {
    input: ff::format::context::Input,
    path: String,
    decoder: ff::decoder::Video,
    stream: usize,
    /// Ticks of one frame in the time base (for synthesised pts).
    frame_ticks: i64,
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
        let stream = input.streams().best(Type::Video).ok_or_else(|| {
            Error::Unsupported(format!("{path}: no video stream (flowsr upscales video)"))
        })?;
        let index = stream.index();
        let time_base = stream.time_base();
        let rate = [stream.avg_frame_rate(), stream.rate()]
            .into_iter()
            .find(|r| rational(*r).is_some());
        let frames = stream.frames();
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
            input,
            path: path.to_string(),
            decoder,
            stream: index,
            frame_ticks,
            av_target: av_format(format)?,
            info,
            scaler: None,
            decoded: AvFrame::empty(),
            converted: AvFrame::empty(),
            next_index: 0,
            last_pts: None,
            routes,
            muxer: None,
            sent_eof: false,
            done: false,
            damage: Vec::new(),
        })
    }

    /// The demuxer, for a sink that copies its streams and chapters.
    pub(crate) fn input(&self) -> (&ff::format::context::Input, usize) {
        (&self.input, self.stream)
    }

    /// Sends the packets of the routed streams to `muxer` from now on.
    pub(crate) fn copy_to(&mut self, muxer: Arc<SharedMuxer>, routes: Vec<(usize, CopyRoute)>) {
        for (i, r) in routes {
            if let Some(slot) = self.routes.get_mut(i) {
                *slot = Some(r);
            }
        }
        self.muxer = Some(muxer);
    }

    fn copy_packet(&mut self, mut packet: ff::Packet) -> Result<()> {
        let (Some(route), Some(muxer)) = (
            self.routes.get(packet.stream()).copied().flatten(),
            self.muxer.as_ref(),
        ) else {
            return Ok(());
        };
        packet.rescale_ts(route.in_tb, route.out_tb);
        packet.set_stream(route.out_index);
        packet.set_position(-1);
        let mut m = muxer.lock();
        if m.finished {
            return Ok(());
        }
        match packet.write_interleaved(&mut m.octx) {
            Ok(()) => Ok(()),
            // Zero-size packets carry nothing to copy.
            Err(ff::Error::InvalidData) if packet.size() == 0 => Ok(()),
            Err(e) => Err(av_error(
                format!(
                    "cannot write a copied packet of input stream {}",
                    route.out_index
                ),
                e,
            )),
        }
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
        if let Some(n) = self.info.frame_count
            && self.next_index < n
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

impl Source for FfmpegSource {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        if self.done {
            return Ok(None);
        }
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return self.make_frame().map(Some),
                Err(ff::Error::Eof) => {
                    self.done = true;
                    return match self.finish_error() {
                        Some(e) => Err(e),
                        None => Ok(None),
                    };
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
                return self.finish_error().map_or(Ok(None), Err);
            }
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.input) {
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
}

/// A swscale context that can move to the reader thread.
struct Scaler(scaling::Context);

// SAFETY: an SwsContext holds no thread-local state; it is owned by one
// source and used by one thread at a time (`&mut self`), never shared.
unsafe impl Send for Scaler {}
