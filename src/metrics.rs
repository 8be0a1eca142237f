//! Quality metrics: PSNR and SSIM of one plane against another.
//!
//! This module owns the figures flowsr reports about its own output, and they
//! are meant to agree with the project's reference tools
//! (`shared/tools/y4m.py`, `compare.py`) to floating-point rounding.
//!
//! Conventions:
//! - **Arithmetic** is in `f64` throughout; samples are the frame's `f32`
//!   code values (0..=255 for 8-bit, 0..=1023 for 10-bit, ...).
//! - **Peak** is the depth's largest code value ([`PixelFormat::max_value`]):
//!   255 for 8-bit, 1023 for 10-bit. That is the same PSNR as EVAL.md's
//!   "scale to 8 bit, then peak 255", and SSIM's constants scale with it
//!   (`C1 = (0.01 L)^2`, `C2 = (0.03 L)^2`).
//! - **Crop**: `crop` pixels are removed from each of the four sides before
//!   anything is measured (EVAL.md uses 8 on the HR luma). For chroma planes
//!   the luma crop is divided by the subsampling factor in that direction,
//!   rounded up: with 4:2:0 and crop 8 the chroma crop is 4 each way; with
//!   4:2:2 and crop 3 it is 2 horizontally and 3 vertically.
//! - **SSIM** is Wang et al. 2004 exactly as `y4m.py` computes it: an 11x11
//!   Gaussian window (sigma 1.5, normalised), "valid" filtering only (the map
//!   is 10 pixels smaller than the cropped plane each way), the mean of the
//!   map. A cropped plane smaller than 11x11 has no SSIM: [`ssim`] returns
//!   `None` and the report shows `-` (no smaller window is substituted).
//! - **PSNR** of identical planes is `f64::INFINITY`, and a stream mean over
//!   frames that include one is infinite too (as `compare.py`'s is).
//!
//! [`compare`] pairs two streams frame by frame and returns a [`Report`] of
//! per-plane means; sizes, formats and frame counts must agree
//! ([`Error::Mismatch`] otherwise).

use rayon::prelude::*;

use crate::frame::Plane;

/// Side of the SSIM window.
pub const SSIM_WINDOW: usize = 11;
/// Standard deviation of the SSIM window's Gaussian.
pub const SSIM_SIGMA: f64 = 1.5;

/// Output rows of the SSIM map per parallel task.
const BAND: usize = 32;

/// PSNR in dB of `b` against `a` with `crop` pixels removed from each side.
///
/// `f64::INFINITY` when the cropped planes are identical.
///
/// # Panics
/// If the planes differ in size or the crop leaves no pixels.
pub fn psnr(a: &Plane, b: &Plane, peak: f64, crop: usize) -> f64 {
    psnr_xy(a, b, peak, crop, crop)
}

/// [`psnr`] with separate horizontal (`crop_x`, left and right) and vertical
/// (`crop_y`, top and bottom) crops, as chroma planes need.
///
/// # Panics
/// If the planes differ in size or the crop leaves no pixels.
pub fn psnr_xy(a: &Plane, b: &Plane, peak: f64, crop_x: usize, crop_y: usize) -> f64 {
    let (w, h) = cropped_size(a, b, crop_x, crop_y);
    assert!(
        w > 0 && h > 0,
        "crop {crop_x}x{crop_y} leaves nothing of a {}x{} plane",
        a.width(),
        a.height()
    );
    let mut sum = 0.0f64;
    for y in crop_y..crop_y + h {
        let ra = &a.row(y)[crop_x..crop_x + w];
        let rb = &b.row(y)[crop_x..crop_x + w];
        sum += ra
            .iter()
            .zip(rb)
            .map(|(&p, &q)| {
                let d = p as f64 - q as f64;
                d * d
            })
            .sum::<f64>();
    }
    let mse = sum / (w * h) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (peak * peak / mse).log10()
    }
}

/// Mean SSIM of `b` against `a` with `crop` pixels removed from each side.
///
/// `None` when the cropped planes are smaller than the 11x11 window in either
/// direction (there is no valid window position).
///
/// # Panics
/// If the planes differ in size.
pub fn ssim(a: &Plane, b: &Plane, peak: f64, crop: usize) -> Option<f64> {
    ssim_xy(a, b, peak, crop, crop)
}

/// [`ssim`] with separate horizontal and vertical crops.
///
/// # Panics
/// If the planes differ in size.
pub fn ssim_xy(a: &Plane, b: &Plane, peak: f64, crop_x: usize, crop_y: usize) -> Option<f64> {
    let (w, h) = cropped_size(a, b, crop_x, crop_y);
    if w < SSIM_WINDOW || h < SSIM_WINDOW {
        return None;
    }
    let g = gaussian_window();
    let c1 = (0.01 * peak) * (0.01 * peak);
    let c2 = (0.03 * peak) * (0.03 * peak);
    let ow = w - (SSIM_WINDOW - 1);
    let oh = h - (SSIM_WINDOW - 1);
    // Each band of output rows filters its own input rows horizontally
    // (10 rows of overlap with the next band), then vertically. Band sums are
    // added in order, so the result does not depend on the thread count.
    let band_sums: Vec<f64> = (0..oh.div_ceil(BAND))
        .into_par_iter()
        .map(|band| {
            let oy0 = band * BAND;
            let oy1 = (oy0 + BAND).min(oh);
            let rows = oy1 - oy0 + SSIM_WINDOW - 1;
            // Horizontally filtered a, b, a*a, b*b, a*b: [quantity][row][x].
            let mut hz = vec![0.0f64; 5 * rows * ow];
            let mut line = vec![0.0f64; 5 * w];
            for r in 0..rows {
                let y = crop_y + oy0 + r;
                let ra = &a.row(y)[crop_x..crop_x + w];
                let rb = &b.row(y)[crop_x..crop_x + w];
                let (la, rest) = line.split_at_mut(w);
                let (lb, rest) = rest.split_at_mut(w);
                let (laa, rest) = rest.split_at_mut(w);
                let (lbb, lab) = rest.split_at_mut(w);
                for x in 0..w {
                    let p = ra[x] as f64;
                    let q = rb[x] as f64;
                    la[x] = p;
                    lb[x] = q;
                    laa[x] = p * p;
                    lbb[x] = q * q;
                    lab[x] = p * q;
                }
                for (qi, src) in [&*la, &*lb, &*laa, &*lbb, &*lab].into_iter().enumerate() {
                    let out = &mut hz[(qi * rows + r) * ow..(qi * rows + r + 1) * ow];
                    filter_valid(src, &g, out);
                }
            }
            let mut v = vec![0.0f64; 5 * ow];
            let mut sum = 0.0f64;
            for r in 0..oy1 - oy0 {
                v.fill(0.0);
                for qi in 0..5 {
                    let vq = &mut v[qi * ow..(qi + 1) * ow];
                    for (k, &gk) in g.iter().enumerate() {
                        let src = &hz[(qi * rows + r + k) * ow..(qi * rows + r + k + 1) * ow];
                        for (o, &s) in vq.iter_mut().zip(src) {
                            *o += gk * s;
                        }
                    }
                }
                let (mu_a, rest) = v.split_at(ow);
                let (mu_b, rest) = rest.split_at(ow);
                let (e_aa, rest) = rest.split_at(ow);
                let (e_bb, e_ab) = rest.split_at(ow);
                let mut row_sum = 0.0f64;
                for x in 0..ow {
                    let (ma, mb) = (mu_a[x], mu_b[x]);
                    let saa = e_aa[x] - ma * ma;
                    let sbb = e_bb[x] - mb * mb;
                    let sab = e_ab[x] - ma * mb;
                    row_sum += ((2.0 * ma * mb + c1) * (2.0 * sab + c2))
                        / ((ma * ma + mb * mb + c1) * (saa + sbb + c2));
                }
                sum += row_sum;
            }
            sum
        })
        .collect();
    Some(band_sums.iter().sum::<f64>() / (ow * oh) as f64)
}

/// The normalised 11-tap Gaussian, sigma 1.5.
fn gaussian_window() -> [f64; SSIM_WINDOW] {
    let c = (SSIM_WINDOW / 2) as f64;
    let mut g = [0.0f64; SSIM_WINDOW];
    for (i, v) in g.iter_mut().enumerate() {
        let d = i as f64 - c;
        *v = (-(d * d) / (2.0 * SSIM_SIGMA * SSIM_SIGMA)).exp();
    }
    let s: f64 = g.iter().sum();
    for v in &mut g {
        *v /= s;
    }
    g
}

/// "Valid" 1-D filtering: `out[x] = sum_k g[k] * src[x + k]`.
fn filter_valid(src: &[f64], g: &[f64; SSIM_WINDOW], out: &mut [f64]) {
    debug_assert_eq!(out.len() + SSIM_WINDOW - 1, src.len());
    out.fill(0.0);
    for (k, &gk) in g.iter().enumerate() {
        for (o, &s) in out.iter_mut().zip(&src[k..]) {
            *o += gk * s;
        }
    }
}

/// Size left after cropping; panics if the planes differ in size.
fn cropped_size(a: &Plane, b: &Plane, crop_x: usize, crop_y: usize) -> (usize, usize) {
    assert!(
        a.width() == b.width() && a.height() == b.height(),
        "plane sizes differ: {}x{} and {}x{}",
        a.width(),
        a.height(),
        b.width(),
        b.height()
    );
    (
        a.width().saturating_sub(2 * crop_x),
        a.height().saturating_sub(2 * crop_y),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random plane (xorshift), values in 0..=max.
    fn noise(w: usize, h: usize, seed: u64, max: u32) -> Plane {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        Plane::from_fn(w, h, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % (max as u64 + 1)) as f32
        })
    }

    /// A smooth image plus noise, so SSIM is neither ~0 nor ~1.
    fn textured(w: usize, h: usize, seed: u64) -> Plane {
        let n = noise(w, h, seed, 40);
        Plane::from_fn(w, h, |x, y| {
            let v = 100.0 + 60.0 * ((x as f32) * 0.4).sin() * ((y as f32) * 0.3).cos();
            v + n.get(x, y)
        })
    }

    /// Straightforward 2-D SSIM: per-window loops, centred moments.
    fn ssim_naive(a: &Plane, b: &Plane, peak: f64, crop: usize) -> f64 {
        let g = gaussian_window();
        let (w, h) = (a.width() - 2 * crop, a.height() - 2 * crop);
        let c1 = (0.01 * peak) * (0.01 * peak);
        let c2 = (0.03 * peak) * (0.03 * peak);
        let at = |p: &Plane, x: usize, y: usize| p.get(x + crop, y + crop) as f64;
        let mut sum = 0.0;
        let (ow, oh) = (w - 10, h - 10);
        for oy in 0..oh {
            for ox in 0..ow {
                let (mut ma, mut mb) = (0.0, 0.0);
                for j in 0..11 {
                    for i in 0..11 {
                        let wt = g[i] * g[j];
                        ma += wt * at(a, ox + i, oy + j);
                        mb += wt * at(b, ox + i, oy + j);
                    }
                }
                let (mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0);
                for j in 0..11 {
                    for i in 0..11 {
                        let wt = g[i] * g[j];
                        let da = at(a, ox + i, oy + j) - ma;
                        let db = at(b, ox + i, oy + j) - mb;
                        saa += wt * da * da;
                        sbb += wt * db * db;
                        sab += wt * da * db;
                    }
                }
                sum += ((2.0 * ma * mb + c1) * (2.0 * sab + c2))
                    / ((ma * ma + mb * mb + c1) * (saa + sbb + c2));
            }
        }
        sum / (ow * oh) as f64
    }

    #[test]
    fn psnr_of_one_code_offset() {
        let a = noise(20, 13, 1, 200);
        let b = Plane::from_fn(20, 13, |x, y| a.get(x, y) + 1.0);
        let want = 10.0 * (255.0f64 * 255.0).log10();
        assert!((psnr(&a, &b, 255.0, 0) - want).abs() < 1e-12);
        assert!((want - 48.1308).abs() < 1e-4);
        // 10-bit: offset 4 codes, peak 1023.
        let b = Plane::from_fn(20, 13, |x, y| a.get(x, y) - 4.0);
        let want = 10.0 * (1023.0f64 * 1023.0 / 16.0).log10();
        assert!((psnr(&a, &b, 1023.0, 0) - want).abs() < 1e-12);
    }

    #[test]
    fn psnr_identical_is_infinite() {
        let a = noise(9, 7, 2, 255);
        assert_eq!(psnr(&a, &a.clone(), 255.0, 0), f64::INFINITY);
    }

    #[test]
    fn psnr_crop_excludes_the_border() {
        let a = noise(16, 12, 3, 255);
        // b differs from a only in a 2-pixel border.
        let b = Plane::from_fn(16, 12, |x, y| {
            let border = x < 2 || y < 2 || x >= 14 || y >= 10;
            if border {
                a.get(x, y) + 50.0
            } else {
                a.get(x, y)
            }
        });
        assert_eq!(psnr(&a, &b, 255.0, 2), f64::INFINITY);
        assert!(psnr(&a, &b, 255.0, 1).is_finite());
        // Crop 1 keeps 14x10 = 140 pixels, of which the 1-pixel ring inside
        // it (2*14 + 2*8 = 44) differs by 50.
        let want = 10.0 * (255.0f64 * 255.0 / (44.0 * 2500.0 / 140.0)).log10();
        assert!((psnr(&a, &b, 255.0, 1) - want).abs() < 1e-12);
        // Separate crops: columns 0..2 and 14..16 out, rows 0..2 kept.
        assert!(psnr_xy(&a, &b, 255.0, 2, 1).is_finite());
        assert_eq!(psnr_xy(&a, &b, 255.0, 2, 2), f64::INFINITY);
    }

    #[test]
    #[should_panic(expected = "leaves nothing")]
    fn psnr_panics_when_crop_leaves_nothing() {
        let a = noise(8, 8, 4, 255);
        psnr(&a, &a, 255.0, 4);
    }

    #[test]
    fn ssim_of_identical_planes_is_one() {
        let a = textured(37, 29, 5);
        let s = ssim(&a, &a.clone(), 255.0, 3).unwrap();
        assert!((s - 1.0).abs() < 1e-15, "{s}");
    }

    #[test]
    fn ssim_matches_naive_2d() {
        for (w, h, crop, peak) in [
            (23, 17, 0, 255.0),
            (40, 31, 0, 255.0),
            (40, 31, 3, 255.0),
            (30, 57, 1, 255.0), // two bands of output rows
            (29, 80, 2, 1023.0),
            (11, 11, 0, 255.0), // a single window position
        ] {
            // 10-bit: the same pictures at four times the code values.
            let k = (peak / 255.0) as f32;
            let t = textured(w, h, w as u64);
            let n = noise(w, h, h as u64, 30);
            let a = Plane::from_fn(w, h, |x, y| t.get(x, y) * k);
            let b = Plane::from_fn(w, h, |x, y| (t.get(x, y) + n.get(x, y) - 15.0) * k);
            let fast = ssim(&a, &b, peak, crop).unwrap();
            let slow = ssim_naive(&a, &b, peak, crop);
            assert!(
                (fast - slow).abs() < 1e-9,
                "{w}x{h} crop {crop}: {fast} vs {slow}"
            );
            assert!(
                fast > 0.01 && fast < 0.99,
                "{w}x{h}: {fast} is not a useful test"
            );
            let swapped = ssim(&b, &a, peak, crop).unwrap();
            assert!((fast - swapped).abs() < 1e-12);
        }
    }

    #[test]
    fn ssim_of_a_shifted_ramp_is_the_luminance_term() {
        // b = a + d: variances and covariance are equal, so the contrast-
        // structure term is 1 and the map is l(mu_a, mu_a + d). On a linear
        // ramp the symmetric window's mean is the centre sample, exactly.
        let (w, h, d) = (31usize, 24usize, 7.0f64);
        let a = Plane::from_fn(w, h, |x, y| (20 + 3 * x + 2 * y) as f32);
        let b = Plane::from_fn(w, h, |x, y| a.get(x, y) + d as f32);
        let c1 = (0.01f64 * 255.0).powi(2);
        let mut want = 0.0;
        for oy in 0..h - 10 {
            for ox in 0..w - 10 {
                let mu = a.get(ox + 5, oy + 5) as f64;
                want += (2.0 * mu * (mu + d) + c1) / (mu * mu + (mu + d) * (mu + d) + c1);
            }
        }
        want /= ((w - 10) * (h - 10)) as f64;
        let got = ssim(&a, &b, 255.0, 0).unwrap();
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        assert!(got < 1.0 - 1e-4);
        // A constant plane: the closed form with a single mean.
        let (c, d) = (60.0f64, 20.0f64);
        let a = Plane::filled(15, 12, c as f32);
        let b = Plane::filled(15, 12, (c + d) as f32);
        let want = (2.0 * c * (c + d) + c1) / (c * c + (c + d) * (c + d) + c1);
        let got = ssim(&a, &b, 255.0, 0).unwrap();
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }

    #[test]
    fn ssim_of_a_plane_smaller_than_the_window_is_none() {
        let a = noise(10, 40, 6, 255);
        assert_eq!(ssim(&a, &a, 255.0, 0), None);
        let a = noise(40, 10, 6, 255);
        assert_eq!(ssim(&a, &a, 255.0, 0), None);
        let a = noise(20, 20, 6, 255);
        assert!(ssim(&a, &a, 255.0, 4).is_some()); // 12x12 left
        assert_eq!(ssim(&a, &a, 255.0, 5), None); // 10x10 left
        assert_eq!(ssim(&a, &a, 255.0, 50), None);
        assert!(ssim_xy(&a, &a, 255.0, 4, 0).is_some());
        assert_eq!(ssim_xy(&a, &a, 255.0, 0, 5), None);
    }
}
