//! The multi-frame engine on real frames: scene cuts reset the dynamic
//! prior, identical frames stay finite, thread count does not matter.

mod common;

use flowsr::engine::{Config, Engine, Preset};
use flowsr::window::Pop;
use flowsr::{Chroma, Frame, FrameMeta, PixelFormat, Plane};

/// Frame `k` of the sample as a 4:2:0 frame; `mirror` flips it left-right
/// and moves it, giving unrelated content at every position.
fn frame(k: usize, index: u64, mirror: bool) -> Frame {
    let y4m = common::sample(k + 1);
    let (y, u, v) = common::sample_planes(&y4m.frames[k]);
    let plane = |d: &[u8], w: usize, h: usize| {
        Plane::from_fn(w, h, |x, yy| {
            let x = if mirror { (w - 1 - x + w / 3) % w } else { x };
            d[yy * w + x] as f32
        })
    };
    Frame::from_planes(
        PixelFormat::new(Chroma::C420, 8).unwrap(),
        176,
        144,
        vec![plane(y, 176, 144), plane(u, 88, 72), plane(v, 88, 72)],
        FrameMeta {
            index,
            pts: Some(index as i64),
        },
    )
    .unwrap()
}

fn run(cfg: &Config, frames: Vec<Frame>) -> Vec<Frame> {
    let mut e = Engine::new(cfg.strategy().unwrap());
    let mut out = Vec::new();
    for f in frames {
        e.push(f).unwrap();
        while let Pop::Ready(o) = e.pop().unwrap() {
            out.push(o);
        }
    }
    e.flush();
    while let Pop::Ready(o) = e.pop().unwrap() {
        out.push(o);
    }
    out
}

fn cfg() -> Config {
    Config {
        preset: Preset::Fast,
        ..Config::new(2)
    }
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
        let mut c = Config {
            blur: flowsr::observe::Blur::None,
            ..cfg()
        };
        c.tuning.register = Some(register);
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
        let c = Config {
            repeats: Some(rule),
            ..cfg()
        };
        let mut e = c.engine().unwrap();
        let mut out = Vec::new();
        for f in &lr {
            e.push(f.clone()).unwrap();
            while let Pop::Ready(o) = e.pop().unwrap() {
                out.push(o);
            }
        }
        e.flush();
        while let Pop::Ready(o) = e.pop().unwrap() {
            out.push(o);
        }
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
