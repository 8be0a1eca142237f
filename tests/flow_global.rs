//! Frequency-domain registration and parametric global motion against
//! known answers on real footage: views of the sample frame through a
//! camera that shifts, turns or undergoes a projective warp, rendered by
//! the bicubic camera model of `flow::synth` so the truth is exact.

mod common;

use flowsr::Plane;
use flowsr::flow::global::{self, Model, Motion};
use flowsr::flow::synth::{truth, view};
use flowsr::flow::{Flow, dis, fourier};
use flowsr::ops::sample::warp_bicubic;
use nalgebra::Matrix3;

/// The sample's first luma frame, 176x144, in [0, 1].
fn scene() -> Plane {
    let y4m = common::sample(1);
    let (y, _, _) = common::sample_planes(&y4m.frames[0]);
    Plane::from_fn(176, 144, |x, yy| y[yy * 176 + x] as f32 / 255.0)
}

/// Scale of the synthetic camera (views of 88x72).
const S: usize = 2;

/// The displacement `d` for which `synth::view` shows the scene moved by
/// `m`: the view sees at `y` what the undisplaced one sees at `m^-1(y)`,
/// so `d(y) = y - m^-1(y)`, and the flow `w = d(x + w)` is `m(x) - x`.
fn displacement(m: &Motion) -> impl Fn(f64, f64) -> (f64, f64) {
    let inv = Matrix3::from_fn(|r, c| m.h[r][c])
        .try_inverse()
        .expect("an invertible motion");
    let inv = Motion {
        h: std::array::from_fn(|r| std::array::from_fn(|c| inv[(r, c)])),
    };
    move |x, y| {
        let (sx, sy) = inv.apply(x, y);
        (x - sx, y - sy)
    }
}

/// The undisplaced view, the view moved by `m`, and the exact flow.
fn views(hr: &Plane, m: &Motion) -> (Plane, Plane, Flow) {
    let d = displacement(m);
    let a = view(hr, S, &|_, _| (0.0, 0.0));
    let b = view(hr, S, &d);
    let t = truth(a.width(), a.height(), &d);
    (a, b, t)
}

/// A rotation by `deg` degrees about the centre of a `w` x `h` frame, then a shift.
fn rotation(deg: f64, shift: (f64, f64), w: usize, h: usize) -> Motion {
    fourier::Registration {
        angle: deg.to_radians(),
        shift,
    }
    .to_motion(w, h)
}

#[test]
fn synth_view_models_a_rotation() {
    let hr = scene();
    let (w, h) = (hr.width() / S, hr.height() / S);
    let m = rotation(2.0, (0.4, -0.3), w, h);
    let (a, b, t) = views(&hr, &m);
    // synth::truth solves w = d(x + w): exactly the motion's field.
    let d = t.max_diff(&m.to_flow(w, h));
    assert!(d < 1e-4, "truth vs motion: {d}");
    // And B warped back by it lays over A (away from the edges, where
    // the rotated view sees past the scene's border).
    let back = warp_bicubic(&b, &t.u, &t.v);
    let mad = |p: &Plane, q: &Plane| {
        let mut s = 0.0;
        let mut n = 0;
        for y in 8..h - 8 {
            for x in 8..w - 8 {
                s += (p.get(x, y) - q.get(x, y)).abs() as f64;
                n += 1;
            }
        }
        s / n as f64
    };
    let (warped, raw) = (mad(&back, &a), mad(&b, &a));
    println!("mean |A - B(x + w)| {warped:.4}, |A - B| {raw:.4}");
    assert!(warped < 0.2 * raw, "{warped} vs {raw}");
}

#[test]
fn fourier_subpixel_shifts() {
    let hr = scene();
    let (w, h) = (hr.width() / S, hr.height() / S);
    for shift in [(0.37, -0.61), (3.3, -2.2)] {
        let m = rotation(0.0, shift, w, h);
        let (a, b, t) = views(&hr, &m);
        let r = fourier::register(&a, &b, &fourier::Params::default());
        let (ex, ey) = (r.shift.0 - shift.0, r.shift.1 - shift.1);
        let epe = fourier::flow(&a, &b, &fourier::Params::default(), None).mean_epe(&t, 0);
        println!(
            "shift {shift:?}: got ({:.4}, {:.4}), angle {:.4} deg, EPE {epe:.4} px",
            r.shift.0,
            r.shift.1,
            r.angle.to_degrees()
        );
        assert!(ex.abs() < 0.1 && ey.abs() < 0.1, "{shift:?}: {r:?}");
        assert!(r.angle.to_degrees().abs() < 0.1, "{shift:?}: {r:?}");
    }
}

#[test]
fn fourier_rotation() {
    let hr = scene();
    let (w, h) = (hr.width() / S, hr.height() / S);
    for (deg, shift) in [(2.0, (0.0, 0.0)), (-2.0, (1.3, -0.8)), (5.0, (-2.5, 1.7))] {
        let m = rotation(deg, shift, w, h);
        let (a, b, t) = views(&hr, &m);
        let p = fourier::Params::default();
        let r = fourier::register(&a, &b, &p);
        let epe = fourier::flow(&a, &b, &p, None).mean_epe(&t, 0);
        println!(
            "rotation {deg} deg {shift:?}: got {:.4} deg ({:.4}, {:.4}), EPE {epe:.4} px",
            r.angle.to_degrees(),
            r.shift.0,
            r.shift.1
        );
        assert!((r.angle.to_degrees() - deg).abs() < 0.1, "{r:?}");
        assert!(
            (r.shift.0 - shift.0).abs() < 0.1 && (r.shift.1 - shift.1).abs() < 0.1,
            "{r:?}"
        );
    }
}

#[test]
fn global_similarity_recovers_a_rotation() {
    let hr = scene();
    let (w, h) = (hr.width() / S, hr.height() / S);
    let m = rotation(2.0, (0.6, 0.3), w, h);
    let (a, b, t) = views(&hr, &m);
    let p = global::Params {
        model: Model::Similarity,
        ..global::Params::default()
    };
    let f = global::flow(&a, &b, &p, None);
    // The field is an exact similarity: refitting it gives its motion.
    let g = global::fit(&f, Model::Similarity, None);
    let angle = g.h[1][0].atan2(g.h[0][0]).to_degrees();
    let dense = dis::flow(&a, &b, &p.dense, None);
    let raw = global::fit(&dense, Model::Similarity, None);
    println!(
        "similarity: {angle:.4} deg (all pixels: {:.4}), DIS EPE {:.4}, fitted EPE {:.4} px",
        raw.h[1][0].atan2(raw.h[0][0]).to_degrees(),
        dense.mean_epe(&t, 0),
        f.mean_epe(&t, 0)
    );
    assert!((angle - 2.0).abs() < 0.1, "{angle}");
    assert!(f.mean_epe(&t, 0) < 0.1);
}

#[test]
fn global_homography_recovers_a_projective_warp() {
    let hr = scene();
    let m = Motion {
        h: [
            [1.02, 0.01, -0.8],
            [-0.015, 0.99, 0.6],
            [2e-4, -1.5e-4, 1.0],
        ],
    };
    let (a, b, t) = views(&hr, &m);
    for model in [Model::Homography, Model::Affine] {
        let p = global::Params {
            model,
            ..global::Params::default()
        };
        let f = global::flow(&a, &b, &p, None);
        let epe = f.mean_epe(&t, 0);
        println!("{}: EPE {epe:.4} px", model.name());
        if model == Model::Homography {
            assert!(epe < 0.1, "{epe}");
        }
    }
    let dense = dis::flow(&a, &b, &dis::Params::default(), None);
    println!("DIS alone: EPE {:.4} px", dense.mean_epe(&t, 0));
}

#[test]
fn constant_frames_give_zero_motion() {
    let flat = Plane::filled(40, 30, 0.5);
    let zero = Flow::zero(40, 30);
    let f = fourier::flow(&flat, &flat, &fourier::Params::default(), None);
    assert!(f.is_finite() && f.mean_epe(&zero, 0) < 1e-9);
    for model in [
        Model::Translation,
        Model::Similarity,
        Model::Affine,
        Model::Homography,
    ] {
        let p = global::Params {
            model,
            ..global::Params::default()
        };
        let f = global::flow(&flat, &flat, &p, None);
        assert!(
            f.is_finite() && f.mean_epe(&zero, 0) < 1e-6,
            "{}",
            model.name()
        );
    }
}
