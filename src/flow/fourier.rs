//! Frequency-domain registration after Vandewalle, Suesstrunk and
//! Vetterli (2006): one rotation and one shift for the whole frame.
//!
//! 1. Rotation ([`Params::rotation`]): both frames, less their mean,
//!    under a circular Tukey window centred on the frame (a window that a
//!    rotation about the centre leaves unchanged), are transformed; their
//!    amplitude spectra `|F|` do not depend on the shift, and rotate with
//!    the picture. Each is sampled in polar coordinates (physical
//!    frequency, so non-square frames are handled) over a radial band
//!    ([`Params::band`], which leaves out the low frequencies the window
//!    dominates and the high ones aliasing dominates) and summed over
//!    the radius into a function of the angle on `[0, 180)` degrees, at
//!    [`Params::angle_step`]. The angle maximising the circular
//!    correlation of the two functions (within [`Params::max_angle`]),
//!    refined by a parabola through the peak and its neighbours, is the
//!    rotation.
//! 2. Shift: A is turned by the rotation about the frame centre
//!    (bicubic), and phase correlation of it and B under a separable
//!    Tukey window gives the shift: the peak of the inverse transform of
//!    the normalised cross-power spectrum, with a parabolic sub-pixel fit,
//!    then [`Params::refine`] rounds of Vandewalle's phase-plane fit: B is
//!    resampled at the current shift (bicubic), and the weighted
//!    least-squares plane through the phase of the cross-power spectrum at
//!    low frequencies ([`Params::shift_band`]) is the residual shift. The
//!    rounds remove the windowing bias: at convergence the two windowed
//!    pictures coincide.
//! 3. Up to [`Params::rounds`] times, the residual rotation between the
//!    turned A and B moved back by its shift (as in 2, one phase-plane
//!    round) is estimated as in 1 and
//!    added: the window sees different content in two shifted frames,
//!    which biases the first estimate (0.4 degrees for a 1.5 px shift on
//!    88x72 views), but not in frames that differ by a rotation about the
//!    centre alone. The shift is then estimated again as in 2.
//!
//! Transforms are planned once per call (rustfft, any size), rows and
//! columns in parallel, the two real frames of a pair in one complex
//! transform. Intensities may be in any range (constant frames
//! register as no motion).

use std::sync::Arc;

use nalgebra::{Matrix2, Vector2};
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use super::Flow;
use super::global::Motion;
use crate::frame::Plane;
use crate::ops::sample::sample_bicubic;

/// Registration parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Estimate the rotation too (else only the shift).
    pub rotation: bool,
    /// Largest rotation searched, degrees either way (at most 90: the
    /// amplitude spectrum repeats every 180 degrees).
    pub max_angle: f64,
    /// Step of the angular search, degrees (refined by a parabola).
    pub angle_step: f64,
    /// Radial band of the rotation estimate, cycles per pixel (Nyquist is 0.5).
    pub band: (f64, f64),
    /// Highest frequency, cycles per pixel, of the phase-plane fit.
    pub shift_band: f64,
    /// Rounds of the phase-plane refinement of the shift.
    pub refine: usize,
    /// Rounds of re-estimating the rotation between A turned by the
    /// estimate and B moved back by the shift (then the shift again).
    pub rounds: usize,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            rotation: true,
            max_angle: 30.0,
            angle_step: 0.1,
            band: (0.03, 0.2),
            shift_band: 0.1,
            refine: 3,
            rounds: 4,
        }
    }
}

/// A global rotation and shift from A to B: pixel `x` of A is at
/// `R(angle) (x - c) + c + shift` in B, with `c` the frame centre
/// (`((w - 1) / 2, (h - 1) / 2)`, pixel centres at integers) and
/// `R = [[cos, -sin], [sin, cos]]` in pixel coordinates (x right, y down,
/// so a positive angle turns the picture clockwise on screen).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Registration {
    /// Radians.
    pub angle: f64,
    /// Pixels.
    pub shift: (f64, f64),
}

impl Registration {
    /// The motion of a `w` x `h` frame.
    pub fn to_motion(&self, w: usize, h: usize) -> Motion {
        let (cx, cy) = centre(w, h);
        let (s, c) = self.angle.sin_cos();
        let (tx, ty) = self.shift;
        Motion {
            h: [
                [c, -s, cx - c * cx + s * cy + tx],
                [s, c, cy - s * cx - c * cy + ty],
                [0.0, 0.0, 1.0],
            ],
        }
    }
}

/// The frame centre.
fn centre(w: usize, h: usize) -> (f64, f64) {
    ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0)
}

/// The dense field of [`register`]'s motion. `init` is ignored: the
/// registration is global and needs no starting point.
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let _ = init;
    let (w, h) = (a.width(), a.height());
    register(a, b, p).to_motion(w, h).to_flow(w, h)
}

/// Global rotation (radians, about the frame centre) and shift from `a`
/// to `b` (planes of one size), see the module doc.
pub fn register(a: &Plane, b: &Plane, p: &Params) -> Registration {
    let (w, h) = (a.width(), a.height());
    let none = Registration {
        angle: 0.0,
        shift: (0.0, 0.0),
    };
    if w == 0 || h == 0 {
        return none;
    }
    let fft = Fft2::new(w, h);
    let rotating = p.rotation && w >= 8 && h >= 8;
    let mut angle = if rotating {
        rotation(a, b, &fft, p)
    } else {
        0.0
    };
    let turned = |angle: f64| {
        if angle != 0.0 {
            rotate(a, angle)
        } else {
            a.clone()
        }
    };
    if rotating {
        // Alternate: with B moved back by the shift, the two frames differ
        // by a rotation about the centre alone, so the window sees the
        // same content in both and the residual rotation is unbiased.
        for _ in 0..p.rounds {
            let ar = turned(angle);
            let t = shift(&ar, b, &fft, p, 1);
            let da = rotation(&ar, &translate(b, t), &fft, p);
            angle += da;
            // 0.005 degrees.
            if da.abs() < 1e-4 {
                break;
            }
        }
    }
    let shift = shift(&turned(angle), b, &fft, p, p.refine);
    let r = Registration { angle, shift };
    if r.angle.is_finite() && r.shift.0.is_finite() && r.shift.1.is_finite() {
        r
    } else {
        none
    }
}

type C = Complex<f64>;

/// 2-D transforms of one size, planned once.
struct Fft2 {
    w: usize,
    h: usize,
    rows: Arc<dyn Fft<f64>>,
    cols: Arc<dyn Fft<f64>>,
    irows: Arc<dyn Fft<f64>>,
    icols: Arc<dyn Fft<f64>>,
}

impl Fft2 {
    fn new(w: usize, h: usize) -> Self {
        let mut pl = FftPlanner::new();
        Fft2 {
            w,
            h,
            rows: pl.plan_fft_forward(w),
            cols: pl.plan_fft_forward(h),
            irows: pl.plan_fft_inverse(w),
            icols: pl.plan_fft_inverse(h),
        }
    }

    /// Forward transform in place (row-major, unnormalised).
    fn forward(&self, d: &mut [C]) {
        self.run(d, &self.rows, &self.cols);
    }

    /// Inverse transform in place (unnormalised).
    fn inverse(&self, d: &mut [C]) {
        self.run(d, &self.irows, &self.icols);
    }

    /// The spectra of two real arrays from one complex transform of
    /// `a + i b` (`F_a(k) = (Z(k) + conj Z(-k)) / 2`,
    /// `F_b(k) = (Z(k) - conj Z(-k)) / 2i`).
    fn forward_pair(&self, a: &[C], b: &[C]) -> (Vec<C>, Vec<C>) {
        let (w, h) = (self.w, self.h);
        let mut z: Vec<C> = a.iter().zip(b).map(|(x, y)| C::new(x.re, y.re)).collect();
        self.forward(&mut z);
        let mut fa = vec![C::default(); w * h];
        let mut fb = vec![C::default(); w * h];
        fa.par_chunks_mut(w)
            .zip(fb.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (ra, rb))| {
                let ny = (h - y) % h;
                for x in 0..w {
                    let zk = z[y * w + x];
                    let zc = z[ny * w + (w - x) % w].conj();
                    ra[x] = (zk + zc) * 0.5;
                    rb[x] = (zk - zc) * C::new(0.0, -0.5);
                }
            });
        (fa, fb)
    }

    fn run(&self, d: &mut [C], rows: &Arc<dyn Fft<f64>>, cols: &Arc<dyn Fft<f64>>) {
        const BLOCK: usize = 16;
        let (w, h) = (self.w, self.h);
        d.par_chunks_mut(w * BLOCK).for_each(|c| rows.process(c));
        let mut t = transpose(d, w, h);
        t.par_chunks_mut(h * BLOCK).for_each(|c| cols.process(c));
        d.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            row.iter_mut()
                .enumerate()
                .for_each(|(x, o)| *o = t[x * h + y])
        });
    }
}

/// The transpose of a row-major `w` x `h` array (`h` x `w`... as `w` rows of `h`).
fn transpose(d: &[C], w: usize, h: usize) -> Vec<C> {
    let mut t = vec![C::default(); w * h];
    t.par_chunks_mut(h).enumerate().for_each(|(x, col)| {
        col.iter_mut()
            .enumerate()
            .for_each(|(y, o)| *o = d[y * w + x])
    });
    t
}

/// The Tukey taper at `t` in `[0, 1]` (0 at the ends, 1 in the middle
/// `1 - alpha`).
fn tukey(t: f64, alpha: f64) -> f64 {
    let e = t.min(1.0 - t);
    if e <= 0.0 {
        0.0
    } else if e >= alpha / 2.0 {
        1.0
    } else {
        0.5 * (1.0 - (std::f64::consts::PI * e / (alpha / 2.0)).cos())
    }
}

/// A separable Tukey window (taper 0.5 of each side).
fn window_separable(w: usize, h: usize) -> Vec<f64> {
    let wx: Vec<f64> = (0..w)
        .map(|x| tukey((x as f64 + 0.5) / w as f64, 0.5))
        .collect();
    let wy: Vec<f64> = (0..h)
        .map(|y| tukey((y as f64 + 0.5) / h as f64, 0.5))
        .collect();
    wy.iter()
        .flat_map(|&a| wx.iter().map(move |&b| a * b))
        .collect()
}

/// A circular Tukey window on the largest centred disc (the outer half of
/// its radius tapered).
fn window_circular(w: usize, h: usize) -> Vec<f64> {
    let (cx, cy) = centre(w, h);
    let r = w.min(h) as f64 / 2.0;
    (0..h)
        .flat_map(|y| {
            (0..w).map(move |x| {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt() / r;
                tukey(0.5 * (1.0 - d).max(0.0), 1.0)
            })
        })
        .collect()
}

/// `(p - mean) * win` as complex samples, the mean weighted by the window.
fn windowed(p: &Plane, win: &[f64]) -> Vec<C> {
    let (s, n) = p
        .data()
        .iter()
        .zip(win)
        .fold((0.0, 0.0), |(s, n), (&v, &k)| (s + k * v as f64, n + k));
    let mean = if n > 0.0 { s / n } else { 0.0 };
    p.data()
        .iter()
        .zip(win)
        .map(|(&v, &k)| C::new((v as f64 - mean) * k, 0.0))
        .collect()
}

/// The rotation from `a` to `b`, radians.
fn rotation(a: &Plane, b: &Plane, fft: &Fft2, p: &Params) -> f64 {
    let win = window_circular(fft.w, fft.h);
    let (fa, fb) = fft.forward_pair(&windowed(a, &win), &windowed(b, &win));
    let step = p.angle_step.clamp(1e-3, 10.0);
    let n = (180.0 / step).round().max(4.0) as usize;
    let step = 180.0 / n as f64;
    let (ha, hb) = rayon::join(|| angular(&fa, fft, p, n), || angular(&fb, fft, p, n));
    let k = ((p.max_angle.clamp(0.0, 90.0) / step).round() as isize).min(n as isize / 2 - 1);
    let corr: Vec<f64> = (-k..=k)
        .into_par_iter()
        .map(|s| {
            (0..n)
                .map(|j| ha[j] * hb[(j as isize + s).rem_euclid(n as isize) as usize])
                .sum()
        })
        .collect();
    let (best, &cmax) = corr
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.total_cmp(y.1))
        .expect("at least one angle");
    if !(cmax > 0.0 && cmax.is_finite()) {
        return 0.0;
    }
    let frac = if best > 0 && best + 1 < corr.len() {
        parabola(corr[best - 1], corr[best], corr[best + 1])
    } else {
        0.0
    };
    ((best as f64 - k as f64 + frac) * step).to_radians()
}

/// The amplitude spectrum summed over the radial band, at `n` angles on
/// `[0, 180)` degrees, less its mean.
fn angular(f: &[C], fft: &Fft2, p: &Params, n: usize) -> Vec<f64> {
    let (w, h) = (fft.w, fft.h);
    let amp: Vec<f64> = f.iter().map(|c| c.norm()).collect();
    let (lo, hi) = (p.band.0.max(0.0), p.band.1.min(0.5 * 2f64.sqrt()));
    let dr = 0.5 / w.max(h) as f64;
    let nr = ((hi - lo) / dr).ceil().max(1.0) as usize;
    let mut out: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (s, c) = (std::f64::consts::PI * i as f64 / n as f64).sin_cos();
            (0..nr)
                .map(|r| {
                    let rho = lo + (r as f64 + 0.5) * (hi - lo) / nr as f64;
                    periodic_bilinear(&amp, w, h, rho * c * w as f64, rho * s * h as f64)
                })
                .sum()
        })
        .collect();
    let mean = out.iter().sum::<f64>() / n as f64;
    out.iter_mut().for_each(|v| *v -= mean);
    out
}

/// Bilinear sample of a periodic `w` x `h` array at bin `(x, y)`.
fn periodic_bilinear(d: &[f64], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (tx, ty) = (x - fx, y - fy);
    let x0 = (fx as i64).rem_euclid(w as i64) as usize;
    let y0 = (fy as i64).rem_euclid(h as i64) as usize;
    let (x1, y1) = ((x0 + 1) % w, (y0 + 1) % h);
    let top = d[y0 * w + x0] + tx * (d[y0 * w + x1] - d[y0 * w + x0]);
    let bot = d[y1 * w + x0] + tx * (d[y1 * w + x1] - d[y1 * w + x0]);
    top + ty * (bot - top)
}

/// The offset of a parabola's vertex through three equally spaced values
/// (in `[-0.5, 0.5]`; 0 where they are not a maximum).
fn parabola(l: f64, c: f64, r: f64) -> f64 {
    let den = l - 2.0 * c + r;
    if den < 0.0 {
        (0.5 * (l - r) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// `a` turned by `angle` about the frame centre: `out(R (x - c) + c) = a(x)`.
fn rotate(a: &Plane, angle: f64) -> Plane {
    let (w, h) = (a.width(), a.height());
    let (cx, cy) = centre(w, h);
    let (s, c) = angle.sin_cos();
    let mut out = Plane::new(w, h);
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            let dy = y as f64 - cy;
            for (x, o) in row.iter_mut().enumerate() {
                let dx = x as f64 - cx;
                let (sx, sy) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
                *o = sample_bicubic(a, sx as f32, sy as f32);
            }
        });
    out
}

/// `b(x + t)` (bicubic).
fn translate(b: &Plane, t: (f64, f64)) -> Plane {
    let w = b.width();
    let mut out = Plane::new(w, b.height());
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                *o = sample_bicubic(b, (x as f64 + t.0) as f32, (y as f64 + t.1) as f32);
            }
        });
    out
}

/// The shift from `a` to `b`: phase correlation, then phase-plane rounds.
fn shift(a: &Plane, b: &Plane, fft: &Fft2, p: &Params, refine: usize) -> (f64, f64) {
    let (w, h) = (fft.w, fft.h);
    let win = window_separable(w, h);
    let spectrum = |p: &Plane| {
        let mut f = windowed(p, &win);
        fft.forward(&mut f);
        f
    };
    let (fa, fb) = fft.forward_pair(&windowed(a, &win), &windowed(b, &win));
    // Normalised cross-power spectrum; its inverse peaks at the shift.
    let mut q: Vec<C> = fb
        .iter()
        .zip(&fa)
        .map(|(&x, &y)| {
            let c = x * y.conj();
            let m = c.norm();
            if m > 1e-300 { c / m } else { C::default() }
        })
        .collect();
    fft.inverse(&mut q);
    // The first highest peak; none at all (constant frames) is no shift.
    let (imax, peak) = q
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(bi, bv), (i, c)| {
            if c.re > bv { (i, c.re) } else { (bi, bv) }
        });
    if !peak.is_finite() || peak <= 1e-9 * (w * h) as f64 {
        return (0.0, 0.0);
    }
    let (px, py) = (imax % w, imax / w);
    let at = |x: usize, y: usize| q[y * w + x].re;
    let fx = if w >= 3 {
        parabola(at((px + w - 1) % w, py), at(px, py), at((px + 1) % w, py))
    } else {
        0.0
    };
    let fy = if h >= 3 {
        parabola(at(px, (py + h - 1) % h), at(px, py), at(px, (py + 1) % h))
    } else {
        0.0
    };
    let signed = |i: usize, n: usize| {
        if i > n / 2 {
            i as f64 - n as f64
        } else {
            i as f64
        }
    };
    let mut t = (signed(px, w) + fx, signed(py, h) + fy);
    for _ in 0..refine {
        let fbt = spectrum(&translate(b, t));
        let d = phase_plane(&fa, &fbt, w, h, p.shift_band);
        t = (t.0 + d.0, t.1 + d.1);
        if d.0.abs().max(d.1.abs()) < 1e-4 {
            break;
        }
    }
    t
}

/// The shift `d` from the picture of `fa` to that of `fb` by the weighted
/// least-squares plane `phase(fb conj(fa)) = -2 pi k . d` over the
/// frequencies `k` (cycles per pixel) up to `band` on both axes, weighted
/// by the cross-power's magnitude.
fn phase_plane(fa: &[C], fb: &[C], w: usize, h: usize, band: f64) -> (f64, f64) {
    let tau = 2.0 * std::f64::consts::PI;
    let mut m = Matrix2::<f64>::zeros();
    let mut g = Vector2::<f64>::zeros();
    let freq = |i: usize, n: usize| {
        let s = if i > n / 2 {
            i as f64 - n as f64
        } else {
            i as f64
        };
        s / n as f64
    };
    for j in 0..h {
        let ky = freq(j, h);
        if ky.abs() > band {
            continue;
        }
        for i in 0..w {
            let kx = freq(i, w);
            if kx.abs() > band || (i == 0 && j == 0) {
                continue;
            }
            let c = fb[j * w + i] * fa[j * w + i].conj();
            let wt = c.norm();
            if !wt.is_finite() || wt <= 0.0 {
                continue;
            }
            let row = Vector2::new(-tau * kx, -tau * ky);
            m += wt * row * row.transpose();
            g += wt * c.arg() * row;
        }
    }
    match m.try_inverse() {
        Some(inv) if m.determinant() > 1e-12 * m.trace().powi(2) => {
            let d = inv * g;
            if d.iter().all(|v| v.is_finite()) {
                (d[0], d[1])
            } else {
                (0.0, 0.0)
            }
        }
        _ => (0.0, 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_of_a_registration() {
        let r = Registration {
            angle: 0.1,
            shift: (1.5, -2.0),
        };
        let m = r.to_motion(11, 9);
        // The centre moves by the shift alone.
        let (x, y) = m.apply(5.0, 4.0);
        assert!((x - 6.5).abs() < 1e-12 && (y - 2.0).abs() < 1e-12);
        // A point right of the centre turns towards +y (down).
        let (x, y) = m.apply(6.0, 4.0);
        assert!((x - (5.0 + 0.1f64.cos() + 1.5)).abs() < 1e-12);
        assert!((y - (4.0 + 0.1f64.sin() - 2.0)).abs() < 1e-12);
    }

    #[test]
    fn integer_shift_of_a_pattern() {
        let a = Plane::from_fn(40, 30, |x, y| {
            ((x as f32 * 0.7).sin() + (y as f32 * 0.45).cos() * (x as f32 * 0.2).sin()) * 0.5
        });
        let b = Plane::from_fn(40, 30, |x, y| a.get_clamped(x as isize - 3, y as isize + 2));
        let p = Params {
            rotation: false,
            ..Params::default()
        };
        let r = register(&a, &b, &p);
        assert!(
            (r.shift.0 - 3.0).abs() < 0.05 && (r.shift.1 + 2.0).abs() < 0.05,
            "{r:?}"
        );
    }

    #[test]
    fn constant_and_tiny_frames() {
        let p = Params::default();
        for (w, h) in [(0, 0), (1, 1), (2, 3), (5, 1), (9, 8), (40, 30)] {
            let a = Plane::filled(w, h, 0.5);
            let r = register(&a, &a, &p);
            assert_eq!(r.angle, 0.0, "{w}x{h}");
            assert!(
                r.shift.0.abs() < 1e-9 && r.shift.1.abs() < 1e-9,
                "{w}x{h} {r:?}"
            );
            assert!(flow(&a, &a, &p, None).is_finite());
            let b = Plane::from_fn(w, h, |x, y| ((x * 7 + y * 3) % 5) as f32);
            assert!(flow(&a, &b, &p, None).is_finite());
            assert!(flow(&b, &b, &p, None).is_finite());
        }
    }
}
