//! Separable blurs of a plane.

use rayon::prelude::*;

use super::kernel::gaussian;
use crate::frame::Plane;

/// Separable Gaussian blur of standard deviation `sigma` (truncated at
/// 3 sigma), edges clamped. `sigma <= 0` returns a copy.
///
/// The kernel is [`gaussian`] in `f32`, normalised in `f32`; rows first,
/// then columns.
pub fn gaussian_blur(p: &Plane, sigma: f32) -> Plane {
    if sigma <= 0.0 {
        return p.clone();
    }
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r).map(|i| gaussian(i as f32, sigma)).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let (w, h) = (p.width(), p.height());
    let mut tmp = Plane::new(w, h);
    tmp.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let src = p.row(y);
            let ru = r as usize;
            for (x, o) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                if x >= ru && x + ru < w {
                    // Interior: the same sum without the clamps.
                    for (&kv, &sv) in k.iter().zip(&src[x - ru..=x + ru]) {
                        acc += kv * sv;
                    }
                } else {
                    for (j, &kv) in k.iter().enumerate() {
                        let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                        acc += kv * src[xx];
                    }
                }
                *o = acc;
            }
        });
    let mut out = Plane::new(w, h);
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for (j, &kv) in k.iter().enumerate() {
                let yy = (y as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
                for (o, &s) in row.iter_mut().zip(tmp.row(yy)) {
                    *o += kv * s;
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_constants_and_mean() {
        let p = Plane::filled(13, 8, 3.0);
        let b = gaussian_blur(&p, 1.3);
        assert!(b.data().iter().all(|&v| (v - 3.0).abs() < 1e-5));
    }
}
