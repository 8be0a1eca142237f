//! Never worse than one frame, on real frames of the sample: without
//! neighbours the multi-frame presets do not fall below the single-frame
//! interpolation on the model's grid, and neighbours given a wrong flow
//! cost (almost) nothing against no neighbours at all.

mod common;

use flowsr::Frame;
use flowsr::engine::{Config, Engine, Preset};
use flowsr::eval;
use flowsr::flow::Solver;
use flowsr::interp::Method;
use flowsr::observe::Blur;
use flowsr::presets::{self, Tuning};
use flowsr::reconstruct::{MultiFrame, Params};

/// The sample's first `n` frames (the HR truth).
fn truth(n: usize) -> Vec<Frame> {
    (0..n)
        .map(|k| common::sample_frame(k, k as u64, |_, x| x))
        .collect()
}

fn psnr_of(truth: &[Frame], out: Vec<Frame>) -> f64 {
    eval::score(truth, &out).unwrap().0
}

fn run(p: Params, lr: &[Frame]) -> Vec<Frame> {
    let engine = Engine::new(Box::new(MultiFrame::new(p)));
    engine
        .process(lr.iter().cloned().map(Ok))
        .collect::<flowsr::Result<_>>()
        .unwrap()
}

#[test]
fn without_neighbours_no_preset_falls_below_one_frame() {
    let hr = truth(12);
    for (blur, single) in [
        (Blur::None, Method::Bicubic),
        (Blur::Bicubic, Method::Lanczos3),
    ] {
        let lr: Vec<Frame> = hr.iter().map(|f| eval::degrade(f, 2, blur)).collect();
        let one = Config::new(2).with_blur(blur).with_interp(Some(single));
        let base = psnr_of(&hr, eval::upscale_all(&one, &lr).unwrap());
        for preset in Preset::ALL {
            let tuning = Tuning {
                neighbours: Some(false),
                ..Tuning::default()
            };
            let config = Config::new(2)
                .with_blur(blur)
                .with_preset(preset)
                .with_tuning(tuning);
            let db = psnr_of(&hr, eval::upscale_all(&config, &lr).unwrap());
            println!("{blur:?} {preset:?} without neighbours: {db:.3} dB, one frame {base:.3}");
            assert!(
                db >= base - 0.02,
                "{blur:?} {preset:?}: {db:.3} < {base:.3}"
            );
        }
    }
}

#[test]
fn neighbours_with_a_wrong_flow_cost_nothing() {
    // The sample's real neighbours, but every flow a translation of 3 LR
    // pixels: far off the real motion, and consistent forwards and
    // backwards, so only the checks against the pictures can catch it.
    let hr = truth(6);
    let blur = Blur::None;
    let lr: Vec<Frame> = hr.iter().map(|f| eval::degrade(f, 2, blur)).collect();
    let p = presets::multi_frame(2, Preset::Fast, blur, &Tuning::default());
    let wrong = Params {
        flow: Solver::Translation { u: 3.0, v: 0.0 },
        register_flow: Solver::Translation { u: 6.0, v: 0.0 },
        ..p
    };
    let alone = Params {
        neighbours: false,
        dynamic: 0.0,
        ..p
    };
    let right = psnr_of(&hr, run(p, &lr));
    let (with, without) = (psnr_of(&hr, run(wrong, &lr)), psnr_of(&hr, run(alone, &lr)));
    println!("wrong flow {with:.3} dB, no neighbour {without:.3}, measured flow {right:.3}");
    assert!(with >= without - 0.05, "{with:.3} vs {without:.3}");
    assert!(right > without + 0.2, "the measured flow helps: {right:.3}");
}
