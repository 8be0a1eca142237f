//! The hot kernels of the multi-frame path, one criterion bench each, on
//! real frames of the sample upscaled to 640x480 (LR) and their x2 HR grid:
//! DIS (whole, and stopped one level early), the variational solver, the
//! rest of the toolbox's estimators (block matching, Lucas-Kanade,
//! Horn-Schunck, Fourier registration, a global homography fitted to DIS
//! flow, and the fit alone), the
//! warp and its adjoint, the observation model and its adjoint, the TV
//! weights and operator, one CG solve step, fusion, and Y4M reading and
//! writing of a 1280x960 frame.

mod common;

use common::real_luma;
use criterion::{Criterion, criterion_group, criterion_main};
use flowsr::Plane;
use flowsr::flow::{self, Flow, Solver, block, dis, fourier, global, hs, lk, variational};
use flowsr::observe::{Blur, Observation};
use flowsr::ops::sample::warp_bicubic;
use flowsr::reconstruct::solver::{self, Observed, Problem, Settings};
use flowsr::reconstruct::{Fusion, fusion};
use flowsr::warp::WarpOp;
use std::hint::black_box;

const LR: (usize, usize) = (640, 480);
const HR: (usize, usize) = (1280, 960);

fn flows(c: &mut Criterion) {
    let a = flow::unit(&real_luma(0, LR.0, LR.1), 255.0);
    let b = flow::unit(&real_luma(1, LR.0, LR.1), 255.0);
    let mut g = c.benchmark_group("flow_640x480");
    g.sample_size(10);
    let p = dis::Params::default();
    g.bench_function("dis", |x| x.iter(|| dis::flow(black_box(&a), &b, &p, None)));
    let coarse = dis::Params { finest: 1, ..p };
    g.bench_function("dis_to_level_1", |x| {
        x.iter(|| dis::flow(black_box(&a), &b, &coarse, None))
    });
    // Every estimator of the toolbox at its defaults, through `Solver`.
    for (name, solver) in [
        (
            "variational",
            Solver::Variational(variational::Params::default()),
        ),
        ("block", Solver::Block(block::Params::default())),
        ("lk", Solver::Lk(lk::Params::default())),
        ("hs", Solver::Hs(hs::Params::default())),
        ("fourier", Solver::Fourier(fourier::Params::default())),
        (
            "global_homography",
            Solver::Global(global::Params::default()),
        ),
    ] {
        g.bench_function(name, |x| {
            x.iter(|| solver.estimate(black_box(&a), &b, None))
        });
    }
    let dense = dis::flow(&a, &b, &p, None);
    // DIS's variational refinement of one full-size level, as `fast` runs
    // it after each level's densification.
    let vp = variational::Params {
        outer: p.refine_outer,
        sor: p.refine_sor,
        alpha: p.refine_alpha,
        gamma: p.refine_gamma,
        median: p.refine_median,
        ..variational::Params::default()
    };
    g.bench_function("variational_refine_level", |x| {
        x.iter_batched_ref(
            || dense.clone(),
            |w| variational::refine(black_box(&a), &b, w, &vp),
            criterion::BatchSize::LargeInput,
        )
    });
    // The refinement's warp of the second image by the current flow.
    g.bench_function("warp_bicubic", |x| {
        x.iter(|| warp_bicubic(black_box(&b), &dense.u, &dense.v))
    });
    g.bench_function("global_fit_homography", |x| {
        x.iter(|| global::fit(black_box(&dense), global::Model::Homography, None))
    });
    g.finish();
}

/// A smooth, real-looking HR flow of about a pixel.
fn hr_flow() -> Flow {
    Flow {
        u: Plane::from_fn(HR.0, HR.1, |x, y| 0.7 + 0.3 * ((x + y) as f32 * 0.01).sin()),
        v: Plane::from_fn(HR.0, HR.1, |x, _| -0.4 + 0.2 * (x as f32 * 0.013).cos()),
    }
}

fn operators(c: &mut Criterion) {
    let x = real_luma(0, HR.0, HR.1);
    let f = hr_flow();
    let warp = WarpOp::new(&f, HR.0, HR.1);
    let obs = Observation::new(HR.0, HR.1, 2, Blur::Bicubic);
    let lr = obs.degrade(&x);
    let mut g = c.benchmark_group("operators_1280x960");
    g.bench_function("warp_new", |b| {
        b.iter(|| WarpOp::new(black_box(&f), HR.0, HR.1))
    });
    g.bench_function("warp_apply", |b| b.iter(|| warp.apply(black_box(&x))));
    g.bench_function("warp_adjoint", |b| b.iter(|| warp.adjoint(black_box(&x))));
    g.bench_function("observe_degrade", |b| b.iter(|| obs.degrade(black_box(&x))));
    // The solver's forward for a neighbour: warp and degrade, stored
    // separately and fused (rows of the warp fed to the degrade).
    let mut out = Plane::new(LR.0, LR.1);
    g.bench_function("warp_then_degrade", |b| {
        b.iter(|| obs.degrade_into(&warp.apply(black_box(&x)), &mut out))
    });
    g.bench_function("degrade_warped", |b| {
        b.iter(|| obs.degrade_warped_into(&warp, black_box(&x), &mut out))
    });
    g.bench_function("observe_adjoint", |b| {
        b.iter(|| obs.adjoint(black_box(&lr)))
    });
    let wt = solver::tv_weights(&x, 0.5, 1.0);
    g.bench_function("tv_weights", |b| {
        b.iter(|| solver::tv_weights(black_box(&x), 0.5, 1.0))
    });
    g.bench_function("tv_apply", |b| {
        b.iter(|| solver::tv_apply(black_box(&x), &wt))
    });
    let ones = Plane::filled(HR.0, HR.1, 1.0);
    let others = vec![(warp.apply(&x), ones.clone()), (x.clone(), ones)];
    g.bench_function("fusion_robust", |b| {
        b.iter(|| fusion::fuse(black_box(&x), &others, Fusion::Robust, 255.0, 8.0))
    });
    g.finish();
}

fn solve(c: &mut Criterion) {
    let truth = real_luma(0, HR.0, HR.1);
    let obs = Observation::new(HR.0, HR.1, 2, Blur::Bicubic);
    let y0 = obs.degrade(&truth);
    let warp = WarpOp::new(&hr_flow(), HR.0, HR.1);
    let y1 = obs.degrade(&warp.apply(&truth));
    let x0 = Plane::filled(HR.0, HR.1, 128.0);
    let problem = Problem {
        obs: &obs,
        frames: vec![
            Observed {
                y: &y0,
                warp: None,
                confidence: Plane::filled(LR.0, LR.1, 1.0),
            },
            Observed {
                y: &y1,
                warp: Some(&warp),
                confidence: Plane::filled(LR.0, LR.1, 1.0),
            },
        ],
        priors: Vec::new(),
        sampled: Vec::new(),
    };
    let one_step = Settings {
        outer: 1,
        cg: 1,
        tv: 0.5,
        tv_eps: 1.0,
        robust: 6.0,
        commute: false,
    };
    let mut g = c.benchmark_group("solver_1280x960");
    g.sample_size(10);
    g.bench_function("one_cg_step_two_frames", |b| {
        b.iter(|| problem.solve(black_box(x0.clone()), &one_step))
    });
    // The reduction of every CG step (twice a step).
    g.bench_function("dot", |b| {
        b.iter(|| solver::dot(black_box(x0.data()), x0.data()))
    });
    g.finish();
}

fn y4m(c: &mut Criterion) {
    use flowsr::io::y4m::{Y4mReader, Y4mWriter};
    use flowsr::io::{Sink, Source, StreamInfo};
    use flowsr::{Frame, FrameMeta, PixelFormat};
    let fmt = PixelFormat::YUV420P8;
    let luma = real_luma(0, HR.0, HR.1);
    let mut frame = Frame::new(fmt, HR.0, HR.1, FrameMeta::default());
    frame.planes[0] = luma;
    let info = StreamInfo::new(HR.0, HR.1, fmt);
    // The frame as Y4M bytes, packed as the writer packs them.
    let mut bytes = format!("YUV4MPEG2 W{} H{}\nFRAME\n", HR.0, HR.1).into_bytes();
    for p in &frame.planes {
        flowsr::io::y4m::pack_plane(p, fmt, &mut bytes);
    }
    let mut g = c.benchmark_group("y4m_1280x960");
    g.bench_function("read_frame", |b| {
        b.iter(|| {
            let cursor = std::io::Cursor::new(bytes.clone());
            let mut r = Y4mReader::new(Box::new(cursor), flowsr::Limits::default()).unwrap();
            r.read_frame().unwrap().unwrap()
        })
    });
    g.bench_function("write_frame", |b| {
        let mut w = Y4mWriter::new(Box::new(std::io::sink()), &info, "bench".into()).unwrap();
        b.iter(|| w.write_frame(black_box(&frame)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, flows, operators, solve, y4m);
criterion_main!(benches);
