//! Each interpolator (NEDI too) at 640x360 -> 2x on a seeded pseudo-random plane, plus
//! the naive reference on a small plane for scale.

mod common;

use common::seeded;
use criterion::{Criterion, criterion_group, criterion_main};
use flowsr::interp::{Grid, Method, reference, resize_plane};
use std::hint::black_box;

fn interpolators(c: &mut Criterion) {
    let src = seeded(640, 360, 0x5eed);
    let mut g = c.benchmark_group("interp_640x360_x2");
    for m in Method::ALL.into_iter().chain([Method::Nedi]) {
        g.bench_function(m.name(), |b| {
            b.iter(|| resize_plane(black_box(&src), 2, 1280, 720, m, Grid::Centred))
        });
    }
    g.finish();
    let small = seeded(64, 36, 7);
    c.bench_function("reference_lanczos_64x36_x2", |b| {
        b.iter(|| {
            reference::resize(
                black_box(&small),
                2.0,
                128,
                72,
                Method::Lanczos3,
                Grid::Centred,
            )
        })
    });
}

criterion_group!(benches, interpolators);
criterion_main!(benches);
