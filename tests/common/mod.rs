//! Helpers shared by the integration tests: running the binary, building
//! and parsing Y4M streams from real footage.
#![allow(dead_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flowsr"))
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The committed sample clip: 30 frames of carphone, 176x144 4:2:0.
pub fn sample_path() -> PathBuf {
    root().join("samples/carphone_qcif_30f.y4m")
}

/// A fresh empty directory for one test, removed when the test passes
/// (kept after a failure, to look at).
pub fn temp_dir(name: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("flowsr-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// A test's directory: a path, removed on drop unless the test panicked.
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs flowsr with `args`, feeding `stdin`.
pub fn run(args: &[&str], stdin: &[u8]) -> Output {
    let mut child = bin()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn flowsr");
    let mut input = child.stdin.take().unwrap();
    let data = stdin.to_vec();
    // Feed from a thread so a large input cannot deadlock against stdout.
    let feeder = std::thread::spawn(move || {
        let _ = input.write_all(&data);
    });
    let out = child.wait_with_output().unwrap();
    feeder.join().unwrap();
    out
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a clean failure: non-zero exit, one `flowsr: error:` line, no panic.
pub fn assert_clean_failure(o: &Output, want: &str) {
    let err = stderr(o);
    assert!(!o.status.success(), "should fail: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.starts_with("flowsr: error:"), "message form: {err:?}");
    assert!(err.contains(want), "{err:?} should mention {want:?}");
    assert!(o.stdout.is_empty() || o.stdout.starts_with(b"YUV4MPEG2"));
}

/// A parsed Y4M stream: header tokens and raw frame payloads.
#[derive(Debug, Clone, PartialEq)]
pub struct Y4m {
    pub tokens: Vec<String>,
    pub frames: Vec<Vec<u8>>,
}

impl Y4m {
    pub fn tag(&self, c: char) -> Option<&str> {
        self.tokens
            .iter()
            .find(|t| t.starts_with(c))
            .map(|t| &t[1..])
    }

    pub fn width(&self) -> usize {
        self.tag('W').unwrap().parse().unwrap()
    }

    pub fn height(&self) -> usize {
        self.tag('H').unwrap().parse().unwrap()
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = format!("YUV4MPEG2 {}\n", self.tokens.join(" ")).into_bytes();
        for f in &self.frames {
            v.extend_from_slice(b"FRAME\n");
            v.extend_from_slice(f);
        }
        v
    }
}

/// Splits a stream whose frames are `frame_bytes` long.
pub fn parse(bytes: &[u8], frame_bytes: usize) -> Y4m {
    let nl = bytes
        .iter()
        .position(|&b| b == b'\n')
        .expect("header newline");
    let header = std::str::from_utf8(&bytes[..nl]).unwrap();
    let mut tokens: Vec<String> = header.split(' ').map(String::from).collect();
    assert_eq!(tokens.remove(0), "YUV4MPEG2");
    let mut frames = Vec::new();
    let mut rest = &bytes[nl + 1..];
    while !rest.is_empty() {
        assert!(rest.starts_with(b"FRAME\n"), "frame marker");
        rest = &rest[6..];
        assert!(rest.len() >= frame_bytes, "whole frame");
        frames.push(rest[..frame_bytes].to_vec());
        rest = &rest[frame_bytes..];
    }
    Y4m { tokens, frames }
}

/// Bytes of one frame: luma plus two chroma planes of the given sizes.
pub fn frame_bytes(w: usize, h: usize, cw: usize, ch: usize, bps: usize) -> usize {
    (w * h + 2 * cw * ch) * bps
}

/// The first `n` frames of the sample clip (176x144 4:2:0 8-bit).
pub fn sample(n: usize) -> Y4m {
    let bytes = std::fs::read(sample_path()).unwrap();
    let mut y = parse(&bytes, frame_bytes(176, 144, 88, 72, 1));
    assert!(n <= y.frames.len());
    y.frames.truncate(n);
    y
}

/// Planes (Y, U, V) of a 4:2:0 8-bit sample frame.
pub fn sample_planes(frame: &[u8]) -> (&[u8], &[u8], &[u8]) {
    let (y, c) = frame.split_at(176 * 144);
    let (u, v) = c.split_at(88 * 72);
    (y, u, v)
}

/// Frame `k` of the sample as a 4:2:0 frame numbered `index`; each plane's
/// column `x` is read from column `column(width, x)` (the identity, or a
/// mirror giving unrelated content).
pub fn sample_frame(k: usize, index: u64, column: impl Fn(usize, usize) -> usize) -> flowsr::Frame {
    use flowsr::{Chroma, Frame, FrameMeta, PixelFormat, Plane};
    let y4m = sample(k + 1);
    let (y, u, v) = sample_planes(&y4m.frames[k]);
    let plane = |d: &[u8], w: usize, h: usize| {
        Plane::from_fn(w, h, |x, yy| d[yy * w + column(w, x)] as f32)
    };
    Frame::from_planes(
        PixelFormat::new(Chroma::C420, 8).unwrap(),
        176,
        144,
        vec![plane(y, 176, 144), plane(u, 88, 72), plane(v, 88, 72)],
        FrameMeta {
            index,
            pts: Some(index as i64),
        },
    )
    .unwrap()
}

/// The sample's first luma frame (176x144).
pub fn sample_luma() -> flowsr::Plane {
    let y4m = sample(1);
    let (y, _, _) = sample_planes(&y4m.frames[0]);
    flowsr::Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32)
}

/// `x` (176x144) seen by a camera displaced by (dx, dy) HR pixels under
/// x2 decimation: LR pixel (i, j) = HR pixel (2i + dx, 2j + dy), edges
/// clamped.
pub fn decimated(x: &flowsr::Plane, dx: usize, dy: usize) -> flowsr::Plane {
    flowsr::Plane::from_fn(88, 72, |i, j| {
        x.get_clamped((2 * i + dx) as isize, (2 * j + dy) as isize)
    })
}

/// Crops a plane stored `w` wide to `cw` x `ch` at the top left.
pub fn crop(p: &[u8], w: usize, cw: usize, ch: usize) -> Vec<u8> {
    (0..ch)
        .flat_map(|y| p[y * w..y * w + cw].to_vec())
        .collect()
}

/// Checks that `bytes` is a whole Y4M stream: a header flowsr can parse and
/// then only complete `FRAME` records. Returns the stream and the number of
/// frames, or what is wrong. Reads no pixels, so huge headers cost nothing.
pub fn check_y4m(bytes: &[u8]) -> Result<(flowsr::io::StreamInfo, usize), String> {
    let nl = bytes
        .iter()
        .position(|&b| b == b'\n')
        .ok_or("no header newline")?;
    let no_limit = flowsr::Limits {
        max_input_pixels: u64::MAX,
        max_output_pixels: u64::MAX,
    };
    let info = flowsr::io::y4m::parse_header(&bytes[..nl], no_limit).map_err(|e| e.to_string())?;
    let size = info
        .format
        .frame_bytes(info.width, info.height)
        .ok_or("frame size overflows")?;
    let mut rest = &bytes[nl + 1..];
    let mut n = 0;
    while !rest.is_empty() {
        let eol = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(format!("frame {n}: no marker line"))?;
        let marker = &rest[..eol];
        if !(marker == b"FRAME" || marker.starts_with(b"FRAME ")) {
            return Err(format!("frame {n}: bad marker"));
        }
        rest = &rest[eol + 1..];
        if rest.len() < size {
            return Err(format!("frame {n}: {} of {size} bytes", rest.len()));
        }
        rest = &rest[size..];
        n += 1;
    }
    Ok((info, n))
}
