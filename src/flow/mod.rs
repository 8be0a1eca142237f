//! Dense optical flow between two frames of the same size.
//!
//! Convention: the flow `w` from frame A to frame B says where each pixel
//! of A is found in B: `A(x) ~ B(x + w(x))`. Backward-warping B by `w`
//! (see [`crate::warp`]) therefore lays B over A.
//!
//! - [`pyramid`]: Gaussian image pyramids (the blur, resampling,
//!   sampling and derivatives the solvers use are in [`crate::ops`]);
//! - [`variational`]: coarse-to-fine variational flow after Brox et al.
//!   (2004) and Ce Liu's implementation: Charbonnier data term on intensity
//!   and gradients, Charbonnier smoothness, warping with fixed-point outer
//!   iterations, IRLS with SOR inner solves;
//! - [`dis`]: Dense Inverse Search (Kroeger et al. 2016): patch-wise inverse
//!   compositional search on a pyramid, densified by patch averaging, with
//!   a short variational refinement;
//! - [`block`]: full-search block matching (SAD or MSE) with half- and
//!   quarter-pixel refinement, densified per block or bilinearly between
//!   block centres;
//! - [`lk`]: dense pyramidal Lucas-Kanade: per-pixel windowed least
//!   squares with Tikhonov damping, iterative warping refinement on a
//!   3-level pyramid;
//! - [`hs`]: Horn-Schunck (quadratic data and smoothness), coarse to fine
//!   with warping, red-black SOR;
//! - [`global`]: parametric global motion (translation, similarity,
//!   affine, homography) fitted robustly (RANSAC, then IRLS) to a dense
//!   field, and as a solver: DIS flow replaced by its fitted model;
//! - [`fourier`]: frequency-domain registration after Vandewalle et al.
//!   (2006): a global rotation from the amplitude spectra, then the shift
//!   by phase correlation, as a dense field;
//! - [`consistency`]: forward-backward confidence;
//! - `synth` (feature `unstable`): views of a real scene with exactly known flow (tests, tuning).
//!
//! Solvers work on luma in the unit range (`[0, 1]`), so their parameters
//! do not depend on the bit depth.

pub mod block;
pub mod consistency;
pub mod dis;
pub mod fourier;
pub mod global;
pub mod hs;
pub mod lk;
pub mod pyramid;
#[cfg(any(test, feature = "unstable"))]
pub mod synth;
pub mod variational;

use rayon::prelude::*;

use crate::frame::Plane;
use crate::ops::resample::resize_bilinear_into;

/// A dense flow field: horizontal and vertical displacement in pixels.
/// (The default is the empty field, a buffer before its first use.)
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Flow {
    pub u: Plane,
    pub v: Plane,
}

impl Flow {
    /// Zero flow of the given size.
    pub fn zero(width: usize, height: usize) -> Self {
        Flow {
            u: Plane::new(width, height),
            v: Plane::new(width, height),
        }
    }

    /// Constant flow.
    pub fn constant(width: usize, height: usize, u: f32, v: f32) -> Self {
        Flow {
            u: Plane::filled(width, height, u),
            v: Plane::filled(width, height, v),
        }
    }

    pub fn width(&self) -> usize {
        self.u.width()
    }

    pub fn height(&self) -> usize {
        self.u.height()
    }

    /// Resamples the field to `width` x `height` (bilinear, centred grid)
    /// and scales the vectors by the size ratio, so it is a flow of the
    /// resized frames.
    pub fn resized(&self, width: usize, height: usize) -> Flow {
        let mut out = Flow::zero(0, 0);
        self.resized_into(width, height, &mut out);
        out
    }

    /// [`Flow::resized`] into `out`: planes kept from frame to frame.
    pub fn resized_into(&self, width: usize, height: usize, out: &mut Flow) {
        let sx = width as f32 / self.width() as f32;
        let sy = height as f32 / self.height() as f32;
        resize_bilinear_into(&self.u, width, height, &mut out.u);
        resize_bilinear_into(&self.v, width, height, &mut out.v);
        out.u.data_mut().iter_mut().for_each(|x| *x *= sx);
        out.v.data_mut().iter_mut().for_each(|x| *x *= sy);
    }

    /// Makes this flow `width` x `height` in the memory it holds (see
    /// [`Plane::reshape`]).
    pub fn reshape(&mut self, width: usize, height: usize) {
        self.u.reshape(width, height);
        self.v.reshape(width, height);
    }

    /// Makes this flow a copy of `other` in the memory it holds.
    pub fn copy_from(&mut self, other: &Flow) {
        self.reshape(other.width(), other.height());
        self.u.data_mut().copy_from_slice(other.u.data());
        self.v.data_mut().copy_from_slice(other.v.data());
    }

    /// Mean end-point error against `truth` over the pixels at least
    /// `border` away from every edge.
    pub fn mean_epe(&self, truth: &Flow, border: usize) -> f64 {
        let (w, h) = (self.width(), self.height());
        let mut sum = 0.0;
        let mut n = 0usize;
        for y in border..h.saturating_sub(border) {
            for x in border..w.saturating_sub(border) {
                let du = (self.u.get(x, y) - truth.u.get(x, y)) as f64;
                let dv = (self.v.get(x, y) - truth.v.get(x, y)) as f64;
                sum += (du * du + dv * dv).sqrt();
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }

    /// The largest difference of a component against `other` (same size).
    pub fn max_diff(&self, other: &Flow) -> f64 {
        self.u
            .data()
            .iter()
            .zip(other.u.data())
            .chain(self.v.data().iter().zip(other.v.data()))
            .map(|(x, y)| (x - y).abs() as f64)
            .fold(0.0, f64::max)
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.u
            .data()
            .iter()
            .chain(self.v.data())
            .all(|v| v.is_finite())
    }
}

/// The buffers a solver keeps from pair to pair ([`Solver::pair_with`]):
/// DIS's analyses of the two frames and its searches' buffers (a video's
/// frames have one size). The other solvers keep none.
#[derive(Default)]
pub struct PairBuffers {
    dis: dis::PairBuffers,
}

/// Which flow solver to use.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Solver {
    Variational(variational::Params),
    Dis(dis::Params),
    Block(block::Params),
    Lk(lk::Params),
    Hs(hs::Params),
    Fourier(fourier::Params),
    Global(global::Params),
    /// No estimation: the same known displacement `(u, v)` at every pixel,
    /// in pixels of the planes given (zero for a locked-off camera, or a
    /// pan measured elsewhere); the reverse flow is its negation.
    Translation {
        u: f32,
        v: f32,
    },
}

impl Solver {
    /// Flow from `a` to `b` (unit-range luma), optionally starting from `init`.
    pub fn estimate(&self, a: &Plane, b: &Plane, init: Option<&Flow>) -> Flow {
        match self {
            Solver::Variational(p) => variational::flow(a, b, p, init),
            Solver::Dis(p) => dis::flow(a, b, p, init),
            Solver::Block(p) => block::flow(a, b, p, init),
            Solver::Lk(p) => lk::flow(a, b, p, init),
            Solver::Hs(p) => hs::flow(a, b, p, init),
            Solver::Fourier(p) => fourier::flow(a, b, p, init),
            Solver::Global(p) => global::flow(a, b, p, init),
            Solver::Translation { u, v } => Flow::constant(a.width(), a.height(), *u, *v),
        }
    }

    /// Flows `a -> b` and `b -> a`, side by side (the same flows as two
    /// [`Solver::estimate`] calls; DIS builds each frame's pyramid once).
    pub fn pair(&self, a: &Plane, b: &Plane) -> (Flow, Flow) {
        self.pair_with(a, b, &mut PairBuffers::default())
    }

    /// [`Solver::pair`] in the buffers `s`, kept from pair to pair (the
    /// same flows).
    pub fn pair_with(&self, a: &Plane, b: &Plane, s: &mut PairBuffers) -> (Flow, Flow) {
        match self {
            Solver::Dis(p) => dis::pair_with(a, b, p, &mut s.dis),
            Solver::Translation { u, v } => (
                Flow::constant(a.width(), a.height(), *u, *v),
                Flow::constant(b.width(), b.height(), -u, -v),
            ),
            _ => rayon::join(|| self.estimate(a, b, None), || self.estimate(b, a, None)),
        }
    }
}

/// Scales a plane of codes to the unit range (in parallel: the real-time
/// tier scales three frames a frame, on the path each frame waits for).
pub fn unit(p: &Plane, max: f32) -> Plane {
    let mut out = Plane::new(0, 0);
    unit_into(p, max, &mut out);
    out
}

/// [`unit()`] into `out`: a plane kept from frame to frame.
pub fn unit_into(p: &Plane, max: f32, out: &mut Plane) {
    let k = 1.0 / max;
    out.reshape(p.width(), p.height());
    out.data_mut()
        .par_chunks_mut(1 << 14)
        .zip(p.data().par_chunks(1 << 14))
        .for_each(|(o, i)| o.iter_mut().zip(i).for_each(|(o, &v)| *o = v * k));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_translation_is_returned_both_ways() {
        let (a, b) = (Plane::new(7, 5), Plane::new(7, 5));
        let s = Solver::Translation { u: 3.0, v: -0.5 };
        let (ab, ba) = s.pair(&a, &b);
        assert_eq!(ab.max_diff(&Flow::constant(7, 5, 3.0, -0.5)), 0.0);
        assert_eq!(ba.max_diff(&Flow::constant(7, 5, -3.0, 0.5)), 0.0);
        assert_eq!(s.estimate(&a, &b, None).max_diff(&ab), 0.0);
    }
}
