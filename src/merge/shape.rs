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
use crate::ops::blur::{column_pass, gaussian_taps_into, row_pass};
use crate::ops::gradient::{dx_row, dy_row};
use crate::ops::local;
use crate::ops::sample::has_avx2;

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
    /// The tensor blur's taps (kept with the forms' memory).
    taps: Vec<f32>,
}

impl Shapes {
    /// Round footprints of `radius` everywhere.
    pub fn round(width: usize, height: usize, radius: f32) -> Self {
        let k = 1.0 / (radius * radius);
        Shapes {
            width,
            height,
            q: vec![[k, 0.0, k]; width * height],
            taps: Vec::new(),
        }
    }

    /// The shapes of a unit-range luma plane.
    pub fn of(luma: &Plane, p: &ShapeParams) -> Self {
        let mut s = Shapes::default();
        s.update(luma, p);
        s
    }

    /// [`Shapes::of`] in place, reusing the memory of the forms (a
    /// video's frames have one size).
    ///
    /// The structure tensor (the products of the gradient, each blurred
    /// by a Gaussian of one pixel) is made a band of rows at a time, its
    /// rows blurred across in cache and then down into each form: the
    /// same sums as blurring whole planes ([`crate::ops::blur::gaussian_blur`], whose
    /// passes these are), without the five planes it wrote and read
    /// back (`the_bands_are_the_whole_plane_passes`). 640x480 on one
    /// thread (`benches/merge.rs`, the 2-core AMD EPYC VM, fastest of
    /// three interleaved runs): 7.26 -> 3.67 ms.
    pub fn update(&mut self, luma: &Plane, p: &ShapeParams) {
        let (w, h) = (luma.width(), luma.height());
        self.width = w;
        self.height = h;
        self.q.resize(w * h, [0.0; 3]);
        if w == 0 || h == 0 {
            return;
        }
        gaussian_taps_into(TENSOR_SIGMA, &mut self.taps);
        let k = &self.taps[..];
        let r = k.len() / 2;
        self.q
            .par_chunks_mut(w * BAND)
            .enumerate()
            .for_each(|(b, out)| {
                let each = |band: &mut Band| {
                    let y0 = b * BAND;
                    let y1 = (y0 + BAND).min(h);
                    // The tensor rows the band's columns read, clamped.
                    let (t0, t1) = (y0.saturating_sub(r), (y1 + r).min(h));
                    band.across(luma, t0, t1, k);
                    let Band { tensor, sums, .. } = band;
                    for s in sums.iter_mut() {
                        s.resize(w, 0.0);
                    }
                    let mut rows = Vec::with_capacity(k.len());
                    for y in y0..y1 {
                        for (c, sum) in sums.iter_mut().enumerate() {
                            let at = |yy: usize| &tensor[c][(yy - t0) * w..(yy - t0 + 1) * w];
                            column_pass(at, h, y, k, &mut rows, sum);
                        }
                        forms(sums, p, &mut out[(y - y0) * w..(y - y0 + 1) * w]);
                    }
                };
                local::with(&BANDS, each)
            });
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

/// Standard deviation (LR pixels) of the structure tensor's averaging.
const TENSOR_SIGMA: f32 = 1.0;

/// Rows of forms made together: the tensor rows a band reads are its own
/// and [`TENSOR_SIGMA`]'s three each side, so a band of 32 rows makes 38.
const BAND: usize = 32;

/// A band's tensor rows, blurred across, and a row of them blurred down
/// (kept per thread: a video's steady state allocates none).
#[derive(Default)]
struct Band {
    gx: Vec<f32>,
    gy: Vec<f32>,
    product: Vec<f32>,
    /// xx, xy, yy, `(t1 - t0) x width` each.
    tensor: [Vec<f32>; 3],
    /// One row of the three blurred down, `width` each.
    sums: [Vec<f32>; 3],
}

thread_local! {
    static BANDS: std::cell::Cell<Band> = std::cell::Cell::default();
}

impl Band {
    /// Rows `t0..t1` of the tensor of `luma`, each product blurred across
    /// by `k`.
    fn across(&mut self, luma: &Plane, t0: usize, t1: usize, k: &[f32]) {
        let w = luma.width();
        for v in [&mut self.gx, &mut self.gy, &mut self.product] {
            v.resize(w, 0.0);
        }
        for t in &mut self.tensor {
            t.resize((t1 - t0) * w, 0.0);
        }
        for y in t0..t1 {
            dx_row(luma, y, &mut self.gx);
            dy_row(luma, y, &mut self.gy);
            let o = (y - t0) * w;
            let products: [fn(f32, f32) -> f32; 3] = [|a, _| a * a, |a, b| a * b, |_, b| b * b];
            for (t, f) in self.tensor.iter_mut().zip(products) {
                let (gx, gy) = (&self.gx, &self.gy);
                for ((v, &a), &b) in self.product.iter_mut().zip(gx).zip(gy) {
                    *v = f(a, b);
                }
                row_pass(&self.product, k, &mut t[o..o + w]);
            }
        }
    }
}

/// The footprint's quadratic form for the tensor `[[xx, xy], [xy, yy]]`.
/// Every case is computed and one selected, so that a row of forms
/// vectorises (with branches it did not: they were 31% of
/// [`Shapes::update`]).
#[inline(always)]
fn form(xx: f32, xy: f32, yy: f32, p: &ShapeParams) -> [f32; 3] {
    let half_tr = 0.5 * (xx + yy);
    let disc = (0.25 * (xx - yy) * (xx - yy) + xy * xy).sqrt();
    let (l1, l2) = (half_tr + disc, (half_tr - disc).max(0.0));
    let coherence = select(l1 > 0.0, (l1 - l2) / (l1 + l2), 0.0);
    let anisotropy = coherence * (l1.sqrt() / p.strength).min(1.0);
    // The dominant gradient direction e1 (across the edge), from the
    // tensor's column with the larger diagonal; (1, 0) without one.
    let wide = xx >= yy;
    let (a, b) = (select(wide, l1 - yy, xy), select(wide, xy, l1 - xx));
    let n = (a * a + b * b).sqrt();
    let edge = disc > 1e-12;
    let (ex, ey) = (select(edge, a / n, 1.0), select(edge, b / n, 0.0));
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

/// The forms of a row of tensors `[xx, xy, yy]` into `out`, eight at a
/// time where the CPU has AVX2: the same code compiled for it, so the
/// same bits (Rust never fuses a multiply and an add on its own).
fn forms([xx, xy, yy]: &[Vec<f32>; 3], p: &ShapeParams, out: &mut [[f32; 3]]) {
    #[inline(always)]
    fn run(xx: &[f32], xy: &[f32], yy: &[f32], p: &ShapeParams, out: &mut [[f32; 3]]) {
        for (((o, &xx), &xy), &yy) in out.iter_mut().zip(xx).zip(xy).zip(yy) {
            *o = form(xx, xy, yy, p);
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(xx: &[f32], xy: &[f32], yy: &[f32], p: &ShapeParams, out: &mut [[f32; 3]]) {
        run(xx, xy, yy, p, out)
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { run_avx2(xx, xy, yy, p, out) };
    }
    run(xx, xy, yy, p, out)
}

/// `if c { a } else { b }`, both already computed.
#[inline(always)]
fn select(c: bool, a: f32, b: f32) -> f32 {
    if c { a } else { b }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(q: [f32; 3], dx: f32, dy: f32) -> f32 {
        q[0] * dx * dx + 2.0 * q[1] * dx * dy + q[2] * dy * dy
    }

    /// The shapes as whole-plane passes: the gradient, its three
    /// products, each blurred, then a form per pixel.
    fn whole_planes(luma: &Plane, p: &ShapeParams) -> Vec<[f32; 3]> {
        use crate::ops::blur::gaussian_blur;
        use crate::ops::gradient::gradient;
        let (w, h) = (luma.width(), luma.height());
        let (gx, gy) = gradient(luma);
        let product = |f: fn(f32, f32) -> f32| {
            let v = gx.data().iter().zip(gy.data()).map(|(&a, &b)| f(a, b));
            gaussian_blur(&Plane::from_vec(w, h, v.collect()), TENSOR_SIGMA)
        };
        let (xx, xy, yy) = (
            product(|a, _| a * a),
            product(|a, b| a * b),
            product(|_, b| b * b),
        );
        (0..w * h)
            .map(|i| form(xx.data()[i], xy.data()[i], yy.data()[i], p))
            .collect()
    }

    #[test]
    fn the_bands_are_the_whole_plane_passes() {
        // Real texture at sizes below, at and past a band (and one band
        // and a row), narrower than the blur and the stencil; one Shapes
        // reused across sizes.
        let p = ShapeParams {
            radius: 0.8,
            stretch: 2.0,
            shrink: 1.0,
            strength: 0.05,
        };
        let real = crate::frame::sample_luma();
        let mut shapes = Shapes::default();
        for (w, h) in [
            (176, 144),
            (40, BAND),
            (33, BAND + 1),
            (3, 70),
            (1, 5),
            (7, 1),
            (5, 2),
        ] {
            let luma = Plane::from_fn(w, h, |x, y| {
                real.get(x * 3 % 176, (y * 2 + 7) % 144) / 255.0
            });
            shapes.update(&luma, &p);
            let want = whole_planes(&luma, &p);
            assert_eq!((shapes.width(), shapes.height()), (w, h));
            for (i, (g, e)) in shapes.q.iter().zip(&want).enumerate() {
                assert_eq!(g.map(f32::to_bits), e.map(f32::to_bits), "{w}x{h} at {i}");
            }
        }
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
