//! Numerical safety: flow and reconstruction never produce NaN or infinity
//! and stay within the sample range, for constant, noise, extreme-value and
//! tiny images, identical consecutive frames and hard cuts.

use flowsr::engine::{Config, Engine, FlowChoice, Preset, Tuning};
use flowsr::flow::{Solver, dis, variational};
use flowsr::observe::Blur;
use flowsr::{Chroma, Frame, FrameMeta, PixelFormat, Plane};
use proptest::prelude::*;

#[derive(Clone, Copy, Debug)]
enum Kind {
    Constant(u16),
    Noise(u64),
    Extremes(u64),
}

fn plane(w: usize, h: usize, kind: Kind, max: f32) -> Plane {
    match kind {
        Kind::Constant(v) => Plane::filled(w, h, (v as f32).min(max)),
        Kind::Noise(mut s) | Kind::Extremes(mut s) => {
            let extremes = matches!(kind, Kind::Extremes(_));
            Plane::from_fn(w, h, |_, _| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                if extremes {
                    if s & 1 == 0 { 0.0 } else { max }
                } else {
                    (s % (max as u64 + 1)) as f32
                }
            })
        }
    }
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        any::<u16>().prop_map(Kind::Constant),
        any::<u64>().prop_map(Kind::Noise),
        any::<u64>().prop_map(Kind::Extremes),
    ]
}

fn frame(w: usize, h: usize, fmt: PixelFormat, kinds: [Kind; 3], index: u64) -> Frame {
    let max = fmt.max_value();
    let planes = fmt
        .plane_sizes(w, h)
        .into_iter()
        .zip(kinds)
        .map(|((pw, ph), k)| plane(pw, ph, k, max))
        .collect();
    Frame::from_planes(
        fmt,
        w,
        h,
        planes,
        FrameMeta {
            index,
            pts: Some(index as i64),
        },
    )
    .unwrap()
}

fn check_engine(cfg: Config, frames: Vec<Frame>) -> Result<(), TestCaseError> {
    let n = frames.len();
    let max = frames[0].format.max_value();
    let e = Engine::new(cfg.strategy().unwrap());
    let mut out = 0;
    for f in e.process(frames.into_iter().map(Ok)) {
        for p in &f.unwrap().planes {
            for &v in p.data() {
                prop_assert!(v.is_finite() && (0.0..=max).contains(&v), "sample {v}");
            }
        }
        out += 1;
    }
    prop_assert_eq!(out, n);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn flow_is_finite(w in 1usize..40, h in 1usize..40, a in kind(), b in kind()) {
        let pa = plane(w, h, a, 1.0);
        let pb = plane(w, h, b, 1.0);
        for s in [Solver::Dis(dis::Params::default()), Solver::Variational(variational::Params::default())] {
            let f = s.estimate(&pa, &pb, None);
            prop_assert!(f.is_finite(), "{s:?}");
            let same = s.estimate(&pa, &pa, None);
            prop_assert!(same.is_finite());
        }
    }

    #[test]
    fn reconstruction_stays_in_range(
        w in 1usize..24, h in 1usize..24, depth in prop_oneof![Just(8u8), Just(10u8), Just(16u8)],
        chroma in prop_oneof![Just(Chroma::C420), Just(Chroma::C444), Just(Chroma::Mono)],
        k1 in kind(), k2 in kind(), k3 in kind(), preset in 0usize..3,
        blur in prop_oneof![Just(Blur::Bicubic), Just(Blur::None), Just(Blur::Box)],
        variational in any::<bool>(), repeat in any::<bool>(),
    ) {
        let fmt = PixelFormat::new(chroma, depth).unwrap();
        let presets = [Preset::Fast, Preset::Balanced, Preset::Quality];
        let cfg = Config::new(2)
            .with_preset(presets[preset])
            .with_blur(blur)
            .with_tuning(Tuning {
                flow: variational.then_some(FlowChoice::Variational),
                ..Tuning::default()
            });
        // Identical consecutive frames, then a hard cut to other content.
        let a = frame(w, h, fmt, [k1, k2, k3], 0);
        let b = if repeat { Frame { meta: FrameMeta { index: 1, pts: Some(1) }, ..a.clone() } }
                else { frame(w, h, fmt, [k2, k3, k1], 1) };
        let c = frame(w, h, fmt, [k3, k1, k2], 2);
        check_engine(cfg, vec![a, b, c])?;
    }
}
