//! The binary end to end: Y4M through stdin/stdout and files, formats,
//! sizes, malformed input, pipes.

mod common;

use common::*;
use std::io::Read;
use std::process::Stdio;

/// Nearest-neighbour x`s` output, decimated back, is exactly the input:
/// so frame k of the output must come from frame k of the input.
fn decimate(plane: &[u8], w: usize, h: usize, s: usize) -> Vec<u8> {
    (0..h / s)
        .flat_map(|y| (0..w / s).map(move |x| plane[y * s * w + x * s]))
        .collect()
}

#[test]
fn frame_count_and_order_preserved() {
    for n in [1usize, 2, 3, 30] {
        let input = sample(n);
        let out = run(&["--interp", "nearest", "-q", "-", "-"], &input.to_bytes());
        assert!(out.status.success(), "{}", stderr(&out));
        let got = parse(&out.stdout, frame_bytes(352, 288, 176, 144, 1));
        assert_eq!(got.frames.len(), n, "frame count for {n}");
        for (k, (a, b)) in input.frames.iter().zip(&got.frames).enumerate() {
            let (y_in, _, _) = sample_planes(a);
            assert_eq!(
                decimate(&b[..352 * 288], 352, 288, 2),
                y_in,
                "frame {k} of {n}"
            );
        }
    }
}

#[test]
fn header_scaled_and_kept() {
    let input = std::fs::read(root().join("tests/data/tiny.y4m")).unwrap();
    let out = run(&["-s", "3", "-", "-"], &input);
    assert!(out.status.success(), "{}", stderr(&out));
    let got = parse(&out.stdout, frame_bytes(144, 96, 72, 48, 1));
    assert_eq!(
        got.tokens.join(" "),
        "W144 H96 F30000:1001 Ip A128:117 C420mpeg2 XYSCSS=420MPEG2"
    );
    assert_eq!(got.frames.len(), 3);
    assert!(!out.stdout.is_empty() && !stderr(&out).contains("panicked"));
}

/// Builds a stream from the sample's real pictures in another layout.
fn build(n: usize, w: usize, h: usize, tag: &str) -> (Vec<u8>, usize, usize, usize) {
    let src = sample(n);
    let (chroma_w, chroma_h, bps) = match tag {
        "444" => (w, h, 1),
        "420p10" => (w.div_ceil(2), h.div_ceil(2), 2),
        "mono" => (0, 0, 1),
        _ => (w.div_ceil(2), h.div_ceil(2), 1),
    };
    let frames = src
        .frames
        .iter()
        .map(|f| {
            let (y, u, v) = sample_planes(f);
            let mut out = crop(y, 176, w, h);
            if tag == "444" {
                // Chroma from the real 4:2:0 planes, repeated to full size.
                for p in [u, v] {
                    for yy in 0..h {
                        for xx in 0..w {
                            out.push(p[(yy / 2) * 88 + xx / 2]);
                        }
                    }
                }
            } else if chroma_w > 0 {
                out.extend(crop(u, 88, chroma_w, chroma_h));
                out.extend(crop(v, 88, chroma_w, chroma_h));
            }
            if bps == 2 {
                out.iter()
                    .flat_map(|&b| ((b as u16) << 2 | 3).to_le_bytes())
                    .collect()
            } else {
                out
            }
        })
        .collect();
    let y = Y4m {
        tokens: vec![
            format!("W{w}"),
            format!("H{h}"),
            "F25:1".into(),
            format!("C{tag}"),
        ],
        frames,
    };
    (y.to_bytes(), chroma_w, chroma_h, bps)
}

#[test]
fn formats_and_odd_sizes() {
    for (w, h, tag) in [
        (176, 144, "420jpeg"),
        (176, 144, "444"),
        (176, 144, "420p10"),
        (175, 143, "420jpeg"),
        (175, 143, "420p10"),
        (33, 17, "mono"),
    ] {
        let (bytes, cw, ch, bps) = build(2, w, h, tag);
        let out = run(&["-q", "--preset", "fast", "-", "-"], &bytes);
        assert!(out.status.success(), "{tag} {w}x{h}: {}", stderr(&out));
        let (ow, oh) = (2 * w, 2 * h);
        let (ocw, och) = match tag {
            "444" => (ow, oh),
            "mono" => (0, 0),
            _ => (ow.div_ceil(2), oh.div_ceil(2)),
        };
        assert!(cw == 0 || cw * 2 >= ocw);
        let _ = ch;
        let got = parse(&out.stdout, frame_bytes(ow, oh, ocw, och, bps));
        assert_eq!(got.frames.len(), 2, "{tag} {w}x{h}");
        assert_eq!((got.width(), got.height()), (ow, oh));
        assert_eq!(got.tag('C'), Some(tag));
        if bps == 2 {
            // 10-bit stays 10-bit: every sample within 0..=1023, and the
            // low bits carry information (not an 8-bit result shifted).
            let vals: Vec<u16> = got.frames[0]
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            assert!(vals.iter().all(|&v| v <= 1023));
            assert!(vals.iter().any(|&v| v & 3 != 3));
            assert!(vals.iter().any(|&v| v > 255));
        }
    }
}

#[test]
fn malformed_headers_fail_cleanly() {
    let cases: &[(&[u8], &str)] = &[
        (b"", "empty"),
        (b"RIFF\x00\x00\x00\x00WAVEfmt ", "not a YUV4MPEG2"),
        (b"YUV4MPEG2 W2 H2 C420", "newline"),
        (b"YUV4MPEG2 W0 H2\nFRAME\n", "positive"),
        (b"YUV4MPEG2 W-4 H2\nFRAME\n", "positive"),
        (b"YUV4MPEG2 W4 H2 Cfoo\nFRAME\n", "unsupported colour space"),
        (b"YUV4MPEG2 W4 H2 C420 C444\n", "twice"),
        (
            b"YUV4MPEG2 W4294967296 H4294967296 C444\nFRAME\n",
            "exceeds the limit",
        ),
        (b"YUV4MPEG2 W4 H4 C420\nFRAMX\n", "FRAME marker"),
    ];
    for (input, want) in cases {
        let out = run(&["-", "-"], input);
        assert_clean_failure(&out, want);
    }
}

#[test]
fn truncated_last_frame_is_an_error() {
    let mut bytes = sample(3).to_bytes();
    bytes.truncate(bytes.len() - 1000);
    let out = run(&["-q", "--preset", "fast", "-", "-"], &bytes);
    assert_clean_failure(&out, "frame 2 is truncated");
    assert!(stderr(&out).contains("2 frames before it were written"));
    // The two whole frames were still written, as a valid stream.
    let got = parse(&out.stdout, frame_bytes(352, 288, 176, 144, 1));
    assert_eq!(got.frames.len(), 2);
}

#[test]
fn closed_output_pipe_ends_quietly() {
    let mut child = bin()
        .args([sample_path().to_str().unwrap(), "-"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 1000];
    child.stdout.as_mut().unwrap().read_exact(&mut buf).unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert!(buf.starts_with(b"YUV4MPEG2 W352 H288"));
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    assert!(!err.contains("panicked") && !err.contains("error"), "{err}");
}

#[test]
fn files_in_and_out() {
    let dir = temp_dir("files");
    let out_path = dir.join("out.y4m");
    let out = bin()
        .args(["-q", "-s", "4"])
        .arg(root().join("tests/data/tiny.y4m"))
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        out.stdout.is_empty(),
        "nothing on stdout when writing a file"
    );
    let got = parse(
        &std::fs::read(&out_path).unwrap(),
        frame_bytes(192, 128, 96, 64, 1),
    );
    assert_eq!(got.frames.len(), 3);
}

/// What an output of unknown type is told: without the `ffmpeg` feature
/// flowsr names the types it knows, with it FFmpeg has no muxer.
fn unknown_type() -> &'static str {
    if cfg!(feature = "ffmpeg") {
        "knows no container"
    } else {
        "unknown file type"
    }
}

#[test]
fn video_files_without_the_feature_say_how_to_build() {
    if cfg!(feature = "ffmpeg") {
        return;
    }
    let tiny = root().join("tests/data/tiny.y4m");
    let o = bin()
        .args([tiny.to_str().unwrap(), "out.mp4"])
        .output()
        .unwrap();
    assert_clean_failure(&o, "--features ffmpeg");
    let o = bin().args(["in.mkv", "-"]).output().unwrap();
    assert_clean_failure(&o, "--features ffmpeg");
}

#[test]
fn usage_errors() {
    let out = bin().output().unwrap();
    assert!(!out.status.success());
    let tiny = root().join("tests/data/tiny.y4m");
    let tiny = tiny.to_str().unwrap();
    for (args, want) in [
        (vec!["-s", "1", tiny, "-"], "scale 1"),
        (vec![tiny, "out.xyz"], unknown_type()),
        (vec!["/nonexistent/in.y4m", "-"], "cannot open"),
        (vec![tiny, "/nonexistent/dir/out.y4m"], "cannot create"),
        (vec![tiny, tiny], "it is an input"),
    ] {
        let o = bin().args(&args).output().unwrap();
        assert_clean_failure(&o, want);
    }
    assert!(
        std::fs::metadata(tiny).unwrap().len() > 0,
        "input untouched"
    );
}

#[test]
fn weights_must_be_finite_and_not_negative() {
    let tiny = root().join("tests/data/tiny.y4m");
    for flag in ["--tv=nan", "--anchor=-1", "--dynamic=inf", "--robust=x"] {
        let o = bin()
            .args([flag, tiny.to_str().unwrap(), "-"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flag} accepted");
        assert!(err.contains("is not a weight"), "{flag}: {err}");
        assert!(o.stdout.is_empty(), "{flag}: output written");
    }
}

#[test]
fn thread_count_does_not_change_output() {
    let input = sample(3).to_bytes();
    let one = run(&["-q", "-t", "1", "-", "-"], &input);
    let four = run(&["-q", "-t", "4", "-", "-"], &input);
    assert!(one.status.success() && four.status.success());
    assert_eq!(one.stdout, four.stdout);
}

/// Bytes of every file, to show nothing was touched.
fn snapshot(paths: &[std::path::PathBuf]) -> Vec<Vec<u8>> {
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

#[test]
fn links_to_the_input_are_refused_before_anything_is_written() {
    let dir = temp_dir("links");
    let input = dir.join("in.y4m");
    std::fs::copy(root().join("tests/data/tiny.y4m"), &input).unwrap();
    let hard = dir.join("hard.y4m");
    std::fs::hard_link(&input, &hard).unwrap();
    let soft = dir.join("soft.y4m");
    std::os::unix::fs::symlink(&input, &soft).unwrap();
    let dotted = dir.join(".").join("in.y4m");
    let before = snapshot(std::slice::from_ref(&input));
    for (i, o) in [
        (&hard, &input),
        (&input, &hard),
        (&input, &soft),
        (&soft, &hard),
        (&input, &dotted),
    ] {
        let out = bin()
            .args(["--interp", "lanczos"])
            .arg(i)
            .arg(o)
            .output()
            .unwrap();
        assert_clean_failure(&out, "refusing to overwrite");
        assert_eq!(
            snapshot(std::slice::from_ref(&input)),
            before,
            "{i:?} -> {o:?}"
        );
    }
    // A different file of the same name elsewhere is fine.
    let other = dir.join("sub");
    std::fs::create_dir(&other).unwrap();
    let out = bin()
        .args(["-q", "--interp", "lanczos"])
        .arg(&input)
        .arg(other.join("in.y4m"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn thread_counts_beyond_the_limit_are_usage_errors() {
    let tiny = root().join("tests/data/tiny.y4m");
    let tiny = tiny.to_str().unwrap();
    for t in ["257", "99999", "x"] {
        let o = bin().args(["-t", t, tiny, "-"]).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "-t {t}: {}", stderr(&o));
        assert!(stderr(&o).contains("--threads"), "{}", stderr(&o));
        assert!(o.stdout.is_empty());
        let o = bin().args(["eval", "-t", t, tiny]).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "eval -t {t}: {}", stderr(&o));
    }
    let o = bin()
        .args(["-q", "-t", "256", "--interp", "bicubic", tiny, "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn start_and_frames_select_part_of_the_input() {
    let input = sample(12);
    let bytes = input.to_bytes();
    let all = run(&["-q", "--interp", "lanczos", "-", "-"], &bytes);
    assert!(all.status.success(), "{}", stderr(&all));
    let fb = frame_bytes(352, 288, 176, 144, 1);
    let all = parse(&all.stdout, fb);
    assert_eq!(all.frames.len(), 12);
    // By frame number, on a pipe (read and dropped) and on a file (skipped
    // without decoding): the same frames as the whole run's.
    let dir = temp_dir("trim");
    let file = dir.join("in.y4m");
    std::fs::write(&file, &bytes).unwrap();
    let f = file.to_str().unwrap();
    for args in [
        vec!["--start", "3", "--frames", "4", "-"],
        vec!["--start", "3", "--frames", "4", f],
    ] {
        let mut a = vec!["-q", "--interp", "lanczos"];
        a.extend(&args);
        a.push("-");
        let o = run(&a, &bytes);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        let got = parse(&o.stdout, fb);
        assert_eq!(got.frames, all.frames[3..7], "{args:?}");
    }
    // By time: the sample is 30000/1001 fps, so 0.2 s is frame 6 (5.994 up).
    let o = run(
        &["-q", "--interp", "lanczos", "--start", "0.2s", f, "-"],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(parse(&o.stdout, fb).frames, all.frames[6..]);
    // The multi-frame path sees only the selected frames: two runs agree.
    let a = run(&["-q", "--preset", "fast", "--frames", "3", f, "-"], &[]);
    let b = run(
        &["-q", "--preset", "fast", "--frames", "3", "-", "-"],
        &bytes,
    );
    assert!(a.status.success() && b.status.success());
    assert_eq!(parse(&a.stdout, fb).frames.len(), 3);
    assert_eq!(a.stdout, b.stdout);
    // A start at or past the end is an error and leaves no output file.
    let out = dir.join("out.y4m");
    for start in ["12", "50", "10s"] {
        let o = bin()
            .args(["--start", start, f, out.to_str().unwrap()])
            .output()
            .unwrap();
        assert_clean_failure(&o, "past the end");
        assert!(!out.exists(), "--start {start} left {out:?}");
    }
    for bad in [
        vec!["--frames", "0"],
        vec!["--start", "1.5"],
        vec!["--start", "-3"],
    ] {
        let mut a = bad.clone();
        a.extend([f, "-"]);
        let o = bin().args(&a).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
}

#[test]
fn an_empty_pipe_names_the_upstream_command() {
    let o = run(&["-", "-"], &[]);
    assert_clean_failure(&o, "nothing came on standard input");
    assert!(stderr(&o).contains("produced no output"), "{}", stderr(&o));
}

#[test]
fn help_lists_video_file_options_only_when_they_work() {
    let o = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--codec",
        "--crf",
        "--no-copy-streams",
        "--frames",
        "--start",
    ] {
        let shown = help.contains(flag);
        let want =
            cfg!(feature = "ffmpeg") || !["--codec", "--crf", "--no-copy-streams"].contains(&flag);
        assert_eq!(shown, want, "{flag} in --help:\n{help}");
    }
}

#[test]
fn one_frame_is_one_frame() {
    let o = run(&["--interp", "bicubic", "-", "-"], &sample(1).to_bytes());
    assert!(o.status.success());
    assert!(stderr(&o).contains("flowsr: 1 frame, "), "{}", stderr(&o));
}

#[test]
fn bench_reports_each_configuration() {
    let o = bin()
        .args([
            "bench", "--preset", "fast", "--interp", "lanczos", "--frames", "3", "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    assert!(lines[0].contains("\"config\":\"fast\""), "{text}");
    assert!(
        lines[1].contains("\"config\":\"--interp lanczos\""),
        "{text}"
    );
    for l in &lines {
        for key in [
            "\"frames\":3",
            "\"fps\":",
            "\"process_ms\":",
            "\"write_ms\":",
            "\"size\":\"176x144 -> 352x288\"",
        ] {
            assert!(l.contains(key), "{key} in {l}");
        }
    }
    // The table form, and a bad clip fails cleanly.
    let o = bin()
        .args(["bench", "--interp", "bicubic", "--frames", "2"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("--interp bicubic"));
    let o = bin().args(["bench", "/nonexistent.y4m"]).output().unwrap();
    assert_clean_failure(&o, "cannot open");
}

/// `eval --sweep`: a row per frame and a column per method (every
/// interpolator, then the preset with each flow estimator), for each clip;
/// the realtime preset (its own flow) and unknown --only names are refused.
#[test]
fn eval_sweep_tables() {
    let tiny = root().join("tests/data/tiny.y4m");
    let tiny = tiny.to_str().unwrap();
    let o = bin()
        .args(["eval", "--sweep", "--frames", "3", tiny, tiny])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout).unwrap();
    let headers: Vec<&str> = out.lines().filter(|l| l.starts_with("frame ")).collect();
    assert_eq!(headers.len(), 2, "one table per clip:\n{out}");
    for name in [
        "nearest",
        "bilinear",
        "bicubic",
        "lanczos",
        "dis",
        "variational",
    ] {
        assert!(
            headers[0].split_whitespace().any(|c| c == name),
            "{name}: {out}"
        );
    }
    let columns = headers[0].split_whitespace().count() - 1;
    for label in ["1", "2", "3", "mean", "SSIM", "fps", "flow"] {
        let rows: Vec<&str> = out
            .lines()
            .filter(|l| l.split_whitespace().next() == Some(label))
            .collect();
        assert_eq!(rows.len(), 2, "{label}:\n{out}");
        assert_eq!(rows[0].split_whitespace().count() - 1, columns, "{label}");
    }
    // PSNR figures are numbers; the single-frame methods have no flow time.
    let mean = out.lines().find(|l| l.starts_with("mean")).unwrap();
    assert!(
        mean.split_whitespace()
            .skip(1)
            .all(|v| v.parse::<f64>().is_ok())
    );
    let flow = out.lines().find(|l| l.starts_with("flow")).unwrap();
    assert_eq!(flow.split_whitespace().nth(1), Some("-"));

    let o = bin()
        .args(["eval", "--sweep", "--preset", "realtime", tiny])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("realtime"), "{}", stderr(&o));
    let o = bin()
        .args(["eval", "--only", "lanczso", tiny])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("lanczso"), "{}", stderr(&o));
}

/// `--flow` names every estimator; a bad name, a flow for the realtime
/// preset and NEDI at x3 are clear errors.
#[test]
fn flow_and_interp_choices() {
    let tiny = root().join("tests/data/tiny.y4m");
    let tiny = tiny.to_str().unwrap();
    for flow in ["block:4:3", "lk", "hs", "fourier", "global:affine"] {
        let o = bin()
            .args(["-q", "--preset", "fast", "--flow", flow, tiny, "-"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{flow}: {}", stderr(&o));
        assert!(!o.stdout.is_empty());
    }
    let o = bin()
        .args(["--flow", "block:1", tiny, "-"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("block[:SIZE[:RANGE]]"),
        "{}",
        stderr(&o)
    );
    assert!(o.stdout.is_empty());
    let o = bin()
        .args(["--preset", "realtime", "--flow", "lk", tiny, "-"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("flow"), "{}", stderr(&o));
    let o = bin()
        .args(["--interp", "nedi", "-s", "3", tiny, "-"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nedi"), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
}
