//! Dense pyramidal Lucas-Kanade (Lucas and Kanade 1981; coarse to fine
//! after Bouguet 2000), one flow vector per pixel.
//!
//! Each pixel's displacement is the least-squares solution of the
//! linearised brightness constancy `grad A . d = A - B(x + w)` over a
//! window centred on it (Gaussian or box weights, radius
//! [`Params::window`]), with a Tikhonov term [`Params::lambda`] that keeps
//! the 2x2 system well posed where the window has no texture (or only an
//! edge): there the increment is small and the flow stays near its guess.
//!
//! On each of [`Params::levels`] pyramid levels (ratio 0.5), coarsest
//! first, starting from the coarser level's flow (or `init`):
//!
//! 1. the structure tensor `sum_window grad A grad A^T` of the reference A
//!    is computed once for the level: the three gradient products are
//!    filtered by the separable window ([`crate::ops::blur::separable`]);
//! 2. [`Params::iterations`] times, B is warped by the current flow
//!    ([`warp_bicubic`]) and each pixel's window system is re-solved with
//!    the data linearised at that pixel's own flow: a neighbour `j` with
//!    flow `w_j` contributes `I_t(j) + grad A(j) . (w - w_j)`, so the
//!    window's right-hand side is the filtered product
//!    `grad A (I_t - grad A . w)`, one separable filter per component for
//!    the whole plane, and the new flow is
//!    `(T + lambda I)^-1 (lambda w - sum_window grad A (I_t - grad A . w))`
//!    (Levenberg-Marquardt damping towards the previous iterate). The
//!    gradients of A stand in for those of the warped B, as in the inverse
//!    compositional form, so the tensor is not rebuilt per iteration;
//! 3. optionally a 5x5 median filter of the flow ([`median5`]) removes
//!    outliers before the flow is upsampled to the next level.
//!
//! Every step works on whole planes, row by row in parallel, with each
//! pixel's arithmetic independent of the others, so the result does not
//! depend on the number of threads.

use rayon::prelude::*;

use super::Flow;
use super::pyramid;
use super::variational::median5;
use crate::frame::Plane;
use crate::ops::blur::separable;
use crate::ops::gradient::gradient;
use crate::ops::kernel::gaussian;
use crate::ops::sample::warp_bicubic;

/// Lucas-Kanade parameters; intensities are in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Pyramid levels (ratio 0.5), the finest at full resolution; fewer
    /// on frames too small for them (no level below 8 px a side).
    pub levels: usize,
    /// Window radius in pixels: the window is `2 window + 1` a side.
    pub window: usize,
    /// Refinement iterations (warp, re-solve, update) per level.
    pub iterations: usize,
    /// Gaussian window weights (standard deviation `window / 2`, truncated
    /// at the radius); uniform (box) if false.
    pub gaussian: bool,
    /// Tikhonov term added to the diagonal of each pixel's window-averaged
    /// structure tensor (unit-range intensity squared per pixel squared):
    /// where the texture's mean squared gradient is well below it, the
    /// increment is damped towards zero.
    pub lambda: f32,
    /// 5x5 median filtering of the flow after each level.
    pub median: bool,
    /// Use the average of the gradients of A and of the warped B (tensor
    /// rebuilt every iteration) rather than those of A alone: on the
    /// known-answer views about 5% better on the non-rigid warp, mixed on
    /// shifts, and 1.5x the time, so off by default.
    pub symmetric: bool,
}

impl Default for Params {
    fn default() -> Self {
        // Tuned on flow::synth views (scale 2) of carphone (88x72) and
        // castel (320x240): a larger window helps the global shifts and
        // hurts the non-rigid warp (radius 4: 0.13/0.09/0.14 px, radius 8:
        // 0.05/0.07/0.19 px on carphone); a larger lambda or more
        // iterations trade the small shift against the large one (the
        // damping is towards the previous iterate, so it also acts as
        // early stopping in weakly textured windows). The median helps
        // by about 15%.
        Params {
            levels: 3,
            window: 6,
            iterations: 4,
            gaussian: true,
            lambda: 2e-4,
            median: true,
            symmetric: false,
        }
    }
}

/// The smallest pyramid side.
const MIN_SIDE: usize = 8;

/// Flow from `a` to `b` (unit-range planes of one size), optionally
/// starting from `init` (a full-resolution flow, resized to the coarsest
/// level).
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let (width, height) = (a.width(), a.height());
    if width == 0 || height == 0 {
        return Flow::zero(width, height);
    }
    let levels = p.levels.max(1);
    let min = MIN_SIDE.min(width).min(height);
    let pa = pyramid::build(a, 0.5, min, levels);
    let pb = pyramid::build(b, 0.5, min, levels);
    let k = window(p);
    pyramid::coarse_to_fine(&pa, &pb, init, |la, lb, w| level(la, lb, w, p, &k))
}

/// The normalised 1-D window taps.
fn window(p: &Params) -> Vec<f32> {
    let r = p.window as isize;
    let sigma = (p.window as f32 * 0.5).max(0.5);
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| {
            if p.gaussian {
                gaussian(i as f32, sigma)
            } else {
                1.0
            }
        })
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// `out[i] = f(x[i], y[i])` over whole planes, rows in parallel.
fn zip_into(out: &mut Plane, x: &Plane, y: &Plane, f: impl Fn(f32, f32) -> f32 + Sync) {
    let w = out.width().max(1);
    out.data_mut()
        .par_chunks_mut(w)
        .zip(x.data().par_chunks(w).zip(y.data().par_chunks(w)))
        .for_each(|(o, (xr, yr))| {
            for ((o, &a), &b) in o.iter_mut().zip(xr).zip(yr) {
                *o = f(a, b);
            }
        });
}

/// The inverse of each pixel's damped window tensor
/// `sum_window g g^T + lambda I`, as `[i11, i12, i22]`, into `inv`
/// (`prod` is scratch).
#[allow(clippy::too_many_arguments)]
fn damped_inverse(
    gx: &Plane,
    gy: &Plane,
    k: &[f32],
    lambda: f64,
    prod: &mut Plane,
    inv: &mut [[f32; 3]],
) {
    let width = gx.width();
    let mut tensor = |f: fn(f32, f32) -> f32| {
        zip_into(prod, gx, gy, f);
        separable(prod, k)
    };
    let txx = tensor(|x, _| x * x);
    let txy = tensor(|x, y| x * y);
    let tyy = tensor(|_, y| y * y);
    inv.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let (xx, xy, yy) = (txx.row(y), txy.row(y), tyy.row(y));
        for (i, o) in row.iter_mut().enumerate() {
            let (a11, a12, a22) = (xx[i] as f64 + lambda, xy[i] as f64, yy[i] as f64 + lambda);
            let det = a11 * a22 - a12 * a12;
            *o = [(a22 / det) as f32, (-a12 / det) as f32, (a11 / det) as f32];
        }
    });
}

/// Refines `w` on one level.
fn level(a: &Plane, b: &Plane, w: &mut Flow, p: &Params, k: &[f32]) {
    let (width, height) = (a.width(), a.height());
    let (ax, ay) = gradient(a);
    let lambda = p.lambda.max(1e-12) as f64;
    let mut prod = Plane::new(width, height);
    let mut inv = vec![[0f32; 3]; width * height];
    // The gradients the window systems use: those of A, or (symmetric)
    // the average of A's and the warped B's, rebuilt per iteration.
    let (mut gx, mut gy) = (ax.clone(), ay.clone());
    if !p.symmetric {
        damped_inverse(&gx, &gy, k, lambda, &mut prod, &mut inv);
    }
    let mut pxt = Plane::new(width, height);
    let mut pyt = Plane::new(width, height);
    for _ in 0..p.iterations {
        let warped = warp_bicubic(b, &w.u, &w.v);
        if p.symmetric {
            let (bx, by) = gradient(&warped);
            zip_into(&mut gx, &ax, &bx, |x, y| 0.5 * (x + y));
            zip_into(&mut gy, &ay, &by, |x, y| 0.5 * (x + y));
            damped_inverse(&gx, &gy, k, lambda, &mut prod, &mut inv);
        }
        // The data term linearised at each pixel's own flow, as seen from
        // zero displacement: `grad A (I_t - grad A . w)`.
        pxt.data_mut()
            .par_chunks_mut(width)
            .zip(pyt.data_mut().par_chunks_mut(width))
            .enumerate()
            .for_each(|(y, (ox, oy))| {
                let (gx, gy, bw, ar) = (gx.row(y), gy.row(y), warped.row(y), a.row(y));
                let (ur, vr) = (w.u.row(y), w.v.row(y));
                for i in 0..width {
                    let r = bw[i] - ar[i] - gx[i] * ur[i] - gy[i] * vr[i];
                    ox[i] = gx[i] * r;
                    oy[i] = gy[i] * r;
                }
            });
        let (sx, sy) = rayon::join(|| separable(&pxt, k), || separable(&pyt, k));
        let lambda = lambda as f32;
        w.u.data_mut()
            .par_chunks_mut(width)
            .zip(w.v.data_mut().par_chunks_mut(width))
            .enumerate()
            .for_each(|(y, (ur, vr))| {
                let (bx, by, m) = (sx.row(y), sy.row(y), &inv[y * width..(y + 1) * width]);
                for i in 0..width {
                    // (T + lambda I) w' = lambda w - sum grad A (I_t - grad A . w).
                    let (cx, cy) = (lambda * ur[i] - bx[i], lambda * vr[i] - by[i]);
                    ur[i] = m[i][0] * cx + m[i][1] * cy;
                    vr[i] = m[i][1] * cx + m[i][2] * cy;
                }
            });
    }
    if p.median && width > 0 && height > 0 {
        w.u = median5(&w.u);
        w.v = median5(&w.v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Smooth texture everywhere: a few plane waves, shifted by (dx, dy).
    fn waves(w: usize, h: usize, dx: f32, dy: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            0.5 + 0.2 * (0.7 * x + 0.3 * y).sin()
                + 0.15 * (0.4 * x - 0.9 * y).sin()
                + 0.1 * (0.25 * x + 0.55 * y + 1.0).cos()
        })
    }

    #[test]
    fn window_taps_are_normalised() {
        for gaussian in [true, false] {
            let k = window(&Params {
                window: 3,
                gaussian,
                ..Params::default()
            });
            assert_eq!(k.len(), 7);
            assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(k.iter().zip(k.iter().rev()).all(|(a, b)| a == b));
        }
    }

    #[test]
    fn smooth_shift_is_recovered() {
        let a = waves(64, 48, 0.0, 0.0);
        for (dx, dy) in [(0.4, -0.3), (1.3, 0.9)] {
            let b = waves(64, 48, dx, dy);
            for (gaussian, symmetric) in [(true, false), (false, false), (true, true)] {
                let p = Params {
                    gaussian,
                    symmetric,
                    ..Params::default()
                };
                let f = flow(&a, &b, &p, None);
                assert!(f.is_finite());
                let e = f.mean_epe(&Flow::constant(64, 48, dx, dy), 8);
                assert!(e < 0.02, "({dx}, {dy}) {p:?}: {e}");
            }
        }
    }

    #[test]
    fn init_is_used() {
        // A shift beyond the pyramid's reach is found from a close guess.
        let a = waves(64, 48, 0.0, 0.0);
        let b = waves(64, 48, 6.3, 0.0);
        let p = Params {
            levels: 1,
            ..Params::default()
        };
        let guess = Flow::constant(64, 48, 6.0, 0.2);
        let f = flow(&a, &b, &p, Some(&guess));
        let e = f.mean_epe(&Flow::constant(64, 48, 6.3, 0.0), 12);
        assert!(e < 0.02, "{e}");
    }

    #[test]
    fn flat_frames_keep_the_guess() {
        let a = Plane::filled(20, 16, 0.5);
        let guess = Flow::constant(20, 16, 0.75, -0.5);
        let f = flow(&a, &a, &Params::default(), Some(&guess));
        assert!(f.is_finite());
        assert!(f.mean_epe(&guess, 0) < 1e-6);
        let z = flow(&a, &a, &Params::default(), None);
        assert_eq!(z, Flow::zero(20, 16));
    }

    #[test]
    fn tiny_and_empty_frames() {
        for (w, h) in [(0, 0), (1, 1), (3, 2), (9, 1)] {
            let a = Plane::from_fn(w, h, |x, y| (x + 2 * y) as f32 * 0.1);
            let f = flow(&a, &a, &Params::default(), None);
            assert_eq!((f.width(), f.height()), (w, h));
            assert!(f.is_finite());
        }
    }

    #[test]
    fn thread_count_does_not_matter() {
        let a = waves(64, 48, 0.0, 0.0);
        let b = waves(64, 48, 0.7, 0.2);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| flow(&a, &b, &Params::default(), None))
        };
        assert_eq!(run(1), run(3));
    }
}
