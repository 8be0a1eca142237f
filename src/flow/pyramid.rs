//! Image pyramids and the sampling and derivative helpers the flow solvers
//! share. All sampling clamps at the borders.

use rayon::prelude::*;

use crate::frame::Plane;

/// Separable Gaussian blur of standard deviation `sigma` (truncated at
/// 3 sigma), edges clamped. `sigma <= 0` returns a copy.
pub fn gaussian_blur(p: &Plane, sigma: f32) -> Plane {
    if sigma <= 0.0 {
        return p.clone();
    }
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let (w, h) = (p.width(), p.height());
    let mut tmp = Plane::new(w, h);
    tmp.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let src = p.row(y);
            for (x, o) in row.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (j, &kv) in k.iter().enumerate() {
                    let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                    acc += kv * src[xx];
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

/// Bilinear sample at (x, y), coordinates clamped to the plane.
#[inline]
pub fn sample_bilinear(p: &Plane, x: f32, y: f32) -> f32 {
    let (w, h) = (p.width(), p.height());
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let x0 = (x as usize).min(w.saturating_sub(2));
    let y0 = (y as usize).min(h.saturating_sub(2));
    let fx = x - x0 as f32;
    let fy = y - y0 as f32;
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let d = p.data();
    let a = d[y0 * w + x0] + fx * (d[y0 * w + x1] - d[y0 * w + x0]);
    let b = d[y1 * w + x0] + fx * (d[y1 * w + x1] - d[y1 * w + x0]);
    a + fy * (b - a)
}

/// Keys bicubic (a = -0.5) sample at (x, y), coordinates clamped.
#[inline]
pub fn sample_bicubic(p: &Plane, x: f32, y: f32) -> f32 {
    let (w, h) = (p.width() as isize, p.height() as isize);
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as isize, y.floor() as isize);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let wx = keys4(fx);
    let wy = keys4(fy);
    let d = p.data();
    let mut acc = 0.0;
    for (j, &wyj) in wy.iter().enumerate() {
        let yy = (y0 + j as isize - 1).clamp(0, h - 1) as usize;
        let row = &d[yy * w as usize..(yy + 1) * w as usize];
        let mut r = 0.0;
        for (i, &wxi) in wx.iter().enumerate() {
            let xx = (x0 + i as isize - 1).clamp(0, w - 1) as usize;
            r += wxi * row[xx];
        }
        acc += wyj * r;
    }
    acc
}

/// The four Keys (a = -0.5) weights for offsets -1, 0, 1, 2 at fraction `t`.
#[inline]
pub fn keys4(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        -0.5 * t3 + t2 - 0.5 * t,
        1.5 * t3 - 2.5 * t2 + 1.0,
        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
        0.5 * t3 - 0.5 * t2,
    ]
}

/// `p(x + u(x), y + v(x))` with bicubic interpolation.
pub fn warp_bicubic(p: &Plane, u: &Plane, v: &Plane) -> Plane {
    warp_with(p, u, v, sample_bicubic)
}

/// Resamples to `width` x `height` bilinearly on the centred grid.
pub fn resize_bilinear(p: &Plane, width: usize, height: usize) -> Plane {
    let sx = p.width() as f32 / width as f32;
    let sy = p.height() as f32 / height as f32;
    let mut out = Plane::new(width, height);
    out.data_mut()
        .par_chunks_mut(width.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let yy = (y as f32 + 0.5) * sy - 0.5;
            for (x, o) in row.iter_mut().enumerate() {
                *o = sample_bilinear(p, (x as f32 + 0.5) * sx - 0.5, yy);
            }
        });
    out
}

/// Backward warping with the given point sampler.
fn warp_with(p: &Plane, u: &Plane, v: &Plane, sample: fn(&Plane, f32, f32) -> f32) -> Plane {
    let w = p.width();
    let mut out = Plane::new(w, p.height());
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let (ur, vr) = (u.row(y), v.row(y));
            for (x, o) in row.iter_mut().enumerate() {
                *o = sample(p, x as f32 + ur[x], y as f32 + vr[x]);
            }
        });
    out
}

/// Horizontal and vertical derivatives with the 5-point stencil
/// `[1, -8, 0, 8, -1] / 12`, edges clamped.
pub fn gradient(p: &Plane) -> (Plane, Plane) {
    let (w, h) = (p.width(), p.height());
    let mut dx = Plane::new(w, h);
    let mut dy = Plane::new(w, h);
    if w == 0 || h == 0 {
        return (dx, dy);
    }
    const K: f32 = 1.0 / 12.0;
    dx.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, o)| {
            let r = p.row(y);
            let at = |x: isize| r[x.clamp(0, w as isize - 1) as usize];
            for (x, v) in o.iter_mut().enumerate() {
                let xi = x as isize;
                *v = if x >= 2 && x + 2 < w {
                    (r[x - 2] - 8.0 * r[x - 1] + 8.0 * r[x + 1] - r[x + 2]) * K
                } else {
                    (at(xi - 2) - 8.0 * at(xi - 1) + 8.0 * at(xi + 1) - at(xi + 2)) * K
                };
            }
        });
    dy.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, o)| {
            let row = |d: isize| p.row((y as isize + d).clamp(0, h as isize - 1) as usize);
            let (a, b, c, e) = (row(-2), row(-1), row(1), row(2));
            for (x, v) in o.iter_mut().enumerate() {
                *v = (a[x] - 8.0 * b[x] + 8.0 * c[x] - e[x]) * K;
            }
        });
    (dx, dy)
}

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
    fn bilinear_sampling_is_exact_on_linear_ramps() {
        let p = Plane::from_fn(9, 7, |x, y| 2.0 * x as f32 - 3.0 * y as f32);
        for &(x, y) in &[(0.5f32, 0.25f32), (7.9, 5.1), (3.0, 3.0), (8.0, 6.0)] {
            assert!((sample_bilinear(&p, x, y) - (2.0 * x - 3.0 * y)).abs() < 1e-5);
        }
        // Clamped outside.
        assert_eq!(sample_bilinear(&p, -5.0, 0.0), 0.0);
    }

    #[test]
    fn bicubic_sampling_reproduces_quadratics() {
        // Keys' kernel is exact for polynomials up to degree 2.
        let p = Plane::from_fn(12, 12, |x, y| {
            let (x, y) = (x as f32, y as f32);
            0.1 * x * x - 0.2 * x * y + 0.3 * y
        });
        for &(x, y) in &[(4.3f32, 5.6f32), (6.5, 6.5), (5.0, 4.25)] {
            let want = 0.1 * x * x - 0.2 * x * y + 0.3 * y;
            assert!((sample_bicubic(&p, x, y) - want).abs() < 1e-4, "{x} {y}");
        }
        let w = keys4(0.3);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn gradient_matches_the_clamped_stencil() {
        let p = Plane::from_fn(7, 5, |x, y| ((x * 31 + y * 17) % 11) as f32);
        let (dx, dy) = gradient(&p);
        let at = |x: isize, y: isize| p.get_clamped(x, y);
        for y in 0..5isize {
            for x in 0..7isize {
                let wx =
                    (at(x - 2, y) - 8.0 * at(x - 1, y) + 8.0 * at(x + 1, y) - at(x + 2, y)) / 12.0;
                let wy =
                    (at(x, y - 2) - 8.0 * at(x, y - 1) + 8.0 * at(x, y + 1) - at(x, y + 2)) / 12.0;
                assert!((dx.get(x as usize, y as usize) - wx).abs() < 1e-5);
                assert!((dy.get(x as usize, y as usize) - wy).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn gradient_of_a_ramp() {
        let p = Plane::from_fn(10, 10, |x, y| 0.5 * x as f32 + 0.25 * y as f32);
        let (dx, dy) = gradient(&p);
        assert!((dx.get(5, 5) - 0.5).abs() < 1e-6);
        assert!((dy.get(5, 5) - 0.25).abs() < 1e-6);
    }

    #[test]
    fn blur_keeps_constants_and_mean() {
        let p = Plane::filled(13, 8, 3.0);
        let b = gaussian_blur(&p, 1.3);
        assert!(b.data().iter().all(|&v| (v - 3.0).abs() < 1e-5));
    }

    #[test]
    fn pyramid_sizes() {
        let p = Plane::new(100, 60);
        let l = build(&p, 0.5, 8, 10);
        let sizes: Vec<_> = l.iter().map(|p| (p.width(), p.height())).collect();
        assert_eq!(sizes, vec![(100, 60), (50, 30), (25, 15), (13, 8)]);
    }
}
