//! The fast separable interpolators against the naive per-pixel reference,
//! on sizes from 1x1 to odd ones, and parallel against serial.

use flowsr::Plane;
use flowsr::interp::{Grid, Method, reference, resize_plane};
use proptest::prelude::*;

/// A deterministic plane with real structure (edges, texture) and extremes.
fn pattern(w: usize, h: usize, seed: u64) -> Plane {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    Plane::from_fn(w, h, |x, y| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let noise = (s >> 56) as f32;
        if (x / 3 + y / 2) % 2 == 0 {
            noise
        } else {
            255.0 - noise / 4.0
        }
    })
}

/// Largest absolute sample difference.
fn max_diff(a: &Plane, b: &Plane) -> f32 {
    a.data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

fn assert_matches_reference(src: &Plane, scale: usize, method: Method) {
    for grid in [Grid::Centred, Grid::Dec] {
        assert_matches_reference_on(src, scale, method, grid);
    }
}

fn assert_matches_reference_on(src: &Plane, scale: usize, method: Method, grid: Grid) {
    let (ow, oh) = (src.width() * scale, src.height() * scale);
    let fast = resize_plane(src, scale, ow, oh, method, grid);
    let slow = reference::resize(src, scale as f64, ow, oh, method, grid);
    assert_eq!((fast.width(), fast.height()), (ow, oh));
    let worst = max_diff(&fast, &slow);
    // f32 accumulation of up to 36 products of values <= 255.
    assert!(
        worst < 2e-3,
        "{method:?} {grid:?} x{scale} on {}x{}: max diff {worst}",
        src.width(),
        src.height()
    );
}

#[test]
fn fixed_sizes_match_reference() {
    for (w, h) in [(1, 1), (2, 1), (1, 3), (5, 4), (65, 127), (17, 9)] {
        let p = pattern(w, h, (w * 131 + h) as u64);
        for m in Method::ALL {
            for s in [2, 3, 4, 8] {
                assert_matches_reference(&p, s, m);
            }
        }
    }
}

#[test]
fn nearest_is_exact_replication() {
    let p = pattern(7, 5, 3);
    let o = resize_plane(&p, 3, 21, 15, Method::Nearest, Grid::Centred);
    for y in 0..15 {
        for x in 0..21 {
            assert_eq!(o.get(x, y), p.get(x / 3, y / 3));
        }
    }
}

#[test]
fn odd_chroma_target_size() {
    // 4:2:0 chroma of a 175-wide frame at x3: 88 samples -> ceil(525/2) = 263.
    let p = pattern(88, 72, 9);
    let fast = resize_plane(&p, 3, 263, 215, Method::Lanczos3, Grid::Centred);
    let slow = reference::resize(&p, 3.0, 263, 215, Method::Lanczos3, Grid::Centred);
    let worst = max_diff(&fast, &slow);
    assert!(worst < 2e-3, "{worst}");
}

#[test]
fn parallel_equals_serial() {
    let p = pattern(97, 61, 5);
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            Method::ALL
                .iter()
                .map(|&m| resize_plane(&p, 2, 194, 122, m, Grid::Centred))
                .collect::<Vec<_>>()
        })
    };
    let serial = run(1);
    let parallel = run(4);
    for (a, b) in serial.iter().zip(&parallel) {
        assert_eq!(
            a.data(),
            b.data(),
            "bit-identical output for 1 and 4 threads"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn random_sizes_match_reference(
        w in 1usize..=65, h in 1usize..=127, seed in any::<u64>(),
        scale in 2usize..=8, m in 0usize..4,
    ) {
        // Keep the naive reference affordable: shrink the big cases at big scales.
        let (w, h) = if scale > 4 { (w.min(20), h.min(20)) } else { (w, h) };
        assert_matches_reference(&pattern(w, h, seed), scale, Method::ALL[m]);
    }
}
