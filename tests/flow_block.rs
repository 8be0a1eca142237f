//! Block-matching flow (`flow::block`) against known answers on real
//! footage: global sub-pixel shifts rendered from the sample clip by the
//! bicubic camera model (`flow::synth`), an exact integer shift of a real
//! crop, identical, constant and degenerate frames, both criteria, and
//! independence from the thread count.

mod common;

use flowsr::Plane;
use flowsr::flow::Flow;
use flowsr::flow::block::{Criterion, Params, Subpel, flow};
use flowsr::flow::synth::{truth, view};

/// The sample's first luma frame, 176x144, in [0, 1].
fn scene() -> Plane {
    let y4m = common::sample(1);
    let (y, _, _) = common::sample_planes(&y4m.frames[0]);
    Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32 / 255.0)
}

/// `w` x `h` of `p` from (x0, y0).
fn crop(p: &Plane, x0: usize, y0: usize, w: usize, h: usize) -> Plane {
    Plane::from_fn(w, h, |x, y| p.get(x0 + x, y0 + y))
}

/// The undisplaced x2 view of `hr`, its view moved by `d`, and the truth.
fn pair(hr: &Plane, d: &dyn Fn(f64, f64) -> (f64, f64)) -> (Plane, Plane, Flow) {
    let a = view(hr, 2, &|_, _| (0.0, 0.0));
    let b = view(hr, 2, d);
    let t = truth(a.width(), a.height(), d);
    (a, b, t)
}

fn epe(hr: &Plane, d: &dyn Fn(f64, f64) -> (f64, f64), p: &Params) -> f64 {
    let (a, b, t) = pair(hr, d);
    let f = flow(&a, &b, p, None);
    assert!(f.is_finite());
    f.mean_epe(&t, 8)
}

/// A displacement field, as `flow::synth` takes it.
type Displacement = dyn Fn(f64, f64) -> (f64, f64);

const SHIFTS: [(f64, f64); 2] = [(0.37, -0.61), (2.5, -1.25)];

#[test]
fn global_subpixel_shift() {
    let hr = scene();
    for (sx, sy) in SHIFTS {
        let d = move |_: f64, _: f64| (sx, sy);
        for subpel in [Subpel::None, Subpel::Half, Subpel::Quarter] {
            let p = Params {
                subpel,
                ..Params::default()
            };
            let e = epe(&hr, &d, &p);
            println!("shift ({sx}, {sy}) {subpel:?}: EPE {e:.4} px");
            // Half-pel vectors cannot be nearer than 0.25 px to
            // (2.5, -1.25): that shift gets the quantisation floor plus a
            // margin at half-pel, 0.25 at quarter-pel.
            let max = match (subpel, sy) {
                (Subpel::None, _) => 1.0,
                (Subpel::Half, -1.25) => 0.4,
                _ => 0.25,
            };
            assert!(e < max, "({sx}, {sy}) {subpel:?}: EPE {e}");
        }
    }
}

#[test]
fn sad_and_mse_both_work() {
    let hr = scene();
    for criterion in [Criterion::Sad, Criterion::Mse] {
        for (sx, sy) in SHIFTS {
            let d = move |_: f64, _: f64| (sx, sy);
            let p = Params {
                criterion,
                ..Params::default()
            };
            let e = epe(&hr, &d, &p);
            println!("{criterion:?} ({sx}, {sy}): EPE {e:.4} px");
            assert!(e < 0.25, "{criterion:?} ({sx}, {sy}): EPE {e}");
        }
    }
}

#[test]
fn integer_shift_of_a_real_crop_is_exact() {
    let s = scene();
    // A(x) = S(x + (24, 24)), B(x) = S(x + (21, 26)): A(x) = B(x + (3, -2)).
    let a = crop(&s, 24, 24, 128, 96);
    let b = crop(&s, 21, 26, 128, 96);
    for criterion in [Criterion::Sad, Criterion::Mse] {
        for subpel in [Subpel::None, Subpel::Half, Subpel::Quarter] {
            for smooth in [false, true] {
                let p = Params {
                    criterion,
                    subpel,
                    smooth,
                    ..Params::default()
                };
                let f = flow(&a, &b, &p, None);
                let what = format!("{criterion:?} {subpel:?} smooth {smooth}");
                // Away from the top and right edges, where the true match
                // reaches outside B (and a block further with smoothing).
                for y in 12..96 {
                    for x in 0..128 - 12 {
                        assert_eq!(
                            (f.u.get(x, y), f.v.get(x, y)),
                            (3.0, -2.0),
                            "{what}: ({x}, {y})"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn identical_and_constant_frames() {
    let a = view(&scene(), 2, &|_, _| (0.0, 0.0));
    let flat = Plane::filled(40, 30, 0.5);
    for criterion in [Criterion::Sad, Criterion::Mse] {
        for bicubic in [false, true] {
            let p = Params {
                criterion,
                bicubic,
                ..Params::default()
            };
            let f = flow(&a, &a, &p, None);
            assert_eq!(f, Flow::zero(a.width(), a.height()), "{criterion:?}");
            let g = flow(&flat, &flat, &p, None);
            assert!(g.is_finite());
            assert_eq!(g, Flow::zero(40, 30), "{criterion:?}: constant");
            // Textureless but different: finite, and within the search.
            let other = Plane::filled(40, 30, 0.25);
            let g = flow(&flat, &other, &p, None);
            assert!(g.is_finite());
            assert!(g.u.data().iter().chain(g.v.data()).all(|v| v.abs() <= 8.0));
        }
    }
}

/// The flow's bits, to compare runs exactly.
fn bits(f: &Flow) -> Vec<u32> {
    f.u.data()
        .iter()
        .chain(f.v.data())
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn thread_count_does_not_change_output() {
    let hr = scene();
    let d = |x: f64, y: f64| {
        (
            0.8 * (2.0 * std::f64::consts::PI * y / 72.0).sin() + 0.3,
            0.6 * (2.0 * std::f64::consts::PI * x / 88.0).cos() - 0.2,
        )
    };
    let (a, b, _) = pair(&hr, &d);
    let init = Flow::constant(a.width(), a.height(), 0.4, -0.3);
    for criterion in [Criterion::Sad, Criterion::Mse] {
        let p = Params {
            criterion,
            ..Params::default()
        };
        let run = |threads: usize, init: Option<&Flow>| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| flow(&a, &b, &p, init))
        };
        for init in [None, Some(&init)] {
            assert_eq!(bits(&run(1, init)), bits(&run(2, init)), "{criterion:?}");
        }
    }
}

#[test]
fn degenerate_sizes_do_not_panic() {
    let s = scene();
    for &(w, h) in &[
        (0, 0),
        (0, 5),
        (1, 1),
        (1, 9),
        (9, 1),
        (5, 3),
        (7, 7),
        (8, 8),
        (9, 17),
    ] {
        let a = crop(&s, 40, 40, w, h);
        let b = crop(&s, 41, 39, w, h);
        for smooth in [false, true] {
            for block in [0, 1, 8, 32] {
                let p = Params {
                    smooth,
                    block,
                    ..Params::default()
                };
                let f = flow(&a, &b, &p, None);
                assert_eq!((f.width(), f.height()), (w, h));
                assert!(f.is_finite());
                let init = Flow::constant(3, 2, 100.0, f32::NAN);
                let g = flow(&a, &b, &p, Some(&init));
                assert_eq!((g.width(), g.height()), (w, h));
                assert!(g.is_finite());
            }
        }
    }
    // A range of 0 is the zero search.
    let a = crop(&s, 10, 10, 30, 20);
    let p = Params {
        range: 0,
        subpel: Subpel::None,
        ..Params::default()
    };
    assert_eq!(flow(&a, &a, &p, None), Flow::zero(30, 20));
}

/// The figures behind the defaults (run with `--release -- --ignored
/// --nocapture`): mean EPE (border 8) of each variant on the two global
/// shifts and the smooth non-rigid warp of tests/flow.rs.
#[test]
#[ignore]
fn measure_defaults() {
    let hr = scene();
    let nonrigid = |x: f64, y: f64| {
        (
            0.8 * (2.0 * std::f64::consts::PI * y / 72.0).sin() + 0.3,
            0.6 * (2.0 * std::f64::consts::PI * x / 88.0).cos() - 0.2,
        )
    };
    let s0 = |_: f64, _: f64| SHIFTS[0];
    let s1 = |_: f64, _: f64| SHIFTS[1];
    let cases: [&Displacement; 3] = [&s0, &s1, &nonrigid];
    // Where the blocks go wrong: the block vectors of the first shift.
    let (a, b, _) = pair(&hr, &s0);
    let raw = Params {
        smooth: false,
        subpel: Subpel::Half,
        ..Params::default()
    };
    let f = flow(&a, &b, &raw, None);
    for y in (3..a.height()).step_by(8) {
        let row: Vec<String> = (3..a.width())
            .step_by(8)
            .map(|x| format!("{:5.1},{:5.1}", f.u.get(x, y), f.v.get(x, y)))
            .collect();
        println!("{}", row.join(" "));
    }
    println!("block crit subpel smooth median | shift0 shift1 nonrigid");
    for block in [8, 12, 16] {
        for criterion in [Criterion::Sad, Criterion::Mse] {
            for subpel in [Subpel::Half, Subpel::Quarter] {
                for smooth in [false, true] {
                    {
                        for median in [false, true] {
                            let p = Params {
                                block,
                                criterion,
                                subpel,
                                smooth,
                                median,
                                ..Params::default()
                            };
                            let e: Vec<String> = cases
                                .iter()
                                .map(|d| format!("{:.4}", epe(&hr, *d, &p)))
                                .collect();
                            println!(
                                "{block} {criterion:?} {subpel:?} {smooth} {median} | {}",
                                e.join(" ")
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Milliseconds per frame pair at 176x144 and 640x480 (run with
/// `--release -- --ignored --nocapture`).
#[test]
#[ignore]
fn timing() {
    let s = scene();
    let big = flowsr::ops::resample::resize_bilinear(&s, 1280, 960);
    for (name, hr) in [("176x144", &s), ("640x480", &big)] {
        let d = |_: f64, _: f64| (1.3, -0.7);
        let (a, b) = if hr.width() == 176 {
            (view(hr, 1, &|_, _| (0.0, 0.0)), view(hr, 1, &d))
        } else {
            (view(hr, 2, &|_, _| (0.0, 0.0)), view(hr, 2, &d))
        };
        for subpel in [Subpel::None, Subpel::Half, Subpel::Quarter] {
            for criterion in [Criterion::Sad, Criterion::Mse] {
                let p = Params {
                    subpel,
                    criterion,
                    ..Params::default()
                };
                let _ = flow(&a, &b, &p, None);
                let n = if hr.width() == 176 { 50 } else { 10 };
                let t = std::time::Instant::now();
                for _ in 0..n {
                    std::hint::black_box(flow(&a, &b, &p, None));
                }
                let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
                println!(
                    "{name} {}x{} {subpel:?} {criterion:?}: {ms:.2} ms",
                    a.width(),
                    a.height()
                );
            }
        }
    }
}
