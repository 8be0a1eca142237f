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
//!   variable) frame timing. An encoder that cannot take the input's time
//!   base (MPEG-4 Part 2 counts at most 65535 ticks a second; MPEG-ts and
//!   -ps inputs have 90000) gets the frame rate's, as ffmpeg uses, and the
//!   pts are rescaled to it. After `write_header`, which may change the
//!   streams' time bases, packets are rescaled to what the muxer chose.
//!   Frames without an input time base (Y4M input) are numbered from 0 at
//!   the stated frame rate (25 fps if none). After a `--start`, the
//!   source's origin (the first frame's pts) is subtracted first, so the
//!   output starts at 0 (see "A start" in the parent module).
//! - Options: `--crf` is checked against the encoder's own range, and an
//!   option the encoder does not take (a `-x` typo) is an error naming it.
//!   The encoder opens before the file is created, so a refused setting
//!   leaves no file; a file whose header cannot be written is removed.
//! - Finishing: before the trailer, the copied streams' packets up to the
//!   end of the last frame written are copied (see the parent module), so a
//!   run stopped early keeps its audio.
//! - Colour primaries, transfer, matrix and range, the frame rate and the
//!   sample aspect ratio are copied from the input's [`VideoTags`].

use std::sync::Arc;

use ff::Rescale;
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

/// Colour primaries, transfer, matrix and range, as the encoder is told.
type Colour = (
    ff::color::Primaries,
    ff::color::TransferCharacteristic,
    ff::color::Space,
    ff::color::Range,
);

/// Encodes frames into a video file.
pub struct FfmpegSink {
    muxer: Arc<SharedMuxer>,
    encoder: ff::encoder::Video,
    path: String,
    info: StreamInfo,
    out_index: usize,
    enc_tb: ff::Rational,
    out_tb: ff::Rational,
    /// The time base of the frames' pts, if they have one (not Y4M input).
    in_tb: Option<ff::Rational>,
    /// Ticks of one frame in `enc_tb` (at least 1).
    frame_ticks: i64,
    /// The last pts sent to the encoder, in `enc_tb`.
    last_pts: Option<i64>,
    /// What is subtracted from the frames' pts, in `in_tb`: the source's
    /// origin, read from the muxer at the first frame (0 without one).
    origin: Option<i64>,
    /// Frames written (numbers the frames when they have no time base).
    written: i64,
    /// [`EncodeOptions::keep_times`]: no origin is subtracted.
    keep_times: bool,
    enc_format: Pixel,
    scaler: Option<Scaler>,
    colour: Colour,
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
    let same_chroma = planar_yuv
        .iter()
        .filter(|(_, f)| f.chroma() == want.chroma());
    if let Some((p, _)) = same_chroma
        .clone()
        .filter(|(_, f)| f.depth() >= want.depth())
        .min_by_key(|(_, f)| f.depth())
    {
        return *p;
    }
    if let Some((p, _)) = same_chroma.max_by_key(|(_, f)| f.depth()) {
        return *p;
    }
    list[0]
}

fn rational(r: Option<(i32, i32)>) -> Option<ff::Rational> {
    r.map(|(n, d)| ff::Rational::new(n, d))
}

/// The muxer FFmpeg picks for `path` by its name (what
/// `ff::format::output` picks), found without creating the file.
fn guess_format(path: &str) -> Result<ff::format::Output> {
    let name = std::ffi::CString::new(path)
        .map_err(|_| Error::InvalidArgument(format!("{path:?}: a path cannot hold a NUL byte")))?;
    // SAFETY: av_guess_format reads the NUL-terminated name and returns a
    // pointer into FFmpeg's static table of muxers, or null.
    let format =
        unsafe { ff::ffi::av_guess_format(std::ptr::null(), name.as_ptr(), std::ptr::null()) };
    if format.is_null() {
        return Err(Error::Unsupported(format!(
            "{path}: FFmpeg knows no container for this file name's extension"
        )));
    }
    // SAFETY: a non-null muxer from FFmpeg's static table, which the
    // wrapper only reads.
    Ok(unsafe { ff::format::Output::wrap(format as *mut _) })
}

/// The highest CRF of encoders whose "crf" option states no useful maximum
/// (libx264 and libx265 declare FLT_MAX and clamp to 51 silently).
fn crf_library_max(name: &str) -> Option<f64> {
    matches!(name, "libx264" | "libx264rgb" | "libx265").then_some(51.0)
}

/// Checks `--crf` against the range of the encoder's "crf" option.
fn check_crf(codec: ff::Codec, crf: u32) -> Result<()> {
    let name = codec.name().to_string();
    let key = c"crf";
    // SAFETY: `codec` is one of FFmpeg's static encoders; its priv_class,
    // when there is one, is static too. AV_OPT_SEARCH_FAKE_OBJ makes
    // av_opt_find take a pointer to the AVClass pointer instead of an
    // object, and it only reads the class's option table.
    let option = unsafe {
        let class = (*codec.as_ptr()).priv_class;
        if class.is_null() {
            std::ptr::null()
        } else {
            let mut class_ptr = class;
            ff::ffi::av_opt_find(
                (&mut class_ptr as *mut *const ff::ffi::AVClass).cast(),
                key.as_ptr(),
                std::ptr::null(),
                0,
                ff::ffi::AV_OPT_SEARCH_FAKE_OBJ,
            )
        }
    };
    if option.is_null() {
        return Err(Error::InvalidArgument(format!(
            "--crf: the {name} encoder has no CRF (constant rate factor) option"
        )));
    }
    // SAFETY: non-null, into the static option table.
    let (min, mut max) = unsafe { ((*option).min, (*option).max) };
    if max >= f32::MAX as f64 {
        max = crf_library_max(&name).unwrap_or(max);
    }
    let min = min.max(0.0);
    if (crf as f64) < min || crf as f64 > max {
        return Err(Error::InvalidArgument(format!(
            "--crf {crf} is out of range for {name} ({min}..={max})"
        )));
    }
    Ok(())
}

/// 1/frame rate (ffmpeg's encoder time base), 1/25 without a rate.
fn rate_time_base(rate: Option<ff::Rational>) -> ff::Rational {
    rate.map_or(ff::Rational::new(1, 25), |r| r.invert().reduce())
}

/// The encoder's time base: the input's, so that the output keeps its
/// (also variable) timing, unless the codec cannot take it; then, and
/// without an input time base, the frame rate's.
fn encoder_time_base(
    codec: ff::codec::Id,
    input: Option<ff::Rational>,
    rate: Option<ff::Rational>,
) -> ff::Rational {
    match input {
        // MPEG-4 Part 2 counts time in 16 bits.
        Some(tb) if codec == ff::codec::Id::MPEG4 && tb.denominator() > 65535 => match rate {
            Some(_) => rate_time_base(rate),
            None => tb.reduce_with_limit(65535).unwrap_or_else(|r| r),
        },
        Some(tb) => tb,
        None => rate_time_base(rate),
    }
}

/// What the encoder is opened with.
struct EncoderSetup {
    codec: ff::Codec,
    width: u32,
    height: u32,
    format: Pixel,
    rate: Option<ff::Rational>,
    sample_aspect: Option<ff::Rational>,
    colour: Colour,
    global_header: bool,
    options: Vec<(String, String)>,
}

impl EncoderSetup {
    /// Opens the encoder with time base `tb`. Returns it and the option
    /// keys it did not take.
    fn open(
        &self,
        tb: ff::Rational,
    ) -> std::result::Result<(ff::encoder::Video, Vec<String>), ff::Error> {
        let mut enc = ff::codec::context::Context::new_with_codec(self.codec)
            .encoder()
            .video()?;
        enc.set_width(self.width);
        enc.set_height(self.height);
        enc.set_format(self.format);
        enc.set_time_base(tb);
        enc.set_frame_rate(self.rate);
        if let Some(sar) = self.sample_aspect {
            enc.set_aspect_ratio(sar);
        }
        enc.set_color_primaries(self.colour.0);
        enc.set_color_transfer_characteristic(self.colour.1);
        enc.set_colorspace(self.colour.2);
        enc.set_color_range(self.colour.3);
        if self.global_header {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        for (k, v) in &self.options {
            opts.set(k, v);
        }
        // ffmpeg-next's open_with drops the dictionary avcodec_open2 leaves
        // the options it did not take in; open it here to read them.
        // SAFETY: `enc` owns a context allocated for `self.codec`; the
        // dictionary is disowned to FFmpeg for the call and owned again
        // after it (avcodec_open2 replaces it with the leftovers).
        let (res, left) = unsafe {
            let mut raw = opts.disown();
            let res = ff::ffi::avcodec_open2(enc.as_mut_ptr(), self.codec.as_ptr(), &mut raw);
            (res, ff::Dictionary::own(raw))
        };
        if res < 0 {
            return Err(ff::Error::from(res));
        }
        let unused = left.iter().map(|(k, _)| k.to_string()).collect();
        Ok((ff::codec::encoder::video::Encoder(enc), unused))
    }
}

/// The error for options the encoder did not take (ffmpeg's "Option ... not
/// found"), naming where they came from.
fn unused_options_error(codec: &str, unused: &[String], encode: &EncodeOptions) -> Error {
    if encode.crf.is_some() && unused.iter().any(|k| k == "crf") {
        return Error::InvalidArgument(format!(
            "--crf: the {codec} encoder has no CRF (constant rate factor) option"
        ));
    }
    let names: Vec<String> = unused.iter().map(|k| format!("{k:?}")).collect();
    Error::InvalidArgument(format!(
        "-x: the {codec} encoder has no option {} (`ffmpeg -h encoder={codec}` lists them)",
        names.join(", ")
    ))
}

impl FfmpegSink {
    /// Creates `path` for the stream `info` with no copied streams.
    pub fn create(path: &str, info: &StreamInfo, encode: &EncodeOptions) -> Result<Self> {
        Ok(Self::create_with(path, info, encode, None)?.0)
    }

    pub(crate) fn muxer(&self) -> Arc<SharedMuxer> {
        self.muxer.clone()
    }

    /// Opens the encoder, then creates `path`, adds the streams of
    /// `copy_from` (the input and its video stream's index) that the
    /// container can hold, its chapters and metadata, and writes the header.
    /// Returns the sink and the routes of the copied streams (input index,
    /// route). Nothing is created when the encoder cannot open, and a file
    /// this created is removed if a later step fails.
    pub(crate) fn create_with(
        path: &str,
        info: &StreamInfo,
        encode: &EncodeOptions,
        copy_from: Option<(&ff::format::context::Input, usize)>,
    ) -> Result<(Self, Vec<(usize, CopyRoute)>)> {
        init()?;
        let format = guess_format(path)?;
        let container = format.name().to_string();
        let codec = match encode.codec.as_deref().or(default_codec_name(&container)) {
            Some(name) => ff::encoder::find_by_name(name).ok_or_else(|| {
                Error::Unsupported(format!(
                    "no encoder named {name:?} in this FFmpeg (`ffmpeg -encoders` lists them)"
                ))
            })?,
            None => {
                let id = format.codec(path, Type::Video);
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
            log::warn!("{codec_name} cannot encode {own:?}; encoding as {enc_format:?}");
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
        if let Some(crf) = encode.crf {
            check_crf(codec, crf)?;
        }

        let in_tb = rational(info.tags.time_base);
        let rate = info
            .frame_rate
            .map(|(n, d)| ff::Rational::new(n as i32, d as i32));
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
        let mut opts = Vec::new();
        if let Some(crf) = encode.crf {
            opts.push(("crf".to_string(), crf.to_string()));
        } else if is_crf_codec(&codec_name) {
            opts.push(("crf".to_string(), DEFAULT_CRF.to_string()));
        }
        if is_crf_codec(&codec_name) {
            opts.push(("preset".to_string(), DEFAULT_PRESET.to_string()));
        }
        opts.extend(encode.options.iter().cloned());
        let setup = EncoderSetup {
            codec,
            width: w,
            height: h,
            format: enc_format,
            rate,
            sample_aspect: rational(info.tags.sample_aspect),
            colour,
            global_header: format.flags().contains(ff::format::Flags::GLOBAL_HEADER),
            options: opts,
        };
        let opened = setup.open(encoder_time_base(codec.id(), in_tb, rate));
        let (encoder, unused) = opened.map_err(|e| {
            let mut given = Vec::new();
            if encode.crf.is_some() {
                given.push("--crf");
            }
            if !encode.options.is_empty() {
                given.push("-x");
            }
            let hint = if given.is_empty() {
                String::new()
            } else {
                format!(" (check the {} options)", given.join(" and "))
            };
            av_error(
                format!("cannot open the {codec_name} encoder for {w}x{h} {enc_format:?}{hint}"),
                e,
            )
        })?;
        if !unused.is_empty() {
            return Err(unused_options_error(&codec_name, &unused, encode));
        }
        let enc_tb = encoder.time_base();

        let mut octx = ff::format::output(path).map_err(|e| match e {
            ff::Error::Other { errno } if errno == libc_einval() => Error::Unsupported(format!(
                "{path}: FFmpeg knows no container for this file name's extension"
            )),
            e => av_error(format!("cannot create {path}"), e),
        })?;
        let mut add_video = |octx: &mut ff::format::context::Output,
                             meta: Option<ff::Dictionary<'static>>|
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
        match add_streams(&mut octx, path, &mut add_video, copy_from) {
            Ok((out_index, routes)) => {
                let out_tb = octx
                    .stream(out_index)
                    .map(|s| s.time_base())
                    .unwrap_or(enc_tb);
                let sink = FfmpegSink {
                    muxer: SharedMuxer::new(octx),
                    enc_tb,
                    in_tb,
                    frame_ticks: rate.map_or(1, |r| 1i64.rescale(r.invert(), enc_tb).max(1)),
                    encoder,
                    path: path.to_string(),
                    info: info.clone(),
                    out_index,
                    out_tb,
                    last_pts: None,
                    origin: None,
                    written: 0,
                    keep_times: encode.keep_times,
                    enc_format,
                    scaler: None,
                    colour,
                    finished: false,
                };
                Ok((sink, routes))
            }
            Err(e) => {
                // Close the file, then remove it: it holds no video.
                drop(octx);
                crate::io::remove_failed_output(path);
                Err(e)
            }
        }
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

/// Adds the video stream (made by `add_video`, given the input video
/// stream's metadata when there is an input) and the copied ones to
/// `octx`, in the input's order, and writes the header. Returns the
/// video's output index and the copy routes. The sink's encoded video and
/// `flowsr join`'s copied one share it, so that a joined file has the
/// streams, metadata and chapters a single run would have written.
pub(crate) fn add_streams(
    octx: &mut ff::format::context::Output,
    path: &str,
    add_video: &mut dyn FnMut(
        &mut ff::format::context::Output,
        Option<ff::Dictionary<'static>>,
    ) -> Result<usize>,
    copy_from: Option<(&ff::format::context::Input, usize)>,
) -> Result<(usize, Vec<(usize, CopyRoute)>)> {
    let container = octx.format().name().to_string();
    // Streams in the input's order, the video where it was.
    let mut out_index = 0;
    let mut routes = Vec::new();
    match copy_from {
        None => out_index = add_video(octx, None)?,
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
                    out_index = add_video(octx, Some(meta))?;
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
                    log::warn!(
                        "the {container} container cannot hold input stream \
                             {i} ({:?} {:?}); it is not copied",
                        par.medium(),
                        par.id()
                    );
                    continue;
                }
                let audio = par.medium() == Type::Audio;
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
                        audio,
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
    for (_, r) in routes.iter_mut() {
        r.out_tb = octx.stream(r.out_index).map_or(r.in_tb, |s| s.time_base());
    }
    Ok((out_index, routes))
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
        let pts = match (frame.meta.pts, self.in_tb) {
            (Some(p), Some(tb)) => {
                // The source recorded the origin before it delivered the
                // first frame, so it is there now if it ever will be.
                let keep = self.keep_times;
                let origin = *self.origin.get_or_insert_with(|| match keep {
                    true => 0,
                    false => self.muxer.lock().origin.map_or(0, |o| o.in_tb(tb)),
                });
                (p - origin).rescale(tb, self.enc_tb)
            }
            // A shard's frames keep their place in the input.
            _ if self.keep_times => frame.meta.index as i64 * self.frame_ticks,
            _ => self.written * self.frame_ticks,
        };
        self.written += 1;
        // Encoders need increasing pts; the sources guarantee them, this
        // keeps a misbehaving one (or a coarser time base) from failing the
        // encode.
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
            // A new frame each time: the encoder may still hold the last
            // one (a reference, for B-frames), and swscale refuses an output
            // frame of another format.
            let mut converted = AvFrame::empty();
            if let Some(s) = self.scaler.as_mut() {
                s.0.run(&av, &mut converted)
                    .map_err(|e| av_error(format!("cannot convert to {:?}", self.enc_format), e))?;
            }
            av = converted;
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
        // The copied streams up to the end of the last frame written, if the
        // source stopped before reading them (a stop, or audio stored after
        // its video).
        let end = self.last_pts.map_or(0, |p| p + self.frame_ticks);
        let mut m = self.muxer.wait_for_source();
        m.copy_rest(end, self.enc_tb)?;
        m.finished = true;
        m.octx
            .write_trailer()
            .map_err(|e| av_error(format!("cannot finish {}", self.path), e))
    }
}
