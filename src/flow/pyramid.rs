//! Image pyramids for the coarse-to-fine flow solvers: each level blurred
//! ([`gaussian_blur`]) and resized ([`resize_bilinear`]) from the previous
//! one. The plane operations themselves live in [`crate::ops`].

use crate::frame::Plane;
use crate::ops::blur::gaussian_blur;
use crate::ops::resample::resize_bilinear;

/// A pyramid, finest level first: each level is the previous one blurred
/// and resized by `ratio`, until a side would drop below `min_size`.
pub fn build(p: &Plane, ratio: f32, min_size: usize, max_levels: usize) -> Vec<Plane> {
    let sigma = (1.0 / (ratio * ratio) - 1.0).sqrt() / 2.0;
    let mut levels = vec![p.clone()];
    while levels.len() < max_levels {
        let last = levels.last().expect("non-empty");
        let w = (last.width() as f32 * ratio).round() as usize;
        let h = (last.height() as f32 * ratio).round() as usize;
        if w < min_size || h < min_size {
            break;
        }
        let blurred = gaussian_blur(last, sigma);
        levels.push(resize_bilinear(&blurred, w, h));
    }
    levels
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
