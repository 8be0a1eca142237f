//! Inputs shared by the benches.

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
