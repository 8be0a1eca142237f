//! Scale-out on the committed sample (real footage, Y4M, no FFmpeg
//! needed): `flowsr plan`, four shards run in parallel by xargs -P, `flowsr
//! join`, against one run over the whole clip. The video file version
//! (audio, pts) is in tests/ffmpeg.rs.

mod common;

use std::path::Path;
use std::process::Command;

use common::{assert_clean_failure, bin, frame_bytes, parse, sample_path, stderr, temp_dir};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn flowsr(args: &[&str]) -> std::process::Output {
    bin().args(args).output().unwrap()
}

fn assert_ok(o: &std::process::Output) {
    assert!(o.status.success(), "flowsr failed: {}", stderr(o));
}

/// Y-PSNR of two 8-bit luma planes (infinite when equal).
fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let se: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum();
    10.0 * (255.0f64.powi(2) * a.len() as f64 / se).log10()
}

#[test]
fn four_parallel_shards_join_into_the_single_run() {
    let dir = temp_dir("shard-y4m");
    let sample = sample_path();
    let plan = dir.join("plan.json");
    let o = flowsr(&["plan", s(&sample), "--shards", "4", "-o", s(&plan)]);
    assert_ok(&o);
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(table.contains("30 frames"), "{table}");
    assert!(table.contains("--frames 8..15"), "{table}");

    let whole = dir.join("whole.y4m");
    assert_ok(&flowsr(&["-q", s(&sample), s(&whole)]));
    // The shards as a batch engine would run them: in parallel, by index.
    let o = Command::new("sh")
        .arg("-c")
        .arg(r#"printf '0\n1\n2\n3\n' | xargs -P 4 -I{} "$0" -q "$1" "$2/shard-{}.y4m" --shard {} --plan "$3""#)
        .args([
            env!("CARGO_BIN_EXE_flowsr"),
            s(&sample),
            s(&dir),
            s(&plan),
        ])
        .output()
        .unwrap();
    assert_ok(&o);
    let parts: Vec<String> = (0..4)
        .map(|i| s(&dir.join(format!("shard-{i}.y4m"))).to_string())
        .collect();
    let joined = dir.join("joined.y4m");
    let mut args = vec!["join", s(&plan)];
    args.extend(parts.iter().map(String::as_str));
    args.push(s(&joined));
    let o = flowsr(&args);
    assert_ok(&o);
    assert!(stderr(&o).contains("30 frames"), "{}", stderr(&o));

    let fb = frame_bytes(352, 288, 176, 144, 1);
    let want = parse(&std::fs::read(&whole).unwrap(), fb);
    let got = parse(&std::fs::read(&joined).unwrap(), fb);
    assert_eq!(got.tokens, want.tokens, "header");
    assert_eq!(got.frames.len(), 30);
    let luma = 352 * 288;
    for (i, (g, w)) in got.frames.iter().zip(&want.frames).enumerate() {
        let p = psnr(&g[..luma], &w[..luma]);
        // Shards 0 and 1 read from frame 0, as the single run does: exact.
        if i < 15 {
            assert_eq!(g, w, "frame {i} of a shard that read from the start");
        }
        assert!(p >= 50.0, "frame {i}: {p:.2} dB against the single run");
    }
}

#[test]
fn a_join_checks_its_shards_and_leaves_nothing_on_failure() {
    let dir = temp_dir("shard-bad");
    let sample = sample_path();
    let plan = dir.join("plan.json");
    assert_ok(&flowsr(&[
        "plan",
        s(&sample),
        "--shards",
        "2",
        "-o",
        s(&plan),
    ]));
    let part = |i: usize| dir.join(format!("p{i}.y4m"));
    for i in 0..2 {
        let shard = format!("{i}/2");
        assert_ok(&flowsr(&[
            "-q",
            s(&sample),
            s(&part(i)),
            "--shard",
            &shard,
            "--preset",
            "realtime",
        ]));
    }
    let out = dir.join("out.y4m");
    // Shard 0 (15 frames) where shard 1 should be: the count is checked.
    // (Both have 15 frames here, so cut the plan into 3 instead.)
    let plan3 = dir.join("plan3.json");
    assert_ok(&flowsr(&[
        "plan",
        s(&sample),
        "--shards",
        "3",
        "-o",
        s(&plan3),
    ]));
    let o = flowsr(&[
        "join",
        s(&plan3),
        s(&part(0)),
        s(&part(1)),
        s(&part(1)),
        s(&out),
    ]);
    assert_clean_failure(&o, "frames, but the plan gives its shard");
    assert!(!out.exists(), "a failed join leaves no output");
    let o = flowsr(&["join", s(&plan), s(&part(0)), s(&out)]);
    assert_clean_failure(&o, "the plan has 2 shards");
    let o = flowsr(&["join", s(&plan), s(&part(0)), s(&part(1)), s(&part(0))]);
    assert_clean_failure(&o, "refusing to overwrite");
    std::fs::write(dir.join("damaged.json"), "{\"version\": 1}").unwrap();
    let o = flowsr(&["join", s(&dir.join("damaged.json")), s(&part(0)), s(&out)]);
    assert_clean_failure(&o, "not a flowsr plan");
    // The pieces join.
    assert_ok(&flowsr(&[
        "join",
        "-q",
        s(&plan),
        s(&part(0)),
        s(&part(1)),
        s(&out),
    ]));

    // Shard arguments that cannot be right.
    for (args, want) in [
        (vec!["--shard", "4/4"], "less than N"),
        (vec!["--shard", "1"], "needs the --plan"),
        (vec!["--frames", "9..3"], "not a range of frames"),
        (vec!["--shard", "39/40"], "there is no shard 39"),
        (vec!["--shard", "0/2", "IMAGES"], "not images"),
    ] {
        let images = dir.join("f%03d.png");
        let mut all = vec![s(&sample), s(&out)];
        if args.last() == Some(&"IMAGES") {
            all[1] = s(&images);
        }
        let args: Vec<&str> = args.into_iter().filter(|&a| a != "IMAGES").collect();
        all.extend(args);
        let o = flowsr(&all);
        let err = stderr(&o);
        assert!(!o.status.success() && err.contains(want), "{all:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
