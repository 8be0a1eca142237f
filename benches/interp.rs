//! Each interpolator (NEDI too) at 640x360 -> 2x on a seeded pseudo-random plane, plus
//! the naive reference on a small plane for scale, and the learned filters
//! (the built-in x2 set) split into their hash and their dot products.

mod common;

use common::seeded;
use criterion::{Criterion, criterion_group, criterion_main};
use flowsr::interp::{
    Grid, Method, reference, resize_plane, upscale_frame, upscale_frame_in, upscale_frame_packed,
};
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
    let set = flowsr::learned::shipped::builtin(
        2,
        flowsr::observe::Blur::Bicubic,
        flowsr::learned::Stage::Interp,
    )
    .unwrap();
    let cheap = resize_plane(&src, 2, 1280, 720, Method::Bicubic, Grid::Centred);
    let mut g = c.benchmark_group("learned_640x360_x2");
    g.bench_function("hash", |b| {
        b.iter(|| set.layout.keys_of(black_box(&src), 1.0 / 255.0))
    });
    let keys = set.layout.keys_of(&src, 1.0 / 255.0);
    let mut out = flowsr::Plane::new(1280, 720);
    g.bench_function("filters", |b| {
        b.iter(|| set.apply_keys(black_box(&cheap), &keys, 640, 255.0, &mut out))
    });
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

/// A whole 4:2:0 frame at vtest's size through Lanczos x2, as `f32`
/// planes made in a frame given back (the library's `f32` path), and
/// straight to 8-bit codes made in codes given back (the `--interp
/// lanczos` path: the fixed-point passes of `ops::fixed`), on the global
/// pool.
fn frames(c: &mut Criterion) {
    let fmt = flowsr::PixelFormat::YUV420P8;
    let planes = fmt
        .plane_sizes(768, 576)
        .into_iter()
        .enumerate()
        .map(|(k, (w, h))| seeded(w, h, 0x5eed + k as u64))
        .collect();
    let meta = flowsr::FrameMeta::default();
    let frame = flowsr::Frame::from_planes(fmt, 768, 576, planes, meta).unwrap();
    let (m, g) = (Method::Lanczos3, Grid::Centred);
    let mut group = c.benchmark_group("frame_768x576_x2_lanczos");
    let mut spare = Some(upscale_frame(&frame, 2, m, g));
    group.bench_function("planes", |b| {
        b.iter(|| {
            let out = upscale_frame_in(black_box(&frame), 2, m, g, spare.take());
            spare = Some(out);
        })
    });
    let mut spare = Some(upscale_frame_packed(&frame, 2, m, g, None));
    group.bench_function("packed", |b| {
        b.iter(|| {
            let out = upscale_frame_packed(black_box(&frame), 2, m, g, spare.take());
            spare = Some(out);
        })
    });
    group.finish();
}

criterion_group!(benches, interpolators, frames);
criterion_main!(benches);
