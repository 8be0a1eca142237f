//! The binary under hostile surroundings: a full disk, a closed pipe,
//! signals.

mod common;

use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// Writing to a full device says so, for a write in the middle of the run
/// (the sample, 150 KB frames) and for the final flush (tiny.y4m's three
/// frames fit in the write buffer), by path and as stdout.
#[test]
fn dev_full_reports_no_space() {
    if !Path::new("/dev/full").exists() {
        eprintln!("no /dev/full here; skipped");
        return;
    }
    let sample = sample_path();
    let tiny = root().join("tests/data/tiny.y4m");
    for input in [&sample, &tiny] {
        let by_path = bin()
            .arg("-q")
            .arg(input)
            .arg("/dev/full")
            .output()
            .unwrap();
        let as_stdout = bin()
            .arg("-q")
            .arg(input)
            .arg("-")
            .stdout(File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        for (out, what) in [(by_path, "/dev/full"), (as_stdout, "standard output")] {
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(1), "{err}");
            assert_eq!(err.lines().count(), 1, "{err}");
            assert!(
                err.starts_with(&format!("flowsr: error: cannot write to {what}: ")),
                "{err}"
            );
            assert!(err.to_lowercase().contains("no space"), "{err}");
        }
    }
    assert!(
        !std::fs::metadata("/dev/full").unwrap().is_file(),
        "/dev/full is still the device"
    );
}

/// A running flowsr fed on stdin by the test, its stdout collected.
struct Live {
    child: std::process::Child,
    stdin: Option<std::process::ChildStdin>,
    out: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    collector: Option<std::thread::JoinHandle<()>>,
}

const IN_FRAME: usize = 6 + 176 * 144 * 3 / 2;
const OUT_FRAME: usize = 6 + 352 * 288 * 3 / 2;

impl Live {
    /// Starts `flowsr --interp nearest -q - -`, reading stdout only if `drain`.
    fn start(drain: bool) -> Live {
        let mut child = bin()
            .args(["--interp", "nearest", "-q", "-", "-"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut stdout = child.stdout.take().unwrap();
        let mut collector = None;
        if drain {
            let sink = out.clone();
            collector = Some(std::thread::spawn(move || {
                let mut buf = [0u8; 1 << 16];
                while let Ok(n) = stdout.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    sink.lock().unwrap().extend_from_slice(&buf[..n]);
                }
            }));
        } else {
            // Just enough to know the pipeline runs, then nobody reads.
            let mut head = [0u8; 1000];
            let sink = out.clone();
            std::thread::spawn(move || {
                if stdout.read_exact(&mut head).is_ok() {
                    sink.lock().unwrap().extend_from_slice(&head);
                }
                std::thread::sleep(Duration::from_secs(3600));
                drop(stdout);
            });
        }
        Live {
            stdin: child.stdin.take(),
            child,
            out,
            collector,
        }
    }

    /// All of stdout, once flowsr has exited and closed it.
    fn output(&mut self) -> Vec<u8> {
        self.collector.take().unwrap().join().unwrap();
        self.out.lock().unwrap().clone()
    }

    fn feed(&mut self, bytes: &[u8]) {
        self.stdin.as_mut().unwrap().write_all(bytes).unwrap();
        self.stdin.as_mut().unwrap().flush().unwrap();
    }

    /// Waits until stdout holds at least `n` bytes.
    fn wait_output(&self, n: usize) {
        let t = Instant::now();
        while self.out.lock().unwrap().len() < n {
            assert!(t.elapsed() < Duration::from_secs(60), "no output");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args(["-s", sig, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -s {sig}");
    }

    /// The exit status, waiting at most `secs` (then the child is killed).
    fn wait_exit(&mut self, secs: u64) -> Option<std::process::ExitStatus> {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            if t.elapsed() > Duration::from_secs(secs) {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn stderr(&mut self) -> String {
        let mut s = String::new();
        self.child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut s)
            .unwrap();
        s
    }
}

/// The header and first three frames of the sample, then frames 3.. .
fn sample_split() -> (Vec<u8>, Vec<u8>) {
    let bytes = sample(30).to_bytes();
    let head = bytes.iter().position(|&b| b == b'\n').unwrap() + 1 + 3 * IN_FRAME;
    (bytes[..head].to_vec(), bytes[head..].to_vec())
}

/// SIGINT while the input is silent (stdin open, nothing more coming): the
/// three frames read are processed and written as a valid stream, exit 130.
#[test]
fn sigint_flushes_frames_in_flight_and_exits_130() {
    let (first, _) = sample_split();
    let mut live = Live::start(true);
    live.feed(&first);
    // Frames 0 and 1 are out; frame 2 waits in the engine's window for its
    // next neighbour, which never comes.
    live.wait_output(2 * OUT_FRAME);
    live.signal("INT");
    let status = live.wait_exit(30).expect("flowsr stopped after SIGINT");
    let err = live.stderr();
    assert_eq!(status.code(), Some(130), "{err}");
    assert_eq!(
        err,
        "flowsr: stopped by a signal; 3 frames were written to standard output\n"
    );
    let out = live.output();
    let (info, n) = check_y4m(&out).unwrap();
    assert_eq!((info.width, info.height, n), (352, 288, 3));
}

/// SIGTERM while the input keeps coming: reading stops at the next frame
/// boundary, everything read is written, exit 130.
#[test]
fn sigterm_stops_reading_a_live_input() {
    let (first, rest) = sample_split();
    let mut live = Live::start(true);
    live.feed(&first);
    live.wait_output(2 * OUT_FRAME);
    live.signal("TERM");
    // Keep sending the other 27 frames; flowsr must not wait for them all.
    let mut stdin = live.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || {
        for f in rest.chunks(IN_FRAME) {
            if stdin.write_all(f).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    });
    let status = live.wait_exit(30).expect("flowsr stopped after SIGTERM");
    let err = live.stderr();
    assert_eq!(status.code(), Some(130), "{err}");
    let out = live.output();
    let (_, n) = check_y4m(&out).unwrap();
    eprintln!("{n} frames written after SIGTERM");
    assert!((3..30).contains(&n), "{n} frames");
    assert_eq!(
        err,
        format!("flowsr: stopped by a signal; {n} frames were written to standard output\n")
    );
    feeder.join().unwrap();
}

/// A second signal ends flowsr at once, even when the clean stop cannot
/// finish (here, nobody reads its output).
#[test]
fn second_signal_exits_at_once() {
    let (first, _) = sample_split();
    let mut live = Live::start(false);
    live.feed(&first);
    live.wait_output(1000);
    live.signal("INT");
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        live.child.try_wait().unwrap().is_none(),
        "the first signal only asks for a clean stop, which is blocked"
    );
    live.signal("INT");
    let status = live.wait_exit(10).expect("the second signal ends it");
    assert_eq!(status.code(), Some(130));
    assert!(!live.stderr().contains("panicked"));
}
