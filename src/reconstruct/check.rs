//! The dynamic prior and the neighbours checked against what is known of
//! the current frame: its own samples.
//!
//! The prior (the previous HR output warped onto this frame) fills the
//! pixels between the current frame's own samples. Its flow confidence
//! says whether the motion is consistent, not whether the warped picture
//! is right: under fast motion or occlusion a consistent flow can carry a
//! stale or shifted picture, and where nothing else constrains those
//! pixels (without neighbours, or where they are not trusted) the result
//! follows it below the single-frame interpolation (`dec`, x2, `fast
//! --no-neighbours`: bikes -0.89, bedroom -0.19 dB against bicubic on the
//! decimation grid).
//!
//! The same holds for a neighbour: its flow can be consistent both ways
//! and still wrong (a repeated texture, a wrong match kept by the
//! smoothness of the flow), and then its samples pull the pixels between
//! the current frame's own samples the wrong way.
//!
//! The current frame's own samples are what is known: a picture that is
//! right on this frame (the prior, or a neighbour's interpolation warped
//! onto it) predicts them under the observation model. [`SampleCheck`]
//! trusts it as far as it does, relative to how hard the place is to
//! fill: a residual the size of the local texture's own high frequencies
//! is what any fill leaves there, while in a flat region a small one
//! already means the picture is off.

use crate::frame::Plane;
use crate::observe::Observation;
use crate::ops::blur::gaussian_blur;
use crate::ops::exp::exp_in_place;

/// The trust in a picture at each LR pixel of the current frame `y`:
///
/// `exp(-E / (2 (noise^2 + texture T)))`
///
/// with `E` the squared residual between `y` and the model's prediction
/// of it from the prior, and `T` the squared high-pass of `y` (`y` minus
/// its Gaussian blur of sigma 1), both averaged over about 3 x 3 pixels
/// (Gaussian, sigma 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleCheck {
    /// The residual tolerated anywhere (codes at 8 bit).
    pub noise: f32,
    /// The share of the local texture energy tolerated on top.
    pub texture: f32,
}

/// The current frame as the checks see it: its samples and their local
/// texture energy `T`, computed once for every picture checked against it.
pub struct Samples<'a> {
    y: &'a Plane,
    texture: Plane,
}

impl<'a> Samples<'a> {
    pub fn new(y: &'a Plane) -> Self {
        let texture = gaussian_blur(&squared_diff(&gaussian_blur(y, 1.0), y), 1.0);
        Samples { y, texture }
    }
}

/// `(a - b)^2`, elementwise (planes of one size).
fn squared_diff(a: &Plane, b: &Plane) -> Plane {
    let d = a.data().iter().zip(b.data());
    Plane::from_vec(
        a.width(),
        a.height(),
        d.map(|(a, b)| (a - b) * (a - b)).collect(),
    )
}

impl SampleCheck {
    /// The trust in the HR picture `x` against the current frame's
    /// `samples` under `obs`, in `[0, 1]` on their grid; `codes` converts
    /// 8-bit codes to the plane's depth (its peak over 255).
    pub fn trust(&self, obs: &Observation, x: &Plane, samples: &Samples, codes: f32) -> Plane {
        let mut v = gaussian_blur(&squared_diff(&obs.degrade(x), samples.y), 1.0);
        let n2 = (self.noise * codes).powi(2);
        for (e, &t) in v.data_mut().iter_mut().zip(samples.texture.data()) {
            let tol = (2.0 * (n2 + self.texture * t)).max(f32::MIN_POSITIVE);
            *e = -*e / tol;
        }
        exp_in_place(v.data_mut());
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::sample_luma;
    use crate::interp::{Grid, Method, resize_plane};
    use crate::observe::Blur;

    fn mean(p: &Plane) -> f32 {
        p.data().iter().sum::<f32>() / p.data().len() as f32
    }

    /// A shifted copy of `p` (edges clamped), by whole pixels.
    fn shifted(p: &Plane, dx: isize, dy: isize) -> Plane {
        Plane::from_fn(p.width(), p.height(), |x, y| {
            p.get_clamped(x as isize + dx, y as isize + dy)
        })
    }

    #[test]
    fn a_right_prior_is_trusted_and_a_shifted_one_is_not() {
        let truth = sample_luma();
        let check = SampleCheck {
            noise: 0.5,
            texture: 0.5,
        };
        for blur in [Blur::None, Blur::Bicubic] {
            let obs = Observation::new(truth.width(), truth.height(), 2, blur);
            let y = obs.degrade(&truth);
            let samples = Samples::new(&y);
            let right = check.trust(&obs, &truth, &samples, 1.0);
            assert!(right.data().iter().all(|&v| v == 1.0), "{blur:?}");
            // The previous output 3 HR px off: distrusted over most of
            // a real frame, and never trusted more than the right one.
            let wrong = check.trust(&obs, &shifted(&truth, 3, 0), &samples, 1.0);
            assert!(wrong.data().iter().all(|&v| (0.0..=1.0).contains(&v)));
            assert!(mean(&wrong) < 0.5, "{blur:?}: {}", mean(&wrong));
        }
    }

    #[test]
    fn texture_tolerates_what_a_fill_leaves_there() {
        // The single-frame interpolation of the same frame as the prior:
        // right at the samples under decimation, so trusted, and under the
        // bicubic model trusted more where the frame is textured than the
        // same residual would be in a flat region.
        let truth = sample_luma();
        let obs = Observation::new(truth.width(), truth.height(), 2, Blur::Bicubic);
        let y = obs.degrade(&truth);
        let (w, h) = (truth.width(), truth.height());
        let interp = resize_plane(&y, 2, w, h, Method::Lanczos3, Grid::Centred);
        let strict = SampleCheck {
            noise: 0.5,
            texture: 0.0,
        };
        let tolerant = SampleCheck {
            texture: 0.5,
            ..strict
        };
        let samples = Samples::new(&y);
        let (a, b) = (
            mean(&strict.trust(&obs, &interp, &samples, 1.0)),
            mean(&tolerant.trust(&obs, &interp, &samples, 1.0)),
        );
        assert!(b > a, "{b} vs {a}");
        let dec = Observation::new(w, h, 2, Blur::None);
        let yd = dec.degrade(&truth);
        let bicubic = resize_plane(&yd, 2, w, h, Method::Bicubic, Grid::Dec);
        let t = strict.trust(&dec, &bicubic, &Samples::new(&yd), 1.0);
        assert!(mean(&t) > 0.99, "{}", mean(&t));
    }
}
