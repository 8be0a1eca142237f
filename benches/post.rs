//! The post-steps at 1280x960 on a seeded pseudo-random plane: Wiener
//! deblurring (with and without building the plans) and median denoising.

mod common;

use common::seeded;
use criterion::{Criterion, criterion_group, criterion_main};
use flowsr::observe::Blur;
use flowsr::reconstruct::post::{DEFAULT_K, Wiener, median_denoise, psf, wiener_deblur};
use std::hint::black_box;

fn post(c: &mut Criterion) {
    let src = seeded(1280, 960, 0x5eed);
    let h = psf(Blur::Bicubic, 2);
    let mut g = c.benchmark_group("post_1280x960");
    g.bench_function("wiener_deblur", |b| {
        b.iter(|| wiener_deblur(black_box(&src), &h, DEFAULT_K))
    });
    let wiener = Wiener::new(1280, 960, &h, DEFAULT_K);
    g.bench_function("wiener_apply", |b| b.iter(|| wiener.apply(black_box(&src))));
    for r in [1, 2] {
        g.bench_function(format!("median_r{r}"), |b| {
            b.iter(|| median_denoise(black_box(&src), r))
        });
    }
    g.finish();
}

criterion_group!(benches, post);
criterion_main!(benches);
