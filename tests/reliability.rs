//! The binary under hostile surroundings: a full disk, a closed pipe,
//! signals.

mod common;

use std::fs::File;
use std::path::Path;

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
