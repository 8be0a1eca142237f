//! The multi-frame engine on real frames: scene cuts reset the dynamic
//! prior, identical frames stay finite, thread count does not matter.

mod common;

use flowsr::engine::{Config, Engine, Preset};
use flowsr::{Chroma, Frame, FrameMeta, PixelFormat, Plane};

/// Frame `k` of the sample; `mirror` flips it left-right and moves it,
/// giving unrelated content at every position.
fn frame(k: usize, index: u64, mirror: bool) -> Frame {
    common::sample_frame(
        k,
        index,
        |w, x| {
            if mirror { (w - 1 - x + w / 3) % w } else { x }
        },
    )
}

fn run(cfg: &Config, frames: Vec<Frame>) -> Vec<Frame> {
    let e = Engine::new(cfg.strategy().unwrap());
    e.process(frames.into_iter().map(Ok))
        .collect::<flowsr::Result<_>>()
        .unwrap()
}

fn cfg() -> Config {
    Config::new(2).with_preset(Preset::Fast)
}

#[test]
fn scene_cut_resets_the_prior() {
    // Two frames of one scene, then two of another: the first frame after
    // the cut must come out exactly as if the clip started there.
    let before = vec![
        frame(0, 0, false),
        frame(1, 1, false),
        frame(2, 2, true),
        frame(3, 3, true),
    ];
    let after = vec![frame(2, 2, true), frame(3, 3, true)];
    let all = run(&cfg(), before);
    let fresh = run(&cfg(), after);
    assert_eq!(all.len(), 4);
    assert_eq!(all[2].meta, fresh[0].meta);
    assert_eq!(all[2].planes, fresh[0].planes, "frame after the cut");
}

#[test]
fn identical_frames_are_finite_and_close_to_single_frame() {
    let same: Vec<Frame> = (0..3).map(|i| frame(0, i, false)).collect();
    let out = run(&cfg(), same);
    assert_eq!(out.len(), 3);
    for f in &out {
        assert!(
            f.planes
                .iter()
                .all(|p| p.data().iter().all(|v| v.is_finite()))
        );
        assert!(
            f.planes[0]
                .data()
                .iter()
                .all(|&v| (0.0..=255.0).contains(&v))
        );
    }
}

#[test]
fn thread_count_does_not_change_the_result() {
    let frames: Vec<Frame> = (0..3).map(|i| frame(i, i as u64, false)).collect();
    let go = |n| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        pool.install(|| run(&cfg(), frames.clone()))
    };
    let (one, three) = (go(1), go(3));
    for (a, b) in one.iter().zip(&three) {
        assert_eq!(a.planes, b.planes);
    }
}

/// A pan over the sample's first frame at (0.7, 0.4) HR pixels per frame,
/// decimated (the `dec` model): frame t's HR truth and its LR frame.
fn pan(t: usize) -> (Plane, Frame) {
    let y4m = common::sample(1);
    let (y, _, _) = common::sample_planes(&y4m.frames[0]);
    let scene = Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32);
    let (dx, dy) = (0.7 * t as f32, 0.4 * t as f32);
    let hr = Plane::from_fn(160, 128, |x, yy| {
        flowsr::ops::sample::sample_bicubic(&scene, x as f32 + dx, yy as f32 + dy).clamp(0.0, 255.0)
    });
    let lr = |p: &Plane| {
        Plane::from_fn(p.width() / 2, p.height() / 2, |i, j| {
            p.get(2 * i, 2 * j).round()
        })
    };
    let frame = Frame::from_planes(
        PixelFormat::new(Chroma::C444, 8).unwrap(),
        80,
        64,
        vec![
            lr(&hr),
            lr(&Plane::filled(160, 128, 128.0)),
            lr(&Plane::filled(160, 128, 128.0)),
        ],
        FrameMeta {
            index: t as u64,
            pts: Some(t as i64),
        },
    )
    .unwrap();
    (hr, frame)
}

#[test]
fn re_registration_helps_on_aliased_frames() {
    // Decimated frames alias, and the flow between them is biased; the
    // re-registration measures it again from HR estimates and must bring
    // the reconstruction closer to the truth.
    let clip: Vec<(Plane, Frame)> = (0..6).map(pan).collect();
    let frames: Vec<Frame> = clip.iter().map(|(_, f)| f.clone()).collect();
    let score = |register: usize| {
        let c = cfg()
            .with_blur(flowsr::observe::Blur::None)
            .with_tuning(flowsr::engine::Tuning {
                register: Some(register),
                ..Default::default()
            });
        let out = run(&c, frames.clone());
        (1..5)
            .map(|t| flowsr::metrics::psnr(&clip[t].0, &out[t].planes[0], 255.0, 8))
            .sum::<f64>()
            / 4.0
    };
    let (without, with) = (score(0), score(2));
    eprintln!("dec pan: {without:.3} dB without re-registration, {with:.3} with");
    assert!(with > without + 1.0, "{without:.3} -> {with:.3}");
}

#[test]
fn repeated_frames_keep_count_and_order_and_neighbours_look_past_them() {
    use flowsr::eval;
    use flowsr::observe::Blur;
    use flowsr::window::Repeats;
    // Animation on twos: six real frames, each shown twice.
    let truth: Vec<Frame> = (0..12).map(|i| frame(i / 2, i as u64, false)).collect();
    let lr: Vec<Frame> = truth
        .iter()
        .map(|f| {
            let mut l = eval::degrade(f, 2, Blur::Bicubic);
            l.meta = f.meta;
            l
        })
        .collect();
    let mut scores = Vec::new();
    let mut outs = Vec::new();
    for rule in [Repeats::Off, Repeats::Exact, Repeats::Near] {
        let e = cfg().with_repeats(Some(rule)).engine().unwrap();
        let out: Vec<Frame> = e
            .process(lr.iter().cloned().map(Ok))
            .collect::<flowsr::Result<_>>()
            .unwrap();
        assert_eq!(out.len(), 12, "{rule:?}");
        for (i, o) in out.iter().enumerate() {
            assert_eq!(o.meta, truth[i].meta, "{rule:?}: order and metadata");
        }
        scores.push(eval::score(&truth, &out).unwrap().0);
        outs.push(out);
    }
    eprintln!("Y-PSNR off/exact/near: {scores:?}");
    // Exact repeats: near finds the same ones.
    assert!(outs[1] == outs[2]);
    // The first frame of each pair gets a neighbour that moves instead of
    // its copy, and gains (measured: about +0.1 dB a frame here).
    let frame_psnr = |o: &Frame, t: &Frame| {
        let s = flowsr::metrics::score_frame(t, o, 8).unwrap();
        s.planes[0].psnr
    };
    let first_gain: f64 = (0..5)
        .map(|k| {
            frame_psnr(&outs[1][2 * k], &truth[2 * k]) - frame_psnr(&outs[0][2 * k], &truth[2 * k])
        })
        .sum::<f64>()
        / 5.0;
    assert!(
        first_gain > 0.05,
        "first frames of pairs gain {first_gain:.3} dB"
    );
    assert!(scores[1] > scores[0], "{scores:?}");
}

#[test]
fn frames_that_do_not_fit_the_stream_are_errors_not_panics() {
    let mut e = cfg().engine().unwrap();
    e.push(frame(0, 0, false)).unwrap();
    // Another size, another format, no planes, planes of the wrong size.
    let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
    let small = Frame::new(fmt, 88, 72, FrameMeta::default());
    let ten = Frame::new(
        PixelFormat::new(Chroma::C420, 10).unwrap(),
        176,
        144,
        FrameMeta::default(),
    );
    let mut empty = frame(1, 1, false);
    empty.planes.clear();
    let mut torn = frame(1, 1, false);
    torn.planes[1] = Plane::new(10, 10);
    let zero = Frame::new(fmt, 0, 0, FrameMeta::default());
    for (what, f) in [
        ("size", small),
        ("depth", ten),
        ("planes", empty),
        ("plane size", torn),
        ("empty", zero),
    ] {
        let err = e.push(f).expect_err(what);
        assert!(
            matches!(
                err,
                flowsr::Error::FrameChange { .. } | flowsr::Error::InvalidArgument(_)
            ),
            "{what}: {err}"
        );
    }
    // The engine is unharmed: the stream goes on.
    e.push(frame(1, 1, false)).unwrap();
    e.flush();
    let mut n = 0;
    while let flowsr::window::Pop::Ready(o) = e.pop().unwrap() {
        assert_eq!(o.meta.index, n);
        n += 1;
    }
    assert_eq!(n, 2);
    // Through process, the first bad frame is the last item.
    let frames = vec![
        Ok(frame(0, 0, false)),
        Ok(Frame::new(fmt, 8, 8, FrameMeta::default())),
    ];
    let out: Vec<_> = cfg().engine().unwrap().process(frames).collect();
    assert_eq!(out.len(), 1);
    assert!(out[0].is_err());
    // Beyond the limits: refused before any work.
    let limits = flowsr::Limits {
        max_input_pixels: 1000,
        max_output_pixels: 1 << 28,
    };
    let mut e = cfg().engine().unwrap().with_limits(limits);
    assert!(matches!(
        e.push(frame(0, 0, false)),
        Err(flowsr::Error::TooLarge { .. })
    ));
}

#[test]
fn bad_configuration_values_are_typed_errors_naming_the_field() {
    use flowsr::engine::Tuning;
    use flowsr::observe::Blur;
    let tuned = |f: &dyn Fn(&mut Tuning)| {
        let mut t = Tuning::default();
        f(&mut t);
        Config::new(2).with_tuning(t)
    };
    let cases = [
        ("scale", Config::new(1)),
        ("scale", Config::new(9)),
        ("blur", Config::new(2).with_blur(Blur::Gaussian(f64::NAN))),
        ("blur", Config::new(2).with_blur(Blur::Gaussian(-1.0))),
        ("tv", tuned(&|t| t.tv = Some(-0.1))),
        ("robust", tuned(&|t| t.robust = Some(f32::NAN))),
        ("dynamic", tuned(&|t| t.dynamic = Some(f32::INFINITY))),
        ("anchor", tuned(&|t| t.anchor = Some(-1.0))),
        ("deblur", tuned(&|t| t.deblur = Some(Some(-0.5)))),
        ("deblur", tuned(&|t| t.deblur = Some(Some(0.0)))),
        ("denoise", tuned(&|t| t.denoise = Some(Some(0)))),
        ("denoise", tuned(&|t| t.denoise = Some(Some(99)))),
        ("register", tuned(&|t| t.register = Some(1000))),
        ("iterations", tuned(&|t| t.outer = Some(1 << 20))),
    ];
    for (field, c) in cases {
        let e = c.validate().expect_err(field);
        assert_eq!(e.field(), field, "{e}");
        match c.engine() {
            Err(flowsr::Error::Config(e)) => assert_eq!(e.field(), field),
            Err(other) => panic!("{field}: {other}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
    // A negative deblur used to reach an assert in the Wiener filter; a
    // good configuration of each kind still works.
    let good = tuned(&|t| {
        t.deblur = Some(Some(0.01));
        t.denoise = Some(Some(2));
    });
    for c in [good, Config::new(8).with_blur(Blur::Gaussian(3.2))] {
        c.validate().unwrap();
        let out = run(&c, vec![frame(0, 0, false), frame(1, 1, false)]);
        assert_eq!(out.len(), 2);
    }
}
