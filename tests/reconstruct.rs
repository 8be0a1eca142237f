//! Reconstruction with known motion on a real frame: four decimated
//! observations at HR shifts (0,0), (1,0), (0,1), (1,1) hold every HR pixel
//! once, so the reconstruction must return the frame; with the assumed
//! shifts wrong by a quarter pixel the robust weighting must still beat
//! single-frame interpolation.

mod common;

use flowsr::Plane;
use flowsr::flow::Flow;
use flowsr::interp::{Grid, Method, resize_plane};
use flowsr::metrics::psnr;
use flowsr::observe::{Blur, Observation};
use flowsr::reconstruct::solver::{Observed, Problem, Settings};
use flowsr::warp::WarpOp;

use common::{decimated as observe, sample_luma as truth};

const SHIFTS: [(usize, usize); 4] = [(0, 0), (1, 0), (0, 1), (1, 1)];

fn solve(assumed: [(f32, f32); 4], settings: Settings) -> Plane {
    let x = truth();
    let obs = Observation::new(176, 144, 2, Blur::None);
    let ys: Vec<Plane> = SHIFTS.iter().map(|&(dx, dy)| observe(&x, dx, dy)).collect();
    let warps: Vec<WarpOp> = assumed
        .iter()
        .map(|&(u, v)| WarpOp::new(&Flow::constant(176, 144, u, v), 176, 144))
        .collect();
    let frames = ys
        .iter()
        .zip(&warps)
        .map(|(y, w)| Observed {
            y,
            warp: Some(w),
            confidence: Plane::filled(88, 72, 1.0),
        })
        .collect();
    let problem = Problem {
        obs: &obs,
        frames,
        priors: Vec::new(),
        sampled: Vec::new(),
    };
    let x0 = resize_plane(&ys[0], 2, 176, 144, Method::Bicubic, Grid::Dec);
    problem.solve(x0, &settings)
}

#[test]
fn exact_shifts_reconstruct_the_frame() {
    let exact = SHIFTS.map(|(dx, dy)| (dx as f32, dy as f32));
    let s = Settings {
        outer: 1,
        cg: 10,
        tv: 0.0,
        tv_eps: 1.0,
        robust: 0.0,
        commute: false,
    };
    let x = solve(exact, s);
    let db = psnr(&truth(), &x, 255.0, 2);
    println!("exact shifts: {db:.2} dB");
    assert!(db >= 40.0, "{db}");
}

#[test]
fn perturbed_shifts_still_beat_one_frame() {
    let t = truth();
    let perturbed = [(0.25, -0.25), (1.25, 0.0), (0.0, 0.75), (0.75, 1.25)];
    let s = Settings {
        outer: 4,
        cg: 8,
        tv: 0.5,
        tv_eps: 1.0,
        robust: 6.0,
        commute: false,
    };
    let x = solve(perturbed, s);
    let multi = psnr(&t, &x, 255.0, 8);
    let single = resize_plane(&observe(&t, 0, 0), 2, 176, 144, Method::Lanczos3, Grid::Dec);
    let one = psnr(&t, &single, 255.0, 8);
    // Without the robust weights the misregistered frames pull harder.
    let plain = psnr(
        &t,
        &solve(perturbed, Settings { robust: 0.0, ..s }),
        255.0,
        8,
    );
    println!("perturbed: {multi:.2} dB (plain LS {plain:.2}), one frame Lanczos {one:.2} dB");
    assert!(multi > one, "{multi} vs {one}");
    assert!(multi >= plain, "robust weighting helps: {multi} vs {plain}");
}
