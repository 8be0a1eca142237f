//! Frame sources and sinks: where frames come from and where they go.
//!
//! - [`y4m`]: YUV4MPEG2 streams on files, stdin and stdout (`-`).
//! - [`image`]: still images and numbered image sequences (`frames/%05d.png`).
//! - [`color`]: RGB <-> YUV conversion for the image formats.
//! - [`trim`]: part of a stream (`--start`, `--frames`).
//! - [`shards`]: indexing an input for a shard plan, joining shard outputs.
//! - `ffmpeg` (cargo feature `ffmpeg`): any container FFmpeg reads or writes,
//!   with the other streams copied.
//!
//! [`open_source`] and [`open_sink`] pick one by path, the way ffmpeg picks a
//! muxer: `-` and `*.y4m` are Y4M, `*.png`/`*.jpg`/`*.jpeg` and `%d`
//! patterns are images, anything else is a video file for FFmpeg.
//! [`open_pair`] opens both ends at once, so that a video file output can
//! copy the input file's audio, subtitles and chapters.

pub mod color;
#[cfg(feature = "ffmpeg")]
pub mod ffmpeg;
pub mod image;
pub mod shards;
pub mod trim;
pub mod y4m;

use std::path::Path;

use crate::error::{Error, Result};
use crate::frame::{Frame, Limits, Packed, PixelFormat};

/// Matrix coefficients of a YUV signal (used only to convert to and from RGB).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Matrix {
    Bt601,
    Bt709,
}

/// Code range of a YUV signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorRange {
    /// Y in 16..=235, chroma in 16..=240 (scaled for higher depths).
    Limited,
    /// The whole code range.
    Full,
}

/// Colour description of a stream, as far as flowsr needs one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ColorInfo {
    pub matrix: Matrix,
    pub range: ColorRange,
}

impl ColorInfo {
    /// What a stream with no colour tags is taken to be: limited range, with
    /// BT.709 from 720 lines up and BT.601 below (ffmpeg's and most players'
    /// guess for untagged video).
    pub fn guess_for_video(height: usize, range: Option<ColorRange>) -> Self {
        ColorInfo {
            matrix: if height >= 720 {
                Matrix::Bt709
            } else {
                Matrix::Bt601
            },
            range: range.unwrap_or(ColorRange::Limited),
        }
    }
}

/// What is known about a stream before its first frame.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct StreamInfo {
    pub width: usize,
    pub height: usize,
    pub format: PixelFormat,
    /// Frames per second as a fraction, when the source states one.
    pub frame_rate: Option<(u32, u32)>,
    /// Number of frames, when the source knows it (image sequences).
    pub frame_count: Option<u64>,
    pub color: ColorInfo,
    /// Y4M header tokens after the magic, in order (`W.. H.. F.. C.. X..`);
    /// a Y4M sink writes them back with W and H replaced, so tags flowsr
    /// does not change pass through. Empty for non-Y4M sources.
    pub y4m_tokens: Vec<String>,
    /// Container facts that Y4M and images do not carry (all `None` there).
    pub tags: VideoTags,
}

/// What a video file says about its picture stream beyond size and format.
/// A video file sink copies these to its output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct VideoTags {
    /// Time base of [`FrameMeta::pts`](crate::FrameMeta) as (numerator,
    /// denominator) seconds; `None` when frames carry no timestamps.
    pub time_base: Option<(i32, i32)>,
    /// Sample (pixel) aspect ratio, when stated.
    pub sample_aspect: Option<(i32, i32)>,
    /// Colour primaries, transfer and matrix as ITU-T H.273 code points
    /// (the numbers FFmpeg, H.264 and HEVC use), when stated.
    pub primaries: Option<u8>,
    pub transfer: Option<u8>,
    pub matrix: Option<u8>,
    /// True if the range was stated by the file (not guessed).
    pub range_stated: bool,
}

impl StreamInfo {
    /// A stream of `width` x `height` frames of `format` with nothing else
    /// known: no frame rate or count, the usual colour guess for its height,
    /// no Y4M tokens or container tags.
    pub fn new(width: usize, height: usize, format: PixelFormat) -> Self {
        StreamInfo {
            width,
            height,
            format,
            frame_rate: None,
            frame_count: None,
            color: ColorInfo::guess_for_video(height, None),
            y4m_tokens: Vec::new(),
            tags: VideoTags::default(),
        }
    }

    /// Checks that `frame` is well formed ([`Frame::check`]) and has this
    /// stream's size and format (what every sink needs before writing it).
    pub fn check_frame(&self, frame: &Frame) -> Result<()> {
        frame.check_fits(self.width, self.height, self.format)
    }

    /// [`StreamInfo::check_frame`] for a packed frame.
    pub fn check_packed(&self, frame: &Packed) -> Result<()> {
        let this = (frame.width(), frame.height(), frame.format());
        if this == (self.width, self.height, self.format) {
            return Ok(());
        }
        Err(Error::FrameChange {
            index: frame.meta.index,
            reason: format!(
                "{}x{} {} {}-bit codes do not match the stream's {}x{} {} {}-bit",
                this.0,
                this.1,
                this.2.chroma().name(),
                this.2.depth(),
                self.width,
                self.height,
                self.format.chroma().name(),
                self.format.depth()
            ),
        })
    }

    /// The same stream with its picture size replaced (the output of a scaler).
    pub fn with_size(&self, width: usize, height: usize) -> StreamInfo {
        StreamInfo {
            width,
            height,
            ..self.clone()
        }
    }
}

/// A stream of frames. `Ok(None)` is the clean end of the stream; a stream
/// that ends inside a frame is an error naming the frame.
pub trait Source: Send {
    fn info(&self) -> &StreamInfo;
    fn read_frame(&mut self) -> Result<Option<Frame>>;

    /// [`Source::read_frame`], made in the planes of `spare` (a frame the
    /// caller is done with, [`crate::engine::Engine::spent`]) where the
    /// source can: a video's steady state then allocates no frame. The
    /// default drops `spare`.
    fn read_frame_in(&mut self, spare: Option<Frame>) -> Result<Option<Frame>> {
        drop(spare);
        self.read_frame()
    }

    /// Moves past the next `frames` frames without returning them (the
    /// start of `--start`), and returns how many were passed: fewer only if
    /// the stream ended first. Frames read after it keep their place in the
    /// stream (`meta.index`, pts). The default reads and drops them; a source
    /// that can seek (a Y4M file, a container with an index) overrides it.
    fn skip(&mut self, frames: u64) -> Result<u64> {
        for done in 0..frames {
            if self.read_frame()?.is_none() {
                return Ok(done);
            }
        }
        Ok(frames)
    }
}

/// Where frames go. `finish` flushes; a sink dropped without it may be incomplete.
pub trait Sink: Send {
    fn write_frame(&mut self, frame: &Frame) -> Result<()>;
    fn finish(&mut self) -> Result<()>;

    /// Writes a frame given as its codes. The default unpacks it and
    /// writes the frame; a sink whose output is those codes (Y4M) writes
    /// them as they are, and says so in [`Sink::takes_packed`].
    fn write_packed(&mut self, frame: &Packed) -> Result<()> {
        self.write_frame(&frame.unpack())
    }

    /// True if [`Sink::write_packed`] is this sink's own path, so that a
    /// producer that can make packed frames straight away should (the
    /// pipeline then sends them).
    fn takes_packed(&self) -> bool {
        false
    }
}

impl<S: Sink + ?Sized> Sink for Box<S> {
    fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        (**self).write_frame(frame)
    }

    fn write_packed(&mut self, frame: &Packed) -> Result<()> {
        (**self).write_packed(frame)
    }

    fn takes_packed(&self) -> bool {
        (**self).takes_packed()
    }

    fn finish(&mut self) -> Result<()> {
        (**self).finish()
    }
}

/// What kind of file a path names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Kind {
    Y4m,
    Image,
    /// A container for FFmpeg (feature `ffmpeg`).
    Video,
}

/// Extensions taken as video files even without the `ffmpeg` feature, so
/// that the error can say how to read them.
const VIDEO_EXTENSIONS: &[&str] = &[
    "mp4", "m4v", "mkv", "mka", "avi", "mov", "webm", "mpeg", "mpg", "ts", "m2ts", "mts", "flv",
    "wmv", "asf", "ogv", "ogg", "nut", "3gp", "mxf", "dv", "h264", "264", "hevc", "265", "ivf",
];

/// Picks the format by name: `-` and `.y4m` are Y4M; image extensions and
/// `%d` patterns are images; a device or FIFO (`/dev/stdout`, `/dev/full`)
/// is Y4M; with the `ffmpeg` feature anything else is a video file (read by
/// content, written by extension).
pub fn kind_of(path: &str) -> Result<Kind> {
    if path == "-" {
        return Ok(Kind::Y4m);
    }
    let ext = Path::new(path)
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("y4m") => Ok(Kind::Y4m),
        Some("png" | "jpg" | "jpeg") => Ok(Kind::Image),
        // A device or pipe by path (/dev/stdout, /dev/full, a FIFO) is a stream.
        _ if is_stream_device(path) => Ok(Kind::Y4m),
        _ if cfg!(feature = "ffmpeg") => Ok(Kind::Video),
        Some(e) if VIDEO_EXTENSIONS.contains(&e) => Ok(Kind::Video),
        _ => Err(Error::Unsupported(format!(
            "{path}: unknown file type (flowsr reads and writes .y4m, - for a Y4M pipe, \
             .png, .jpg/.jpeg and numbered patterns like frames/%05d.png)"
        ))),
    }
}

/// True if `path` exists and is neither a regular file nor a directory.
fn is_stream_device(path: &str) -> bool {
    std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

/// Opens an input by path (`-` is stdin).
pub fn open_source(path: &str, limits: Limits) -> Result<Box<dyn Source>> {
    match kind_of(path)? {
        Kind::Y4m => Ok(Box::new(y4m::Y4mReader::open(path, limits)?)),
        Kind::Image => Ok(Box::new(image::ImageSource::open(path, limits)?)),
        Kind::Video => open_video_source(path, limits),
    }
}

/// Opens an output by path (`-` is stdout) for a stream described by `info`.
/// Files are created here, so an unwritable path fails before any work.
/// A video file gets the default encoder settings and no copied streams;
/// use [`open_pair`] for more.
pub fn open_sink(path: &str, info: &StreamInfo) -> Result<Box<dyn Sink>> {
    match kind_of(path)? {
        Kind::Y4m => Ok(Box::new(y4m::Y4mWriter::create(path, info)?)),
        Kind::Image => Ok(Box::new(image::ImageSink::create(path, info)?)),
        Kind::Video => open_video_sink(path, info, &EncodeOptions::default()),
    }
}

/// How to encode a video file output. Ignored by Y4M and image outputs, which
/// refuse any setting other than the default.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodeOptions {
    /// Encoder name (`libx264`, `ffv1`, ...); `None` picks by extension.
    pub codec: Option<String>,
    /// Constant rate factor for encoders that have one (libx264: 18).
    pub crf: Option<u32>,
    /// Encoder options as `key=value` pairs, in order (`preset=slow`).
    pub options: Vec<(String, String)>,
    /// Copy the input's other streams, chapters and metadata.
    pub copy_streams: bool,
    /// Keep the input's timestamps after a start (`--start`) instead of
    /// starting the output at 0: a shard, which `flowsr join` puts in place.
    pub keep_times: bool,
}

impl Default for EncodeOptions {
    fn default() -> Self {
        EncodeOptions {
            codec: None,
            crf: None,
            options: Vec::new(),
            copy_streams: true,
            keep_times: false,
        }
    }
}

impl EncodeOptions {
    fn sets_encoder(&self) -> bool {
        self.codec.is_some() || self.crf.is_some() || !self.options.is_empty()
    }
}

/// A file's identity: device and inode on Unix (so hard links and symbolic
/// links to one file compare equal), the resolved path elsewhere.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct FileId(
    #[cfg(unix)] (u64, u64),
    #[cfg(not(unix))] std::path::PathBuf,
);

impl FileId {
    /// The identity of the file `path` resolves to, if it exists.
    fn of(path: &Path) -> Option<FileId> {
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            let m = std::fs::metadata(path).ok()?;
            Some(FileId((m.dev(), m.ino())))
        }
        #[cfg(not(unix))]
        {
            path.canonicalize().ok().map(FileId)
        }
    }
}

/// The files `path` names (none for stdin/stdout); an image pattern names
/// those `pattern_files` lists for it.
fn named_files(
    path: &str,
    pattern_files: fn(&str) -> Result<Vec<std::path::PathBuf>>,
) -> Result<Vec<std::path::PathBuf>> {
    if path == "-" {
        return Ok(Vec::new());
    }
    match kind_of(path)? {
        Kind::Image => pattern_files(path),
        Kind::Y4m | Kind::Video => Ok(vec![path.into()]),
    }
}

/// Removes a failed run's output at `path` if it is a regular file; a
/// device or pipe (`/dev/full`, `-`) is never removed. Errors are ignored:
/// the run has failed already and says why.
pub fn remove_failed_output(path: &str) {
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.is_file()) {
        let _ = std::fs::remove_file(path);
    }
}

/// Refuses an output that would write over any file the input reads,
/// compared by identity (a hard link, a symbolic link or another spelling
/// of the same path is the same file), for every file an image pattern
/// names. Devices and pipes (`/dev/stdout`) are never refused: writing to
/// them destroys nothing. [`open_pair`] calls it before it opens anything.
pub fn check_not_overwriting(input: &str, output: &str) -> Result<()> {
    let inputs: std::collections::HashMap<FileId, std::path::PathBuf> =
        named_files(input, image::input_files)?
            .into_iter()
            .filter(|p| std::fs::metadata(p).is_ok_and(|m| m.is_file()))
            .filter_map(|p| Some((FileId::of(&p)?, p)))
            .collect();
    for out in named_files(output, image::output_files)? {
        if let Some(same) = FileId::of(&out).and_then(|id| inputs.get(&id)) {
            let also = if same == &out {
                String::new()
            } else {
                format!(" (the same file as {})", same.display())
            };
            return Err(Error::InvalidArgument(format!(
                "{} would be written, but it is an input{also}; refusing to overwrite it \
                 (choose another output name)",
                out.display()
            )));
        }
    }
    Ok(())
}

/// Opens an input and an output together. `output_info` maps the input's
/// description to the output's (the scaler's size); it runs after the input
/// is open and before the output is created. When both are video files the
/// input's other streams are copied to the output (see [`EncodeOptions`]).
/// As with [`open_sink`], an unwritable output fails here, before any work,
/// and so does an output that would overwrite an input
/// ([`check_not_overwriting`]).
pub fn open_pair(
    input: &str,
    output: &str,
    limits: Limits,
    output_info: &dyn Fn(&StreamInfo) -> Result<StreamInfo>,
    encode: &EncodeOptions,
) -> Result<(Box<dyn Source>, Box<dyn Sink>)> {
    let out_kind = kind_of(output)?;
    check_not_overwriting(input, output)?;
    if out_kind != Kind::Video && encode.sets_encoder() {
        return Err(Error::InvalidArgument(format!(
            "--codec, --crf and -x apply to video file outputs, not to {output}"
        )));
    }
    #[cfg(feature = "ffmpeg")]
    if kind_of(input)? == Kind::Video && out_kind == Kind::Video {
        return ffmpeg::open_pair(input, output, limits, output_info, encode);
    }
    let source = open_source(input, limits)?;
    let out_info = output_info(source.info())?;
    let sink = match out_kind {
        Kind::Video => open_video_sink(output, &out_info, encode)?,
        _ => open_sink(output, &out_info)?,
    };
    Ok((source, sink))
}

#[cfg(feature = "ffmpeg")]
fn open_video_source(path: &str, limits: Limits) -> Result<Box<dyn Source>> {
    Ok(Box::new(ffmpeg::FfmpegSource::open(path, limits)?))
}

#[cfg(feature = "ffmpeg")]
fn open_video_sink(path: &str, info: &StreamInfo, encode: &EncodeOptions) -> Result<Box<dyn Sink>> {
    Ok(Box::new(ffmpeg::FfmpegSink::create(path, info, encode)?))
}

#[cfg(not(feature = "ffmpeg"))]
fn needs_ffmpeg(path: &str) -> Error {
    Error::Unsupported(format!(
        "{path}: video files need FFmpeg; this flowsr was built without it \
         (rebuild with `cargo build --release --features ffmpeg`, see the README), \
         or pipe Y4M to and from the ffmpeg command (`-f yuv4mpegpipe`)"
    ))
}

#[cfg(not(feature = "ffmpeg"))]
fn open_video_source(path: &str, _limits: Limits) -> Result<Box<dyn Source>> {
    Err(needs_ffmpeg(path))
}

#[cfg(not(feature = "ffmpeg"))]
fn open_video_sink(
    path: &str,
    _info: &StreamInfo,
    _encode: &EncodeOptions,
) -> Result<Box<dyn Sink>> {
    Err(needs_ffmpeg(path))
}
