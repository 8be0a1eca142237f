//! YUV4MPEG2 reading and writing, on files and on stdin/stdout (`-`).
//!
//! The reader validates the header before allocating anything: W and H must
//! be positive integers, the frame size is computed with checked arithmetic
//! and checked against [`Limits`], and the C tag must name a layout flowsr
//! handles (`420jpeg`, `420mpeg2`, `420paldv`, `420`, `422`, `444`, `mono`,
//! each with an optional `p9`..`p16` depth suffix; `mono9`..`mono16`).
//! A stream that ends inside a frame, even inside its `FRAME` line, is an
//! error naming the frame; only an end exactly between frames is the end.
//!
//! Header tokens flowsr does not change (F, A, I, X tags, C) are kept in
//! [`StreamInfo::y4m_tokens`] and written back by [`Y4mWriter`] with W and H
//! replaced. Frame parameters after `FRAME` are accepted and not passed on.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Write};

use super::{ColorInfo, ColorRange, Sink, Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::{
    Chroma, Frame, FrameMeta, Limits, Packed, PixelFormat, Plane, pack_codes, unpack_codes,
};

const MAGIC: &[u8] = b"YUV4MPEG2";
/// Longest header or FRAME line accepted, so a stream with no newline
/// cannot make the reader buffer without end.
const MAX_LINE: usize = 64 * 1024;
/// The header error of an input with no bytes at all.
const EMPTY: &str = "the input is empty";

/// Parses a Y4M `C` tag value (without the `C`) into a pixel format.
pub fn parse_colorspace(tag: &str) -> Result<PixelFormat> {
    let (chroma, depth) = if let Some(rest) = tag.strip_prefix("mono") {
        let depth = if rest.is_empty() {
            8
        } else {
            parse_depth(tag, rest)?
        };
        (Chroma::Mono, depth)
    } else {
        let (layout, depth) = match tag.split_once('p') {
            // "420paldv" has a 'p' that is no depth suffix.
            Some((l, d)) if !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()) => {
                (l, parse_depth(tag, d)?)
            }
            _ => (tag, 8),
        };
        let chroma = match layout {
            "420" | "420jpeg" | "420mpeg2" | "420paldv" => Chroma::C420,
            "422" => Chroma::C422,
            "444" => Chroma::C444,
            _ => {
                return Err(Error::Y4mHeader(format!(
                    "unsupported colour space C{tag} (flowsr reads 420, 422, 444 and mono, \
                     8 to 16 bits)"
                )));
            }
        };
        (chroma, depth)
    };
    PixelFormat::new(chroma, depth)
        .map_err(|_| Error::Y4mHeader(format!("unsupported bit depth in C{tag}")))
}

fn parse_depth(tag: &str, digits: &str) -> Result<u8> {
    match digits.parse::<u8>() {
        Ok(d) if (9..=16).contains(&d) => Ok(d),
        _ => Err(Error::Y4mHeader(format!(
            "unsupported bit depth in C{tag} (9 to 16 bits after 'p')"
        ))),
    }
}

/// The `C` tag value flowsr writes for a format it made itself.
pub fn colorspace_tag(format: PixelFormat) -> String {
    let base = match format.chroma() {
        Chroma::C420 => "420jpeg",
        Chroma::C422 => "422",
        Chroma::C444 => "444",
        Chroma::Mono => "mono",
    };
    match (format.chroma(), format.depth()) {
        (_, 8) => base.to_string(),
        (Chroma::Mono, d) => format!("mono{d}"),
        (Chroma::C420, d) => format!("420p{d}"),
        (_, d) => format!("{base}p{d}"),
    }
}

fn parse_dimension(name: char, value: &str) -> Result<u64> {
    match value.parse::<u64>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(Error::Y4mHeader(format!(
            "{name}{value}: the {} must be a positive integer",
            if name == 'W' { "width" } else { "height" }
        ))),
    }
}

fn parse_ratio(tag: &str, value: &str, allow_zero: bool) -> Result<(u32, u32)> {
    let bad = || Error::Y4mHeader(format!("{tag}{value}: expected two integers as N:D"));
    let (n, d) = value.split_once(':').ok_or_else(bad)?;
    let n: u32 = n.parse().map_err(|_| bad())?;
    let d: u32 = d.parse().map_err(|_| bad())?;
    if !allow_zero && (n == 0 || d == 0) {
        return Err(bad());
    }
    Ok((n, d))
}

/// Parses the header line (without its newline) into a stream description.
pub fn parse_header(line: &[u8], limits: Limits) -> Result<StreamInfo> {
    let rest = line.strip_prefix(MAGIC).ok_or_else(|| {
        let shown = String::from_utf8_lossy(&line[..line.len().min(16)]).into_owned();
        Error::Y4mHeader(format!(
            "not a YUV4MPEG2 stream (starts with {shown:?}; expected \"YUV4MPEG2 \")"
        ))
    })?;
    if !rest.is_empty() && rest[0] != b' ' {
        return Err(Error::Y4mHeader(
            "no space after the YUV4MPEG2 magic".into(),
        ));
    }
    // Printable ASCII only, so no value quoted in a message can carry a
    // control character (or a CR from a CRLF line end) to the terminal.
    if let Some(i) = rest.iter().position(|b| !(0x20..=0x7e).contains(b)) {
        return Err(Error::Y4mHeader(format!(
            "byte 0x{:02X} at offset {} is not printable ASCII{}",
            rest[i],
            MAGIC.len() + i,
            if rest[i] == b'\r' {
                " (a CRLF line end?)"
            } else {
                ""
            }
        )));
    }
    let text = std::str::from_utf8(rest)
        .map_err(|_| Error::Y4mHeader("the header is not ASCII text".into()))?;
    let (mut width, mut height, mut format, mut frame_rate, mut range) =
        (None, None, None, None, None);
    let mut tokens = Vec::new();
    for tok in text.split(' ').filter(|t| !t.is_empty()) {
        let (tag, value) = tok.split_at(1);
        match tag {
            "W" | "H" => {
                let v = parse_dimension(tag.chars().next().unwrap_or('W'), value)?;
                let slot = if tag == "W" { &mut width } else { &mut height };
                if slot.replace(v).is_some() {
                    return Err(Error::Y4mHeader(format!("{tag} is given twice")));
                }
            }
            "C" => {
                let f = parse_colorspace(value)?;
                if format.replace(f).is_some() {
                    return Err(Error::Y4mHeader("C (colour space) is given twice".into()));
                }
            }
            "F" => frame_rate = Some(parse_ratio(tag, value, false)?),
            "A" => {
                parse_ratio(tag, value, true)?;
            }
            "I" => {
                if !matches!(value, "p" | "t" | "b" | "m" | "?") {
                    return Err(Error::Y4mHeader(format!(
                        "I{value}: interlacing must be one of p, t, b, m, ?"
                    )));
                }
            }
            "X" => match value {
                "COLORRANGE=FULL" => range = Some(ColorRange::Full),
                "COLORRANGE=LIMITED" => range = Some(ColorRange::Limited),
                _ => {}
            },
            _ => {
                return Err(Error::Y4mHeader(format!(
                    "unknown header tag {tok:?} (known: W H F I A C X)"
                )));
            }
        }
        tokens.push(tok.to_string());
    }
    let width = width.ok_or_else(|| Error::Y4mHeader("no width (W) given".into()))?;
    let height = height.ok_or_else(|| Error::Y4mHeader("no height (H) given".into()))?;
    limits.check_input(width, height)?;
    // Within the limit both fit in usize on any 32/64-bit target.
    let (width, height) = (width as usize, height as usize);
    let format = format.unwrap_or(PixelFormat::YUV420P8);
    format.frame_bytes(width, height).ok_or(Error::TooLarge {
        what: "input",
        width: width as u64,
        height: height as u64,
        limit: limits.max_input_pixels,
    })?;
    Ok(StreamInfo {
        width,
        height,
        format,
        frame_rate,
        frame_count: None,
        color: ColorInfo::guess_for_video(height, range),
        y4m_tokens: tokens,
        tags: Default::default(),
    })
}

/// Reads a Y4M stream frame by frame.
pub struct Y4mReader {
    input: BufReader<Box<dyn Read + Send>>,
    info: StreamInfo,
    frame_bytes: usize,
    buf: Vec<u8>,
    next_index: u64,
    /// Bytes of the header line, newline included.
    header_len: u64,
}

impl std::fmt::Debug for Y4mReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Y4mReader")
            .field("info", &self.info)
            .field("next_index", &self.next_index)
            .finish()
    }
}

/// Reads one line (up to `\n`, not included) of at most `MAX_LINE` bytes.
/// Returns the bytes read and whether a newline ended them.
fn read_line(input: &mut impl BufRead, out: &mut Vec<u8>) -> io::Result<bool> {
    out.clear();
    let n = input
        .by_ref()
        .take(MAX_LINE as u64 + 1)
        .read_until(b'\n', out)?;
    if n > 0 && out.last() == Some(&b'\n') {
        out.pop();
        return Ok(true);
    }
    Ok(false)
}

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_full(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match input.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

impl Y4mReader {
    /// Opens a file, or stdin for `-`, and reads its header.
    pub fn open(path: &str, limits: Limits) -> Result<Self> {
        let input: Box<dyn Read + Send> = if path == "-" {
            Box::new(io::stdin())
        } else {
            Box::new(File::open(path).map_err(|e| Error::io(format!("cannot open {path}"), e))?)
        };
        // The payload size of a regular file, for the frame count.
        let file_len = (path != "-")
            .then(|| std::fs::metadata(path).ok().filter(|m| m.is_file()))
            .flatten()
            .map(|m| m.len());
        let mut reader = Self::new(input, limits).map_err(|e| match e {
            Error::Y4mHeader(m) if path != "-" => Error::Y4mHeader(format!("{path}: {m}")),
            Error::Y4mHeader(m) if m == EMPTY => Error::Y4mHeader(
                "the input is empty: nothing came on standard input, so the command \
                 piping into flowsr produced no output (check its messages; with \
                 ffmpeg, `-pix_fmt yuv420p -f yuv4mpegpipe -`)"
                    .into(),
            ),
            e => e,
        })?;
        if let Some(len) = file_len {
            reader.info.frame_count = reader.count_frames(len);
        }
        Ok(reader)
    }

    /// The frame count of a file of `len` bytes whose frames all have a bare
    /// `FRAME` line (what every writer emits); `None` if the size does not
    /// fit that (frame parameters, or a truncated file, reported when read).
    fn count_frames(&self, len: u64) -> Option<u64> {
        let payload = len.checked_sub(self.header_len)?;
        let per_frame = self.frame_bytes as u64 + 6;
        (payload % per_frame == 0).then_some(payload / per_frame)
    }

    /// Reads the header of a stream from any reader.
    pub fn new(input: Box<dyn Read + Send>, limits: Limits) -> Result<Self> {
        let mut input = BufReader::with_capacity(1 << 16, input);
        let mut line = Vec::new();
        let ended = read_line(&mut input, &mut line)
            .map_err(|e| Error::io("cannot read the Y4M header", e))?;
        if line.is_empty() && !ended {
            return Err(Error::Y4mHeader(EMPTY.into()));
        }
        if !ended && (line.starts_with(MAGIC) || MAGIC.starts_with(&line)) {
            return Err(Error::Y4mHeader(if line.len() > MAX_LINE {
                format!("no newline within the first {MAX_LINE} bytes")
            } else {
                "the header has no terminating newline".into()
            }));
        }
        let info = parse_header(&line, limits)?;
        let frame_bytes = info
            .format
            .frame_bytes(info.width, info.height)
            .expect("checked by parse_header");
        let header_len = line.len() as u64 + 1;
        let mut buf = Vec::new();
        buf.try_reserve_exact(frame_bytes).map_err(|_| {
            Error::io(
                format!("cannot allocate a {frame_bytes}-byte frame buffer"),
                io::Error::from(io::ErrorKind::OutOfMemory),
            )
        })?;
        buf.resize(frame_bytes, 0);
        Ok(Y4mReader {
            input,
            info,
            frame_bytes,
            buf,
            next_index: 0,
            header_len,
        })
    }

    /// The frame in `buf`, made in the planes of `spare` when it is one of
    /// this stream's frames.
    fn unpack(&self, meta: FrameMeta, spare: Option<Frame>) -> Frame {
        let info = &self.info;
        let bps = info.format.bytes_per_sample();
        let sizes = info.format.plane_sizes(info.width, info.height);
        let mut planes = match spare {
            Some(f) if (f.format, f.width, f.height) == (info.format, info.width, info.height) => {
                f.planes
            }
            _ => Vec::new(),
        };
        planes.resize_with(sizes.len(), Plane::default);
        let mut offset = 0;
        for (p, (w, h)) in planes.iter_mut().zip(sizes) {
            let bytes = &self.buf[offset..offset + w * h * bps];
            offset += w * h * bps;
            p.reshape(w, h);
            unpack_codes(bytes, info.format, p.data_mut());
        }
        Frame {
            format: info.format,
            width: info.width,
            height: info.height,
            planes,
            meta,
        }
    }
}

impl Source for Y4mReader {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        self.read_frame_in(None)
    }

    fn read_frame_in(&mut self, spare: Option<Frame>) -> Result<Option<Frame>> {
        let index = self.next_index;
        if !self.read_raw()? {
            return Ok(None);
        }
        let meta = FrameMeta {
            index,
            pts: Some(index as i64),
        };
        Ok(Some(self.unpack(meta, spare)))
    }

    /// Reads the frames' bytes without converting them to samples.
    fn skip(&mut self, frames: u64) -> Result<u64> {
        for done in 0..frames {
            if !self.read_raw()? {
                return Ok(done);
            }
        }
        Ok(frames)
    }
}

impl Y4mReader {
    /// Reads the next frame's marker and bytes into `buf`; false at a clean end.
    fn read_raw(&mut self) -> Result<bool> {
        let index = self.next_index;
        let mut line = Vec::new();
        let ended = read_line(&mut self.input, &mut line)
            .map_err(|e| Error::io(format!("cannot read frame {index}"), e))?;
        if line.is_empty() && !ended {
            return Ok(false);
        }
        if !line.starts_with(b"FRAME") || (line.len() > 5 && line[5] != b' ') {
            if !ended && b"FRAME".starts_with(&line) {
                return Err(Error::TruncatedFrame {
                    index,
                    expected: self.frame_bytes,
                    got: 0,
                });
            }
            let shown = String::from_utf8_lossy(&line[..line.len().min(16)]).into_owned();
            return Err(Error::Y4mFrame {
                index,
                reason: format!("expected a FRAME marker, found {shown:?}"),
            });
        }
        if !ended && line.len() > MAX_LINE {
            return Err(Error::Y4mFrame {
                index,
                reason: format!("no newline within {MAX_LINE} bytes of the FRAME marker"),
            });
        }
        if !ended {
            return Err(Error::TruncatedFrame {
                index,
                expected: self.frame_bytes,
                got: 0,
            });
        }
        let got = read_full(&mut self.input, &mut self.buf)
            .map_err(|e| Error::io(format!("cannot read frame {index}"), e))?;
        if got != self.frame_bytes {
            return Err(Error::TruncatedFrame {
                index,
                expected: self.frame_bytes,
                got,
            });
        }
        self.next_index += 1;
        Ok(true)
    }
}

/// Header tokens for `info`, with W and H set to its size; a C tag is added
/// when the tokens have none and the format is not the Y4M default.
fn header_tokens(info: &StreamInfo) -> Vec<String> {
    let mut out = Vec::with_capacity(info.y4m_tokens.len() + 3);
    out.push(format!("W{}", info.width));
    out.push(format!("H{}", info.height));
    let mut has_c = false;
    for t in &info.y4m_tokens {
        match t.as_bytes().first() {
            Some(b'W' | b'H') => {}
            Some(b'C') => {
                has_c = true;
                out.push(t.clone());
            }
            _ => out.push(t.clone()),
        }
    }
    if !has_c && info.format != PixelFormat::YUV420P8 {
        out.push(format!("C{}", colorspace_tag(info.format)));
    }
    if info.y4m_tokens.is_empty() {
        if let Some((n, d)) = info.frame_rate {
            out.insert(2, format!("F{n}:{d}"));
        }
        if info.color.range == ColorRange::Full {
            out.push("XCOLORRANGE=FULL".into());
        }
    }
    out
}

/// Writes a Y4M stream.
pub struct Y4mWriter {
    out: BufWriter<Box<dyn Write + Send>>,
    info: StreamInfo,
    buf: Vec<u8>,
    what: String,
}

impl Y4mWriter {
    /// Creates a file, or uses stdout for `-`, and writes the header.
    pub fn create(path: &str, info: &StreamInfo) -> Result<Self> {
        let out: Box<dyn Write + Send> = if path == "-" {
            Box::new(io::stdout())
        } else {
            Box::new(File::create(path).map_err(|e| Error::io(format!("cannot create {path}"), e))?)
        };
        let what = if path == "-" {
            "standard output".to_string()
        } else {
            path.to_string()
        };
        Self::new(out, info, what)
    }

    /// Writes to any writer; `what` names it in error messages.
    pub fn new(out: Box<dyn Write + Send>, info: &StreamInfo, what: String) -> Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 16, out);
        let mut header = String::from("YUV4MPEG2");
        for t in header_tokens(info) {
            header.push(' ');
            header.push_str(&t);
        }
        header.push('\n');
        out.write_all(header.as_bytes())
            .map_err(|e| Error::io(format!("cannot write to {what}"), e))?;
        Ok(Y4mWriter {
            out,
            info: info.clone(),
            buf: Vec::new(),
            what,
        })
    }
}

/// Rounds and clamps f32 samples into `out` as 8-bit or 16-bit LE codes.
pub fn pack_plane(plane: &Plane, format: PixelFormat, out: &mut Vec<u8>) {
    pack_samples(plane.data(), format, out)
}

/// Samples a frame is packed and written in at a time: the codes are
/// still in the cache when the kernel copies them out (a whole 1536x1152
/// frame packed first, then written, spent a third of a file-to-file
/// upscale in that copy).
const WRITE_CHUNK: usize = 1 << 15;

/// [`pack_plane`] of any run of samples.
fn pack_samples(data: &[f32], format: PixelFormat, out: &mut Vec<u8>) {
    let start = out.len();
    out.resize(start + data.len() * format.bytes_per_sample(), 0);
    pack_codes(data, format, &mut out[start..]);
}

impl Sink for Y4mWriter {
    fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        self.info.check_frame(frame)?;
        let what = &self.what;
        let failed = |e| Error::io(format!("cannot write to {what}"), e);
        self.out.write_all(b"FRAME\n").map_err(failed)?;
        for p in &frame.planes {
            for run in p.data().chunks(WRITE_CHUNK) {
                // (The buffer only grows: no zeroing of a run's bytes
                // before their codes are written.)
                let n = run.len() * frame.format.bytes_per_sample();
                if self.buf.len() < n {
                    self.buf.resize(n, 0);
                }
                pack_codes(run, frame.format, &mut self.buf[..n]);
                self.out.write_all(&self.buf[..n]).map_err(failed)?;
            }
        }
        // The frame's last run is still in the buffer: a live reader (a
        // pipe to a player) gets each frame whole as soon as it is made.
        self.out.flush().map_err(failed)
    }

    /// The codes as they are: nothing to pack. (Written whole: in runs
    /// of 32 KiB to 1 MiB it measured no faster.)
    fn write_packed(&mut self, frame: &Packed) -> Result<()> {
        self.info.check_packed(frame)?;
        let what = &self.what;
        let failed = |e| Error::io(format!("cannot write to {what}"), e);
        self.out.write_all(b"FRAME\n").map_err(failed)?;
        self.out.write_all(frame.bytes()).map_err(failed)?;
        self.out.flush().map_err(failed)
    }

    fn takes_packed(&self) -> bool {
        true
    }

    fn finish(&mut self) -> Result<()> {
        let what = &self.what;
        self.out
            .flush()
            .map_err(|e| Error::io(format!("cannot write to {what}"), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(bytes: &[u8]) -> Result<Y4mReader> {
        Y4mReader::new(Box::new(io::Cursor::new(bytes.to_vec())), Limits::default())
    }

    fn read_all(bytes: &[u8]) -> Result<Vec<Frame>> {
        let mut r = reader(bytes)?;
        let mut v = Vec::new();
        while let Some(f) = r.read_frame()? {
            v.push(f);
        }
        Ok(v)
    }

    #[test]
    fn colorspace_tags() {
        let f = |t| parse_colorspace(t).unwrap();
        assert_eq!(f("420paldv"), PixelFormat::new(Chroma::C420, 8).unwrap());
        assert_eq!(f("420p10"), PixelFormat::new(Chroma::C420, 10).unwrap());
        assert_eq!(f("444p16"), PixelFormat::new(Chroma::C444, 16).unwrap());
        assert_eq!(f("mono12"), PixelFormat::new(Chroma::Mono, 12).unwrap());
        assert_eq!(f("422"), PixelFormat::new(Chroma::C422, 8).unwrap());
        for bad in [
            "411", "444alpha", "420p8", "420p17", "420p", "mono7", "", "xyz",
        ] {
            assert!(parse_colorspace(bad).is_err(), "{bad}");
        }
        for fmt in [f("420p10"), f("444"), f("mono16"), f("422p12"), f("420")] {
            assert_eq!(parse_colorspace(&colorspace_tag(fmt)).unwrap(), fmt);
        }
    }

    /// A 2x2 4:4:4 stream of `n` frames; sample i of frame k is 10 i + k.
    fn counted(n: u8) -> Vec<u8> {
        let mut s = b"YUV4MPEG2 W2 H2 F30:1 C444\n".to_vec();
        for k in 0..n {
            s.extend_from_slice(b"FRAME\n");
            s.extend((0..12).map(|i| i * 10 + k));
        }
        s
    }

    #[test]
    fn reads_frames_and_values() {
        let frames = read_all(&counted(2)).unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].meta.index, 1);
        assert_eq!(frames[1].planes[2].data(), &[81.0, 91.0, 101.0, 111.0]);
    }

    #[test]
    fn a_frame_read_into_a_spent_one_is_the_frame_in_its_memory() {
        let want = read_all(&counted(3)).unwrap();
        let mut r = reader(&counted(3)).unwrap();
        let mut spare = r.read_frame().unwrap();
        for w in &want[1..] {
            let mut s = spare.take().unwrap();
            s.planes
                .iter_mut()
                .for_each(|p| p.data_mut().fill(f32::NAN));
            let at = s.planes[0].data().as_ptr();
            let got = r.read_frame_in(Some(s)).unwrap().unwrap();
            assert_eq!(&got, w);
            assert_eq!(got.planes[0].data().as_ptr(), at, "the spare's memory");
            spare = Some(got);
        }
        // A frame of another stream is not used.
        let other = Frame::new(
            PixelFormat::new(Chroma::C420, 8).unwrap(),
            4,
            4,
            FrameMeta::default(),
        );
        let mut r = reader(&counted(1)).unwrap();
        assert_eq!(r.read_frame_in(Some(other)).unwrap().unwrap(), want[0]);
    }

    #[test]
    fn a_file_knows_its_frame_count_and_skips_without_decoding() {
        let s = counted(5);
        let dir = std::env::temp_dir().join(format!("flowsr-y4m-count-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("five.y4m");
        std::fs::write(&path, &s).unwrap();
        let p = path.to_str().unwrap();
        let mut r = Y4mReader::open(p, Limits::default()).unwrap();
        assert_eq!(r.info().frame_count, Some(5));
        assert_eq!(r.skip(3).unwrap(), 3);
        let f = r.read_frame().unwrap().unwrap();
        assert_eq!((f.meta.index, f.meta.pts), (3, Some(3)));
        assert_eq!(f.planes[0].data(), &[3.0, 13.0, 23.0, 33.0]);
        assert_eq!(r.skip(9).unwrap(), 1, "only one frame was left");
        assert!(r.read_frame().unwrap().is_none());
        // A truncated file has no count (its last frame is an error when read),
        // and neither does a pipe.
        std::fs::write(&path, &s[..s.len() - 1]).unwrap();
        let r = Y4mReader::open(p, Limits::default()).unwrap();
        assert_eq!(r.info().frame_count, None);
        assert_eq!(reader(&s).unwrap().info().frame_count, None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ten_bit_is_little_endian() {
        let mut s = b"YUV4MPEG2 W1 H1 Cmono10\nFRAME\n".to_vec();
        s.extend_from_slice(&1000u16.to_le_bytes());
        let frames = read_all(&s).unwrap();
        assert_eq!(frames[0].planes[0].data(), &[1000.0]);
    }

    #[test]
    fn header_errors_are_clear() {
        let cases: &[(&[u8], &str)] = &[
            (b"", "empty"),
            (b"YUV4MPEG W2 H2\n", "not a YUV4MPEG2"),
            (b"YUV4MPEG2W2 H2\n", "no space"),
            (b"RIFF W2 H2\n", "not a YUV4MPEG2"),
            (b"YUV4MPEG2 W2 H2", "newline"),
            (b"YUV4MPEG2 W0 H2\n", "positive"),
            (b"YUV4MPEG2 W-4 H2\n", "positive"),
            (b"YUV4MPEG2 Wabc H2\n", "positive"),
            (b"YUV4MPEG2 H2\n", "no width"),
            (b"YUV4MPEG2 W2\n", "no height"),
            (b"YUV4MPEG2 W2 H2 C411\n", "unsupported colour space"),
            (b"YUV4MPEG2 W2 H2 C420 C444\n", "twice"),
            (b"YUV4MPEG2 W2 H2 F30\n", "N:D"),
            (b"YUV4MPEG2 W2 H2 Iz\n", "interlacing"),
            (b"YUV4MPEG2 W2 H2 Q1\n", "unknown header tag"),
            (
                b"YUV4MPEG2 W4294967296 H4294967296 C444\n",
                "exceeds the limit",
            ),
            (b"YUV4MPEG2 W18446744073709551615 H2\n", "exceeds the limit"),
            (b"YUV4MPEG2 W99999999999999999999 H2\n", "positive"),
        ];
        for (input, want) in cases {
            let err = reader(input).unwrap_err().to_string();
            assert!(
                err.contains(want),
                "{:?}: {err:?} should mention {want:?}",
                String::from_utf8_lossy(input)
            );
        }
    }

    #[test]
    fn truncation_is_an_error_naming_the_frame() {
        let mut s = b"YUV4MPEG2 W2 H2 C420\n".to_vec();
        for _ in 0..2 {
            s.extend_from_slice(b"FRAME\n");
            s.extend_from_slice(&[0u8; 6]);
        }
        // Every strict prefix that ends inside frame 1 is an error about frame 1.
        let frame1 = s.len() - 12;
        for cut in frame1 + 1..s.len() {
            let err = read_all(&s[..cut]).unwrap_err();
            assert!(
                matches!(err, Error::TruncatedFrame { index: 1, .. }),
                "cut {cut}: {err}"
            );
        }
        assert_eq!(read_all(&s[..frame1]).unwrap().len(), 1);
        assert_eq!(read_all(&s).unwrap().len(), 2);
    }

    #[test]
    fn bad_frame_marker() {
        let s = b"YUV4MPEG2 W1 H1 Cmono\nFRAMEX\n\0";
        assert!(matches!(
            read_all(s).unwrap_err(),
            Error::Y4mFrame { index: 0, .. }
        ));
        let s = b"YUV4MPEG2 W1 H1 Cmono\nFRAME Ixyz\n\x07";
        assert_eq!(read_all(s).unwrap()[0].planes[0].data(), &[7.0]);
    }

    #[test]
    fn writer_keeps_tags_and_replaces_size() {
        let r = reader(b"YUV4MPEG2 W3 H2 F30000:1001 Ip A1:1 C420mpeg2 XYSCSS=420MPEG2\n").unwrap();
        let info = r.info().with_size(6, 4);
        let mut out = Vec::new();
        let tokens = header_tokens(&info).join(" ");
        assert_eq!(
            tokens,
            "W6 H4 F30000:1001 Ip A1:1 C420mpeg2 XYSCSS=420MPEG2"
        );
        let mut frame = Frame::new(info.format, 6, 4, FrameMeta::default());
        frame.planes[0].data_mut()[0] = 300.0;
        frame.planes[1].data_mut()[0] = -3.0;
        frame.planes[2].data_mut()[0] = 7.6;
        for p in &frame.planes {
            pack_plane(p, frame.format, &mut out);
        }
        assert_eq!(out.len(), 24 + 6 + 6);
        assert_eq!((out[0], out[24], out[30]), (255, 0, 8));
    }

    /// A writer whose bytes the test keeps.
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn round_trip_through_writer() {
        let mut s = b"YUV4MPEG2 W3 H1 C422p10 XCOLORRANGE=FULL\nFRAME\n".to_vec();
        for v in [1u16, 2, 1023, 4, 5, 6, 7] {
            s.extend_from_slice(&v.to_le_bytes());
        }
        let mut r = reader(&s).unwrap();
        assert_eq!(r.info().color.range, ColorRange::Full);
        let f = r.read_frame().unwrap().unwrap();
        let shared = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut w =
            Y4mWriter::new(Box::new(Shared(shared.clone())), r.info(), "test".into()).unwrap();
        // A frame whose planes do not fit its format is refused, not written.
        let mut torn = f.clone();
        torn.planes.pop();
        assert!(matches!(
            w.write_frame(&torn),
            Err(Error::InvalidArgument(_))
        ));
        w.write_frame(&f).unwrap();
        w.finish().unwrap();
        assert_eq!(*shared.lock().unwrap(), s);
    }

    #[test]
    fn packed_frames_are_written_as_their_frames() {
        // 8 and 10 bits, samples off the codes and out of range: the
        // stream of packed frames is the stream of the frames; a packed
        // frame of another size is refused, not written.
        for (tag, depth) in [("C420jpeg", 8), ("C420p10", 10)] {
            let header = format!("YUV4MPEG2 W5 H3 {tag}\n");
            let info = reader(header.as_bytes()).unwrap().info().clone();
            let fmt = PixelFormat::new(Chroma::C420, depth).unwrap();
            let mut f = Frame::new(fmt, 5, 3, FrameMeta::default());
            for (k, p) in f.planes.iter_mut().enumerate() {
                for (i, v) in p.data_mut().iter_mut().enumerate() {
                    *v = (i as f32 * 97.3 + k as f32 * 13.1) % 1100.0 - 20.0;
                }
            }
            let write = |packed: bool| {
                let shared = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
                let out = Box::new(Shared(shared.clone()));
                let mut w = Y4mWriter::new(out, &info, "test".into()).unwrap();
                assert!(w.takes_packed());
                for _ in 0..2 {
                    match packed {
                        true => w.write_packed(&Packed::pack(&f)).unwrap(),
                        false => w.write_frame(&f).unwrap(),
                    }
                }
                let other = Packed::pack(&Frame::new(fmt, 4, 3, FrameMeta::default()));
                assert!(matches!(
                    w.write_packed(&other),
                    Err(Error::FrameChange { .. })
                ));
                w.finish().unwrap();
                shared.lock().unwrap().clone()
            };
            assert_eq!(write(true), write(false), "{depth}-bit");
        }
    }

    #[test]
    fn frames_larger_than_a_write_run_are_written_whole() {
        // 8 and 10 bits, planes of several runs and a part run: the
        // stream is the header, then per frame FRAME and each plane's codes
        // in order, as a frame packed whole.
        for depth in [8u8, 10] {
            let format = PixelFormat::new(Chroma::C420, depth).unwrap();
            let (w, h) = (301, 250);
            let mut frame = Frame::new(format, w, h, FrameMeta::default());
            for (k, p) in frame.planes.iter_mut().enumerate() {
                for (i, v) in p.data_mut().iter_mut().enumerate() {
                    *v = ((i * 7 + k * 13) % 1100) as f32 * 0.93 - 20.0;
                }
            }
            assert!(frame.planes[0].data().len() > 2 * WRITE_CHUNK);
            let info = StreamInfo::new(w, h, format);
            let shared = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
            let mut y4m =
                Y4mWriter::new(Box::new(Shared(shared.clone())), &info, "test".into()).unwrap();
            for _ in 0..2 {
                y4m.write_frame(&frame).unwrap();
            }
            y4m.finish().unwrap();
            let out = shared.lock().unwrap();
            let mut want = Vec::new();
            for _ in 0..2 {
                want.extend_from_slice(b"FRAME\n");
                for p in &frame.planes {
                    pack_plane(p, format, &mut want);
                }
            }
            let header = out.iter().position(|&b| b == b'\n').unwrap() + 1;
            assert_eq!(out[header..], want[..], "{depth} bits");
        }
    }
}
