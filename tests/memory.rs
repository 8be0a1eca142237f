//! Memory stays bounded however long the video is: peak RSS of the binary
//! on 1,000 frames is within 1.2x of its peak on 30 (the sample clip looped,
//! fed through stdin). And frames past the pixel limit are refused, with the
//! numbers, before anything is allocated.
//!
//! Each child's peak RSS comes from `wait4`, so the other children of this
//! test process do not count. Linux carries the spawning process's peak
//! over into the child's at exec, so the input is streamed from the 30-frame
//! clip (never built whole here) and the test checks that the child's figure
//! is above this process's own peak, which makes it the child's own.

mod common;

use std::io::Write;
use std::process::Stdio;

use common::*;

/// This process's peak RSS in KiB.
fn own_peak_kib() -> i64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// Runs flowsr on the sample looped to `frames` frames, fed through stdin,
/// output discarded; returns its peak RSS in KiB.
// The child is reaped by `wait4`, which clippy cannot see.
#[allow(clippy::zombie_processes)]
fn peak_rss_kib(args: &[&str], clip: &Y4m, frames: usize) -> i64 {
    let header = format!("YUV4MPEG2 {}\n", clip.tokens.join(" "));
    let pictures = clip.frames.clone();
    let before = own_peak_kib();
    let mut child = bin()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || -> std::io::Result<()> {
        stdin.write_all(header.as_bytes())?;
        for k in 0..frames {
            stdin.write_all(b"FRAME\n")?;
            stdin.write_all(&pictures[k % pictures.len()])?;
        }
        Ok(())
    });
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value of this plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `pid` is our child, not yet waited for; both pointers are to
    // live locals. std's Child is not used to wait afterwards.
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(r, pid, "wait4");
    feeder.join().unwrap().unwrap();
    assert!(
        libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        "flowsr failed: status {status}"
    );
    let peak = usage.ru_maxrss; // KiB on Linux
    assert!(
        peak > before,
        "{peak} KiB is not above this process's {before} KiB: not the child's own"
    );
    peak
}

#[test]
fn peak_rss_does_not_grow_with_length() {
    // Nearest keeps the debug build fast; the frames in flight are the same
    // size whatever the method. Fixed threads, so the machine does not matter.
    let args = ["-q", "-t", "2", "--interp", "nearest", "-", "-"];
    // How full the channels get varies from run to run by a frame or two:
    // the short clip's peak is the highest of three runs.
    let clip = sample(30);
    let short = (0..3)
        .map(|_| peak_rss_kib(&args, &clip, 30))
        .max()
        .unwrap();
    let long = peak_rss_kib(&args, &clip, 1000);
    eprintln!("peak RSS: {short} KiB at 30 frames, {long} KiB at 1000 frames");
    assert!(short > 1000, "a plausible RSS: {short} KiB");
    assert!(
        long as f64 <= 1.2 * short as f64,
        "peak RSS {long} KiB at 1000 frames vs {short} KiB at 30"
    );
}

#[test]
fn pixel_limits_are_clear() {
    let out = run(&["-", "-"], b"YUV4MPEG2 W8193 H8193 C420jpeg\nFRAME\n");
    assert_clean_failure(
        &out,
        "input frame 8193x8193 exceeds the limit of 67108864 pixels",
    );
    assert!(out.stdout.is_empty());
    // 8192x8192 is allowed in, but 3x of it is past the output limit.
    let out = run(&["-s", "3", "-", "-"], b"YUV4MPEG2 W8192 H8192 C420jpeg\n");
    assert_clean_failure(
        &out,
        "output frame 24576x24576 exceeds the limit of 268435456 pixels",
    );
    assert!(out.stdout.is_empty());
}
