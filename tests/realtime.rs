//! The real-time tier (`--preset realtime`) on real frames: the merge
//! with exact motion returns the frame, the preset beats single-frame
//! interpolation on the sample, a scene cut resets its prior, and the
//! thread count does not change its output.

mod common;

use flowsr::engine::{Config, Engine, Preset};
use flowsr::eval;
use flowsr::flow::Flow;
use flowsr::interp::{Grid, Method, resize_plane};
use flowsr::merge::regress::{Geometry, Merger, Source, residuals};
use flowsr::merge::shape::{ShapeParams, Shapes};
use flowsr::metrics::psnr;
use flowsr::observe::Blur;
use flowsr::window::Pop;
use flowsr::{Frame, Plane};

use common::{decimated as observe, sample_luma as truth};

/// The current frame (shift 0) merged with the other three phases, each
/// with its exact motion, under `shape`.
fn merge_exact(shape: &ShapeParams) -> (Plane, Plane) {
    let x = truth();
    let g = Geometry {
        scale: 2,
        grid: Grid::Dec,
    };
    let cur = observe(&x, 0, 0);
    let base = resize_plane(&cur, 2, 176, 144, Method::Bicubic, Grid::Dec);
    let ones = Plane::filled(88, 72, 1.0);
    let views: Vec<(Plane, Flow, Flow)> = [(1, 0), (0, 1), (1, 1)]
        .iter()
        .map(|&(dx, dy)| {
            let (u, v) = (dx as f32 / 2.0, dy as f32 / 2.0);
            // Sample i of the view sits at i + d/2 in the current frame.
            (
                observe(&x, dx, dy),
                Flow::constant(88, 72, u, v),
                Flow::constant(88, 72, -u, -v),
            )
        })
        .collect();
    let rs: Vec<Plane> = views
        .iter()
        .map(|(y, to_cur, _)| {
            let mut r = Plane::new(88, 72);
            residuals(y, to_cur, &base, g, &mut r);
            r
        })
        .collect();
    let sources: Vec<Source> = views
        .iter()
        .zip(&rs)
        .map(|((_, _, from_cur), r)| Source {
            residual: r,
            weight: &ones,
            flow: from_cur,
        })
        .collect();
    let shapes = Shapes::of(&flowsr::flow::unit(&cur, 255.0), shape);
    let mut out = Plane::new(176, 144);
    Merger::default().run(&base, &sources, None, &shapes, g, 0.05, &mut out);
    (out, base)
}

#[test]
fn exact_shifts_merge_to_the_frame() {
    // Round footprints of half an LR pixel: each HR pixel is reached only
    // by the one sample on it.
    let narrow = ShapeParams {
        radius: 0.5,
        stretch: 0.0,
        shrink: 0.0,
        strength: 1.0,
    };
    let (out, base) = merge_exact(&narrow);
    let t = truth();
    let (db, single) = (psnr(&t, &out, 255.0, 2), psnr(&t, &base, 255.0, 2));
    println!("exact shifts: {db:.2} dB (bicubic on the dec grid {single:.2} dB)");
    assert!(db >= 40.0, "{db}");
    // The preset's own footprints (wider, shaped by the structure) blend
    // neighbouring samples but must still come close to the frame.
    let preset = flowsr::presets::realtime(2, Blur::None, &Default::default()).shape;
    let (out, _) = merge_exact(&preset);
    let db_preset = psnr(&t, &out, 255.0, 2);
    println!("with the preset's footprints: {db_preset:.2} dB");
    assert!(db_preset >= single + 3.0, "{db_preset} vs {single}");
}

fn sample_frames(n: usize) -> Vec<Frame> {
    (0..n)
        .map(|k| common::sample_frame(k, k as u64, |_, x| x))
        .collect()
}

fn run(cfg: &Config, frames: Vec<Frame>) -> Vec<Frame> {
    let e = Engine::new(cfg.strategy().unwrap());
    e.process(frames.into_iter().map(Ok))
        .collect::<flowsr::Result<_>>()
        .unwrap()
}

#[test]
fn realtime_beats_single_frame_interpolation_on_the_sample() {
    // The EVAL.md protocol on the sample's first 12 frames, x2: realtime
    // against Lanczos under `bi` and against bicubic on the decimation
    // grid under `dec` (Y-PSNR, 8 px crop, mean over frames).
    let truth: Vec<Frame> = sample_frames(12)
        .iter()
        .map(|f| eval::crop_to_multiple(f, 2))
        .collect();
    let score = |out: &[Frame]| {
        truth
            .iter()
            .zip(out)
            .map(|(t, o)| psnr(t.luma(), o.luma(), 255.0, 8))
            .sum::<f64>()
            / truth.len() as f64
    };
    for (blur, single) in [
        (Blur::Bicubic, Method::Lanczos3),
        (Blur::None, Method::Bicubic),
    ] {
        let lr: Vec<Frame> = truth.iter().map(|f| eval::degrade(f, 2, blur)).collect();
        let rt = Config::new(2).with_preset(Preset::Realtime).with_blur(blur);
        let one = Config::new(2).with_interp(Some(single)).with_blur(blur);
        let (a, b) = (score(&run(&rt, lr.clone())), score(&run(&one, lr)));
        println!("{blur}: realtime {a:.3} dB, {} {b:.3} dB", single.name());
        assert!(a > b + 0.3, "{blur}: {a} vs {b}");
    }
}

#[test]
fn realtime_resets_its_prior_at_a_scene_cut_and_ignores_thread_count() {
    let frames = sample_frames(6);
    // Frames 0-2, then the same clip mirrored (unrelated content).
    let mirrored: Vec<Frame> = frames[3..]
        .iter()
        .map(|f| {
            let mut f = f.clone();
            for p in &mut f.planes {
                for y in 0..p.height() {
                    p.row_mut(y).reverse();
                }
            }
            f
        })
        .collect();
    let cfg = Config::new(2).with_preset(Preset::Realtime);
    let mut clip: Vec<Frame> = frames[..3].to_vec();
    clip.extend(mirrored.iter().cloned());
    let all = run(&cfg, clip.clone());
    let fresh = run(&cfg, mirrored.clone());
    assert_eq!(all.len(), 6);
    assert_eq!(all[3].planes, fresh[0].planes, "the frame after the cut");
    let go = |n| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        pool.install(|| run(&cfg, clip.clone()))
    };
    let (one, three) = (go(1), go(3));
    for (a, b) in one.iter().zip(&three) {
        assert_eq!(a.planes, b.planes);
    }
}

#[test]
fn knobs_the_merge_does_not_have_are_errors_naming_them() {
    use flowsr::engine::Tuning;
    let base = Config::new(2).with_preset(Preset::Realtime);
    for (t, field) in [
        (
            Tuning {
                outer: Some(3),
                ..Tuning::default()
            },
            "iterations",
        ),
        (
            Tuning {
                tv: Some(0.2),
                ..Tuning::default()
            },
            "tv",
        ),
        (
            Tuning {
                deblur: Some(Some(0.01)),
                ..Tuning::default()
            },
            "deblur",
        ),
    ] {
        let err = base.clone().with_tuning(t).validate().unwrap_err();
        assert_eq!(err.field(), field);
    }
    // The two that apply are accepted.
    let ok = Tuning {
        neighbours: Some(false),
        dynamic: Some(0.0),
        ..Tuning::default()
    };
    assert!(base.with_tuning(ok).validate().is_ok());
    // On the command line: a clear message and a non-zero exit.
    let out = common::run(
        &["-", "-", "--preset", "realtime", "--cg", "3", "-q"],
        &std::fs::read(common::sample_path()).unwrap(),
    );
    assert!(!out.status.success());
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("cg") && msg.contains("realtime"), "{msg}");
}

#[test]
fn outputs_made_in_frames_given_back_are_the_same() {
    // Each output, once taken, is given back filled with NaN: a sample the
    // next output left unwritten would show.
    let cfg = Config::new(2).with_preset(Preset::Realtime);
    let fresh = run(&cfg, sample_frames(8));
    let mut e = Engine::new(cfg.strategy().unwrap());
    let mut got = Vec::new();
    let take = |e: &mut Engine, got: &mut Vec<Frame>| {
        while let Pop::Ready(out) = e.pop().unwrap() {
            let mut junk = out.clone();
            junk.planes
                .iter_mut()
                .for_each(|p| p.data_mut().fill(f32::NAN));
            got.push(out);
            e.recycle(junk);
        }
    };
    for f in sample_frames(8) {
        e.push(f).unwrap();
        take(&mut e, &mut got);
    }
    e.flush();
    take(&mut e, &mut got);
    assert_eq!(got.len(), fresh.len());
    for (a, b) in got.iter().zip(&fresh) {
        assert_eq!(a.meta, b.meta);
        assert_eq!(a.planes, b.planes, "frame {}", a.meta.index);
    }
}
