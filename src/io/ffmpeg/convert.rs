//! Pixel formats and sample copies between FFmpeg frames and flowsr frames.
//!
//! flowsr works on planar YUV (or mono) at 8, 10, 12 or 16 bits. A decoded
//! frame in one of those layouts is copied as is (the JPEG-range `yuvj*`
//! formats included: they are the same bytes with a full-range tag); any
//! other format goes through swscale first. RGB becomes 4:4:4, 4:1:1 and
//! other rare layouts become 4:4:4, alpha is dropped.

use ff::format::Pixel;
use ff::util::frame::video::Video as AvFrame;
use ffmpeg_next as ff;

use crate::error::{Error, Result};
use crate::frame::{Chroma, Frame, FrameMeta, PixelFormat, Plane, quantize};

/// The FFmpeg pixel format holding a flowsr format's samples.
pub fn av_format(f: PixelFormat) -> Result<Pixel> {
    use Pixel::*;
    let p = match (f.chroma(), f.depth()) {
        (Chroma::C420, 8) => YUV420P,
        (Chroma::C420, 9) => YUV420P9LE,
        (Chroma::C420, 10) => YUV420P10LE,
        (Chroma::C420, 12) => YUV420P12LE,
        (Chroma::C420, 14) => YUV420P14LE,
        (Chroma::C420, 16) => YUV420P16LE,
        (Chroma::C422, 8) => YUV422P,
        (Chroma::C422, 9) => YUV422P9LE,
        (Chroma::C422, 10) => YUV422P10LE,
        (Chroma::C422, 12) => YUV422P12LE,
        (Chroma::C422, 14) => YUV422P14LE,
        (Chroma::C422, 16) => YUV422P16LE,
        (Chroma::C444, 8) => YUV444P,
        (Chroma::C444, 9) => YUV444P9LE,
        (Chroma::C444, 10) => YUV444P10LE,
        (Chroma::C444, 12) => YUV444P12LE,
        (Chroma::C444, 14) => YUV444P14LE,
        (Chroma::C444, 16) => YUV444P16LE,
        (Chroma::Mono, 8) => GRAY8,
        (Chroma::Mono, 9) => GRAY9LE,
        (Chroma::Mono, 10) => GRAY10LE,
        (Chroma::Mono, 12) => GRAY12LE,
        (Chroma::Mono, 14) => GRAY14LE,
        (Chroma::Mono, 16) => GRAY16LE,
        (c, d) => {
            return Err(Error::Unsupported(format!(
                "{} {d}-bit has no FFmpeg pixel format (8, 9, 10, 12, 14 and 16 bits do)",
                c.name()
            )));
        }
    };
    Ok(p)
}

/// What a decoded pixel format is, as far as choosing flowsr's format goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub components: u8,
    pub log2_chroma: (u8, u8),
    pub depth: u8,
    pub rgb: bool,
    pub planar: bool,
}

/// Reads the descriptor of an FFmpeg pixel format.
pub fn layout(p: Pixel) -> Option<Layout> {
    let d = p.descriptor()?;
    // SAFETY: `descriptor()` returned a pointer into FFmpeg's static
    // table of pixel format descriptors, valid for the program's life.
    let (depth, flags) = unsafe {
        let raw = &*d.as_ptr();
        (raw.comp[0].depth as u8, raw.flags)
    };
    Some(Layout {
        components: d.nb_components(),
        log2_chroma: (d.log2_chroma_w(), d.log2_chroma_h()),
        depth,
        rgb: flags & ff::ffi::AV_PIX_FMT_FLAG_RGB as u64 != 0,
        planar: flags & ff::ffi::AV_PIX_FMT_FLAG_PLANAR as u64 != 0,
    })
}

/// The flowsr format a decoded format is converted to: its chroma layout
/// where flowsr has it (RGB and others: 4:4:4), its depth rounded up to 8,
/// 10, 12 or 16 bits.
pub fn flowsr_format(p: Pixel) -> Result<PixelFormat> {
    let l = layout(p).ok_or_else(|| {
        Error::Unsupported(format!("the decoder's pixel format {p:?} is unknown"))
    })?;
    let chroma = if l.components <= 2 && !l.rgb {
        Chroma::Mono
    } else if l.rgb {
        Chroma::C444
    } else {
        match l.log2_chroma {
            (1, 1) => Chroma::C420,
            (1, 0) => Chroma::C422,
            _ => Chroma::C444,
        }
    };
    let depth = match l.depth {
        0..=8 => 8,
        9 | 10 => 10,
        11 | 12 => 12,
        _ => 16,
    };
    PixelFormat::new(chroma, depth)
}

/// True if frames of `p` can be copied straight into `target` without
/// swscale: the same layout (the full-range `yuvj` formats count as their
/// `yuv` twins; the range travels as a tag).
pub fn is_direct(p: Pixel, target: Pixel) -> bool {
    use Pixel::*;
    p == target
        || matches!(
            (p, target),
            (YUVJ420P, YUV420P) | (YUVJ422P, YUV422P) | (YUVJ444P, YUV444P)
        )
}

/// Copies an FFmpeg frame in `format`'s own layout into a flowsr frame.
pub fn to_frame(av: &AvFrame, format: PixelFormat, meta: FrameMeta) -> Result<Frame> {
    let (w, h) = (av.width() as usize, av.height() as usize);
    let mut planes = Vec::with_capacity(3);
    for (i, (pw, ph)) in format.plane_sizes(w, h).into_iter().enumerate() {
        let stride = av.stride(i);
        let data = av.data(i);
        let bps = format.bytes_per_sample();
        if stride < pw * bps || data.len() < stride * (ph - 1) + pw * bps {
            return Err(Error::Unsupported(format!(
                "decoded plane {i} is smaller than {pw}x{ph} (stride {stride})"
            )));
        }
        let mut out = Vec::with_capacity(pw * ph);
        for y in 0..ph {
            let row = &data[y * stride..y * stride + pw * bps];
            if bps == 1 {
                out.extend(row.iter().map(|&b| b as f32));
            } else {
                out.extend(
                    row.chunks_exact(2)
                        .map(|c| u16::from_le_bytes([c[0], c[1]]) as f32),
                );
            }
        }
        planes.push(Plane::from_vec(pw, ph, out));
    }
    Frame::from_planes(format, w, h, planes, meta)
}

/// Rounds a flowsr frame into an FFmpeg frame of its own layout
/// ([`av_format`]), allocated here.
pub fn from_frame(frame: &Frame) -> Result<AvFrame> {
    let mut av = AvFrame::new(
        av_format(frame.format)?,
        frame.width as u32,
        frame.height as u32,
    );
    let max = frame.format.max_value();
    let bps = frame.format.bytes_per_sample();
    for (i, plane) in frame.planes.iter().enumerate() {
        let stride = av.stride(i);
        let data = av.data_mut(i);
        let pw = plane.width();
        for y in 0..plane.height() {
            let row = &mut data[y * stride..y * stride + pw * bps];
            let src = plane.row(y);
            if bps == 1 {
                crate::frame::quantize_u8(src, max, row);
            } else {
                for (o, &v) in row.chunks_exact_mut(2).zip(src) {
                    o.copy_from_slice(&quantize(v, max).to_le_bytes());
                }
            }
        }
    }
    Ok(av)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_map_both_ways() {
        for chroma in [Chroma::C420, Chroma::C422, Chroma::C444, Chroma::Mono] {
            for depth in [8, 10, 12, 16] {
                let f = PixelFormat::new(chroma, depth).unwrap();
                assert_eq!(flowsr_format(av_format(f).unwrap()).unwrap(), f);
            }
        }
        let c444 = |d| PixelFormat::new(Chroma::C444, d).unwrap();
        assert_eq!(flowsr_format(Pixel::RGB24).unwrap(), c444(8));
        assert_eq!(flowsr_format(Pixel::GBRP10LE).unwrap(), c444(10));
        assert_eq!(flowsr_format(Pixel::YUV411P).unwrap(), c444(8));
        assert_eq!(
            flowsr_format(Pixel::NV12).unwrap(),
            PixelFormat::new(Chroma::C420, 8).unwrap()
        );
        assert_eq!(
            flowsr_format(Pixel::YUVA420P).unwrap(),
            PixelFormat::new(Chroma::C420, 8).unwrap()
        );
        assert!(is_direct(Pixel::YUVJ420P, Pixel::YUV420P));
        assert!(!is_direct(Pixel::NV12, Pixel::YUV420P));
    }

    #[test]
    fn samples_round_trip() {
        ff::init().unwrap();
        let f = PixelFormat::new(Chroma::C420, 10).unwrap();
        let mut frame = Frame::new(f, 5, 3, FrameMeta::default());
        for (i, p) in frame.planes.iter_mut().enumerate() {
            for (j, v) in p.data_mut().iter_mut().enumerate() {
                *v = ((i * 100 + j * 37) % 1024) as f32;
            }
        }
        let av = from_frame(&frame).unwrap();
        let back = to_frame(&av, f, FrameMeta::default()).unwrap();
        assert_eq!(back, frame);
    }
}
