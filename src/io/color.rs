//! RGB <-> YUV conversion for the image formats, and the chroma upsampler
//! used to write subsampled YUV as RGB.
//!
//! Everything here is pure `f32` arithmetic. RGB samples are 8- or 16-bit
//! codes (0..=255 or 0..=65535); YUV samples are codes of any depth 8..=16.
//! The ranges follow ITU-T H.273 / BT.601 / BT.709:
//!
//! - full range: Y = E'y * (2^d - 1), C = 2^(d-1) + E'c * (2^d - 1);
//! - limited range: Y = (16 + 219 E'y) * 2^(d-8), C = (128 + 224 E'c) * 2^(d-8);
//!
//! with E'y = Kr R + (1 - Kr - Kb) G + Kb B and E'c in -0.5..=0.5.
//! The converters return unrounded values; callers round and clamp with
//! [`quantize`].

use super::{ColorInfo, ColorRange, Matrix};
use crate::frame::{Chroma, Plane};

/// Kr and Kb of a matrix: BT.601 0.299/0.114, BT.709 0.2126/0.0722.
pub fn kr_kb(matrix: Matrix) -> (f32, f32) {
    match matrix {
        Matrix::Bt601 => (0.299, 0.114),
        Matrix::Bt709 => (0.2126, 0.0722),
    }
}

/// Largest code of a `depth`-bit sample.
fn code_max(depth: u8) -> f32 {
    ((1u32 << depth) - 1) as f32
}

/// Offset and scale of Y and of chroma for a YUV depth and range:
/// `code = offset + scale * E'`.
fn yuv_scales(depth: u8, range: ColorRange) -> (f32, f32, f32, f32) {
    debug_assert!((8..=16).contains(&depth), "YUV depth {depth}");
    match range {
        ColorRange::Full => {
            let max = code_max(depth);
            (0.0, max, (1u32 << (depth - 1)) as f32, max)
        }
        ColorRange::Limited => {
            let k = (1u32 << (depth - 8)) as f32;
            (16.0 * k, 219.0 * k, 128.0 * k, 224.0 * k)
        }
    }
}

/// Converts RGB codes of one depth to YUV codes of another.
#[derive(Clone, Copy, Debug)]
pub struct RgbToYuv {
    kr: f32,
    kb: f32,
    rgb_inv: f32,
    y_off: f32,
    y_scale: f32,
    c_off: f32,
    c_scale: f32,
}

impl RgbToYuv {
    /// `rgb_depth` is 8 or 16 (any 1..=16 works); `yuv_depth` is 8..=16.
    pub fn new(rgb_depth: u8, yuv_depth: u8, color: ColorInfo) -> Self {
        let (kr, kb) = kr_kb(color.matrix);
        let (y_off, y_scale, c_off, c_scale) = yuv_scales(yuv_depth, color.range);
        RgbToYuv {
            kr,
            kb,
            rgb_inv: 1.0 / code_max(rgb_depth),
            y_off,
            y_scale,
            c_off,
            c_scale,
        }
    }

    /// YUV codes (unrounded) of one RGB pixel.
    #[inline]
    pub fn convert(&self, r: f32, g: f32, b: f32) -> [f32; 3] {
        let (r, g, b) = (r * self.rgb_inv, g * self.rgb_inv, b * self.rgb_inv);
        let ey = self.kr * r + (1.0 - self.kr - self.kb) * g + self.kb * b;
        let epb = (b - ey) / (2.0 * (1.0 - self.kb));
        let epr = (r - ey) / (2.0 * (1.0 - self.kr));
        [
            self.y_off + self.y_scale * ey,
            self.c_off + self.c_scale * epb,
            self.c_off + self.c_scale * epr,
        ]
    }
}

/// Converts YUV codes of one depth to RGB codes of another.
#[derive(Clone, Copy, Debug)]
pub struct YuvToRgb {
    kr: f32,
    kb: f32,
    rgb_max: f32,
    y_off: f32,
    y_inv: f32,
    c_off: f32,
    c_inv: f32,
}

impl YuvToRgb {
    /// `yuv_depth` is 8..=16; `rgb_depth` is 8 or 16 (any 1..=16 works).
    pub fn new(yuv_depth: u8, rgb_depth: u8, color: ColorInfo) -> Self {
        let (kr, kb) = kr_kb(color.matrix);
        let (y_off, y_scale, c_off, c_scale) = yuv_scales(yuv_depth, color.range);
        YuvToRgb {
            kr,
            kb,
            rgb_max: code_max(rgb_depth),
            y_off,
            y_inv: 1.0 / y_scale,
            c_off,
            c_inv: 1.0 / c_scale,
        }
    }

    /// RGB codes (unrounded, unclamped) of one YUV pixel.
    #[inline]
    pub fn convert(&self, y: f32, u: f32, v: f32) -> [f32; 3] {
        let ey = (y - self.y_off) * self.y_inv;
        let epb = (u - self.c_off) * self.c_inv;
        let epr = (v - self.c_off) * self.c_inv;
        let r = ey + 2.0 * (1.0 - self.kr) * epr;
        let b = ey + 2.0 * (1.0 - self.kb) * epb;
        let g = (ey - self.kr * r - self.kb * b) / (1.0 - self.kr - self.kb);
        [r * self.rgb_max, g * self.rgb_max, b * self.rgb_max]
    }
}

/// Rounds to the nearest code and clamps to 0..=max.
#[inline]
pub fn quantize(v: f32, max: f32) -> f32 {
    crate::frame::quantize(v, max) as f32
}

/// Upsamples a chroma plane of a `chroma`-subsampled frame to the luma size
/// `width` x `height`: bilinear, with chroma samples at the centres of the
/// luma blocks they cover (JPEG/MPEG-1 siting), edges clamped. 4:4:4 and mono
/// planes are returned as they are.
pub fn upsample_chroma(plane: &Plane, chroma: Chroma, width: usize, height: usize) -> Plane {
    let (sx, sy) = chroma.subsampling();
    if sx == 1 && sy == 1 {
        return plane.clone();
    }
    // For each output coordinate: the two source indices and the weight of the second.
    let taps = |n: usize, s: usize, src_n: usize| -> Vec<(usize, usize, f32)> {
        (0..n)
            .map(|i| {
                let c = ((i as f32 + 0.5) / s as f32 - 0.5).max(0.0);
                let i0 = (c.floor() as usize).min(src_n - 1);
                let i1 = (i0 + 1).min(src_n - 1);
                (i0, i1, c - i0 as f32)
            })
            .collect()
    };
    let xt = taps(width, sx, plane.width());
    let yt = taps(height, sy, plane.height());
    let mut out = Plane::new(width, height);
    for (y, &(y0, y1, wy)) in yt.iter().enumerate() {
        let (r0, r1) = (plane.row(y0), plane.row(y1));
        for (o, &(x0, x1, wx)) in out.row_mut(y).iter_mut().zip(&xt) {
            let top = r0[x0] + (r0[x1] - r0[x0]) * wx;
            let bot = r1[x0] + (r1[x1] - r1[x0]) * wx;
            *o = top + (bot - top) * wy;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const FULL601: ColorInfo = ColorInfo {
        matrix: Matrix::Bt601,
        range: ColorRange::Full,
    };
    const LIM709: ColorInfo = ColorInfo {
        matrix: Matrix::Bt709,
        range: ColorRange::Limited,
    };

    fn yuv8(c: ColorInfo, rgb: [f32; 3]) -> [f32; 3] {
        RgbToYuv::new(8, 8, c)
            .convert(rgb[0], rgb[1], rgb[2])
            .map(|v| quantize(v, 255.0))
    }

    #[test]
    fn textbook_codes_601_full() {
        assert_eq!(yuv8(FULL601, [255.0; 3]), [255.0, 128.0, 128.0]);
        assert_eq!(yuv8(FULL601, [0.0; 3]), [0.0, 128.0, 128.0]);
        assert_eq!(yuv8(FULL601, [128.0; 3]), [128.0, 128.0, 128.0]);
        // JFIF red: Y 76.245, Cb 84.97, Cr 255.5 -> clamped.
        assert_eq!(yuv8(FULL601, [255.0, 0.0, 0.0]), [76.0, 85.0, 255.0]);
    }

    #[test]
    fn textbook_codes_709_limited() {
        assert_eq!(yuv8(LIM709, [255.0; 3]), [235.0, 128.0, 128.0]);
        assert_eq!(yuv8(LIM709, [0.0; 3]), [16.0, 128.0, 128.0]);
        // 709 red: Y 16 + 219 * 0.2126 = 62.56, Cb 102.33, Cr 240.
        assert_eq!(yuv8(LIM709, [255.0, 0.0, 0.0]), [63.0, 102.0, 240.0]);
        // 10-bit limited white and black scale by 4.
        let c = RgbToYuv::new(8, 10, LIM709);
        assert_eq!(
            c.convert(255.0, 255.0, 255.0).map(|v| v.round()),
            [940.0, 512.0, 512.0]
        );
        assert_eq!(
            c.convert(0.0, 0.0, 0.0).map(|v| v.round()),
            [64.0, 512.0, 512.0]
        );
    }

    #[test]
    fn full_range_16_bit_centres_chroma() {
        let c = RgbToYuv::new(16, 16, FULL601);
        let w = c.convert(65535.0, 65535.0, 65535.0);
        assert!((w[0] - 65535.0).abs() < 0.05 && (w[1] - 32768.0).abs() < 0.05);
        let back = YuvToRgb::new(16, 16, FULL601).convert(65535.0, 32768.0, 32768.0);
        // Chroma centre is 32768 = 32767.5 + 0.5 codes: tiny offset, rounds away.
        assert!(back.iter().all(|&v| (v - 65535.0).abs() < 1.0), "{back:?}");
    }

    /// Round trip through rounded YUV codes, returning the largest RGB error.
    fn round_trip_error(depth: u8, color: ColorInfo, step: usize) -> f32 {
        let max = code_max(depth);
        let fwd = RgbToYuv::new(depth, depth, color);
        let inv = YuvToRgb::new(depth, depth, color);
        let mut values: Vec<f32> = (0..=max as usize).step_by(step).map(|v| v as f32).collect();
        values.push(max);
        let mut worst = 0.0f32;
        for &r in &values {
            for &g in &values {
                for &b in &values {
                    let yuv = fwd.convert(r, g, b).map(|v| quantize(v, max));
                    let rgb = inv
                        .convert(yuv[0], yuv[1], yuv[2])
                        .map(|v| quantize(v, max));
                    for (a, b) in rgb.iter().zip([r, g, b]) {
                        worst = worst.max((a - b).abs());
                    }
                }
            }
        }
        worst
    }

    #[test]
    fn round_trip_8_bit_within_one_code() {
        // Every 3rd code on each axis plus 255: 86^3 colours.
        assert!(round_trip_error(8, FULL601, 3) <= 1.0);
    }

    #[test]
    fn round_trip_16_bit_within_one_code() {
        // 16-bit full range 601: within 1 code of 65535 (f32 keeps ~0.004 codes).
        assert!(round_trip_error(16, FULL601, 771) <= 1.0);
    }

    #[test]
    fn upsample_keeps_flat_and_interpolates() {
        let flat = Plane::filled(3, 2, 100.0);
        let up = upsample_chroma(&flat, Chroma::C420, 5, 3);
        assert_eq!((up.width(), up.height()), (5, 3));
        assert!(up.data().iter().all(|&v| v == 100.0));

        // A horizontal ramp 0, 8: luma x=0 clamps to 0, x=1 is at chroma 0.25,
        // x=2 at 0.75, x=3 clamps to 8.
        let ramp = Plane::from_vec(2, 1, vec![0.0, 8.0]);
        let up = upsample_chroma(&ramp, Chroma::C422, 4, 1);
        assert_eq!(up.data(), &[0.0, 2.0, 6.0, 8.0]);

        let same = Plane::from_fn(4, 4, |x, y| (x * 4 + y) as f32);
        assert_eq!(upsample_chroma(&same, Chroma::C444, 4, 4), same);
    }
}
