//! Single-frame interpolation to the target size.
//!
//! Every method but NEDI is a separable kernel. On the sample-centred grid
//! ([`Grid::Centred`], the convention of ffmpeg's scaler and of the `bi`
//! protocol) output pixel `o` has its centre at `(o + 0.5) / s - 0.5` in
//! input coordinates; on the decimation grid ([`Grid::Dec`]) at `o / s`. Samples
//! outside the picture repeat the edge (clamp); weights are normalised to
//! sum to one. NEDI is aligned with the same grids.
//!
//! - [`kernel`]: the kernels (nearest, bilinear, Keys bicubic, Lanczos-3);
//! - [`separable`]: the fast path (weight tables applied by
//!   [`crate::ops::resample`]: horizontal then vertical pass, bands of
//!   rows in parallel on the current rayon pool);
//! - [`nedi`]: new edge-directed interpolation (Li and Orchard 2001) for
//!   the power-of-two scales, covariance-weighted with a bicubic fallback;
//! - `reference` (feature `unstable`): a naive per-pixel implementation the fast one is tested
//!   against.

pub mod kernel;
pub mod nedi;
#[cfg(any(test, feature = "unstable"))]
pub mod reference;
pub mod separable;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::frame::{Frame, Packed, Plane};

pub use kernel::Method;

/// Where the input samples sit on the output grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Grid {
    /// Input pixel `i` covers output pixels `s*i .. s*i + s`; its centre is
    /// at output `(i + 0.5) * s - 0.5` (ffmpeg, MATLAB `imresize`, the
    /// `bi`/`bd` protocols).
    Centred,
    /// Input pixel `i` is output pixel `s*i` (plain decimation, the `dec`
    /// protocol and the seed report's model).
    Dec,
}

impl Grid {
    /// Input coordinate of the centre of output sample `o`.
    #[inline]
    pub fn centre(self, o: usize, scale: f64) -> f64 {
        match self {
            Grid::Centred => (o as f64 + 0.5) / scale - 0.5,
            Grid::Dec => o as f64 / scale,
        }
    }
}

/// Scale factors flowsr accepts.
pub const SCALES: std::ops::RangeInclusive<usize> = 2..=8;

/// Checks that `scale` is one flowsr handles.
pub fn check_scale(scale: usize) -> Result<()> {
    if SCALES.contains(&scale) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "scale {scale} is not supported (use an integer from {} to {})",
            SCALES.start(),
            SCALES.end()
        )))
    }
}

/// Resamples `plane` by `scale` to `out_w` x `out_h` (normally `scale`
/// times its size; chroma of odd-sized frames may be one sample off that).
pub fn resize_plane(
    plane: &Plane,
    scale: usize,
    out_w: usize,
    out_h: usize,
    method: Method,
    grid: Grid,
) -> Plane {
    let mut out = Plane::new(0, 0);
    resize_plane_into(plane, scale, (out_w, out_h), method, grid, &mut out);
    out
}

/// [`resize_plane`] into `out` (reshaped to `out_w` x `out_h`): a plane
/// kept from frame to frame. NEDI, which builds its result in stages,
/// still makes a new plane.
pub fn resize_plane_into(
    plane: &Plane,
    scale: usize,
    (out_w, out_h): (usize, usize),
    method: Method,
    grid: Grid,
    out: &mut Plane,
) {
    match method {
        Method::Nedi => *out = nedi::upscale(plane, scale, out_w, out_h, grid, None),
        _ => separable::resize_into(plane, scale as f64, (out_w, out_h), method, grid, None, out),
    }
}

/// Upscales every plane of `frame` by `scale` with `method`; overshoot
/// (Lanczos and bicubic ring at edges) is clamped to the format's range.
pub fn upscale_frame(frame: &Frame, scale: usize, method: Method, grid: Grid) -> Frame {
    upscale_frame_in(frame, scale, method, grid, None)
}

/// [`upscale_frame`], made in the planes of `spare` (an output given back,
/// [`crate::strategy::Reconstruct::recycle`]) when it has the output's
/// format and size: every sample is written, so a video's steady state
/// allocates no plane (NEDI, built in stages, still makes its own).
pub fn upscale_frame_in(
    frame: &Frame,
    scale: usize,
    method: Method,
    grid: Grid,
    spare: Option<Frame>,
) -> Frame {
    let (w, h) = (frame.width * scale, frame.height * scale);
    let sizes = frame.format.plane_sizes(w, h);
    let max = frame.format.max_value();
    let mut planes = match spare {
        Some(f) if f.format == frame.format && (f.width, f.height) == (w, h) => f.planes,
        _ => Vec::new(),
    };
    planes.resize_with(sizes.len(), Plane::default);
    frame
        .planes
        .par_iter()
        .zip(planes.par_iter_mut())
        .zip(sizes)
        .for_each(|((p, out), (pw, ph))| match method {
            Method::Nedi => *out = nedi::upscale(p, scale, pw, ph, grid, Some(max)),
            _ => separable::resize_into(p, scale as f64, (pw, ph), method, grid, Some(max), out),
        });
    Frame {
        format: frame.format,
        width: w,
        height: h,
        planes,
        meta: frame.meta,
    }
}

/// [`upscale_frame`] straight to codes, made in the memory of `spare` (a
/// packed output given back), without its `f32` planes. The separable
/// methods make 8-bit codes in fixed point ([`crate::ops::fixed`]: each
/// within one of packing [`upscale_frame`]'s frame) and other depths as
/// the codes of packing that frame, each row as it is made; NEDI, built in
/// stages, makes its planes and packs them.
pub fn upscale_frame_packed(
    frame: &Frame,
    scale: usize,
    method: Method,
    grid: Grid,
    spare: Option<Packed>,
) -> Packed {
    if method == Method::Nedi {
        return Packed::pack(&upscale_frame(frame, scale, method, grid));
    }
    let (w, h) = (frame.width * scale, frame.height * scale);
    let mut out = spare.unwrap_or_default();
    out.reshape(frame.format, w, h);
    out.meta = frame.meta;
    let format = frame.format;
    let sizes = format.plane_sizes(w, h);
    frame
        .planes
        .par_iter()
        .zip(out.planes_mut().into_par_iter())
        .zip(sizes)
        .for_each(|((p, codes), size)| {
            separable::resize_packed(p, scale as f64, size, method, grid, format, codes)
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};

    #[test]
    fn frame_sizes_follow_the_format() {
        let fmt = PixelFormat::new(Chroma::C420, 10).unwrap();
        let f = Frame::new(fmt, 175, 143, FrameMeta::default());
        let up = upscale_frame(&f, 3, Method::Lanczos3, Grid::Centred);
        assert_eq!((up.width, up.height), (525, 429));
        let sizes: Vec<_> = up.planes.iter().map(|p| (p.width(), p.height())).collect();
        assert_eq!(sizes, vec![(525, 429), (263, 215), (263, 215)]);
        assert_eq!(up.format, fmt);
    }

    #[test]
    fn a_frame_given_back_leaves_no_trace() {
        // Its samples NaN: one left unwritten would show (NaN != NaN).
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut f = Frame::new(fmt, 37, 22, FrameMeta::default());
        for (k, p) in f.planes.iter_mut().enumerate() {
            let w = p.width();
            for (i, v) in p.data_mut().iter_mut().enumerate() {
                *v = ((i % w * 7 + i / w * 13 + k * 50) % 256) as f32;
            }
        }
        for method in [
            Method::Nearest,
            Method::Bicubic,
            Method::Lanczos3,
            Method::Nedi,
        ] {
            let fresh = upscale_frame(&f, 2, method, Grid::Centred);
            let mut spare = fresh.clone();
            spare
                .planes
                .iter_mut()
                .for_each(|p| p.data_mut().fill(f32::NAN));
            let made = upscale_frame_in(&f, 2, method, Grid::Centred, Some(spare));
            assert_eq!(made, fresh, "{method:?}");
        }
    }

    /// (At 8 bits the separable methods' codes are the fixed-point
    /// passes', each within one of the packed frame's.)
    #[test]
    fn packed_upscales_are_the_packed_frames() {
        // Edges from 0 to the top code, so the kernels overshoot both ways
        // and the clamping shows; odd sizes, 8 and 10 bits, and a spare of
        // another size full of other codes.
        for depth in [8, 10] {
            let fmt = PixelFormat::new(Chroma::C420, depth).unwrap();
            let top = fmt.max_value();
            let mut f = Frame::new(
                fmt,
                37,
                23,
                FrameMeta {
                    index: 4,
                    pts: Some(9),
                },
            );
            for (k, p) in f.planes.iter_mut().enumerate() {
                let w = p.width();
                for (i, v) in p.data_mut().iter_mut().enumerate() {
                    let (x, y) = (i % w, i / w);
                    let edge = if (x / 3 + y / 4 + k) % 2 == 0 {
                        top
                    } else {
                        0.0
                    };
                    *v = if (x + y) % 5 == 0 {
                        (x * 37 + y * 11) as f32 % top
                    } else {
                        edge
                    };
                }
            }
            for method in [
                Method::Nearest,
                Method::Bilinear,
                Method::Bicubic,
                Method::Lanczos3,
                Method::Nedi,
            ] {
                for scale in [2, 3, 4] {
                    if method == Method::Nedi && scale == 3 {
                        continue; // (NEDI doubles.)
                    }
                    let want = Packed::pack(&upscale_frame(&f, scale, method, Grid::Centred));
                    let mut spare = Packed::pack(&Frame::new(fmt, 40, 10, FrameMeta::default()));
                    spare.meta.index = 99;
                    let got = upscale_frame_packed(&f, scale, method, Grid::Centred, Some(spare));
                    let what = format!("{method:?} x{scale} {depth}-bit");
                    if depth == 8 && method != Method::Nedi {
                        // The fixed-point passes: within one code.
                        assert_within_one(&got, &want, &what);
                    } else {
                        assert_eq!(got, want, "{what}");
                    }
                    assert_eq!(got.meta, f.meta);
                }
            }
        }
    }

    /// `got` has `want`'s format, size and meta, and each code within one
    /// of `want`'s, with at most one in 20 off (the fixed-point passes
    /// against the `f32` frame, packed).
    fn assert_within_one(got: &Packed, want: &Packed, what: &str) {
        assert_eq!(
            (got.format(), got.width(), got.height(), got.meta),
            (want.format(), want.width(), want.height(), want.meta),
            "{what}"
        );
        let (a, b) = (got.bytes(), want.bytes());
        assert_eq!(a.len(), b.len(), "{what}");
        let off = a.iter().zip(b).filter(|(x, y)| x != y).count();
        assert!(a.iter().zip(b).all(|(&x, &y)| x.abs_diff(y) <= 1), "{what}");
        assert!(
            off * 20 <= a.len(),
            "{what}: {off} of {} codes off",
            a.len()
        );
    }

    #[test]
    fn packed_upscales_do_not_depend_on_the_thread_count() {
        // Bands per thread: 1, 3 and 8 threads cut a frame differently.
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut f = Frame::new(fmt, 61, 47, FrameMeta::default());
        for (k, p) in f.planes.iter_mut().enumerate() {
            for (i, v) in p.data_mut().iter_mut().enumerate() {
                *v = ((i * 53 + k * 17) % 256) as f32;
            }
        }
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| upscale_frame_packed(&f, 2, Method::Lanczos3, Grid::Centred, None))
        };
        let one = on(1);
        let float = Packed::pack(&upscale_frame(&f, 2, Method::Lanczos3, Grid::Centred));
        assert_within_one(&one, &float, "Lanczos x2");
        for threads in [3, 8] {
            assert_eq!(on(threads), one, "{threads} threads");
        }
    }

    #[test]
    fn scale_range() {
        assert!(check_scale(1).is_err());
        assert!(check_scale(9).is_err());
        assert!(check_scale(2).is_ok() && check_scale(8).is_ok());
    }
}
