//! Frame sources and sinks: where frames come from and where they go.
//!
//! - [`y4m`]: YUV4MPEG2 streams on files, stdin and stdout (`-`).
//! - [`image`]: still images and numbered image sequences (`frames/%05d.png`).
//! - [`color`]: RGB <-> YUV conversion for the image formats.
//!
//! [`open_source`] and [`open_sink`] pick one by path, the way ffmpeg picks a
//! muxer: `-` and `*.y4m` are Y4M, `*.png`/`*.jpg`/`*.jpeg` and `%d`
//! patterns are images.

pub mod color;
pub mod image;
pub mod y4m;

use std::path::Path;

use crate::error::{Error, Result};
use crate::frame::{Frame, Limits, PixelFormat};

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
}

impl StreamInfo {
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
}

/// Where frames go. `finish` flushes; a sink dropped without it may be incomplete.
pub trait Sink: Send {
    fn write_frame(&mut self, frame: &Frame) -> Result<()>;
    fn finish(&mut self) -> Result<()>;
}

/// What kind of file a path names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Y4m,
    Image,
}

/// Picks the format by name: `-` and `.y4m` are Y4M; image extensions and
/// `%d` patterns are images; a device or FIFO without an extension is Y4M.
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
    }
}

/// Opens an output by path (`-` is stdout) for a stream described by `info`.
/// Files are created here, so an unwritable path fails before any work.
pub fn open_sink(path: &str, info: &StreamInfo) -> Result<Box<dyn Sink>> {
    match kind_of(path)? {
        Kind::Y4m => Ok(Box::new(y4m::Y4mWriter::create(path, info)?)),
        Kind::Image => Ok(Box::new(image::ImageSink::create(path, info)?)),
    }
}
