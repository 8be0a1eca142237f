//! Writing a video file: encode, then mux with the copied streams.
//!
//! - Encoder: `--codec NAME`, else libx264 for .mp4/.mkv/.mov (CRF 18,
//!   preset medium: visually lossless for an upscale that is to be watched,
//!   at a sane speed), else the container's default video codec.
//!   `-x KEY=VALUE` goes to the encoder (`-x preset=slow`, `-x tune=film`).
//! - Pixel format: the frames' own (4:2:0/4:2:2/4:4:4/mono, 8..16 bits) when
//!   the encoder takes it, else the nearest it takes (with a warning).
//! - Odd sizes: an encoder with subsampled chroma usually needs even sizes;
//!   flowsr then stops before any work with a message saying what to do
//!   (an even `--scale`, or `--codec ffv1`, which takes any size). It never
//!   pads or crops silently.
//! - Timestamps: the encoder's time base is the input's, and each frame's
//!   pts is the input frame's, so the output keeps the input's (also
//!   variable) frame timing. After `write_header`, which may change the
//!   streams' time bases, packets are rescaled to what the muxer chose.
//!   Frames without an input time base (Y4M input) are numbered at the
//!   stated frame rate (25 fps if none).
//! - Colour primaries, transfer, matrix and range, the frame rate and the
//!   sample aspect ratio are copied from the input's [`VideoTags`].

use std::sync::Arc;

use ff::format::Pixel;
use ff::media::Type;
use ff::software::scaling;
use ff::util::frame::video::Video as AvFrame;
use ffmpeg_next as ff;

use super::convert::{av_format, flowsr_format, from_frame, layout};
use super::{CopyRoute, SharedMuxer, av_error, init, matrix_from, primaries_from, transfer_from};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::io::{ColorRange, EncodeOptions, Sink, StreamInfo, VideoTags};

/// Default constant rate factor for libx264/libx265.
pub const DEFAULT_CRF: u32 = 18;
/// Default libx264/libx265 preset (their own default).
pub const DEFAULT_PRESET: &str = "medium";

/// Encodes frames into a video file.
pub struct FfmpegSink {
    muxer: Arc<SharedMuxer>,
    encoder: ff::encoder::Video,
    path: String,
    info: StreamInfo,
    out_index: usize,
    enc_tb: ff::Rational,
    out_tb: ff::Rational,
    /// True if frames' pts are in `enc_tb` (the input had a time base).
    use_pts: bool,
    last_pts: Option<i64>,
    enc_format: Pixel,
    scaler: Option<Scaler>,
    converted: AvFrame,
    colour: (
        ff::color::Primaries,
        ff::color::TransferCharacteristic,
        ff::color::Space,
        ff::color::Range,
    ),
    finished: bool,
}

/// A swscale context that can move to another thread.
struct Scaler(scaling::Context);

// SAFETY: an SwsContext holds no thread-local state; it is owned by one
// sink and used through `&mut self` only, never shared.
unsafe impl Send for Scaler {}

fn default_codec_name(container: &str) -> Option<&'static str> {
    match container {
        "mp4" | "matroska" | "mov" => Some("libx264"),
        _ => None,
    }
}

fn is_crf_codec(name: &str) -> bool {
    matches!(name, "libx264" | "libx264rgb" | "libx265")
}

/// The pixel format to encode `own` with: `own` if the encoder takes it,
/// else one with the same chroma and at least the depth, else the same
/// chroma, else the encoder's first.
fn choose_format(own: Pixel, supported: Option<Vec<Pixel>>) -> Pixel {
    let Some(list) = supported.filter(|l| !l.is_empty()) else {
        return own;
    };
    if list.contains(&own) {
        return own;
    }
    let Ok(want) = flowsr_format(own) else {
        return list[0];
    };
    let planar_yuv: Vec<(Pixel, crate::PixelFormat)> = list
        .iter()
        .filter(|p| layout(**p).is_some_and(|l| l.planar && !l.rgb))
        .filter_map(|&p| flowsr_format(p).ok().map(|f| (p, f)))
        .filter(|(p, f)| av_format(*f).ok() == Some(*p))
        .collect();
    let same_chroma = planar_yuv.iter().filter(|(_, f)| f.chroma == want.chroma);
    if let Some((p, _)) = same_chroma
        .clone()
        .filter(|(_, f)| f.depth >= want.depth)
        .min_by_key(|(_, f)| f.depth)
    {
        return *p;
    }
    if let Some((p, _)) = same_chroma.max_by_key(|(_, f)| f.depth) {
        return *p;
    }
    list[0]
}

fn rational(r: Option<(i32, i32)>) -> Option<ff::Rational> {
    r.map(|(n, d)| ff::Rational::new(n, d))
}

impl FfmpegSink {
    /// Creates `path` for the stream `info` with no copied streams.
    pub fn create(path: &str, info: &StreamInfo, encode: &EncodeOptions) -> Result<Self> {
        Ok(Self::create_with(path, info, encode, None)?.0)
    }

    pub(crate) fn muxer(&self) -> Arc<SharedMuxer> {
        self.muxer.clone()
    }

    /// Creates `path`, opens the encoder, adds the streams of `copy_from`
    /// (the input and its video stream's index) that the container can hold,
    /// its chapters and metadata, and writes the header. Returns the sink and
    /// the routes of the copied streams (input index, route).
    pub(crate) fn create_with(
        path: &str,
        info: &StreamInfo,
        encode: &EncodeOptions,
        copy_from: Option<(&ff::format::context::Input, usize)>,
    ) -> Result<(Self, Vec<(usize, CopyRoute)>)> {
        init()?;
        let mut octx = ff::format::output(path).map_err(|e| match e {
            ff::Error::Other { errno } if errno == libc_einval() => Error::Unsupported(format!(
                "{path}: FFmpeg knows no container for this file name's extension"
            )),
            e => av_error(format!("cannot create {path}"), e),
        })?;
        let container = octx.format().name().to_string();
        let codec = match encode.codec.as_deref().or(default_codec_name(&container)) {
            Some(name) => ff::encoder::find_by_name(name).ok_or_else(|| {
                Error::Unsupported(format!(
                    "no encoder named {name:?} in this FFmpeg (`ffmpeg -encoders` lists them)"
                ))
            })?,
            None => {
                let id = octx.format().codec(path, Type::Video);
                ff::encoder::find(id).ok_or_else(|| {
                    Error::Unsupported(format!(
                        "{path}: no video encoder for the {container} container; name one with --codec"
                    ))
                })?
            }
        };
        let codec_name = codec.name().to_string();
        let video_caps = codec
            .video()
            .map_err(|_| Error::InvalidArgument(format!("{codec_name} is not a video encoder")))?;
        let own = av_format(info.format)?;
        let enc_format = choose_format(own, video_caps.formats().map(|f| f.collect()));
        if enc_format != own {
            eprintln!(
                "flowsr: warning: {codec_name} cannot encode {own:?}; encoding as {enc_format:?}"
            );
        }
        let (w, h) = (info.width as u32, info.height as u32);
        if let Some(l) = layout(enc_format)
            && ((l.log2_chroma.0 > 0 && w % 2 == 1) || (l.log2_chroma.1 > 0 && h % 2 == 1))
            && !matches!(codec_name.as_str(), "ffv1" | "rawvideo")
        {
            return Err(Error::Unsupported(format!(
                "the output is {w}x{h}, but {codec_name} with {enc_format:?} needs an even width \
                 and height; use an even --scale, or --codec ffv1 (any size)"
            )));
        }

        let use_pts = info.tags.time_base.is_some();
        let rate = info
            .frame_rate
            .map(|(n, d)| ff::Rational::new(n as i32, d as i32));
        let enc_tb = rational(info.tags.time_base)
            .or(rate.map(|r| r.invert()))
            .unwrap_or(ff::Rational::new(1, 25));
        let colour = (
            info.tags
                .primaries
                .map_or(ff::color::Primaries::Unspecified, primaries_from),
            info.tags.transfer.map_or(
                ff::color::TransferCharacteristic::Unspecified,
                transfer_from,
            ),
            info.tags
                .matrix
                .map_or(ff::color::Space::Unspecified, matrix_from),
            match (
                info.color.range,
                info.tags.range_stated || info.tags == VideoTags::default(),
            ) {
                (ColorRange::Full, _) => ff::color::Range::JPEG,
                (ColorRange::Limited, true) => ff::color::Range::MPEG,
                _ => ff::color::Range::Unspecified,
            },
        );

        let mut enc = ff::codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| av_error(format!("cannot set up {codec_name}"), e))?;
        enc.set_width(w);
        enc.set_height(h);
        enc.set_format(enc_format);
        enc.set_time_base(enc_tb);
        enc.set_frame_rate(rate);
        if let Some((n, d)) = info.tags.sample_aspect {
            enc.set_aspect_ratio(ff::Rational::new(n, d));
        }
        enc.set_color_primaries(colour.0);
        enc.set_color_transfer_characteristic(colour.1);
        enc.set_colorspace(colour.2);
        enc.set_color_range(colour.3);
        if octx
            .format()
            .flags()
            .contains(ff::format::Flags::GLOBAL_HEADER)
        {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        if let Some(crf) = encode.crf {
            opts.set("crf", &crf.to_string());
        } else if is_crf_codec(&codec_name) {
            opts.set("crf", &DEFAULT_CRF.to_string());
        }
        if is_crf_codec(&codec_name) {
            opts.set("preset", DEFAULT_PRESET);
        }
        for (k, v) in &encode.options {
            opts.set(k, v);
        }
        let encoder = enc.open_with(opts).map_err(|e| {
            av_error(
                format!(
                    "cannot open the {codec_name} encoder for {w}x{h} {enc_format:?} \
                     (check --crf and -x options)"
                ),
                e,
            )
        })?;

        // Streams in the input's order, the video where it was.
        let mut out_index = 0;
        let mut routes = Vec::new();
        let add_video = |octx: &mut ff::format::context::Output,
                         meta: Option<ff::Dictionary>|
         -> Result<usize> {
            let mut ost = octx
                .add_stream(codec)
                .map_err(|e| av_error(format!("{path}: cannot add the video stream"), e))?;
            ost.set_parameters(&encoder);
            ost.set_time_base(enc_tb);
            if let Some(r) = rate {
                ost.set_avg_frame_rate(r);
            }
            if let Some(m) = meta {
                ost.set_metadata(m);
            }
            Ok(ost.index())
        };
        match copy_from {
            None => out_index = add_video(&mut octx, None)?,
            Some((ictx, video)) => {
                for ist in ictx.streams() {
                    let i = ist.index();
                    if i == video {
                        let mut meta = ist.metadata().to_owned();
                        // Describes the old encode, not ours.
                        for k in [
                            "encoder",
                            "BPS",
                            "DURATION",
                            "NUMBER_OF_FRAMES",
                            "NUMBER_OF_BYTES",
                        ] {
                            if meta.get(k).is_some() {
                                meta = strip(meta, k);
                            }
                        }
                        out_index = add_video(&mut octx, Some(meta))?;
                        continue;
                    }
                    let par = ist.parameters();
                    if !matches!(
                        par.medium(),
                        Type::Audio | Type::Subtitle | Type::Data | Type::Attachment
                    ) {
                        continue;
                    }
                    // SAFETY: `octx.format()` wraps the muxer's static
                    // AVOutputFormat; the query reads it and nothing else.
                    let fits = unsafe {
                        ff::ffi::avformat_query_codec(
                            octx.format().as_ptr(),
                            par.id().into(),
                            ff::ffi::FF_COMPLIANCE_NORMAL,
                        )
                    };
                    if fits == 0 || (fits < 0 && par.medium() == Type::Data) {
                        eprintln!(
                            "flowsr: warning: the {container} container cannot hold input stream \
                             {i} ({:?} {:?}); it is not copied",
                            par.medium(),
                            par.id()
                        );
                        continue;
                    }
                    let mut ost = octx
                        .add_stream(ff::encoder::find(ff::codec::Id::None))
                        .map_err(|e| av_error(format!("{path}: cannot add stream {i}"), e))?;
                    ost.set_parameters(par);
                    ost.set_time_base(ist.time_base());
                    ost.set_metadata(ist.metadata().to_owned());
                    let disposition = ist.disposition().bits();
                    // SAFETY: `ost` points at a stream the muxer owns; the
                    // codec tag and disposition are plain integers. A zero
                    // tag lets the muxer pick its own for the codec.
                    unsafe {
                        (*(*ost.as_mut_ptr()).codecpar).codec_tag = 0;
                        (*ost.as_mut_ptr()).disposition = disposition;
                    }
                    routes.push((
                        i,
                        CopyRoute {
                            out_index: ost.index(),
                            in_tb: ist.time_base(),
                            out_tb: ist.time_base(),
                        },
                    ));
                }
                octx.set_metadata(ictx.metadata().to_owned());
                for ch in ictx.chapters() {
                    let title = ch.metadata().get("title").unwrap_or("").to_string();
                    let mut out = octx
                        .add_chapter(ch.id(), ch.time_base(), ch.start(), ch.end(), &title)
                        .map_err(|e| av_error(format!("{path}: cannot add a chapter"), e))?;
                    for (k, v) in ch.metadata().iter() {
                        out.set_metadata(k, v);
                    }
                }
            }
        }
        octx.write_header()
            .map_err(|e| av_error(format!("cannot write the header of {path}"), e))?;
        // write_header may have changed the time bases.
        let tb_of = |octx: &ff::format::context::Output, i: usize| {
            octx.stream(i).map(|s| s.time_base()).unwrap_or(enc_tb)
        };
        let out_tb = tb_of(&octx, out_index);
        for (_, r) in routes.iter_mut() {
            r.out_tb = tb_of(&octx, r.out_index);
        }
        let sink = FfmpegSink {
            muxer: SharedMuxer::new(octx),
            enc_tb: encoder.time_base(),
            encoder,
            path: path.to_string(),
            info: info.clone(),
            out_index,
            out_tb,
            use_pts,
            last_pts: None,
            enc_format,
            scaler: None,
            converted: AvFrame::empty(),
            colour,
            finished: false,
        };
        Ok((sink, routes))
    }

    fn drain(&mut self) -> Result<()> {
        let mut packet = ff::Packet::empty();
        loop {
            match self.encoder.receive_packet(&mut packet) {
                Ok(()) => {
                    packet.set_stream(self.out_index);
                    packet.rescale_ts(self.enc_tb, self.out_tb);
                    let mut m = self.muxer.lock();
                    packet
                        .write_interleaved(&mut m.octx)
                        .map_err(|e| av_error(format!("cannot write to {}", self.path), e))?;
                }
                Err(ff::Error::Eof) => return Ok(()),
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {
                    return Ok(());
                }
                Err(e) => return Err(av_error(format!("{}: the encoder failed", self.path), e)),
            }
        }
    }
}

fn strip(meta: ff::Dictionary<'static>, key: &str) -> ff::Dictionary<'static> {
    let mut out = ff::Dictionary::new();
    for (k, v) in meta.iter() {
        if k != key {
            out.set(k, v);
        }
    }
    out
}

fn libc_einval() -> i32 {
    22
}

impl Sink for FfmpegSink {
    fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        self.info.check_frame(frame)?;
        let mut av = from_frame(frame)?;
        let pts = match frame.meta.pts {
            Some(p) if self.use_pts => p,
            _ => frame.meta.index as i64,
        };
        // Encoders need increasing pts; the sources guarantee them, this
        // keeps a misbehaving one from failing the encode.
        let pts = match self.last_pts {
            Some(l) if pts <= l => l + 1,
            _ => pts,
        };
        self.last_pts = Some(pts);
        if self.enc_format != av.format() {
            if self.scaler.is_none() {
                let s = scaling::Context::get(
                    av.format(),
                    av.width(),
                    av.height(),
                    self.enc_format,
                    av.width(),
                    av.height(),
                    scaling::Flags::BICUBIC | scaling::Flags::ACCURATE_RND,
                )
                .map_err(|e| av_error(format!("cannot convert to {:?}", self.enc_format), e))?;
                self.scaler = Some(Scaler(s));
            }
            if let Some(s) = self.scaler.as_mut() {
                s.0.run(&av, &mut self.converted)
                    .map_err(|e| av_error(format!("cannot convert to {:?}", self.enc_format), e))?;
            }
            std::mem::swap(&mut av, &mut self.converted);
        }
        av.set_pts(Some(pts));
        av.set_color_primaries(self.colour.0);
        av.set_color_transfer_characteristic(self.colour.1);
        av.set_color_space(self.colour.2);
        av.set_color_range(self.colour.3);
        self.encoder.send_frame(&av).map_err(|e| {
            av_error(
                format!("{}: cannot encode frame {}", self.path, frame.meta.index),
                e,
            )
        })?;
        self.drain()
    }

    fn finish(&mut self) -> Result<()> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        self.encoder
            .send_eof()
            .map_err(|e| av_error(format!("{}: cannot flush the encoder", self.path), e))?;
        self.drain()?;
        let mut m = self.muxer.lock();
        m.finished = true;
        m.octx
            .write_trailer()
            .map_err(|e| av_error(format!("cannot finish {}", self.path), e))
    }
}
