//! Video files in and out through FFmpeg (feature `ffmpeg`), on clips the
//! ffmpeg binary makes from the committed sample (samples/, real footage),
//! with outputs checked with ffprobe: frame counts, per-frame timestamps,
//! packet checksums of the copied streams. Nothing outside the repository
//! is read.
#![cfg(feature = "ffmpeg")]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{assert_clean_failure, bin, sample_path, stderr, temp_dir};

/// The sample (30 frames of carphone, 176x144, 30000/1001 fps) as an
/// H.264 mp4 in `dir`.
fn carphone(dir: &Path) -> PathBuf {
    let out = dir.join("carphone.mp4");
    if !out.exists() {
        from_sample(&out, "-c:v libx264 -preset veryfast -crf 16");
    }
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs the ffmpeg binary quietly; panics with its stderr on failure.
fn ffmpeg(args: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-nostdin"])
        .args(args)
        .output()
        .expect("the ffmpeg binary (apt-get install ffmpeg)");
    assert!(o.status.success(), "ffmpeg {args:?}: {}", stderr(&o));
}

/// Makes `out` from the committed sample with the ffmpeg binary:
/// `ffmpeg -i SAMPLE ARGS OUT`, ARGS split at spaces.
fn from_sample(out: &Path, args: &str) {
    let sample = sample_path();
    let mut all = vec!["-i", s(&sample)];
    all.extend(args.split_whitespace());
    all.push(s(out));
    ffmpeg(&all);
}

/// ffprobe's compact output for `entries` of `streams` (e.g. "v", "a:0").
fn probe(file: &Path, streams: Option<&str>, entries: &str) -> String {
    let mut c = Command::new("ffprobe");
    c.args(["-v", "error"]);
    if let Some(st) = streams {
        c.args(["-select_streams", st]);
    }
    let o = c
        .args(["-show_entries", entries, "-of", "compact=p=0:nk=1", s(file)])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "ffprobe {}: {}",
        file.display(),
        stderr(&o)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Per-frame presentation times of the video, as ffprobe -show_frames
/// gives them.
fn frame_times(file: &Path) -> Vec<String> {
    // Side data, when a frame has some, prints as a line of its own.
    probe(file, Some("v:0"), "frame=pts_time")
        .lines()
        .map(|l| l.split('|').next().unwrap_or("").to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

/// framemd5 of one stream's packets, stream copied: sizes, timestamps and
/// checksums of every packet.
fn packet_md5(file: &Path, map: &str) -> String {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i", s(file), "-map", map])
        .args(["-c", "copy", "-f", "framemd5", "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    // Drop the header comments (they name the stream index and time base).
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_once(',').map_or(l, |(_, rest)| rest))
        .collect::<Vec<_>>()
        .join("\n")
}

fn flowsr(args: &[&str]) -> std::process::Output {
    bin().arg("-q").args(args).output().unwrap()
}

fn assert_ok(o: &std::process::Output) {
    assert!(o.status.success(), "flowsr failed: {}", stderr(o));
}

/// Carphone's first `n` frames with an AAC track and a subtitle track,
/// a title and (for .mkv) a chapter.
fn carphone_with_streams(dir: &Path, ext: &str, n: usize) -> PathBuf {
    let srt = dir.join("subs.srt");
    std::fs::write(
        &srt,
        "1\n00:00:00,000 --> 00:00:00,150\nHello\n\n2\n00:00:00,200 --> 00:00:00,300\nWorld\n",
    )
    .unwrap();
    let meta = dir.join("meta.txt");
    std::fs::write(
        &meta,
        ";FFMETADATA1\ntitle=carphone test\n[CHAPTER]\nTIMEBASE=1/1000\nSTART=0\nEND=200\ntitle=first\n",
    )
    .unwrap();
    let out = dir.join(format!("in.{ext}"));
    let sub_codec = if ext == "mp4" { "mov_text" } else { "srt" };
    let frames = n.to_string();
    ffmpeg(&[
        "-i",
        s(&carphone(dir)),
        "-f",
        "lavfi",
        "-i",
        "sine=frequency=440:duration=0.5",
        "-i",
        s(&srt),
        "-i",
        s(&meta),
        "-map",
        "0:v",
        "-map",
        "1:a",
        "-map",
        "2:s",
        "-map_metadata",
        "3",
        "-map_chapters",
        "3",
        "-frames:v",
        &frames,
        "-c:v",
        "copy",
        "-c:a",
        "aac",
        "-c:s",
        sub_codec,
        s(&out),
    ]);
    out
}

#[test]
fn mp4_in_mp4_out_keeps_pts_audio_subtitles_and_metadata() {
    let dir = temp_dir("ff-mp4");
    let input = carphone_with_streams(&dir, "mp4", 12);
    let output = dir.join("out.mp4");
    assert_ok(&flowsr(&[s(&input), s(&output)]));

    // mp4 keeps chapters in a text track, which shows as a data stream.
    let types = probe(&input, None, "stream=codec_type");
    assert!(types.starts_with("video\naudio\nsubtitle\n"), "{types}");
    assert_eq!(probe(&output, None, "stream=codec_type"), types);
    assert_eq!(
        probe(&output, Some("v"), "stream=codec_name,width,height"),
        "h264|352|288\n"
    );
    let want = frame_times(&input);
    assert_eq!(want.len(), 12);
    assert_eq!(frame_times(&output), want, "per-frame pts");
    assert_eq!(
        packet_md5(&output, "0:a"),
        packet_md5(&input, "0:a"),
        "audio"
    );
    assert_eq!(
        packet_md5(&output, "0:s"),
        packet_md5(&input, "0:s"),
        "subtitles"
    );
    assert!(!packet_md5(&input, "0:a").is_empty());
    assert_eq!(probe(&output, None, "format_tags=title"), "carphone test\n");
    // Colour and frame rate come from the input.
    assert_eq!(
        probe(&output, Some("v"), "stream=r_frame_rate"),
        probe(&input, Some("v"), "stream=r_frame_rate")
    );
}

#[test]
fn mkv_keeps_chapters_and_variable_frame_rate() {
    let dir = temp_dir("ff-mkv");
    let input = carphone_with_streams(&dir, "mkv", 8);
    // Variable frame rate: frame times 0, 40, 80, 200, 240, ... ms.
    let vfr = dir.join("vfr.mkv");
    ffmpeg(&[
        "-i",
        s(&input),
        "-map",
        "0",
        "-c:a",
        "copy",
        "-c:s",
        "copy",
        "-c:v",
        "ffv1",
        "-vf",
        "setpts=(N*40+gte(N\\,3)*80)/1000/TB",
        "-fps_mode",
        "passthrough",
        "-enc_time_base:v",
        "1/1000",
        s(&vfr),
    ]);
    let want = frame_times(&vfr);
    assert_eq!(want.len(), 8);
    assert_eq!(want[2..4], ["0.080000".to_string(), "0.200000".to_string()]);
    let output = dir.join("out.mkv");
    assert_ok(&flowsr(&[s(&vfr), s(&output)]));
    assert_eq!(frame_times(&output), want, "variable frame rate kept");
    // Shards are named by frame number, which a skip finds by time: a
    // variable rate cannot be cut, and says so.
    let o = bin()
        .args(["plan", s(&vfr), "--shards", "2"])
        .output()
        .unwrap();
    assert_clean_failure(&o, "constant frame rate");
    assert_eq!(packet_md5(&output, "0:a"), packet_md5(&vfr, "0:a"));
    assert_eq!(packet_md5(&output, "0:s"), packet_md5(&vfr, "0:s"));
    assert_eq!(
        probe(
            &output,
            None,
            "chapter=start_time,end_time:chapter_tags=title"
        ),
        probe(&vfr, None, "chapter=start_time,end_time:chapter_tags=title")
    );
    assert!(probe(&output, None, "chapter_tags=title").contains("first"));

    // --no-copy-streams: the pictures only.
    let bare = dir.join("bare.mkv");
    assert_ok(&flowsr(&["--no-copy-streams", s(&vfr), s(&bare)]));
    assert_eq!(probe(&bare, None, "stream=codec_type"), "video\n");
    assert_eq!(frame_times(&bare), want);
}

#[test]
fn ten_bit_stays_ten_bit() {
    let dir = temp_dir("ff-10bit");
    let input = dir.join("in10.mkv");
    ffmpeg(&[
        "-i",
        s(&carphone(&dir)),
        "-frames:v",
        "4",
        "-pix_fmt",
        "yuv422p10le",
        "-c:v",
        "ffv1",
        s(&input),
    ]);
    for (name, args) in [
        ("x264.mkv", vec!["-x", "preset=ultrafast"]),
        ("ffv1.mkv", vec!["--codec", "ffv1"]),
    ] {
        let out = dir.join(name);
        let mut a = args.clone();
        a.extend([s(&input), s(&out)]);
        assert_ok(&flowsr(&a));
        assert_eq!(
            probe(&out, Some("v"), "stream=pix_fmt,width,height"),
            "352|288|yuv422p10le\n",
            "{name}"
        );
        assert_eq!(frame_times(&out).len(), 4);
    }
    // Lossless FFV1 of the decoded input equals flowsr's Y4M output.
    let via_y4m = dir.join("out.y4m");
    assert_ok(&flowsr(&[s(&input), s(&via_y4m)]));
    let a = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-i",
            s(&dir.join("ffv1.mkv")),
            "-f",
            "rawvideo",
            "-",
        ])
        .output()
        .unwrap();
    let b = Command::new("ffmpeg")
        .args(["-v", "error", "-i", s(&via_y4m), "-f", "rawvideo", "-"])
        .output()
        .unwrap();
    assert!(!a.stdout.is_empty());
    assert!(a.stdout == b.stdout, "ffv1 output is lossless");
}

#[test]
fn avi_without_pts_gets_increasing_pts() {
    let dir = temp_dir("ff-avi");
    let input = dir.join("vtest.avi");
    from_sample(&input, "-frames:v 3 -r 10 -c:v msmpeg4");
    let output = dir.join("out.mp4");
    assert_ok(&flowsr(&["-x", "preset=ultrafast", s(&input), s(&output)]));
    assert_eq!(
        probe(&output, Some("v"), "stream=width,height"),
        "352|288\n"
    );
    let t: Vec<f64> = frame_times(&output)
        .iter()
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(t.len(), 3);
    for (i, v) in t.iter().enumerate() {
        assert!((v - i as f64 * 0.1).abs() < 1e-6, "{t:?}");
    }
}

#[test]
fn file_to_y4m_and_y4m_to_file() {
    let dir = temp_dir("ff-mixed");
    let input = dir.join("in.mp4");
    ffmpeg(&[
        "-i",
        s(&carphone(&dir)),
        "-frames:v",
        "5",
        "-c",
        "copy",
        s(&input),
    ]);
    let o = flowsr(&[s(&input), "-"]);
    assert_ok(&o);
    let header = o.stdout.split(|&b| b == b'\n').next().unwrap();
    assert_eq!(header, b"YUV4MPEG2 W352 H288 F30000:1001");
    let frame = 352 * 288 * 3 / 2;
    assert_eq!(o.stdout.len(), header.len() + 1 + 5 * (6 + frame));

    let out = dir.join("from_y4m.mkv");
    assert_ok(&flowsr(&[
        "-x",
        "preset=ultrafast",
        s(&sample_path()),
        s(&out),
    ]));
    assert_eq!(frame_times(&out).len(), 30);
    assert_eq!(probe(&out, Some("v"), "stream=width,height"), "352|288\n");
    assert_eq!(
        probe(&out, Some("v"), "stream=r_frame_rate"),
        "30000/1001\n"
    );
}

#[test]
fn odd_output_size_is_refused_for_420_and_fine_for_ffv1() {
    let dir = temp_dir("ff-odd");
    let input = dir.join("odd.mkv");
    ffmpeg(&[
        "-i",
        s(&carphone(&dir)),
        "-frames:v",
        "2",
        "-vf",
        "scale=175:143",
        "-c:v",
        "ffv1",
        s(&input),
    ]);
    let out = dir.join("out.mp4");
    let o = flowsr(&["-s", "3", s(&input), s(&out)]);
    assert_clean_failure(&o, "even");
    let out = dir.join("out.mkv");
    assert_ok(&flowsr(&["-s", "3", "--codec", "ffv1", s(&input), s(&out)]));
    assert_eq!(probe(&out, Some("v"), "stream=width,height"), "525|429\n");
}

#[test]
fn bad_inputs_and_outputs_fail_clearly() {
    let dir = temp_dir("ff-bad");
    let input = dir.join("in.mp4");
    ffmpeg(&[
        "-i",
        s(&carphone(&dir)),
        "-frames:v",
        "20",
        "-c",
        "copy",
        s(&input),
    ]);

    // Unwritable output: fails before any work, the input untouched.
    let o = flowsr(&[s(&input), "/nonexistent/dir/out.mp4"]);
    assert_clean_failure(&o, "cannot create /nonexistent/dir/out.mp4");

    // No moov atom (the index is at the end): nothing to decode.
    let bytes = std::fs::read(&input).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = flowsr(&[s(&cut), s(&dir.join("o1.mp4"))]);
    assert_clean_failure(&o, "cannot open");

    // Index first, data cut: the frames that decode are written, then an
    // error says so and the exit code is non-zero.
    let fast = dir.join("fast.mp4");
    ffmpeg(&[
        "-i",
        s(&input),
        "-c",
        "copy",
        "-movflags",
        "+faststart",
        s(&fast),
    ]);
    let bytes = std::fs::read(&fast).unwrap();
    let cut = dir.join("cut_fast.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let o1 = dir.join("o2.mp4");
    let o = flowsr(&[s(&cut), s(&o1)]);
    assert_clean_failure(&o, "truncated");
    let n = frame_times(&o1).len();
    assert!(n > 0 && n < 20, "{n} frames written");
    assert!(stderr(&o).contains(&format!("{n} frames before it were written")));

    // Not a video at all.
    let junk = dir.join("junk.mkv");
    std::fs::write(&junk, b"this is not a video file").unwrap();
    assert_clean_failure(&flowsr(&[s(&junk), "-"]), "cannot open");

    // Encoder errors name the encoder.
    let o = flowsr(&["--codec", "nosuchcodec", s(&input), s(&dir.join("o3.mp4"))]);
    assert_clean_failure(&o, "no encoder named \"nosuchcodec\"");
    let o = flowsr(&["--crf", "20", s(&input), "-"]);
    assert_clean_failure(&o, "apply to video file outputs");
    let o = bin()
        .args(["-x", "novalue", s(&input), "-"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("KEY=VALUE"));
}

/// Frames ffprobe decodes from the video stream.
fn decoded_frames(file: &Path) -> usize {
    let mut c = Command::new("ffprobe");
    let o = c
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args([
            "-show_entries",
            "stream=nb_read_frames",
            "-of",
            "compact=p=0:nk=1",
        ])
        .arg(file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap().trim().parse().unwrap()
}

/// The first `n` sample frames in `pix_fmt`, as Y4M or (for .mkv) FFV1.
fn sample_as(dir: &Path, pix_fmt: &str, ext: &str, n: usize) -> PathBuf {
    let out = dir.join(format!("{pix_fmt}.{ext}"));
    let frames = n.to_string();
    let sample = sample_path();
    let mut args = vec!["-i", s(&sample), "-frames:v", &frames];
    args.extend(["-pix_fmt", pix_fmt, "-strict", "-1"]);
    if ext == "mkv" {
        args.extend(["-c:v", "ffv1"]);
    }
    args.push(s(&out));
    ffmpeg(&args);
    out
}

#[test]
fn formats_the_encoder_lacks_are_converted_for_every_frame() {
    // mpeg4 takes yuv420p only: every other layout the readers produce is
    // converted, frame after frame, into a whole readable file.
    let dir = temp_dir("ff-nearest");
    let layouts = [
        "gray",
        "yuv420p",
        "yuv422p",
        "yuv444p",
        "gray10le",
        "yuv420p10le",
        "yuv422p10le",
        "yuv444p10le",
    ];
    for pix_fmt in layouts {
        for (ext, out_ext) in [("y4m", "avi"), ("mkv", "mkv")] {
            if ext == "mkv" && !matches!(pix_fmt, "gray" | "yuv444p" | "yuv420p10le") {
                continue;
            }
            let input = sample_as(&dir, pix_fmt, ext, 6);
            let out = dir.join(format!("{pix_fmt}-{ext}.{out_ext}"));
            let o = bin()
                .args(["--interp", "lanczos", "--codec", "mpeg4"])
                .args([s(&input), s(&out)])
                .output()
                .unwrap();
            assert_ok(&o);
            let err = stderr(&o);
            if pix_fmt != "yuv420p" {
                assert!(err.contains("encoding as YUV420P"), "{pix_fmt}: {err}");
            }
            assert_eq!(decoded_frames(&out), 6, "{pix_fmt} {ext}: {err}");
            assert_eq!(
                probe(&out, Some("v"), "stream=pix_fmt,width,height"),
                "352|288|yuv420p\n",
                "{pix_fmt} {ext}"
            );
        }
    }
}

#[test]
fn mpeg4_gets_a_time_base_it_accepts() {
    // MPEG-PS has 90 kHz timestamps; MPEG-4 Part 2 counts at most 65535
    // ticks a second. The AVI gets one index entry per frame.
    let dir = temp_dir("ff-tb");
    let input = dir.join("in.mpeg");
    from_sample(&input, "-frames:v 10 -c:v mpeg1video");
    assert_eq!(probe(&input, Some("v"), "stream=time_base"), "1/90000\n");
    let out = dir.join("out.avi");
    assert_ok(&flowsr(&["--interp", "lanczos", s(&input), s(&out)]));
    assert_eq!(
        probe(&out, Some("v"), "stream=codec_name,time_base"),
        "mpeg4|1001/30000\n"
    );
    assert_eq!(decoded_frames(&out), 10);
    // The pts are kept, so the AVI starts with empty entries for the
    // input's start time (MPEG-PS streams start at about 0.5 s).
    let start: f64 = probe(&input, Some("v"), "stream=start_time")
        .trim()
        .parse()
        .unwrap();
    let lead = (start * 30000.0 / 1001.0).round() as usize;
    let entries: usize = probe(&out, Some("v"), "stream=nb_frames")
        .trim()
        .parse()
        .unwrap();
    assert!(
        entries <= lead + 11,
        "{entries} index entries for 10 frames from {start} s"
    );
    let t: Vec<f64> = frame_times(&out)
        .iter()
        .map(|x| x.parse().unwrap())
        .collect();
    // (The AVI muxer puts the first frame at entry 0 whatever its pts, so
    // the frame intervals are checked from the second frame.)
    assert_eq!(t.len(), 10);
    for w in t[1..].windows(2) {
        assert!((w[1] - w[0] - 1001.0 / 30000.0).abs() < 1e-6, "{t:?}");
    }

    // A failed open names only the options the user gave.
    let o = flowsr(&["-x", "bf=-100", s(&input), s(&dir.join("o.mp4"))]);
    assert_clean_failure(&o, "cannot open the libx264 encoder");
    assert!(
        stderr(&o).contains("check the -x options"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("--crf"), "{}", stderr(&o));
    assert!(!dir.join("o.mp4").exists(), "no file left");
}

#[test]
fn variable_rate_avi_is_not_damaged() {
    // Every third frame kept: the AVI index holds empty entries for the
    // others, so it states 28 frames for 10. ffmpeg decodes all 10 without
    // error, and so does flowsr.
    let dir = temp_dir("ff-vfr-avi");
    let input = dir.join("vfr.avi");
    from_sample(
        &input,
        "-vf select='not(mod(n\\,3))' -fps_mode passthrough -c:v mpeg4",
    );
    assert_eq!(probe(&input, Some("v"), "stream=nb_frames"), "28\n");
    assert_eq!(decoded_frames(&input), 10);
    let out = dir.join("out.mkv");
    let o = flowsr(&["--interp", "lanczos", "--codec", "ffv1", s(&input), s(&out)]);
    assert_ok(&o);
    assert_eq!(stderr(&o), "", "silent");
    let t = frame_times(&out);
    assert_eq!(t.len(), 10);
    assert_eq!(t[1], "0.100000", "{t:?}");
}

#[test]
fn interrupted_run_keeps_the_copied_audio() {
    // A fragmented mp4 stores each fragment's video before its audio, and
    // the demuxer reads up to a second of video ahead of the audio: a run
    // stopped early had read little or no audio.
    let dir = temp_dir("ff-sigint");
    let input = dir.join("in.mp4");
    ffmpeg(&[
        "-stream_loop",
        "19",
        "-i",
        s(&sample_path()),
        "-f",
        "lavfi",
        "-i",
        "sine=frequency=440:duration=20",
        "-map",
        "0:v",
        "-map",
        "1:a",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-g",
        "600",
        "-c:a",
        "aac",
        "-shortest",
        "-movflags",
        "frag_keyframe+empty_moov",
        s(&input),
    ]);
    let out = dir.join("out.mp4");
    // Full SR (a few frames a second here): stopped after a few seconds,
    // far from the end.
    let child = bin()
        .args(["-q", "--codec", "mpeg4"])
        .args([s(&input), s(&out)])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !out.exists() {
        assert!(t0.elapsed().as_secs() < 60, "no output");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(2500));
    // SAFETY: signals the child this test started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("stopped by a signal"));

    assert_eq!(probe(&out, None, "stream=codec_type"), "video\naudio\n");
    let n = frame_times(&out).len();
    assert!(n > 0 && n < 600, "{n} frames");
    let video = n as f64 * 1001.0 / 30000.0;
    let audio: f64 = probe(&out, Some("a"), "stream=duration")
        .trim()
        .parse()
        .unwrap();
    assert!(
        (audio - video).abs() < 0.4,
        "audio {audio} s for video {video} s"
    );
}

#[test]
fn encoder_options_are_checked() {
    let dir = temp_dir("ff-opts");
    let input = sample_as(&dir, "yuv420p", "y4m", 3);
    let out = dir.join("out.mp4");
    let o = flowsr(&[
        "-x",
        "preset=ultrafast",
        "-x",
        "nosuchkey=1",
        s(&input),
        s(&out),
    ]);
    assert_clean_failure(&o, "no option \"nosuchkey\"");
    assert!(!stderr(&o).contains("preset"), "{}", stderr(&o));
    let o = flowsr(&["--crf", "99", s(&input), s(&out)]);
    assert_clean_failure(&o, "--crf 99 is out of range for libx264 (0..=51)");
    let o = flowsr(&["--crf", "20", "--codec", "mpeg4", s(&input), s(&out)]);
    assert_clean_failure(&o, "--crf: the mpeg4 encoder has no CRF");
    let o = flowsr(&["--codec", "nosuch", s(&input), s(&out)]);
    assert_clean_failure(&o, "no encoder named");
    assert!(!out.exists(), "a refused encoder leaves no file");
    // In range, and a generic codec option, are fine.
    assert_ok(&flowsr(&[
        "--interp",
        "lanczos",
        "--crf",
        "30",
        "-x",
        "preset=ultrafast",
        "-x",
        "g=2",
        s(&input),
        s(&out),
    ]));
    assert_eq!(decoded_frames(&out), 3);
}

#[test]
fn skip_seeks_and_keeps_pts_and_pictures() {
    use flowsr::io::Source;
    use flowsr::io::ffmpeg::FfmpegSource;
    let dir = temp_dir("ff-skip");
    let input = dir.join("gop4.mp4");
    from_sample(&input, "-c:v libx264 -preset ultrafast -g 4");
    let open = || FfmpegSource::open(s(&input), flowsr::Limits::default()).unwrap();
    let mut read = open();
    let mut eleventh = None;
    for _ in 0..11 {
        eleventh = read.read_frame().unwrap();
    }
    let eleventh = eleventh.unwrap();
    let mut skipped = open();
    assert_eq!(skipped.skip(10).unwrap(), 10);
    let f = skipped.read_frame().unwrap().unwrap();
    assert_eq!(f.meta, eleventh.meta, "index and pts");
    assert_eq!(f.planes, eleventh.planes, "picture");
    // The frames after it follow as they would.
    let next = read.read_frame().unwrap().unwrap();
    assert_eq!(skipped.read_frame().unwrap().unwrap(), next);
    // Skips add up, and stop at the end.
    assert_eq!(skipped.skip(5).unwrap(), 5);
    assert_eq!(skipped.read_frame().unwrap().unwrap().meta.index, 17);
    assert_eq!(skipped.skip(100).unwrap(), 12);
    assert!(skipped.read_frame().unwrap().is_none());
}

/// The sample (30 frames, 30000/1001 fps) as H.264 with a keyframe every 4
/// frames (so a start really seeks) and 1 s of AAC, in an mp4.
fn gop4_with_audio(dir: &Path) -> PathBuf {
    let out = dir.join("gop4a.mp4");
    from_sample(
        &out,
        "-f lavfi -i sine=frequency=440:duration=1 -c:v libx264 -preset ultrafast -g 4 -c:a aac -shortest",
    );
    out
}

/// The video's pictures, decoded by ffmpeg to 8-bit 4:2:0 (`w` x `h`).
fn yuv_frames(file: &Path, w: usize, h: usize) -> Vec<Vec<u8>> {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i", s(file), "-map", "0:v"])
        .args([
            "-fps_mode",
            "passthrough",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "yuv420p",
            "-",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let n = w * h * 3 / 2;
    assert_eq!(o.stdout.len() % n, 0);
    o.stdout.chunks(n).map(<[u8]>::to_vec).collect()
}

/// Where a stream's packets start and end, in seconds (the end of its
/// last packet), by ffprobe.
fn start_and_end(file: &Path, stream: &str) -> (f64, f64) {
    let p = probe(file, Some(stream), "packet=pts_time,duration_time");
    let spans: Vec<(f64, f64)> = p
        .lines()
        .filter_map(|l| {
            // A duration may be N/A (Matroska's first audio packet).
            let mut v = l.split('|').map(|x| x.parse::<f64>());
            Some((v.next()?.ok()?, v.next()?.unwrap_or(0.0)))
        })
        .collect();
    let start = spans.iter().map(|s| s.0).fold(f64::INFINITY, f64::min);
    let end = spans.iter().map(|s| s.0 + s.1).fold(0.0, f64::max);
    (start, end)
}

#[test]
fn start_cuts_every_stream_to_the_range_and_starts_at_zero() {
    let dir = temp_dir("ff-start-range");
    let input = gop4_with_audio(&dir);
    let frame = 1001.0 / 30000.0;
    // An AAC frame: 1024 samples at 44.1 kHz (lavfi's sine).
    let audio_frame = 1024.0 / 44100.0;
    let lanczos = ["--interp", "lanczos", "--codec", "ffv1"];
    let full = dir.join("full.mkv");
    assert_ok(&flowsr(&[&lanczos[..], &[s(&input), s(&full)]].concat()));
    let all = yuv_frames(&full, 352, 288);
    assert_eq!(all.len(), 30);

    // (args, first frame, frames): 0.5 s is frame ceil(14.985) = 15.
    let cases: [(&[&str], usize, usize); 3] = [
        (&["--start", "10", "--frames", "10"], 10, 10),
        (&["--start", "0.5s"], 15, 15),
        (&["--frames", "10"], 0, 10),
    ];
    for (args, first, n) in cases {
        for ext in ["mkv", "mp4"] {
            let out = dir.join(format!("cut.{ext}"));
            let codec: &[&str] = if ext == "mkv" {
                &lanczos
            } else {
                &lanczos[..2]
            };
            assert_ok(&flowsr(&[codec, args, &[s(&input), s(&out)]].concat()));
            let what = format!("{args:?} to {ext}");
            assert_eq!(
                probe(&out, None, "stream=codec_type"),
                "video\naudio\n",
                "{what}"
            );
            let t = frame_times(&out);
            assert_eq!(t.len(), n, "{what}: {t:?}");
            let t0: f64 = t[0].parse().unwrap();
            let full_t0: f64 = frame_times(&full)[0].parse().unwrap();
            if first > 0 {
                assert!(t0.abs() < 1e-3, "{what}: video starts at {t0}");
            } else if ext == "mkv" {
                // Unchanged without a start: Matroska moves everything
                // after the AAC priming packet at -23 ms, as ffmpeg does.
                assert_eq!(t0, full_t0, "{what}");
            }
            if ext == "mkv" {
                // Lossless: exactly the full run's frames first..first+n.
                let got = yuv_frames(&out, 352, 288);
                assert!(got == all[first..first + n], "{what}: not the frames");
            }
            // The audio starts within one of its frames after the start,
            // never before it, and ends with the video (the source reads a
            // few frames ahead, whose audio is copied).
            let video = t0 + n as f64 * frame;
            let (a0, a1) = start_and_end(&out, "a");
            if first > 0 {
                assert!(
                    (-1e-3..audio_frame + 1e-3).contains(&a0),
                    "{what}: audio starts at {a0}"
                );
            }
            assert!(
                (a1 - video).abs() < 0.1,
                "{what}: audio {a0}..{a1} s for video {t0}..{video} s"
            );
        }
    }

    // Y4M out: the same pictures as the file output.
    let o = flowsr(&["--interp", "lanczos", "--start", "10", s(&input), "-"]);
    assert_ok(&o);
    let y4m = common::parse(&o.stdout, 352 * 288 * 3 / 2);
    assert!(y4m.frames == all[10..], "Y4M frames 10..30");
}

/// flowsr with a subcommand (`flowsr` above puts -q first).
fn command(args: &[&str]) -> std::process::Output {
    bin().args(args).output().unwrap()
}

/// Decodes a video file's frames to Y4M with the ffmpeg binary.
fn decoded(file: &Path, frame_bytes: usize) -> common::Y4m {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i", s(file)])
        .args([
            "-map",
            "0:v",
            "-fps_mode",
            "passthrough",
            "-f",
            "yuv4mpegpipe",
            "-",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    common::parse(&o.stdout, frame_bytes)
}

/// Runs the shards of `plan` as a batch engine would (xargs -P 4, by
/// index), each writing `dir/shard-I.EXT` with `flags`, and joins them
/// into `out`.
fn shards_joined(input: &Path, plan: &Path, dir: &Path, ext: &str, flags: &str, out: &Path) {
    let n = flowsr::shard::Plan::from_json(&std::fs::read_to_string(plan).unwrap())
        .unwrap()
        .shards
        .len();
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!(
            r#"seq 0 {} | xargs -P 4 -I{{}} "$0" -q "$1" "$2/shard-{{}}.{ext}" --shard {{}} --plan "$3" {flags}"#,
            n - 1
        ))
        .args([env!("CARGO_BIN_EXE_flowsr"), s(input), s(dir), s(plan)])
        .output()
        .unwrap();
    assert_ok(&o);
    let parts: Vec<String> = (0..n)
        .map(|i| s(&dir.join(format!("shard-{i}.{ext}"))).to_string())
        .collect();
    let mut args = vec!["join", s(plan)];
    args.extend(parts.iter().map(String::as_str));
    args.push(s(out));
    assert_ok(&command(&args));
}

#[test]
fn four_shards_joined_match_one_run_in_frames_pts_and_audio() {
    let dir = temp_dir("ff-shards");
    // Keyframes every 8 frames, B-frames: cuts move to keyframes, and the
    // joined H.264 must keep its decode order.
    from_sample(
        &dir.join("carphone.mp4"),
        "-c:v libx264 -preset veryfast -crf 16 -g 8 -bf 2",
    );
    let input = carphone_with_streams(&dir, "mkv", 30);
    let plan = dir.join("plan.json");
    assert_ok(&command(&[
        "plan",
        s(&input),
        "--shards",
        "4",
        "-o",
        s(&plan),
    ]));
    let p = flowsr::shard::Plan::from_json(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let starts: Vec<u64> = p.shards.iter().map(|s| s.start).collect();
    assert_eq!(starts, [0, 8, 16, 24], "cuts on the keyframes");

    // Lossless shards: what differs is the SR, not the encoder.
    let flags = "--preset realtime --codec ffv1";
    let whole = dir.join("whole.mkv");
    let mut args = vec![s(&input), s(&whole)];
    args.extend(flags.split(' '));
    assert_ok(&flowsr(&args));
    let joined = dir.join("joined.mkv");
    shards_joined(&input, &plan, &dir, "mkv", flags, &joined);

    assert_eq!(
        probe(&joined, None, "stream=codec_type"),
        probe(&whole, None, "stream=codec_type")
    );
    let times = frame_times(&whole);
    assert_eq!(times.len(), 30);
    assert_eq!(frame_times(&joined), times, "per-frame pts");
    for map in ["0:a", "0:s"] {
        let want = packet_md5(&whole, map);
        assert!(!want.is_empty());
        assert_eq!(packet_md5(&joined, map), want, "{map}");
    }
    assert_eq!(probe(&joined, None, "format_tags=title"), "carphone test\n");
    let fb = 352 * 288 * 3 / 2;
    let (a, b) = (decoded(&joined, fb), decoded(&whole, fb));
    assert_eq!(a.frames.len(), 30);
    for (i, (x, y)) in a.frames.iter().zip(&b.frames).enumerate() {
        let luma = 352 * 288;
        let se: f64 = x[..luma]
            .iter()
            .zip(&y[..luma])
            .map(|(&p, &q)| (p as f64 - q as f64).powi(2))
            .sum();
        let psnr = 10.0 * (255.0f64.powi(2) * luma as f64 / se).log10();
        assert!(
            psnr >= 50.0,
            "frame {i}: {psnr:.2} dB against the single run"
        );
    }

    // H.264 shards in mp4 (B-frames, an edit list per shard) join with the
    // single run's frame times and audio.
    let whole = dir.join("whole.mp4");
    assert_ok(&flowsr(&[s(&input), s(&whole), "--preset", "realtime"]));
    let joined = dir.join("joined.mp4");
    shards_joined(&input, &plan, &dir, "mp4", "--preset realtime", &joined);
    assert_eq!(frame_times(&joined), frame_times(&whole), "mp4 pts");
    assert_eq!(packet_md5(&joined, "0:a"), packet_md5(&whole, "0:a"));

    // Out of order, the shards are refused and nothing is written.
    let bad = dir.join("bad.mkv");
    let part = |i: usize| dir.join(format!("shard-{i}.mkv"));
    let o = command(&[
        "join",
        s(&plan),
        s(&part(0)),
        s(&part(2)),
        s(&part(1)),
        s(&part(3)),
        s(&bad),
    ]);
    assert_clean_failure(&o, "in shard order");
    assert!(!bad.exists());
}
