//! The real-time tier's kernels, one criterion bench each, on real frames
//! of the sample upscaled to 640x480 (LR) and their x2 HR grid, single
//! threaded so that the figures add up to a frame's CPU time: the DIS pair
//! at the preset's operating point, the flow confidence, the residuals,
//! the footprints, the merge (two neighbours and the dynamic prior; then
//! without the prior, and with the current frame's own samples only, to
//! split its cost), the restoration filter, and the Lanczos base.

mod common;

use common::real_luma;
use criterion::{Criterion, criterion_group, criterion_main};
use flowsr::flow::{self, consistency};
use flowsr::interp::{Grid, Method, resize_plane};
use flowsr::merge::regress::{self, Geometry, Merger, Prior, Source};
use flowsr::merge::restore::{Restore, inverse_taps};
use flowsr::merge::shape::Shapes;
use flowsr::observe::{Blur, psf};
use flowsr::presets::{self, Tuning};
use flowsr::{Plane, flow::Solver};
use std::hint::black_box;

const LR: (usize, usize) = (640, 480);

fn realtime(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let p = presets::realtime(2, Blur::Bicubic, &Tuning::default());
    let y: Vec<Plane> = (0..3).map(|k| real_luma(k, LR.0, LR.1)).collect();
    let u: Vec<Plane> = y.iter().map(|p| flow::unit(p, 255.0)).collect();
    let solver = Solver::Dis(p.flow);
    let mut g = c.benchmark_group("realtime_640x480_x2");
    g.sample_size(10);
    g.bench_function("dis_pair", |b| {
        b.iter(|| pool.install(|| solver.pair(black_box(&u[0]), &u[1])))
    });
    let (prev_cur, cur_prev) = solver.pair(&u[0], &u[1]);
    let (next_cur, cur_next) = solver.pair(&u[2], &u[1]);
    let conf =
        |f, b, x, y| consistency::confidence_photometric(f, b, x, y, p.fb_sigma, p.photo_sigma);
    g.bench_function("confidence", |b| {
        b.iter(|| pool.install(|| conf(black_box(&prev_cur), &cur_prev, &u[0], &u[1])))
    });
    let (c_prev, c_next) = (
        conf(&prev_cur, &cur_prev, &u[0], &u[1]),
        conf(&next_cur, &cur_next, &u[2], &u[1]),
    );
    let c_cur = conf(&cur_prev, &prev_cur, &u[1], &u[0]);
    let (hw, hh) = (LR.0 * 2, LR.1 * 2);
    let base = resize_plane(&y[1], 2, hw, hh, Method::Lanczos3, Grid::Centred);
    let geo = Geometry {
        scale: 2,
        grid: Grid::Centred,
    };
    let mut r_prev = Plane::new(LR.0, LR.1);
    g.bench_function("residuals", |b| {
        b.iter(|| {
            pool.install(|| {
                regress::residuals(black_box(&y[0]), &prev_cur, &base, geo, &mut r_prev)
            })
        })
    });
    let mut r_next = Plane::new(LR.0, LR.1);
    regress::residuals(&y[2], &next_cur, &base, geo, &mut r_next);
    g.bench_function("shapes", |b| {
        b.iter(|| pool.install(|| Shapes::of(black_box(&u[1]), &p.shape)))
    });
    let shapes = Shapes::of(&u[1], &p.shape);
    g.bench_function("base_lanczos", |b| {
        b.iter(|| {
            pool.install(|| {
                resize_plane(black_box(&y[1]), 2, hw, hh, Method::Lanczos3, Grid::Centred)
            })
        })
    });
    let sources = [
        Source {
            residual: &r_prev,
            weight: &c_prev,
            flow: &cur_prev,
        },
        Source {
            residual: &r_next,
            weight: &c_next,
            flow: &cur_next,
        },
    ];
    let prior = Prior {
        z: &base,
        flow: &cur_prev,
        confidence: &c_cur,
        // The dec model's weight (the bi model runs without the prior).
        weight: presets::realtime(2, Blur::None, &Tuning::default()).dynamic,
    };
    let mut z = Plane::new(hw, hh);
    let mut merger = Merger::default();
    g.bench_function("merge", |b| {
        b.iter(|| {
            pool.install(|| {
                merger.run(
                    black_box(&base),
                    &sources,
                    Some(&prior),
                    &shapes,
                    geo,
                    p.floor,
                    &mut z,
                )
            })
        })
    });
    g.bench_function("merge_no_prior", |b| {
        b.iter(|| {
            pool.install(|| {
                merger.run(
                    black_box(&base),
                    &sources,
                    None,
                    &shapes,
                    geo,
                    p.floor,
                    &mut z,
                )
            })
        })
    });
    g.bench_function("merge_own_only", |b| {
        b.iter(|| {
            pool.install(|| merger.run(black_box(&base), &[], None, &shapes, geo, p.floor, &mut z))
        })
    });
    let taps = inverse_taps(&psf(p.blur, 2), p.restore_radius, p.restore_k as f64);
    let mut restore = Restore::new(taps, p.dering);
    let mut out = Plane::default();
    g.bench_function("restore", |b| {
        b.iter(|| pool.install(|| restore.apply_into(black_box(&z), &mut out)))
    });
    g.finish();
}

criterion_group!(benches, realtime);
criterion_main!(benches);
