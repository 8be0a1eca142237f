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
//! - **PSNR cap**: a frame's PSNR ([`score_frame`], and so every report and
//!   `flowsr eval` table) is capped at [`psnr_cap`] dB, `6 x depth + 12`
//!   (60 dB at 8 bits, 72 at 10), as libvmaf caps it. Without a cap one frame
//!   reproduced exactly (a black frame) makes the mean over a clip infinite.
//!   The plane primitive [`psnr`] is uncapped: infinite for identical planes.
//!
//! [`compare`] pairs two streams frame by frame and returns a [`Report`] of
//! per-plane means; sizes, formats and frame counts must agree
//! ([`Error::Mismatch`] otherwise).

use std::fmt;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frame::{Chroma, Frame, PixelFormat, Plane};
use crate::io::Source;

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
    let mse = mse_xy(a, b, crop_x, crop_y);
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (peak * peak / mse).log10()
    }
}

/// The mean squared error of `b` against `a` with separate horizontal and
/// vertical crops (as [`psnr_xy`]), summed in f64 in raster order.
///
/// # Panics
/// If the planes differ in size or the crop leaves no pixels.
pub fn mse_xy(a: &Plane, b: &Plane, crop_x: usize, crop_y: usize) -> f64 {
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
        for (&p, &q) in ra.iter().zip(rb) {
            let d = (p - q) as f64;
            sum += d * d;
        }
    }
    sum / (w * h) as f64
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

/// Names of the planes in frame order.
pub const PLANE_NAMES: [&str; 3] = ["Y", "U", "V"];

/// The crop of plane `index` (0 = luma) of a `chroma` frame for a luma crop
/// of `crop`: chroma divides by the subsampling factor in each direction,
/// rounding up. Returns `(crop_x, crop_y)`.
pub fn plane_crop(chroma: Chroma, index: usize, crop: usize) -> (usize, usize) {
    if index == 0 {
        return (crop, crop);
    }
    let (sx, sy) = chroma.subsampling();
    (crop.div_ceil(sx), crop.div_ceil(sy))
}

/// The largest per-frame PSNR reported at `depth` bits: `6 x depth + 12` dB
/// (libvmaf's cap: 60 dB at 8 bits). An error below one code in a thousand
/// pixels is already past it, so the cap changes no score of a real upscale.
pub fn psnr_cap(depth: u8) -> f64 {
    6.0 * depth as f64 + 12.0
}

/// PSNR and SSIM of one plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneScore {
    /// dB, at most [`psnr_cap`] of the depth.
    pub psnr: f64,
    /// `None` when the cropped plane is smaller than the 11x11 window.
    pub ssim: Option<f64>,
}

/// Scores of one frame: Y, U, V (only Y for mono), in [`PLANE_NAMES`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameScore {
    pub planes: Vec<PlaneScore>,
}

fn describe(f: &Frame) -> String {
    format!(
        "{}x{} {} {}-bit",
        f.width,
        f.height,
        f.format.chroma().name(),
        f.format.depth()
    )
}

/// Scores `test` against `reference` with a luma crop of `crop` (chroma crop
/// per [`plane_crop`]) and the depth's peak ([`PixelFormat::max_value`]).
///
/// [`Error::Mismatch`] if the frames differ in size, format or plane sizes;
/// [`Error::InvalidArgument`] if the crop leaves nothing of some plane.
pub fn score_frame(reference: &Frame, test: &Frame, crop: usize) -> Result<FrameScore> {
    let same_planes = reference.planes.len() == test.planes.len()
        && reference
            .planes
            .iter()
            .zip(&test.planes)
            .all(|(a, b)| a.width() == b.width() && a.height() == b.height());
    if reference.format != test.format
        || reference.width != test.width
        || reference.height != test.height
        || !same_planes
    {
        return Err(Error::Mismatch(format!(
            "reference is {}, test is {}",
            describe(reference),
            describe(test)
        )));
    }
    let format: PixelFormat = reference.format;
    let peak = format.max_value() as f64;
    let mut planes = Vec::with_capacity(reference.planes.len());
    for (i, (a, b)) in reference.planes.iter().zip(&test.planes).enumerate() {
        let (cx, cy) = plane_crop(format.chroma(), i, crop);
        if a.width() <= 2 * cx || a.height() <= 2 * cy {
            return Err(Error::InvalidArgument(format!(
                "crop {crop} (crop {cx}x{cy} on this plane) leaves nothing of the {}x{} {} plane",
                a.width(),
                a.height(),
                PLANE_NAMES.get(i).unwrap_or(&"?")
            )));
        }
        planes.push(PlaneScore {
            psnr: psnr_xy(a, b, peak, cx, cy).min(psnr_cap(format.depth())),
            ssim: ssim_xy(a, b, peak, cx, cy),
        });
    }
    Ok(FrameScore { planes })
}

/// Sums frame scores into per-plane means.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    frames: u64,
    psnr_sum: Vec<f64>,
    ssim_sum: Vec<f64>,
    ssim_frames: Vec<u64>,
}

impl Accumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one frame. [`Error::Mismatch`] if its plane count differs from
    /// the first frame's.
    pub fn push(&mut self, score: &FrameScore) -> Result<()> {
        let n = score.planes.len();
        if self.frames == 0 {
            self.psnr_sum = vec![0.0; n];
            self.ssim_sum = vec![0.0; n];
            self.ssim_frames = vec![0; n];
        } else if n != self.psnr_sum.len() {
            return Err(Error::Mismatch(format!(
                "frame {} has {n} planes, earlier frames {}",
                self.frames,
                self.psnr_sum.len()
            )));
        }
        for (i, p) in score.planes.iter().enumerate() {
            self.psnr_sum[i] += p.psnr;
            if let Some(s) = p.ssim {
                self.ssim_sum[i] += s;
                self.ssim_frames[i] += 1;
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames added so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Means so far. With no frames, the report has no planes.
    pub fn report(&self) -> Report {
        let n = self.frames as f64;
        let planes = (0..self.psnr_sum.len())
            .map(|i| PlaneMean {
                name: PLANE_NAMES.get(i).copied().unwrap_or("?"),
                psnr: self.psnr_sum[i] / n,
                // A mean over every frame or none: never over a subset.
                ssim: (self.ssim_frames[i] == self.frames).then(|| self.ssim_sum[i] / n),
            })
            .collect();
        Report {
            frames: self.frames,
            planes,
        }
    }
}

/// Mean scores of one plane over a stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneMean {
    /// "Y", "U" or "V".
    pub name: &'static str,
    /// Mean PSNR in dB over frames, each frame's capped at [`psnr_cap`].
    pub psnr: f64,
    /// Mean SSIM over frames; `None` if the plane is too small for SSIM.
    pub ssim: Option<f64>,
}

/// Per-plane means over a stream, and the number of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub frames: u64,
    /// Y, U, V (only Y for mono); empty if there were no frames.
    pub planes: Vec<PlaneMean>,
}

impl Report {
    /// The luma means, if there were any frames.
    pub fn luma(&self) -> Option<&PlaneMean> {
        self.planes.first()
    }

    /// Human-readable lines: the frame count, then one line per plane
    /// (PSNR to 3 decimals, SSIM to 4, `-` where there is no SSIM).
    pub fn table(&self) -> String {
        let mut s = format!("frames: {}\nplane  PSNR(dB)  SSIM\n", self.frames);
        for p in &self.planes {
            let ssim = p.ssim.map_or("-".to_string(), |v| format!("{v:.4}"));
            s += &format!("{:<7}{:<10}{ssim}\n", p.name, format!("{:.3}", p.psnr));
        }
        s
    }

    /// One line in `compare.py`'s key format:
    /// `psnr_y=31.123 ssim_y=0.9321 frames=30`. `ssim_y` is left out when
    /// luma has no SSIM, and both are left out when there were no frames.
    pub fn summary_line(&self) -> String {
        let mut s = String::new();
        if let Some(y) = self.luma() {
            s += &format!("psnr_y={:.3} ", y.psnr);
            if let Some(v) = y.ssim {
                s += &format!("ssim_y={v:.4} ");
            }
        }
        s + &format!("frames={}", self.frames)
    }
}

impl fmt::Display for Report {
    /// [`Report::table`] followed by [`Report::summary_line`].
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.table(), self.summary_line())
    }
}

/// Scores `test` against `reference`, pairing frames in order, with a luma
/// crop of `crop` pixels per side (see the module doc). Reads one frame of
/// each at a time.
///
/// Errors: read errors of either stream; [`Error::Mismatch`] naming the
/// frame when a pair differs in size or format, or when one stream has more
/// frames than the other (both counts stated; the longer stream is read to
/// its end to count it); [`Error::InvalidArgument`] when the crop leaves
/// nothing of a plane or both streams are empty.
pub fn compare(reference: &mut dyn Source, test: &mut dyn Source, crop: usize) -> Result<Report> {
    compare_frames(
        std::iter::from_fn(|| reference.read_frame().transpose()),
        std::iter::from_fn(|| test.read_frame().transpose()),
        crop,
    )
}

/// [`compare`] over two iterators of frames.
pub fn compare_frames<R, T>(reference: R, test: T, crop: usize) -> Result<Report>
where
    R: IntoIterator<Item = Result<Frame>>,
    T: IntoIterator<Item = Result<Frame>>,
{
    let mut reference = reference.into_iter();
    let mut test = test.into_iter();
    let mut acc = Accumulator::new();
    loop {
        let n = acc.frames();
        match (reference.next().transpose()?, test.next().transpose()?) {
            (None, None) => break,
            (Some(r), Some(t)) => {
                let score = score_frame(&r, &t, crop).map_err(|e| match e {
                    Error::Mismatch(m) => Error::Mismatch(format!("frame {n}: {m}")),
                    e => e,
                })?;
                acc.push(&score)?;
            }
            (Some(_), None) => {
                return Err(count_mismatch(n, "reference", "test", reference));
            }
            (None, Some(_)) => {
                return Err(count_mismatch(n, "test", "reference", test));
            }
        }
    }
    if acc.frames() == 0 {
        return Err(Error::InvalidArgument(
            "nothing to compare: both streams are empty".into(),
        ));
    }
    Ok(acc.report())
}

/// The error for `longer` having more than `n` frames, where `shorter` has
/// exactly `n`; `rest` is `longer` after its frame `n`.
fn count_mismatch(
    n: u64,
    longer: &str,
    shorter: &str,
    rest: impl Iterator<Item = Result<Frame>>,
) -> Error {
    let mut count = n + 1;
    for f in rest {
        match f {
            Ok(_) => count += 1,
            Err(e) => {
                return Error::Mismatch(format!(
                    "frame count differs: {shorter} has {n} frames, {longer} has at least \
                     {count} (frame {n} has no partner; reading the rest failed: {e})"
                ));
            }
        }
    }
    let (r, t) = if longer == "reference" {
        (count, n)
    } else {
        (n, count)
    };
    Error::Mismatch(format!(
        "frame count differs: reference has {r} frames, test has {t} \
         (frame {n} has no partner)"
    ))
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
    fn window_is_the_normalised_sigma_1_5_gaussian() {
        // Values from y4m.py's numpy expression.
        let g = gaussian_window();
        for (i, want) in [
            (0, 0.00102838008447911),
            (3, 0.10936068950970002),
            (5, 0.26601172486179436),
        ] {
            assert!((g[i] - want).abs() < 1e-15, "g[{i}] = {}", g[i]);
            assert_eq!(g[i], g[10 - i]);
        }
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-15);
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
    // ---- frames and streams ----

    use crate::frame::FrameMeta;
    use crate::io::{ColorInfo, ColorRange, Matrix, StreamInfo};

    /// A frame whose plane `i` is `f(i, x, y)`.
    fn frame(
        chroma: Chroma,
        depth: u8,
        w: usize,
        h: usize,
        f: impl Fn(usize, usize, usize) -> f32,
    ) -> Frame {
        let format = PixelFormat::new(chroma, depth).unwrap();
        let planes = format
            .plane_sizes(w, h)
            .into_iter()
            .enumerate()
            .map(|(i, (pw, ph))| Plane::from_fn(pw, ph, |x, y| f(i, x, y)))
            .collect();
        Frame::from_planes(format, w, h, planes, FrameMeta::default()).unwrap()
    }

    fn pattern(i: usize, x: usize, y: usize) -> f32 {
        (((x * 7 + y * 13 + i * 31) * 2654435761usize) % 200) as f32 + 20.0
    }

    struct VecSource {
        info: StreamInfo,
        frames: std::vec::IntoIter<Frame>,
    }

    impl VecSource {
        fn new(frames: Vec<Frame>) -> Self {
            let f = &frames[0];
            let info = StreamInfo {
                width: f.width,
                height: f.height,
                format: f.format,
                frame_rate: Some((25, 1)),
                frame_count: Some(frames.len() as u64),
                color: ColorInfo {
                    matrix: Matrix::Bt601,
                    range: ColorRange::Limited,
                },
                y4m_tokens: Vec::new(),
                tags: Default::default(),
            };
            VecSource {
                info,
                frames: frames.into_iter(),
            }
        }
    }

    impl Source for VecSource {
        fn info(&self) -> &StreamInfo {
            &self.info
        }
        fn read_frame(&mut self) -> Result<Option<Frame>> {
            Ok(self.frames.next())
        }
    }

    #[test]
    fn chroma_crop_is_divided_rounding_up() {
        assert_eq!(plane_crop(Chroma::C420, 0, 3), (3, 3));
        assert_eq!(plane_crop(Chroma::C420, 1, 3), (2, 2));
        assert_eq!(plane_crop(Chroma::C420, 2, 8), (4, 4));
        assert_eq!(plane_crop(Chroma::C422, 1, 3), (2, 3));
        assert_eq!(plane_crop(Chroma::C444, 2, 3), (3, 3));
        // The rule is applied: 4:2:0 chroma differing only in a 2-pixel
        // border is identical under luma crop 3 (chroma crop 2, not 1).
        let a = frame(Chroma::C420, 8, 30, 30, pattern);
        let b = frame(Chroma::C420, 8, 30, 30, |i, x, y| {
            let edge = i > 0 && (x < 2 || y < 2 || x >= 13 || y >= 13);
            pattern(i, x, y) + if edge { 9.0 } else { 0.0 }
        });
        let s = score_frame(&a, &b, 3).unwrap();
        assert_eq!(s.planes.len(), 3);
        assert!(s.planes.iter().all(|p| p.psnr == psnr_cap(8)));
        assert!(score_frame(&a, &b, 2).unwrap().planes[1].psnr.is_finite());
        assert_eq!(s.planes[0].ssim, Some(1.0));
        // 15x15 chroma less 2x2 crop is 11x11: one SSIM window.
        assert_eq!(s.planes[1].ssim, Some(1.0));
        assert_eq!(score_frame(&a, &b, 5).unwrap().planes[1].ssim, None); // 9x9
    }

    #[test]
    fn frame_scores_use_the_depth_peak() {
        let a = frame(Chroma::Mono, 10, 20, 16, |_, x, y| (x * 40 + y) as f32);
        let b = frame(Chroma::Mono, 10, 20, 16, |_, x, y| {
            (x * 40 + y) as f32 + 2.0
        });
        let s = score_frame(&a, &b, 1).unwrap();
        assert_eq!(s.planes.len(), 1);
        let want = 10.0 * (1023.0f64 * 1023.0 / 4.0).log10();
        assert!((s.planes[0].psnr - want).abs() < 1e-12);
        let pk = 1023.0;
        assert_eq!(s.planes[0].ssim, ssim(&a.planes[0], &b.planes[0], pk, 1));
    }

    #[test]
    fn frame_psnr_is_capped_like_libvmaf() {
        assert_eq!(psnr_cap(8), 60.0);
        assert_eq!(psnr_cap(10), 72.0);
        let a = frame(Chroma::C420, 8, 32, 32, pattern);
        let black = frame(Chroma::C420, 8, 32, 32, |_, _, _| 0.0);
        let mut b = a.clone();
        // One code off in one pixel of 1024: 90.2 dB uncapped.
        b.planes[0].data_mut()[100] += 1.0;
        let s = score_frame(&a, &b, 0).unwrap();
        assert_eq!(s.planes[0].psnr, 60.0);
        assert_eq!(s.planes[1].psnr, 60.0);
        // A clip with an exact frame keeps a finite, meaningful mean.
        let mut c = a.clone();
        c.planes[0].data_mut().iter_mut().for_each(|v| *v += 4.0);
        let r = compare_frames([Ok(black.clone()), Ok(a.clone())], [Ok(black), Ok(c)], 0).unwrap();
        let want = (60.0 + 10.0 * (255.0f64 * 255.0 / 16.0).log10()) / 2.0;
        assert!((r.luma().unwrap().psnr - want).abs() < 1e-9, "{r}");
        // Ten bits: the cap follows the depth.
        let a10 = frame(Chroma::Mono, 10, 16, 16, |_, x, y| (x * 40 + y) as f32);
        let s = score_frame(&a10, &a10, 0).unwrap();
        assert_eq!(s.planes[0].psnr, 72.0);
    }

    #[test]
    fn crop_that_leaves_nothing_is_an_error() {
        let a = frame(Chroma::C420, 8, 16, 16, pattern);
        // Luma 16 - 2*8 = 0.
        let e = score_frame(&a, &a, 8).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e}");
        // Luma keeps 2x2 but chroma (8x8, crop 4) keeps nothing.
        let e = score_frame(&a, &a, 7).unwrap_err();
        assert!(e.to_string().contains("U plane"), "{e}");
    }

    #[test]
    fn compare_means_over_frames() {
        let offsets = [1.0f32, 2.0, 4.0];
        let refs: Vec<Frame> = (0..3)
            .map(|_| frame(Chroma::C420, 8, 32, 24, pattern))
            .collect();
        let tests: Vec<Frame> = offsets
            .iter()
            .map(|&d| frame(Chroma::C420, 8, 32, 24, |i, x, y| pattern(i, x, y) + d))
            .collect();
        let report = compare(
            &mut VecSource::new(refs.clone()),
            &mut VecSource::new(tests.clone()),
            2,
        )
        .unwrap();
        assert_eq!(report.frames, 3);
        assert_eq!(report.planes.len(), 3);
        let want: f64 = offsets
            .iter()
            .map(|&d| 10.0 * (255.0f64 * 255.0 / (d as f64 * d as f64)).log10())
            .sum::<f64>()
            / 3.0;
        for p in &report.planes {
            assert!((p.psnr - want).abs() < 1e-9, "{} {}", p.name, p.psnr);
        }
        let want_ssim: f64 = refs
            .iter()
            .zip(&tests)
            .map(|(r, t)| ssim(&r.planes[0], &t.planes[0], 255.0, 2).unwrap())
            .sum::<f64>()
            / 3.0;
        assert!((report.planes[0].ssim.unwrap() - want_ssim).abs() < 1e-12);
        // Chroma is 16x12, less 1 each side: 14x10, too small for SSIM.
        assert_eq!(report.planes[1].ssim, None);
        assert_eq!(report.planes[2].name, "V");
    }

    #[test]
    fn frame_count_mismatch_names_both_counts() {
        let f = frame(Chroma::C420, 8, 24, 24, pattern);
        let e = compare(
            &mut VecSource::new(vec![f.clone(); 3]),
            &mut VecSource::new(vec![f.clone(); 5]),
            0,
        )
        .unwrap_err();
        let m = match &e {
            Error::Mismatch(m) => m.clone(),
            e => panic!("not a mismatch: {e}"),
        };
        assert!(m.contains("reference has 3 frames, test has 5"), "{m}");
        assert!(m.contains("frame 3"), "{m}");
        let e = compare(
            &mut VecSource::new(vec![f.clone(); 4]),
            &mut VecSource::new(vec![f.clone(); 1]),
            0,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("reference has 4 frames, test has 1"),
            "{e}"
        );
        // An empty test stream.
        let e = compare_frames(vec![Ok(f.clone())], Vec::new(), 0).unwrap_err();
        assert!(
            e.to_string().contains("reference has 1 frames, test has 0"),
            "{e}"
        );
        assert!(matches!(
            compare_frames(Vec::new(), Vec::new(), 0),
            Err(Error::InvalidArgument(_))
        ));
    }

    #[test]
    fn size_and_format_mismatch_name_the_frame() {
        let a = frame(Chroma::C420, 8, 24, 24, pattern);
        let small = frame(Chroma::C420, 8, 24, 22, pattern);
        let e = compare(
            &mut VecSource::new(vec![a.clone(), a.clone()]),
            &mut VecSource::new(vec![a.clone(), small]),
            0,
        )
        .unwrap_err();
        assert!(matches!(e, Error::Mismatch(_)), "{e}");
        let m = e.to_string();
        assert!(m.starts_with("frame 1:"), "{m}");
        assert!(m.contains("24x24") && m.contains("24x22"), "{m}");
        let ten = frame(Chroma::C420, 10, 24, 24, pattern);
        let e = compare_frames(vec![Ok(a.clone())], vec![Ok(ten)], 0).unwrap_err();
        assert!(matches!(e, Error::Mismatch(_)), "{e}");
        assert!(e.to_string().contains("10-bit"), "{e}");
        let c444 = frame(Chroma::C444, 8, 24, 24, pattern);
        assert!(matches!(score_frame(&a, &c444, 0), Err(Error::Mismatch(_))));
    }

    #[test]
    fn read_errors_pass_through() {
        let a = frame(Chroma::Mono, 8, 24, 24, pattern);
        let bad = || {
            Err(Error::Y4mFrame {
                index: 1,
                reason: "boom".into(),
            })
        };
        let e =
            compare_frames(vec![Ok(a.clone()), bad()], vec![Ok(a.clone()), Ok(a)], 0).unwrap_err();
        assert!(matches!(e, Error::Y4mFrame { .. }), "{e}");
    }

    #[test]
    fn report_table_and_summary_line() {
        let r = Report {
            frames: 30,
            planes: vec![
                PlaneMean {
                    name: "Y",
                    psnr: 31.12345,
                    ssim: Some(0.93214),
                },
                PlaneMean {
                    name: "U",
                    psnr: 38.4561,
                    ssim: Some(0.97119),
                },
                PlaneMean {
                    name: "V",
                    psnr: f64::INFINITY,
                    ssim: None,
                },
            ],
        };
        assert_eq!(
            r.table(),
            "frames: 30\n\
             plane  PSNR(dB)  SSIM\n\
             Y      31.123    0.9321\n\
             U      38.456    0.9712\n\
             V      inf       -\n"
        );
        assert_eq!(r.summary_line(), "psnr_y=31.123 ssim_y=0.9321 frames=30");
        assert_eq!(r.to_string(), r.table() + &r.summary_line());
        let empty = Accumulator::new().report();
        assert_eq!(empty.summary_line(), "frames=0");
        let no_ssim = Report {
            frames: 2,
            planes: vec![PlaneMean {
                name: "Y",
                psnr: 40.0,
                ssim: None,
            }],
        };
        assert_eq!(no_ssim.summary_line(), "psnr_y=40.000 frames=2");
    }

    #[test]
    fn accumulator_refuses_a_change_of_plane_count() {
        let mut acc = Accumulator::new();
        let p = PlaneScore {
            psnr: 30.0,
            ssim: Some(0.9),
        };
        acc.push(&FrameScore { planes: vec![p; 3] }).unwrap();
        assert!(matches!(
            acc.push(&FrameScore { planes: vec![p] }),
            Err(Error::Mismatch(_))
        ));
        // SSIM mean only when every frame had one.
        let q = PlaneScore {
            psnr: 20.0,
            ssim: None,
        };
        acc.push(&FrameScore {
            planes: vec![p, q, p],
        })
        .unwrap();
        let r = acc.report();
        assert_eq!(r.frames, 2);
        assert_eq!(r.planes[0].ssim, Some(0.9));
        assert_eq!(r.planes[1].ssim, None);
        assert_eq!(r.planes[1].psnr, 25.0);
    }
}
