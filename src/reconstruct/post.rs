//! Post-steps (placeholder until the Wiener/median branch lands).

use crate::frame::Plane;
use crate::observe::Blur;

pub fn psf(_blur: Blur, _scale: usize) -> Vec<f32> {
    vec![1.0]
}

pub fn wiener_deblur(p: &Plane, _psf: &[f32], _k: f32) -> Plane {
    p.clone()
}

pub fn median_denoise(p: &Plane, _radius: usize) -> Plane {
    p.clone()
}
