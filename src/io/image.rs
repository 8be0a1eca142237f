//! Still images and numbered image sequences: PNG/JPEG files in, PNG out.
//!
//! This module owns file-name patterns, reading image files into frames and
//! writing frames as PNG files. The colour arithmetic lives in
//! [`super::color`].
//!
//! **Names.** A path with a printf-style number, `%d` or `%0Nd` (`%Nd` is
//! taken as `%0Nd`, like ffmpeg), is a numbered sequence, as with ffmpeg's
//! image2 demuxer and muxer; `%%` is a literal percent. The number must be in
//! the file name, not in a directory. Input starts at the smallest index
//! found in the directory and runs while the next index exists (a gap ends
//! it); output is numbered from 1. Any other path is a single still.
//!
//! **Input.** PNG (8 or 16 bit; grey, grey+alpha, RGB, RGBA, palette) and
//! JPEG. Grey becomes [`Chroma::Mono`] at the file's depth, Y = grey value.
//! RGB becomes YUV 4:4:4 at the file's depth, **full range BT.601**: the JFIF
//! convention, which makes RGB -> YUV -> RGB nearly lossless (within one
//! code). Alpha is dropped, with one warning per source. Image dimensions are
//! read and checked against [`Limits`] before any pixel data is decoded (the
//! image crate's own allocation limits are then lifted: ours apply). Every
//! frame of a sequence must have the first one's size and kind (grey or
//! colour, 8 or 16 bit). The stream is 25 fps (ffmpeg's image2 default) and
//! `pts` is the frame index.
//!
//! **Output.** PNG only, 8-bit when the stream is 8-bit, else 16-bit with
//! values rescaled to 0..=65535. YUV is converted to RGB with the stream's
//! [`ColorInfo`], upsampling 4:2:0/4:2:2 chroma bilinearly;
//! mono becomes grey (limited-range luma is expanded to full range). The first
//! file is created by [`ImageSink::create`], so an unwritable path fails
//! before any work.

use std::borrow::Cow;
use std::collections::HashSet;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use image::codecs::png::PngEncoder;
use image::{ColorType, DynamicImage, ImageBuffer, ImageDecoder, ImageReader, Luma, Rgb};

use super::color::{RgbToYuv, YuvToRgb, quantize, upsample_chroma};
use super::{ColorInfo, ColorRange, Matrix, Sink, Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::{Chroma, Frame, FrameMeta, Limits, PixelFormat, Plane};

/// Colour of image input: full-range BT.601, as JFIF.
const IMAGE_COLOR: ColorInfo = ColorInfo {
    matrix: Matrix::Bt601,
    range: ColorRange::Full,
};

/// Frame rate given to image input (ffmpeg's image2 default).
const IMAGE_FPS: (u32, u32) = (25, 1);

/// A file name with one printf-style frame number.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Pattern {
    /// The pattern as given, for messages.
    text: String,
    /// Directory to list ("" for the current one).
    dir: String,
    /// File-name text before the number, `%%` already unescaped.
    prefix: String,
    /// Zero-padded width of the number (0: no padding).
    width: usize,
    /// File-name text after the number.
    suffix: String,
}

/// What a path names: one file or a numbered sequence.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Name {
    Plain(PathBuf),
    Pattern(Pattern),
}

fn bad_pattern(path: &str, why: &str) -> Error {
    Error::InvalidArgument(format!("{path}: {why}"))
}

/// Splits `path` into a plain name or a pattern; `%%` is a literal percent.
fn parse_name(path: &str) -> Result<Name> {
    let mut text = String::new();
    // (text before the number, zero-pad width), once the number is seen.
    let mut number: Option<(String, usize)> = None;
    let mut chars = path.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '%' {
            text.push(c);
            continue;
        }
        if chars.peek() == Some(&'%') {
            chars.next();
            text.push('%');
            continue;
        }
        let mut digits = String::new();
        while let Some(&d) = chars.peek().filter(|d| d.is_ascii_digit()) {
            digits.push(d);
            chars.next();
        }
        if chars.next() != Some('d') {
            return Err(bad_pattern(
                path,
                "a '%' must start a frame number %d or %0Nd, or be doubled (%%) for a literal percent",
            ));
        }
        if number.is_some() {
            return Err(bad_pattern(path, "only one frame number (%d) is allowed"));
        }
        let width = if digits.is_empty() {
            0
        } else {
            match digits.parse::<usize>() {
                Ok(w) if w <= 20 => w,
                _ => return Err(bad_pattern(path, "frame number width must be at most 20")),
            }
        };
        number = Some((std::mem::take(&mut text), width));
    }
    let Some((before, width)) = number else {
        return Ok(Name::Plain(PathBuf::from(text)));
    };
    if text.contains(std::path::is_separator) {
        return Err(bad_pattern(
            path,
            "the frame number must be in the file name, not in a directory name",
        ));
    }
    let (dir, prefix) = match before.rfind(std::path::is_separator) {
        Some(i) => (before[..=i].to_string(), before[i + 1..].to_string()),
        None => (String::new(), before),
    };
    Ok(Name::Pattern(Pattern {
        text: path.to_string(),
        dir,
        prefix,
        width,
        suffix: text,
    }))
}

impl Pattern {
    /// The file name of frame number `n`.
    fn path(&self, n: u64) -> PathBuf {
        PathBuf::from(format!(
            "{}{}{n:0w$}{}",
            self.dir,
            self.prefix,
            self.suffix,
            w = self.width
        ))
    }

    /// The number in `name` if `name` is what the pattern gives for it.
    fn match_name(&self, name: &str) -> Option<u64> {
        let mid = name
            .strip_prefix(&self.prefix)?
            .strip_suffix(&self.suffix)?;
        if mid.is_empty() || !mid.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let n: u64 = mid.parse().ok()?;
        (format!("{n:0w$}", w = self.width) == mid).then_some(n)
    }

    fn dir_path(&self) -> &Path {
        Path::new(if self.dir.is_empty() { "." } else { &self.dir })
    }

    /// Lists the directory: the smallest index present and how many
    /// consecutive indices follow it (itself included).
    fn find_run(&self) -> Result<(u64, u64)> {
        let dir = self.dir_path();
        let cannot_list = |e| {
            Error::io(
                format!("{}: cannot list directory {}", self.text, dir.display()),
                e,
            )
        };
        let mut found = HashSet::new();
        for entry in fs::read_dir(dir).map_err(cannot_list)? {
            let entry = entry.map_err(cannot_list)?;
            if let Some(n) = entry.file_name().to_str().and_then(|s| self.match_name(s)) {
                found.insert(n);
            }
        }
        let Some(&first) = found.iter().min() else {
            return Err(Error::io(
                format!(
                    "no file matches the pattern {} (in directory {})",
                    self.text,
                    dir.display()
                ),
                io::Error::from(io::ErrorKind::NotFound),
            ));
        };
        let mut count = 1;
        while first.checked_add(count).is_some_and(|n| found.contains(&n)) {
            count += 1;
        }
        Ok((first, count))
    }
}

/// The files an image input path reads: the still itself, or every file
/// of the sequence's run (what [`ImageSource::open`] would read).
pub(crate) fn input_files(path: &str) -> Result<Vec<PathBuf>> {
    Ok(match parse_name(path)? {
        Name::Plain(p) => vec![p],
        Name::Pattern(pattern) => {
            let (first, count) = pattern.find_run()?;
            (first..first + count).map(|n| pattern.path(n)).collect()
        }
    })
}

/// The existing files an image output path could write: the file itself,
/// or every file in its directory that the pattern names (output numbers
/// run from 1 with no bound known in advance, so each match counts).
pub(crate) fn output_files(path: &str) -> Result<Vec<PathBuf>> {
    Ok(match parse_name(path)? {
        Name::Plain(p) => vec![p],
        Name::Pattern(pattern) => match fs::read_dir(pattern.dir_path()) {
            // A directory that cannot be listed holds nothing we would write;
            // creating the first file reports why.
            Err(_) => Vec::new(),
            Ok(entries) => entries
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name();
                    let n = pattern.match_name(name.to_str()?)?;
                    Some(pattern.path(n))
                })
                .collect(),
        },
    })
}

/// What a decoded image is, as far as frames are concerned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct ImageKind {
    grey: bool,
    depth: u8,
    alpha: bool,
}

impl ImageKind {
    fn of(color: ColorType, path: &Path) -> Result<Self> {
        let (grey, depth, alpha) = match color {
            ColorType::L8 => (true, 8, false),
            ColorType::La8 => (true, 8, true),
            ColorType::Rgb8 => (false, 8, false),
            ColorType::Rgba8 => (false, 8, true),
            ColorType::L16 => (true, 16, false),
            ColorType::La16 => (true, 16, true),
            ColorType::Rgb16 => (false, 16, false),
            ColorType::Rgba16 => (false, 16, true),
            other => {
                return Err(Error::Unsupported(format!(
                    "{}: pixel type {other:?} (8- and 16-bit grey and RGB images are supported)",
                    path.display()
                )));
            }
        };
        Ok(ImageKind { grey, depth, alpha })
    }

    /// Same frames: alpha may come and go, it is dropped anyway.
    fn same_frames(self, other: ImageKind) -> bool {
        self.grey == other.grey && self.depth == other.depth
    }

    fn describe(self) -> String {
        format!(
            "{}-bit {}",
            self.depth,
            if self.grey { "grey" } else { "colour" }
        )
    }

    fn format(self) -> PixelFormat {
        let chroma = if self.grey {
            Chroma::Mono
        } else {
            Chroma::C444
        };
        PixelFormat::new(chroma, self.depth).expect("image depths are 8 or 16")
    }
}

/// Opens `path` and reads its header: a decoder positioned before the pixels.
fn open_decoder(path: &Path) -> Result<impl ImageDecoder> {
    let cannot_open = |e| Error::io(format!("cannot open {}", path.display()), e);
    let mut reader = ImageReader::open(path)
        .map_err(cannot_open)?
        .with_guessed_format()
        .map_err(cannot_open)?;
    // Our own pixel limit is checked on the dimensions before decoding.
    reader.no_limits();
    reader.into_decoder().map_err(|source| Error::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// Y4M header tokens describing an image stream.
fn y4m_tokens(width: usize, height: usize, kind: ImageKind) -> Vec<String> {
    let c = match (kind.grey, kind.depth) {
        (true, 8) => "Cmono",
        (true, _) => "Cmono16",
        (false, 8) => "C444",
        (false, _) => "C444p16",
    };
    vec![
        format!("W{width}"),
        format!("H{height}"),
        format!("F{}:{}", IMAGE_FPS.0, IMAGE_FPS.1),
        "Ip".to_string(),
        "A1:1".to_string(),
        c.to_string(),
        "XCOLORRANGE=FULL".to_string(),
    ]
}

/// Planes of a `width` x `height` image of interleaved grey or RGB samples
/// with `channels` per pixel (alpha, if any, last and ignored).
fn planes_from<T: Copy + Into<f32>>(
    data: &[T],
    channels: usize,
    kind: ImageKind,
    width: usize,
    height: usize,
) -> Vec<Plane> {
    let pixels = data.chunks_exact(channels);
    if kind.grey {
        return vec![Plane::from_vec(
            width,
            height,
            pixels.map(|p| p[0].into()).collect(),
        )];
    }
    let max = ((1u32 << kind.depth) - 1) as f32;
    let conv = RgbToYuv::new(kind.depth, kind.depth, IMAGE_COLOR);
    let n = width * height;
    let (mut y, mut u, mut v) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for p in pixels {
        let [py, pu, pv] = conv.convert(p[0].into(), p[1].into(), p[2].into());
        y.push(quantize(py, max));
        u.push(quantize(pu, max));
        v.push(quantize(pv, max));
    }
    vec![
        Plane::from_vec(width, height, y),
        Plane::from_vec(width, height, u),
        Plane::from_vec(width, height, v),
    ]
}

/// Converts a decoded image to a frame.
fn image_to_frame(
    img: DynamicImage,
    kind: ImageKind,
    path: &Path,
    meta: FrameMeta,
) -> Result<Frame> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let planes = match &img {
        DynamicImage::ImageLuma8(b) => planes_from(b.as_raw(), 1, kind, w, h),
        DynamicImage::ImageLumaA8(b) => planes_from(b.as_raw(), 2, kind, w, h),
        DynamicImage::ImageRgb8(b) => planes_from(b.as_raw(), 3, kind, w, h),
        DynamicImage::ImageRgba8(b) => planes_from(b.as_raw(), 4, kind, w, h),
        DynamicImage::ImageLuma16(b) => planes_from(b.as_raw(), 1, kind, w, h),
        DynamicImage::ImageLumaA16(b) => planes_from(b.as_raw(), 2, kind, w, h),
        DynamicImage::ImageRgb16(b) => planes_from(b.as_raw(), 3, kind, w, h),
        DynamicImage::ImageRgba16(b) => planes_from(b.as_raw(), 4, kind, w, h),
        other => {
            return Err(Error::Unsupported(format!(
                "{}: pixel type {:?}",
                path.display(),
                other.color()
            )));
        }
    };
    Frame::from_planes(kind.format(), w, h, planes, meta)
}

/// Where the files of a source are.
enum Files {
    Single(PathBuf),
    Sequence { pattern: Pattern, first: u64 },
}

impl Files {
    fn path(&self, index: u64) -> PathBuf {
        match self {
            Files::Single(p) => p.clone(),
            Files::Sequence { pattern, first } => pattern.path(first + index),
        }
    }
}

/// Frames read from one still image or a numbered sequence.
pub struct ImageSource {
    info: StreamInfo,
    files: Files,
    kind: ImageKind,
    limits: Limits,
    next: u64,
    warned_alpha: bool,
}

impl ImageSource {
    /// Opens a still or a `%d` sequence and reads the first file's header.
    pub fn open(path: &str, limits: Limits) -> Result<Self> {
        let (files, count) = match parse_name(path)? {
            Name::Plain(p) => (Files::Single(p), 1),
            Name::Pattern(pattern) => {
                let (first, count) = pattern.find_run()?;
                (Files::Sequence { pattern, first }, count)
            }
        };
        let first_path = files.path(0);
        let decoder = open_decoder(&first_path)?;
        let (w, h) = decoder.dimensions();
        limits.check_input(w.into(), h.into())?;
        let kind = ImageKind::of(decoder.color_type(), &first_path)?;
        let (width, height) = (w as usize, h as usize);
        let info = StreamInfo {
            width,
            height,
            format: kind.format(),
            frame_rate: Some(IMAGE_FPS),
            frame_count: Some(count),
            color: IMAGE_COLOR,
            y4m_tokens: y4m_tokens(width, height, kind),
            tags: Default::default(),
        };
        Ok(ImageSource {
            info,
            files,
            kind,
            limits,
            next: 0,
            warned_alpha: false,
        })
    }
}

impl Source for ImageSource {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        let index = self.next;
        if self.info.frame_count.is_none_or(|n| index >= n) {
            return Ok(None);
        }
        let path = self.files.path(index);
        let decoder = open_decoder(&path)?;
        let (w, h) = decoder.dimensions();
        self.limits.check_input(w.into(), h.into())?;
        let kind = ImageKind::of(decoder.color_type(), &path)?;
        let (w0, h0) = (self.info.width, self.info.height);
        if (w as usize, h as usize) != (w0, h0) {
            return Err(Error::FrameChange {
                index,
                reason: format!(
                    "{} is {w}x{h}, but the sequence started with {w0}x{h0} ({})",
                    path.display(),
                    self.files.path(0).display()
                ),
            });
        }
        if !kind.same_frames(self.kind) {
            return Err(Error::FrameChange {
                index,
                reason: format!(
                    "{} is {}, but the sequence started with {} ({})",
                    path.display(),
                    kind.describe(),
                    self.kind.describe(),
                    self.files.path(0).display()
                ),
            });
        }
        if kind.alpha && !self.warned_alpha {
            log::warn!("{} has an alpha channel; it is dropped", path.display());
            self.warned_alpha = true;
        }
        let img = DynamicImage::from_decoder(decoder).map_err(|source| Error::Image {
            path: path.clone(),
            source,
        })?;
        let meta = FrameMeta {
            index,
            pts: Some(index as i64),
        };
        let frame = image_to_frame(img, self.kind, &path, meta)?;
        self.next += 1;
        Ok(Some(frame))
    }
}

/// Frames written as PNG files: one file, or one per frame of a `%d` pattern.
pub struct ImageSink {
    name: Name,
    info: StreamInfo,
    /// The first output file, created (empty) by `create`.
    first: Option<(PathBuf, File)>,
    written: u64,
}

impl ImageSink {
    /// Checks the name and creates the first output file, so that a bad or
    /// unwritable path fails here.
    pub fn create(path: &str, info: &StreamInfo) -> Result<Self> {
        let ext = Path::new(path)
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => {}
            Some("jpg" | "jpeg") => {
                return Err(Error::Unsupported(format!(
                    "{path}: JPEG output (flowsr writes images as PNG only; name the output \
                     .png, e.g. out_%05d.png)"
                )));
            }
            _ => {
                return Err(Error::Unsupported(format!(
                    "{path}: image output other than PNG (name the output .png, e.g. out_%05d.png)"
                )));
            }
        }
        // Validates the depth before any file is made.
        PixelFormat::new(info.format.chroma(), info.format.depth())?;
        let name = parse_name(path)?;
        let first_path = match &name {
            Name::Plain(p) => p.clone(),
            Name::Pattern(p) => p.path(1),
        };
        let dir = match first_path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        if !dir.is_dir() {
            return Err(Error::io(
                format!(
                    "cannot write {path}: directory {} does not exist",
                    dir.display()
                ),
                io::Error::from(io::ErrorKind::NotFound),
            ));
        }
        let file = create_file(&first_path)?;
        Ok(ImageSink {
            name,
            info: info.clone(),
            first: Some((first_path, file)),
            written: 0,
        })
    }
}

fn create_file(path: &Path) -> Result<File> {
    File::create(path).map_err(|e| Error::io(format!("cannot create {}", path.display()), e))
}

/// A sequence name suggested for a plain output name: `dir/stem_%05d.png`.
fn suggest_pattern(path: &Path) -> String {
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("out")
        .replace('%', "%%");
    let file = format!("{stem}_%05d.png");
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(d) => d.join(file).display().to_string(),
        None => file,
    }
}

/// The RGB (or grey) image of a frame, as an 8- or 16-bit PNG buffer.
enum Png {
    Grey8(ImageBuffer<Luma<u8>, Vec<u8>>),
    Grey16(ImageBuffer<Luma<u16>, Vec<u16>>),
    Rgb8(ImageBuffer<Rgb<u8>, Vec<u8>>),
    Rgb16(ImageBuffer<Rgb<u16>, Vec<u16>>),
}

/// Converts a frame to grey or RGB samples at `out_depth` (8 or 16) bits.
fn frame_to_samples(frame: &Frame, color: ColorInfo, out_depth: u8) -> Vec<f32> {
    let (w, h) = (frame.width, frame.height);
    let depth = frame.format.depth();
    let out_max = ((1u32 << out_depth) - 1) as f32;
    let conv = YuvToRgb::new(depth, out_depth, color);
    let y = frame.luma().data();
    if frame.format.chroma() == Chroma::Mono {
        // Neutral chroma: grey = E'y * out_max, honouring the range.
        let centre = match color.range {
            ColorRange::Full => (1u32 << (depth - 1)) as f32,
            ColorRange::Limited => (128u32 << (depth - 8)) as f32,
        };
        return y
            .iter()
            .map(|&v| quantize(conv.convert(v, centre, centre)[0], out_max))
            .collect();
    }
    let up = |i: usize| -> Cow<'_, Plane> {
        let p = &frame.planes[i];
        if frame.format.chroma() == Chroma::C444 {
            Cow::Borrowed(p)
        } else {
            Cow::Owned(upsample_chroma(p, frame.format.chroma(), w, h))
        }
    };
    let (u, v) = (up(1), up(2));
    let mut out = Vec::with_capacity(w * h * 3);
    for ((&y, &u), &v) in y.iter().zip(u.data()).zip(v.data()) {
        out.extend(conv.convert(y, u, v).map(|c| quantize(c, out_max)));
    }
    out
}

fn frame_to_png(frame: &Frame, color: ColorInfo) -> Png {
    let (w, h) = (frame.width as u32, frame.height as u32);
    let grey = frame.format.chroma() == Chroma::Mono;
    let out_depth = if frame.format.depth() == 8 { 8 } else { 16 };
    let s = frame_to_samples(frame, color, out_depth);
    // Samples are rounded and clamped to the output range, so `as` is exact.
    let to8 = || s.iter().map(|&v| v as u8).collect::<Vec<_>>();
    let to16 = || s.iter().map(|&v| v as u16).collect::<Vec<_>>();
    let bad = "PNG buffer size";
    match (grey, out_depth) {
        (true, 8) => Png::Grey8(ImageBuffer::from_raw(w, h, to8()).expect(bad)),
        (true, _) => Png::Grey16(ImageBuffer::from_raw(w, h, to16()).expect(bad)),
        (false, 8) => Png::Rgb8(ImageBuffer::from_raw(w, h, to8()).expect(bad)),
        (false, _) => Png::Rgb16(ImageBuffer::from_raw(w, h, to16()).expect(bad)),
    }
}

impl Sink for ImageSink {
    fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        self.info.check_frame(frame)?;
        let (path, file) = match (&self.name, self.first.take()) {
            (_, Some(first)) => first,
            (Name::Plain(p), None) => {
                return Err(Error::InvalidArgument(format!(
                    "{} is a single image file and holds one frame, but the stream has more; \
                     to write every frame use a numbered pattern such as {}",
                    p.display(),
                    suggest_pattern(p)
                )));
            }
            (Name::Pattern(p), None) => {
                let path = p.path(self.written + 1);
                let file = create_file(&path)?;
                (path, file)
            }
        };
        let mut w = BufWriter::new(file);
        let encoder = PngEncoder::new(&mut w);
        let res = match frame_to_png(frame, self.info.color) {
            Png::Grey8(b) => b.write_with_encoder(encoder),
            Png::Grey16(b) => b.write_with_encoder(encoder),
            Png::Rgb8(b) => b.write_with_encoder(encoder),
            Png::Rgb16(b) => b.write_with_encoder(encoder),
        };
        res.map_err(|source| Error::Image {
            path: path.clone(),
            source,
        })?;
        w.flush()
            .map_err(|e| Error::io(format!("cannot write {}", path.display()), e))?;
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        // No frame came: do not leave the empty first file behind.
        if let Some((path, file)) = self.first.take() {
            drop(file);
            fs::remove_file(&path)
                .map_err(|e| Error::io(format!("cannot remove {}", path.display()), e))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(path: &str) -> Pattern {
        match parse_name(path).unwrap() {
            Name::Pattern(p) => p,
            other => panic!("{path}: {other:?}"),
        }
    }

    #[test]
    fn names_parse_like_printf() {
        let p = pattern("frames/a%%b_%05d.png");
        assert_eq!((p.dir.as_str(), p.prefix.as_str()), ("frames/", "a%b_"));
        assert_eq!((p.width, p.suffix.as_str()), (5, ".png"));
        assert_eq!(p.path(3), PathBuf::from("frames/a%b_00003.png"));
        assert_eq!(pattern("%d.png").path(12), PathBuf::from("12.png"));
        assert_eq!(
            parse_name("100%%.png").unwrap(),
            Name::Plain("100%.png".into())
        );
        assert!(parse_name("a%s.png").is_err());
        assert!(parse_name("a%d_%d.png").is_err());
        assert!(parse_name("dir%d/a.png").is_err());
        assert!(parse_name("a%5").is_err());
    }

    #[test]
    fn names_match_exactly() {
        let p = pattern("x/f%03d.png");
        assert_eq!(p.match_name("f007.png"), Some(7));
        assert_eq!(p.match_name("f1234.png"), Some(1234));
        assert_eq!(p.match_name("f07.png"), None);
        assert_eq!(p.match_name("f0007.png"), None);
        assert_eq!(p.match_name("f007.jpg"), None);
        assert_eq!(p.match_name("f.png"), None);
        let p = pattern("%d.png");
        assert_eq!(p.match_name("0.png"), Some(0));
        assert_eq!(p.match_name("01.png"), None);
        assert_eq!(p.match_name("+1.png"), None);
    }

    #[test]
    fn suggestion_keeps_directory() {
        assert_eq!(suggest_pattern(Path::new("out/a.png")), "out/a_%05d.png");
        assert_eq!(suggest_pattern(Path::new("b.png")), "b_%05d.png");
    }

    #[test]
    fn tokens_name_the_format() {
        let k = ImageKind {
            grey: false,
            depth: 16,
            alpha: false,
        };
        assert_eq!(
            y4m_tokens(640, 480, k),
            [
                "W640",
                "H480",
                "F25:1",
                "Ip",
                "A1:1",
                "C444p16",
                "XCOLORRANGE=FULL"
            ]
        );
        let k = ImageKind { grey: true, ..k };
        assert_eq!(y4m_tokens(1, 2, k)[5], "Cmono16");
    }

    #[test]
    fn limited_mono_expands_to_full_grey() {
        let f = PixelFormat::new(Chroma::Mono, 8).unwrap();
        let plane = Plane::from_vec(3, 1, vec![16.0, 235.0, 126.0]);
        let frame = Frame::from_planes(f, 3, 1, vec![plane], FrameMeta::default()).unwrap();
        let lim = ColorInfo {
            matrix: Matrix::Bt709,
            range: ColorRange::Limited,
        };
        assert_eq!(frame_to_samples(&frame, lim, 8), [0.0, 255.0, 128.0]);
        assert_eq!(
            frame_to_samples(&frame, IMAGE_COLOR, 8),
            [16.0, 235.0, 126.0]
        );
        // 8-bit grey to 16-bit: x * 257.
        assert_eq!(frame_to_samples(&frame, IMAGE_COLOR, 16)[1], 235.0 * 257.0);
    }
}
