//! Frame-accurate golden checks, like FFmpeg's framecrc: one line per output
//! frame (index, pts, a hash of each plane's 8-bit samples) for the sample
//! clip through every preset and a forced interpolator, compared as text
//! with the committed references in tests/golden/, and identical for 1, 2
//! and 8 threads. After an intended change of output, regenerate with
//! `FLOWSR_BLESS=1 cargo test --test golden` and review the diff.

mod common;

use flowsr::engine::{Config, Engine, Preset};
use flowsr::frame::quantize;
use flowsr::interp::Method;
use flowsr::io::Source;
use flowsr::io::y4m::Y4mReader;
use flowsr::observe::Blur;
use flowsr::{Frame, Limits};

/// FNV-1a over the quantised samples: stable, dependency-free.
fn hash(frame: &Frame, plane: usize) -> u64 {
    let max = frame.format.max_value();
    let mut h: u64 = 0xcbf29ce484222325;
    for &v in frame.planes[plane].data() {
        for b in quantize(v, max).to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
    }
    h
}

/// The framecrc-style text for the first `n` sample frames through `cfg`.
fn framecrc(cfg: &Config, n: usize, threads: usize) -> String {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let file = std::fs::File::open(common::sample_path()).unwrap();
        let mut reader = Y4mReader::new(Box::new(file), Limits::default()).unwrap();
        let engine = Engine::new(cfg.strategy().unwrap());
        let frames = (0..n).map(|_| Ok(reader.read_frame().unwrap().unwrap()));
        let mut lines = String::new();
        for f in engine.process(frames) {
            let f = f.unwrap();
            lines.push_str(&format!("{}, {}", f.meta.index, f.meta.pts.unwrap_or(-1)));
            for p in 0..f.planes.len() {
                lines.push_str(&format!(", {:016x}", hash(&f, p)));
            }
            lines.push('\n');
        }
        lines
    })
}

fn check(name: &str, cfg: Config) {
    let n = 5;
    let got = framecrc(&cfg, n, 1);
    assert_eq!(got.lines().count(), n, "one line per frame");
    for threads in [2, 8] {
        assert_eq!(
            framecrc(&cfg, n, threads),
            got,
            "{name}: {threads} threads vs 1"
        );
    }
    let path = common::root().join(format!("tests/golden/{name}.framecrc"));
    if std::env::var_os("FLOWSR_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|_| panic!("{} missing: run with FLOWSR_BLESS=1", path.display()));
    assert_eq!(
        got, want,
        "{name}: output changed (FLOWSR_BLESS=1 regenerates)"
    );
}

#[test]
fn preset_fast() {
    check("fast", Config::new(2).with_preset(Preset::Fast));
}

#[test]
fn preset_balanced() {
    check("balanced", Config::new(2));
}

#[test]
fn preset_quality() {
    check("quality", Config::new(2).with_preset(Preset::Quality));
}

/// Without blur: re-registration from HR estimates, the dec protocol.
#[test]
fn dec_fast() {
    let cfg = Config::new(2).with_preset(Preset::Fast);
    check("dec_fast", cfg.with_blur(Blur::None));
}

#[test]
fn dec_quality() {
    let cfg = Config::new(2).with_preset(Preset::Quality);
    check("dec_quality", cfg.with_blur(Blur::None));
}

#[test]
fn lanczos_x3() {
    check(
        "lanczos_x3",
        Config::new(3).with_interp(Some(Method::Lanczos3)),
    );
}

/// The learned single-frame path, x2 and x4 (built-in sets).
#[test]
fn learned_x2() {
    check(
        "learned_x2",
        Config::new(2).with_interp(Some(Method::Learned)),
    );
}

#[test]
fn learned_x4() {
    check(
        "learned_x4",
        Config::new(4).with_interp(Some(Method::Learned)),
    );
}

/// The one-pass real-time tier.
#[test]
fn preset_realtime() {
    check("realtime", Config::new(2).with_preset(Preset::Realtime));
}
