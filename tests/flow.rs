//! Flow solvers against known answers on real footage: a global sub-pixel
//! shift and a smooth non-rigid warp, rendered from the sample clip by the
//! bicubic camera model at shifted sample centres (so the truth is exact),
//! plus identical and constant frames.

mod common;

use flowsr::Plane;
use flowsr::flow::synth::{truth, view};
use flowsr::flow::{Flow, Solver, dis, variational};

/// The sample's first luma frame, 176x144, in [0, 1].
fn scene() -> Plane {
    let y4m = common::sample(1);
    let (y, _, _) = common::sample_planes(&y4m.frames[0]);
    Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32 / 255.0)
}

fn solvers() -> Vec<(&'static str, Solver)> {
    vec![
        (
            "variational",
            Solver::Variational(variational::Params::default()),
        ),
        ("dis", Solver::Dis(dis::Params::default())),
    ]
}

#[test]
fn global_subpixel_shift() {
    let hr = scene();
    let d = |_: f64, _: f64| (0.37, -0.61);
    each_solver(&hr, &d, "global shift", 0.05);
}

/// Runs every solver on a view of `hr` and its view moved by `d`, and
/// checks the mean end-point error against the known flow.
fn each_solver(hr: &Plane, d: &dyn Fn(f64, f64) -> (f64, f64), what: &str, max_epe: f64) {
    let a = view(hr, 2, &|_, _| (0.0, 0.0));
    let b = view(hr, 2, d);
    let t = truth(a.width(), a.height(), d);
    for (name, s) in solvers() {
        let f = s.estimate(&a, &b, None);
        let epe = f.mean_epe(&t, 8);
        println!("{name}: {what} EPE {epe:.4} px");
        assert!(f.is_finite(), "{name}");
        assert!(epe < max_epe, "{name}: {what} EPE {epe}");
    }
}

#[test]
fn smooth_nonrigid_warp() {
    let hr = scene();
    let (w, h) = (88.0, 72.0);
    let d = move |x: f64, y: f64| {
        (
            0.8 * (2.0 * std::f64::consts::PI * y / h).sin() + 0.3,
            0.6 * (2.0 * std::f64::consts::PI * x / w).cos() - 0.2,
        )
    };
    each_solver(&hr, &d, "non-rigid", 0.15);
}

#[test]
fn identical_and_constant_frames_give_zero_flow() {
    let a = view(&scene(), 2, &|_, _| (0.0, 0.0));
    let flat = Plane::filled(40, 30, 0.5);
    for (name, s) in solvers() {
        let f = s.estimate(&a, &a, None);
        assert!(f.is_finite(), "{name}");
        assert!(
            f.mean_epe(&Flow::zero(a.width(), a.height()), 0) < 1e-3,
            "{name}"
        );
        let g = s.estimate(&flat, &flat, None);
        assert!(g.is_finite(), "{name}: constant frames");
        assert!(g.mean_epe(&Flow::zero(40, 30), 0) < 1e-3, "{name}");
    }
}
