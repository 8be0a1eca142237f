//! Dense Lucas-Kanade and Horn-Schunck against known answers on real
//! footage (views of the sample's first frame by the bicubic camera model,
//! as in tests/flow.rs): global sub-pixel and multi-pixel shifts, a smooth
//! non-rigid warp, identical and constant frames, and independence of the
//! thread count.

mod common;

use flowsr::Plane;
use flowsr::flow::synth::{truth, view};
use flowsr::flow::{Flow, hs, lk};

/// The sample's first luma frame, 176x144, in [0, 1].
fn scene() -> Plane {
    let y4m = common::sample(1);
    let (y, _, _) = common::sample_planes(&y4m.frames[0]);
    Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32 / 255.0)
}

type Solve = fn(&Plane, &Plane) -> Flow;

fn solvers() -> [(&'static str, Solve); 2] {
    [
        ("lk", |a, b| lk::flow(a, b, &lk::Params::default(), None)),
        ("hs", |a, b| hs::flow(a, b, &hs::Params::default(), None)),
    ]
}

/// Mean end-point error (border 8) of each solver on a view of `hr` and
/// its view moved by `d`, checked against `max_epe[solver]`.
fn each_solver(d: &dyn Fn(f64, f64) -> (f64, f64), what: &str, max_epe: [f64; 2]) {
    let hr = scene();
    let a = view(&hr, 2, &|_, _| (0.0, 0.0));
    let b = view(&hr, 2, d);
    let t = truth(a.width(), a.height(), d);
    for ((name, solve), max) in solvers().into_iter().zip(max_epe) {
        let f = solve(&a, &b);
        let epe = f.mean_epe(&t, 8);
        println!("{name}: {what} EPE {epe:.4} px");
        assert!(f.is_finite(), "{name}");
        assert!(epe < max, "{name}: {what} EPE {epe}");
    }
}

// Mean EPE (border 8) with the defaults, on the 88x72 views: LK 0.069,
// HS 0.060 px (DIS default 0.043).
#[test]
fn lkhs_global_subpixel_shift() {
    each_solver(&|_, _| (0.37, -0.61), "shift (0.37, -0.61)", [0.1, 0.1]);
}

// LK 0.069, HS 0.061 px (DIS default 0.038).
#[test]
fn lkhs_global_large_shift() {
    each_solver(&|_, _| (2.6, -1.9), "shift (2.6, -1.9)", [0.1, 0.1]);
}

// LK 0.142, HS 0.069 px (DIS default 0.102): LK's 13x13 window averages
// over the varying flow.
#[test]
fn lkhs_smooth_nonrigid_warp() {
    let (w, h) = (88.0, 72.0);
    let d = move |x: f64, y: f64| {
        (
            0.8 * (2.0 * std::f64::consts::PI * y / h).sin() + 0.3,
            0.6 * (2.0 * std::f64::consts::PI * x / w).cos() - 0.2,
        )
    };
    each_solver(&d, "non-rigid", [0.16, 0.08]);
}

#[test]
fn lkhs_identical_and_constant_frames_give_zero_flow() {
    let a = view(&scene(), 2, &|_, _| (0.0, 0.0));
    let flat = Plane::filled(40, 30, 0.5);
    for (name, solve) in solvers() {
        let f = solve(&a, &a);
        assert!(f.is_finite(), "{name}");
        let e = f.mean_epe(&Flow::zero(a.width(), a.height()), 0);
        assert!(e < 1e-3, "{name}: {e}");
        let g = solve(&flat, &flat);
        assert_eq!(g, Flow::zero(40, 30), "{name}: constant frames");
    }
}

#[test]
fn lkhs_thread_count_does_not_change_the_flow() {
    let hr = scene();
    let d = |x: f64, y: f64| (0.9 + 0.01 * x, -0.4 + 0.008 * y);
    let a = view(&hr, 2, &|_, _| (0.0, 0.0));
    let b = view(&hr, 2, &d);
    for (name, solve) in solvers() {
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| solve(&a, &b))
        };
        assert_eq!(run(1), run(2), "{name}");
    }
}
