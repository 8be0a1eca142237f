//! The seed's toolbox inside the reconstruction: each flow estimator
//! (`FlowChoice::sweep`) and NEDI run end to end on real frames of the
//! sample, through the same engine and the EVAL.md protocol as
//! `flowsr eval --sweep`.

mod common;

use flowsr::Frame;
use flowsr::engine::{Config, FlowChoice, Preset, Tuning};
use flowsr::eval::{self, Protocol};
use flowsr::interp::Method;

/// The first six frames of the sample (the truth) and their LR views.
fn clip(protocol: Protocol) -> (Vec<Frame>, Vec<Frame>) {
    let truth: Vec<Frame> = (0..6)
        .map(|k| common::sample_frame(k, k as u64, |_, x| x))
        .collect();
    let lr = truth
        .iter()
        .map(|f| eval::degrade(f, 2, protocol.blur(2)))
        .collect();
    (truth, lr)
}

fn psnr(cfg: &Config, truth: &[Frame], lr: &[Frame]) -> f64 {
    let out = eval::upscale_all(cfg, lr).unwrap();
    assert_eq!(out.len(), lr.len());
    for f in &out {
        assert!(
            f.planes
                .iter()
                .all(|p| p.data().iter().all(|v| v.is_finite()))
        );
    }
    eval::score(truth, &out).unwrap().0
}

/// Every estimator's motion is good enough to help on the sample (a
/// passenger in a moving car): under `bi` each beats ffmpeg's Lanczos by
/// half a dB (measured: +1.2 to +1.5 dB), under `dec` each beats bicubic on
/// the decimation grid (measured: +0.25 to +1.6 dB). This is not so on
/// every clip: under `dec` the global models lose on scenes that do not
/// move as one (README, "The seed report's toolbox, compared").
#[test]
fn every_estimator_helps_the_reconstruction() {
    for (protocol, base, margin) in [
        (Protocol::Bi, Method::Lanczos3, 0.5),
        (Protocol::Dec, Method::Bicubic, 0.1),
    ] {
        let blur = protocol.blur(2);
        let (truth, lr) = clip(protocol);
        let single = psnr(
            &Config::new(2).with_interp(Some(base)).with_blur(blur),
            &truth,
            &lr,
        );
        for flow in FlowChoice::sweep() {
            let cfg = Config::new(2)
                .with_preset(Preset::Fast)
                .with_blur(blur)
                .with_tuning(Tuning {
                    flow: Some(flow),
                    ..Tuning::default()
                });
            let p = psnr(&cfg, &truth, &lr);
            eprintln!(
                "{} {}: {p:.3} dB ({single:.3} single-frame)",
                protocol.name(),
                flow.name()
            );
            assert!(
                p > single + margin,
                "{} {}: {p:.3} against {single:.3}",
                protocol.name(),
                flow.name()
            );
        }
    }
}

/// NEDI through the engine: better than bicubic on its own grid under
/// decimation (measured on these frames: +0.42 dB), and refused where it
/// cannot go (x3).
#[test]
fn nedi_through_the_engine() {
    let (truth, lr) = clip(Protocol::Dec);
    let on_dec = |m| {
        Config::new(2)
            .with_interp(Some(m))
            .with_blur(Protocol::Dec.blur(2))
    };
    let nedi = psnr(&on_dec(Method::Nedi), &truth, &lr);
    let bicubic = psnr(&on_dec(Method::Bicubic), &truth, &lr);
    eprintln!("dec: nedi {nedi:.3}, bicubic {bicubic:.3}");
    assert!(nedi > bicubic + 0.2, "{nedi:.3} against {bicubic:.3}");
    let e = Config::new(3)
        .with_interp(Some(Method::Nedi))
        .strategy()
        .err()
        .unwrap();
    assert!(e.to_string().contains("nedi"), "{e}");
}
