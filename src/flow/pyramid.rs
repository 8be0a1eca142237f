//! Image pyramids for the coarse-to-fine flow solvers: each level blurred
//! ([`gaussian_blur_into`]) and resized ([`resize_bilinear_into`]) from the previous
//! one, and the coarse-to-fine loop that runs over them ([`coarse_to_fine`]).
//! The plane operations themselves live in [`crate::ops`].

use super::Flow;
use crate::frame::Plane;
use crate::ops::blur::gaussian_blur_into;
use crate::ops::resample::resize_bilinear_into;

/// A pyramid, finest level first: each level is the previous one blurred
/// and resized by `ratio`, until a side would drop below `min_size`.
pub fn build(p: &Plane, ratio: f32, min_size: usize, max_levels: usize) -> Vec<Plane> {
    let mut levels = Vec::new();
    let shape = (ratio, min_size, max_levels);
    build_into(p, shape, &mut levels, &mut Buffers::default());
    levels
}

/// The buffers of [`build_into`]: the blur's taps and, per level (so
/// that each keeps its size from frame to frame), its planes.
#[derive(Default)]
pub struct Buffers {
    taps: Vec<f32>,
    blurs: Vec<(Plane, Plane)>,
}

/// [`build`] (`(ratio, min_size, max_levels)`) into `levels`, in the
/// buffers `b`: planes kept from frame to frame.
pub fn build_into(
    p: &Plane,
    (ratio, min_size, max_levels): (f32, usize, usize),
    levels: &mut Vec<Plane>,
    b: &mut Buffers,
) {
    let sigma = (1.0 / (ratio * ratio) - 1.0).sqrt() / 2.0;
    if levels.is_empty() {
        levels.push(Plane::default());
    }
    levels[0].reshape(p.width(), p.height());
    levels[0].data_mut().copy_from_slice(p.data());
    let mut n = 1;
    while n < max_levels {
        let last = &levels[n - 1];
        let w = (last.width() as f32 * ratio).round() as usize;
        let h = (last.height() as f32 * ratio).round() as usize;
        if w < min_size || h < min_size {
            break;
        }
        if b.blurs.len() < n {
            b.blurs.push(Default::default());
        }
        let (tmp, blurred) = &mut b.blurs[n - 1];
        gaussian_blur_into(last, sigma, &mut b.taps, tmp, blurred);
        if levels.len() == n {
            levels.push(Plane::default());
        }
        resize_bilinear_into(blurred, w, h, &mut levels[n]);
        n += 1;
    }
    levels.truncate(n);
}

/// The coarse-to-fine loop of the warping solvers: starts from `init`
/// (resized to the coarsest level) or zero, and at each level from the
/// coarsest to the finest resizes the flow to it and lets `level` refine
/// it with that level of `pa` and `pb` (pyramids of one shape).
pub fn coarse_to_fine(
    pa: &[Plane],
    pb: &[Plane],
    init: Option<&Flow>,
    mut level: impl FnMut(&Plane, &Plane, &mut Flow),
) -> Flow {
    let coarsest = pa.last().expect("a pyramid has a level");
    let mut w = match init {
        Some(f) => f.resized(coarsest.width(), coarsest.height()),
        None => Flow::zero(coarsest.width(), coarsest.height()),
    };
    for (la, lb) in pa.iter().zip(pb).rev() {
        if (w.width(), w.height()) != (la.width(), la.height()) {
            w = w.resized(la.width(), la.height());
        }
        level(la, lb, &mut w);
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_sizes() {
        let p = Plane::new(100, 60);
        let l = build(&p, 0.5, 8, 10);
        let sizes: Vec<_> = l.iter().map(|p| (p.width(), p.height())).collect();
        assert_eq!(sizes, vec![(100, 60), (50, 30), (25, 15), (13, 8)]);
    }
}
