//! Kernel shapes from the local structure of the current frame.
//!
//! Each LR pixel gets an elliptical footprint for the samples merged near
//! it (after Wronski et al. 2019, section 5.1.1): round in flat or
//! isotropic texture, stretched along an edge and narrowed across it where
//! the structure tensor shows one dominant gradient direction. A sample
//! displaced by `d` (LR pixels) from the output position then weighs
//! `(1 - t)^2` for `t = d^T Q d < 1` and nothing beyond: a compact kernel
//! (the biweight profile) that needs no exponential and lets a pixel with
//! no sample near it fall back to the base estimate.

use rayon::prelude::*;

use crate::frame::Plane;
use crate::ops::blur::gaussian_blur;
use crate::ops::gradient::gradient;

/// How the footprint follows the structure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeParams {
    /// Radius of the round footprint (LR pixels).
    pub radius: f32,
    /// Along a fully coherent edge the radius grows by `1 + stretch` ...
    pub stretch: f32,
    /// ... and across it shrinks by `1 + shrink`.
    pub shrink: f32,
    /// Gradient magnitude (unit-range intensity per LR pixel) at which an
    /// edge is fully trusted; weaker ones are stretched less.
    pub strength: f32,
}

/// The quadratic form `Q = [[a, b], [b, c]]` of each LR pixel's footprint,
/// row-major on the LR grid.
#[derive(Clone, Debug, Default)]
pub struct Shapes {
    width: usize,
    height: usize,
    q: Vec<[f32; 3]>,
}

impl Shapes {
    /// Round footprints of `radius` everywhere.
    pub fn round(width: usize, height: usize, radius: f32) -> Self {
        let k = 1.0 / (radius * radius);
        Shapes {
            width,
            height,
            q: vec![[k, 0.0, k]; width * height],
        }
    }

    /// The shapes of a unit-range luma plane.
    pub fn of(luma: &Plane, p: &ShapeParams) -> Self {
        let (w, h) = (luma.width(), luma.height());
        let (gx, gy) = gradient(luma);
        // The structure tensor's three products in one pass, then each
        // averaged over about a patch.
        let n = w * h;
        let (mut xx, mut xy, mut yy) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for (&a, &b) in gx.data().iter().zip(gy.data()) {
            xx.push(a * a);
            xy.push(a * b);
            yy.push(b * b);
        }
        let blur = |v: Vec<f32>| gaussian_blur(&Plane::from_vec(w, h, v), 1.0);
        let (jxx, jxy, jyy) = (blur(xx), blur(xy), blur(yy));
        let mut q = vec![[0f32; 3]; w * h];
        q.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            let (rxx, rxy, ryy) = (jxx.row(y), jxy.row(y), jyy.row(y));
            for (x, o) in row.iter_mut().enumerate() {
                *o = form(rxx[x], rxy[x], ryy[x], p);
            }
        });
        Shapes {
            width: w,
            height: h,
            q,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The forms of LR row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &[[f32; 3]] {
        &self.q[y * self.width..(y + 1) * self.width]
    }

    /// The form at LR pixel (x, y).
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> [f32; 3] {
        self.q[y * self.width + x]
    }
}

/// The footprint's quadratic form for the tensor `[[xx, xy], [xy, yy]]`.
fn form(xx: f32, xy: f32, yy: f32, p: &ShapeParams) -> [f32; 3] {
    let half_tr = 0.5 * (xx + yy);
    let disc = (0.25 * (xx - yy) * (xx - yy) + xy * xy).sqrt();
    let (l1, l2) = (half_tr + disc, (half_tr - disc).max(0.0));
    let coherence = if l1 > 0.0 { (l1 - l2) / (l1 + l2) } else { 0.0 };
    let anisotropy = coherence * (l1.sqrt() / p.strength).min(1.0);
    // The dominant gradient direction e1 (across the edge).
    let (ex, ey) = if disc > 1e-12 {
        let (a, b) = if xx >= yy {
            (l1 - yy, xy)
        } else {
            (xy, l1 - xx)
        };
        let n = (a * a + b * b).sqrt();
        (a / n, b / n)
    } else {
        (1.0, 0.0)
    };
    let across = p.radius / (1.0 + p.shrink * anisotropy);
    let along = p.radius * (1.0 + p.stretch * anisotropy);
    let (ka, kl) = (1.0 / (across * across), 1.0 / (along * along));
    // Q = e1 e1^T / across^2 + e2 e2^T / along^2, e2 = (-ey, ex).
    [
        ex * ex * ka + ey * ey * kl,
        ex * ey * (ka - kl),
        ey * ey * ka + ex * ex * kl,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(q: [f32; 3], dx: f32, dy: f32) -> f32 {
        q[0] * dx * dx + 2.0 * q[1] * dx * dy + q[2] * dy * dy
    }

    #[test]
    fn flat_areas_are_round() {
        let p = ShapeParams {
            radius: 0.8,
            stretch: 2.0,
            shrink: 1.0,
            strength: 0.05,
        };
        let s = Shapes::of(&Plane::filled(9, 7, 0.5), &p);
        let q = s.at(4, 3);
        for (dx, dy) in [(0.8, 0.0), (0.0, 0.8), (0.5657, 0.5657)] {
            assert!((t(q, dx, dy) - 1.0).abs() < 1e-3, "{q:?}");
        }
    }

    #[test]
    fn a_vertical_edge_stretches_the_footprint_vertically() {
        let p = ShapeParams {
            radius: 0.8,
            stretch: 2.0,
            shrink: 1.0,
            strength: 0.05,
        };
        let luma = Plane::from_fn(16, 16, |x, _| if x < 8 { 0.2 } else { 0.8 });
        let q = Shapes::of(&luma, &p).at(8, 8);
        // Along the edge (y) the support reaches 0.8 * 3, across (x) 0.8 / 2.
        assert!((t(q, 0.0, 2.4) - 1.0).abs() < 1e-2, "{q:?}");
        assert!((t(q, 0.4, 0.0) - 1.0).abs() < 1e-2, "{q:?}");
        assert!(q[1].abs() < 1e-4, "{q:?}");
    }
}
