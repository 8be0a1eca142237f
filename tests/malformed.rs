//! The malformed-input corpus (`tests/malformed/`, made by its `gen.py`):
//! every file through the binary, on stdin and by path, checked against
//! `expected.txt`; and every prefix of real streams through the reader.
//!
//! What "no partial output that looks complete" means here:
//! - a header error happens before the output is opened, so no file is made
//!   and nothing is written to stdout;
//! - an error after some frames leaves those frames as a valid stream (the
//!   exit is non-zero and the message says how many were written);
//! - an error before the first frame removes the output file (on stdout the
//!   header has gone out already: a valid empty stream, and a non-zero exit).

mod common;

use std::io::Cursor;
use std::path::Path;

use common::*;
use flowsr::io::Source;
use flowsr::io::y4m::Y4mReader;
use flowsr::{Error, Limits};

struct Case {
    name: String,
    ok: bool,
    frames: usize,
    want: String,
}

fn cases() -> Vec<Case> {
    let dir = root().join("tests/malformed");
    let table = std::fs::read_to_string(dir.join("expected.txt")).unwrap();
    let cases: Vec<Case> = table
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            Case {
                name: f[0].to_string(),
                ok: f[1] == "ok",
                frames: f[2].parse().unwrap(),
                want: f.get(3).unwrap_or(&"").to_string(),
            }
        })
        .collect();
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".y4m"))
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = cases.iter().map(|c| c.name.clone()).collect();
    listed.sort();
    assert_eq!(on_disk, listed, "expected.txt lists exactly the corpus");
    assert!(cases.len() >= 30);
    cases
}

/// The checks shared by both ways of running a case.
fn check(case: &Case, how: &str, out: &std::process::Output, written: Option<&[u8]>) {
    let err = stderr(out);
    let at = format!("{} ({how})", case.name);
    assert!(!err.contains("panicked"), "{at}: panic: {err}");
    if case.ok {
        assert!(out.status.success(), "{at}: should succeed: {err}");
        assert!(err.is_empty(), "{at}: -q prints nothing: {err:?}");
    } else {
        assert_eq!(out.status.code(), Some(1), "{at}: exit code; {err}");
        assert!(
            err.starts_with("flowsr: error: ") && err.ends_with('\n') && err.lines().count() == 1,
            "{at}: one line: {err:?}"
        );
        assert!(
            err.contains(&case.want),
            "{at}: {err:?} lacks {:?}",
            case.want
        );
        if case.frames > 0 {
            let said = format!("({} frames before it were written", case.frames);
            assert!(err.contains(&said), "{at}: {err:?} lacks {said:?}");
        }
    }
    // Whatever was written is a whole stream of exactly the frames done.
    if let Some(bytes) = written {
        let (_, n) = check_y4m(bytes).unwrap_or_else(|e| panic!("{at}: bad output: {e}"));
        assert_eq!(n, case.frames, "{at}: frames in the output");
    }
}

#[test]
fn corpus_through_the_binary() {
    let dir = temp_dir("malformed");
    for case in cases() {
        let path = root().join("tests/malformed").join(&case.name);
        let bytes = std::fs::read(&path).unwrap();

        let out = run(&["-q", "--interp", "nearest", "-", "-"], &bytes);
        // A header error writes nothing at all; otherwise stdout is checked.
        let header_error = !case.ok && case.frames == 0 && out.stdout.is_empty();
        check(
            &case,
            "stdin",
            &out,
            (!header_error).then_some(&out.stdout[..]),
        );

        let out_path = dir.join("out.y4m");
        let _ = std::fs::remove_file(&out_path);
        let out = bin()
            .args(["-q", "--interp", "nearest"])
            .arg(&path)
            .arg(&out_path)
            .output()
            .unwrap();
        assert!(out.stdout.is_empty());
        let file = std::fs::read(&out_path).ok();
        if !case.ok && case.frames == 0 {
            assert!(
                file.is_none(),
                "{}: a failed run with no frame leaves no file",
                case.name
            );
        } else {
            let file = file.unwrap_or_else(|| panic!("{}: no output file", case.name));
            check(&case, "file", &out, Some(&file));
        }
        // 8192x8192 is past the output limit at x4.
        if case.ok && !case.name.contains("8192") {
            // Larger factors too: a 1-wide 4:2:0 frame at x4 once panicked.
            for s in ["4", "8"] {
                let out = run(&["-q", "-s", s, "-", "-"], &bytes);
                check(&case, &format!("-s {s}"), &out, Some(&out.stdout));
            }
        }
        if !case.ok {
            let err = stderr(&out);
            // Header errors name the file they are about.
            if err.contains("bad Y4M header") {
                assert!(err.contains(path.to_str().unwrap()), "{err}");
            }
        }
    }
}

/// Reads a stream the way the pipeline does: frames until the end or an error.
fn read_all(bytes: &[u8]) -> (Vec<flowsr::Frame>, Option<Error>) {
    let mut r = match Y4mReader::new(Box::new(Cursor::new(bytes.to_vec())), Limits::default()) {
        Ok(r) => r,
        Err(e) => return (vec![], Some(e)),
    };
    let mut frames = vec![];
    loop {
        match r.read_frame() {
            Ok(Some(f)) => frames.push(f),
            Ok(None) => return (frames, None),
            Err(e) => return (frames, Some(e)),
        }
    }
}

/// Every prefix of a real stream, at `stride`, is either the whole frames
/// before the cut (a cut between frames) or those frames and then a header
/// error or `TruncatedFrame` naming the next frame: never a panic, never a
/// short frame passed off as whole.
fn prefixes(bytes: &[u8], frame_len: usize, stride: usize) {
    let header_len = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    let (full, e) = read_all(bytes);
    assert!(e.is_none());
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(stride).collect();
    for k in 0..=full.len() {
        let b = header_len + k * frame_len;
        cuts.extend([b.saturating_sub(1), b, b + 1, b + 5, b + 6]);
    }
    for cut in cuts.into_iter().filter(|&c| c <= bytes.len()) {
        let (frames, err) = read_all(&bytes[..cut]);
        if cut < header_len {
            assert!(
                matches!(err, Some(Error::Y4mHeader(_))),
                "cut {cut}: {err:?}"
            );
            continue;
        }
        let (whole, rest) = (
            (cut - header_len) / frame_len,
            (cut - header_len) % frame_len,
        );
        assert_eq!(frames.len(), whole, "cut {cut}");
        for (a, b) in frames.iter().zip(&full) {
            assert_eq!(a.planes, b.planes, "cut {cut}: frame {}", a.meta.index);
        }
        match err {
            None => assert_eq!(rest, 0, "cut {cut}: a short frame was accepted"),
            Some(Error::TruncatedFrame { index, got, .. }) => {
                assert!(rest > 0, "cut {cut}");
                assert_eq!(index as usize, whole, "cut {cut}");
                assert_eq!(got, rest.saturating_sub(6), "cut {cut}");
            }
            Some(e) => panic!("cut {cut}: {e}"),
        }
    }
}

#[test]
fn every_prefix_of_real_streams() {
    // tiny.y4m: 48x32 4:2:0, 3 frames, every prefix.
    let tiny = std::fs::read(root().join("tests/data/tiny.y4m")).unwrap();
    prefixes(&tiny, 6 + 48 * 32 * 3 / 2, 1);
    // Three frames of the sample at a stride.
    prefixes(&sample(3).to_bytes(), 6 + 176 * 144 * 3 / 2, 97);
}

#[test]
fn long_lines_are_refused_without_buffering_them() {
    let mut long = b"YUV4MPEG2 W2 H2".to_vec();
    long.resize(200_000, b' ');
    let (_, err) = read_all(&long);
    assert!(err.unwrap().to_string().contains("no newline within"));
    let mut frame = b"YUV4MPEG2 W2 H2\nFRAME".to_vec();
    frame.resize(200_000, b' ');
    let (_, err) = read_all(&frame);
    let msg = err.unwrap().to_string();
    assert!(msg.contains("bad Y4M frame 0: no newline"), "{msg}");
}

/// Tiny frames of every layout, at every factor, through every method and
/// preset: the engine never panics and keeps the sizes.
#[test]
fn tiny_frames_every_layout_scale_and_method() {
    use flowsr::engine::{Config, Engine, Preset};
    use flowsr::interp::Method;
    use flowsr::{Chroma, Frame, FrameMeta, PixelFormat};
    let methods = [
        None,
        Some(Method::Nearest),
        Some(Method::Bilinear),
        Some(Method::Bicubic),
        Some(Method::Lanczos3),
    ];
    for chroma in [Chroma::C420, Chroma::C422, Chroma::C444, Chroma::Mono] {
        let format = PixelFormat::new(chroma, 10).unwrap();
        for (w, h) in [(1, 1), (1, 2), (2, 1), (1, 5), (3, 1), (3, 3), (5, 2)] {
            for scale in 2..=8 {
                for (m, preset) in methods.iter().zip([
                    Preset::Fast,
                    Preset::Balanced,
                    Preset::Quality,
                    Preset::Fast,
                    Preset::Balanced,
                ]) {
                    let cfg = Config::new(scale).with_preset(preset).with_interp(*m);
                    let e = Engine::new(cfg.strategy().unwrap());
                    let frames = (0..2).map(|i| {
                        let meta = FrameMeta {
                            index: i,
                            pts: None,
                        };
                        Ok(Frame::new(format, w, h, meta))
                    });
                    let mut n = 0;
                    for f in e.process(frames) {
                        let f = f.unwrap();
                        let want = format.plane_sizes(w * scale, h * scale);
                        let got: Vec<_> =
                            f.planes.iter().map(|p| (p.width(), p.height())).collect();
                        assert_eq!(got, want, "{chroma:?} {w}x{h} x{scale} {m:?}");
                        n += 1;
                    }
                    assert_eq!(n, 2);
                }
            }
        }
    }
}

#[test]
fn corpus_files_are_small() {
    for case in cases() {
        let len = std::fs::metadata(Path::new(&root().join("tests/malformed").join(&case.name)))
            .unwrap()
            .len();
        assert!(len < 4096, "{} is {len} bytes", case.name);
    }
}
