//! Inputs shared by the benches (each bench uses some of them).
#![allow(dead_code)]

use flowsr::Plane;

/// A `w` x `h` plane of pseudo-random 8-bit codes (xorshift from `s`), the
/// same for every run.
pub fn seeded(w: usize, h: usize, mut s: u64) -> Plane {
    Plane::from_fn(w, h, |_, _| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % 256) as f32
    })
}

/// Frames `k` of the committed sample (176x144 carphone), luma upscaled by
/// Lanczos to `w` x `h`: real picture content at a bench's size.
pub fn real_luma(k: usize, w: usize, h: usize) -> Plane {
    use flowsr::interp::{Grid, Method, resize_plane};
    use flowsr::io::{Source, y4m::Y4mReader};
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/carphone_qcif_30f.y4m");
    let file = std::fs::File::open(path).expect("the committed sample");
    let mut r = Y4mReader::new(Box::new(file), flowsr::Limits::default()).unwrap();
    r.skip(k as u64).unwrap();
    let f = r.read_frame().unwrap().expect("a frame of the sample");
    let s = w.div_ceil(f.width).max(h.div_ceil(f.height));
    resize_plane(f.luma(), s, w, h, Method::Lanczos3, Grid::Centred)
}
