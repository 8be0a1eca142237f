//! The frame model: planar pictures, their pixel format and the metadata
//! that travels with each one.
//!
//! Samples are held as `f32` in the input's own code range (0..=255 for
//! 8-bit, 0..=1023 for 10-bit, ...), so every stage works on one type and the
//! integer round trip is exact. Writers round and clamp back to the depth.

use crate::error::{Error, Result};

/// Chroma layout of a planar YUV frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Chroma {
    /// 4:2:0: chroma halved in both directions (rounded up).
    C420,
    /// 4:2:2: chroma halved horizontally (rounded up).
    C422,
    /// 4:4:4: chroma at full size.
    C444,
    /// Luma only.
    Mono,
}

impl Chroma {
    /// Number of planes: 3, or 1 for mono.
    pub fn plane_count(self) -> usize {
        match self {
            Chroma::Mono => 1,
            _ => 3,
        }
    }

    /// Horizontal and vertical subsampling factors of the chroma planes.
    pub fn subsampling(self) -> (usize, usize) {
        match self {
            Chroma::C420 => (2, 2),
            Chroma::C422 => (2, 1),
            Chroma::C444 | Chroma::Mono => (1, 1),
        }
    }

    /// Name used in messages: "4:2:0", "4:2:2", "4:4:4", "mono".
    pub fn name(self) -> &'static str {
        match self {
            Chroma::C420 => "4:2:0",
            Chroma::C422 => "4:2:2",
            Chroma::C444 => "4:4:4",
            Chroma::Mono => "mono",
        }
    }
}

/// Chroma layout plus bit depth (8..=16 bits per sample). Built only by
/// [`PixelFormat::new`], so the depth is always in range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PixelFormat {
    chroma: Chroma,
    depth: u8,
}

impl PixelFormat {
    /// 8-bit 4:2:0, the Y4M default.
    pub const YUV420P8: PixelFormat = PixelFormat {
        chroma: Chroma::C420,
        depth: 8,
    };

    /// A format with `depth` bits per sample, 8 to 16.
    pub fn new(chroma: Chroma, depth: u8) -> Result<Self> {
        if !(8..=16).contains(&depth) {
            return Err(Error::Unsupported(format!(
                "bit depth {depth} (8 to 16 bits per sample are supported)"
            )));
        }
        Ok(PixelFormat { chroma, depth })
    }

    /// The chroma layout.
    pub fn chroma(self) -> Chroma {
        self.chroma
    }

    /// Bits per sample, 8 to 16.
    pub fn depth(self) -> u8 {
        self.depth
    }

    /// Largest sample value: 255 for 8-bit, 1023 for 10-bit.
    pub fn max_value(self) -> f32 {
        ((1u32 << self.depth) - 1) as f32
    }

    /// Bytes per stored sample: 1 for 8-bit, 2 (little-endian) above.
    pub fn bytes_per_sample(self) -> usize {
        if self.depth > 8 { 2 } else { 1 }
    }

    /// Sizes of each plane of a `width` x `height` frame; chroma rounds up.
    pub fn plane_sizes(self, width: usize, height: usize) -> Vec<(usize, usize)> {
        let (sx, sy) = self.chroma.subsampling();
        let mut v = vec![(width, height)];
        if self.chroma != Chroma::Mono {
            let c = (width.div_ceil(sx), height.div_ceil(sy));
            v.push(c);
            v.push(c);
        }
        v
    }

    /// Stored bytes of one frame, with checked arithmetic.
    pub fn frame_bytes(self, width: usize, height: usize) -> Option<usize> {
        let mut total = 0usize;
        for (w, h) in self.plane_sizes(width, height) {
            total = total.checked_add(w.checked_mul(h)?)?;
        }
        total.checked_mul(self.bytes_per_sample())
    }
}

impl Default for PixelFormat {
    /// [`PixelFormat::YUV420P8`].
    fn default() -> Self {
        PixelFormat::YUV420P8
    }
}

/// Limits checked when a stream is opened, before any buffer is allocated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest luma size of an input frame, in pixels.
    pub max_input_pixels: u64,
    /// Largest luma size of an output frame, in pixels.
    pub max_output_pixels: u64,
}

impl Default for Limits {
    fn default() -> Self {
        // 8192x8192 in, 16384x16384 out: one f32 output luma plane is then 1 GiB.
        Limits {
            max_input_pixels: 1 << 26,
            max_output_pixels: 1 << 28,
        }
    }
}

impl Limits {
    /// Checks a `width` x `height` input frame against the limit.
    pub fn check_input(&self, width: u64, height: u64) -> Result<()> {
        check_pixels(width, height, self.max_input_pixels, "input")
    }

    /// Checks the output of upscaling a `width` x `height` frame by `scale`.
    pub fn check_output(&self, width: u64, height: u64, scale: u64) -> Result<()> {
        let w = width.checked_mul(scale).ok_or(Error::TooLarge {
            what: "output",
            width: u64::MAX,
            height,
            limit: self.max_output_pixels,
        })?;
        let h = height.checked_mul(scale).ok_or(Error::TooLarge {
            what: "output",
            width: w,
            height: u64::MAX,
            limit: self.max_output_pixels,
        })?;
        check_pixels(w, h, self.max_output_pixels, "output")
    }
}

fn check_pixels(width: u64, height: u64, limit: u64, what: &'static str) -> Result<()> {
    match width.checked_mul(height) {
        Some(p) if p <= limit => Ok(()),
        _ => Err(Error::TooLarge {
            what,
            width,
            height,
            limit,
        }),
    }
}

/// Rounds a sample to the nearest code in `0..=max` (halves up; NaN is 0).
/// Written as clamp-then-truncate so that it vectorises.
#[inline]
pub fn quantize(v: f32, max: f32) -> u16 {
    // Comparisons rather than `clamp` (which keeps NaN) so this maps to
    // packed max/min and a packed truncating convert.
    // `max` itself held to 0..=65535 (the codes of 16 bits; NaN is 0).
    let max = if max > 0.0 { max } else { 0.0 };
    let max = if max < 65535.0 { max } else { 65535.0 };
    let v = if v > 0.0 { v } else { 0.0 };
    let v = if v < max { v } else { max };
    // SAFETY: `v` is now in `[0, 65535]` (NaN became 0), so `v + 0.5` is
    // finite and in range of i32. The checked `as` conversion gives the
    // same value but does not vectorise; this one packs Y4M 5x faster.
    unsafe { (v + 0.5).to_int_unchecked::<i32>() as u16 }
}

/// [`quantize`] of every sample of `src` into the 8-bit codes `out` (of
/// the same length; `max` at most 255), in AVX2 where the CPU has it (the
/// same codes: `quantize_u8_is_quantize`).
pub fn quantize_u8(src: &[f32], max: f32, out: &mut [u8]) {
    assert_eq!(src.len(), out.len(), "as many codes as samples");
    assert!(max <= 255.0, "8-bit codes");
    #[cfg(target_arch = "x86_64")]
    let done = if crate::ops::sample::has_avx2() {
        // SAFETY: the CPU has AVX2.
        unsafe { avx2::quantize_u8(src, max, out) }
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for (o, &v) in out[done..].iter_mut().zip(&src[done..]) {
        *o = quantize(v, max) as u8;
    }
}

/// The samples of 8-bit codes: `out[i] = codes[i] as f32` (of the same
/// length), 32 at a time in AVX2 where the CPU has it (the same values:
/// `unpack_u8_is_the_codes`). A reader's inner loop.
pub fn unpack_u8(codes: &[u8], out: &mut [f32]) {
    assert_eq!(codes.len(), out.len(), "as many samples as codes");
    #[cfg(target_arch = "x86_64")]
    let done = if crate::ops::sample::has_avx2() {
        // SAFETY: the CPU has AVX2.
        unsafe { avx2::unpack_u8(codes, out) }
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for (o, &c) in out[done..].iter_mut().zip(&codes[done..]) {
        *o = c as f32;
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use std::arch::x86_64::*;

    use crate::ops::sample::avx2::load;

    /// [`super::unpack_u8`] of the first codes, 32 at a time (each
    /// widened to 32 bits and converted, exactly); returns how many were
    /// done.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn unpack_u8(codes: &[u8], out: &mut [f32]) -> usize {
        let n = codes.len().min(out.len()) / 32 * 32;
        for (c, o) in codes[..n]
            .chunks_exact(32)
            .zip(out[..n].chunks_exact_mut(32))
        {
            for k in 0..4 {
                // SAFETY: `c` holds 32 codes and `o` 32 samples; eight of
                // each from 8 k.
                unsafe {
                    let eight = _mm_loadl_epi64(c.as_ptr().add(8 * k).cast());
                    let v = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(eight));
                    _mm256_storeu_ps(o.as_mut_ptr().add(8 * k), v);
                }
            }
        }
        n
    }

    /// [`super::quantize`] of eight samples, as 32-bit codes (`zero`,
    /// `top` and `half` splat 0, the clamped `max` and 0.5). maxps(v, 0)
    /// is v when v > 0 and 0 otherwise (NaN too), minps(v, max) is v when
    /// v < max and max otherwise: `quantize`'s tests, in its order.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn codes8(v: __m256, zero: __m256, top: __m256, half: __m256) -> __m256i {
        let v = _mm256_min_ps(_mm256_max_ps(v, zero), top);
        _mm256_cvttps_epi32(_mm256_add_ps(v, half))
    }

    /// [`super::quantize_u8`] of the first samples, 32 at a time: the
    /// same comparisons in the same order; returns how many were done.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn quantize_u8(src: &[f32], max: f32, out: &mut [u8]) -> usize {
        let n = src.len().min(out.len()) / 32 * 32;
        let max = if max > 0.0 { max } else { 0.0 };
        let (zero, top, half) = (
            _mm256_setzero_ps(),
            _mm256_set1_ps(max),
            _mm256_set1_ps(0.5),
        );
        let code = |at: usize| {
            // SAFETY: AVX2 is enabled here.
            codes8(unsafe { load(src, at) }, zero, top, half)
        };
        // After the two packs the 4-byte groups are a0 b0 c0 d0 a1 b1 c1 d1
        // (x0 = codes 0..4 of vector x, x1 = codes 4..8).
        let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
        for (c, o) in out[..n].chunks_exact_mut(32).enumerate() {
            let at = 32 * c;
            let ab = _mm256_packus_epi32(code(at), code(at + 8));
            let cd = _mm256_packus_epi32(code(at + 16), code(at + 24));
            let bytes = _mm256_permutevar8x32_epi32(_mm256_packus_epi16(ab, cd), order);
            // SAFETY: `o` holds 32 bytes.
            unsafe { _mm256_storeu_si256(o.as_mut_ptr().cast(), bytes) };
        }
        n
    }
}

/// A 2-D array of samples, row-major with no padding.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane<T = f32> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// The empty plane (0 x 0), which holds no memory: a buffer before its
/// first use.
impl<T> Default for Plane<T> {
    fn default() -> Self {
        Plane {
            width: 0,
            height: 0,
            data: Vec::new(),
        }
    }
}

impl<T: Copy + Default> Plane<T> {
    /// A plane filled with `T::default()`.
    pub fn new(width: usize, height: usize) -> Self {
        Plane {
            width,
            height,
            data: vec![T::default(); width * height],
        }
    }

    /// A plane filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Plane {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Wraps `data`; its length must be `width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Self {
        assert_eq!(data.len(), width * height, "plane data length");
        Plane {
            width,
            height,
            data,
        }
    }

    /// A plane whose sample (x, y) is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Plane {
            width,
            height,
            data,
        }
    }

    /// Makes this a `width` x `height` plane in the memory it holds: a
    /// buffer kept from frame to frame. Samples are left as they are (the
    /// caller overwrites them all); a plane that grows within its memory
    /// is filled past its old samples with `T::default()`, and one that
    /// outgrows it is made anew of `T::default()` (for a zero default,
    /// memory the allocator hands out zeroed without writing it, where a
    /// fill would write every sample before the caller does).
    pub fn reshape(&mut self, width: usize, height: usize) {
        let n = width * height;
        if n > self.data.capacity() {
            self.data = vec![T::default(); n];
        } else {
            self.data.resize(n, T::default());
        }
        self.width = width;
        self.height = height;
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn data(&self) -> &[T] {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// Sample at (x, y).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> T {
        self.data[y * self.width + x]
    }

    /// Sample at (x, y) with coordinates clamped to the plane (edge extension).
    #[inline]
    pub fn get_clamped(&self, x: isize, y: isize) -> T {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: T) {
        self.data[y * self.width + x] = v;
    }

    /// Row `y`.
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }
}

/// Metadata that rides with a frame from reader to writer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameMeta {
    /// Position in the input stream, from 0.
    pub index: u64,
    /// Presentation time in the source's time base, where the container has one.
    pub pts: Option<i64>,
}

/// One planar picture: Y, then U and V unless mono.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub format: PixelFormat,
    pub width: usize,
    pub height: usize,
    pub planes: Vec<Plane>,
    pub meta: FrameMeta,
}

impl Frame {
    /// A black-filled (zero) frame of the given format and size.
    pub fn new(format: PixelFormat, width: usize, height: usize, meta: FrameMeta) -> Self {
        let planes = format
            .plane_sizes(width, height)
            .into_iter()
            .map(|(w, h)| Plane::new(w, h))
            .collect();
        Frame {
            format,
            width,
            height,
            planes,
            meta,
        }
    }

    /// Checks that the planes fit the format and size, and that the frame
    /// is not empty: what [`Frame::from_planes`] ensures, for a frame whose
    /// public fields were set by hand.
    pub fn check(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::InvalidArgument(format!(
                "frame {}: an empty {}x{} frame",
                self.meta.index, self.width, self.height
            )));
        }
        let want = self.format.plane_sizes(self.width, self.height);
        let got: Vec<_> = self
            .planes
            .iter()
            .map(|p| (p.width(), p.height()))
            .collect();
        if want != got {
            return Err(Error::InvalidArgument(format!(
                "frame {}: plane sizes {got:?} do not fit a {}x{} {} frame (want {want:?})",
                self.meta.index,
                self.width,
                self.height,
                self.format.chroma().name()
            )));
        }
        Ok(())
    }

    /// [`Frame::check`], and that the frame is `width` x `height` in
    /// `format` (a stream's): [`Error::FrameChange`] naming both otherwise.
    pub fn check_fits(&self, width: usize, height: usize, format: PixelFormat) -> Result<()> {
        self.check()?;
        if (self.width, self.height, self.format) == (width, height, format) {
            return Ok(());
        }
        Err(Error::FrameChange {
            index: self.meta.index,
            reason: format!(
                "{}x{} {} {}-bit does not match the stream's {width}x{height} {} {}-bit",
                self.width,
                self.height,
                self.format.chroma().name(),
                self.format.depth(),
                format.chroma().name(),
                format.depth()
            ),
        })
    }

    /// Builds a frame from planes, checking that their sizes fit the format.
    pub fn from_planes(
        format: PixelFormat,
        width: usize,
        height: usize,
        planes: Vec<Plane>,
        meta: FrameMeta,
    ) -> Result<Self> {
        let want = format.plane_sizes(width, height);
        let got: Vec<_> = planes.iter().map(|p| (p.width(), p.height())).collect();
        if want != got {
            return Err(Error::InvalidArgument(format!(
                "plane sizes {got:?} do not fit a {width}x{height} {} frame (want {want:?})",
                format.chroma().name()
            )));
        }
        Ok(Frame {
            format,
            width,
            height,
            planes,
            meta,
        })
    }

    /// The luma plane.
    pub fn luma(&self) -> &Plane {
        &self.planes[0]
    }
}

/// [`quantize`] of every sample of `data` into `out` as the format's codes:
/// one byte a sample up to 8 bits, two (little-endian) beyond, the layout
/// Y4M and raw YUV carry. `out` is exactly as long as the codes.
pub fn pack_codes(data: &[f32], format: PixelFormat, out: &mut [u8]) {
    let max = format.max_value();
    if format.bytes_per_sample() == 1 {
        quantize_u8(data, max, out);
    } else {
        assert_eq!(out.len(), 2 * data.len(), "two bytes a sample");
        for (o, &v) in out.chunks_exact_mut(2).zip(data) {
            o.copy_from_slice(&quantize(v, max).to_le_bytes());
        }
    }
}

/// The samples of codes packed as [`pack_codes`] packs them: each code's
/// value, `out` as long as the samples. The inverse of `pack_codes` for
/// samples that are codes.
pub fn unpack_codes(codes: &[u8], format: PixelFormat, out: &mut [f32]) {
    if format.bytes_per_sample() == 1 {
        unpack_u8(codes, out);
    } else {
        assert_eq!(codes.len(), 2 * out.len(), "two bytes a sample");
        for (o, c) in out.iter_mut().zip(codes.chunks_exact(2)) {
            *o = u16::from_le_bytes([c[0], c[1]]) as f32;
        }
    }
}

/// A frame as the codes a writer puts out: its planes one after another,
/// each row-major, packed as [`pack_codes`] does (the payload of a Y4M
/// frame). A strategy that can make its output straight in this form
/// ([`crate::strategy::Reconstruct::makes_packed`]) never holds the
/// output's `f32` samples whole: for a single-frame upscale that is most
/// of the memory traffic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Packed {
    pub meta: FrameMeta,
    format: PixelFormat,
    width: usize,
    height: usize,
    bytes: Vec<u8>,
}

impl Packed {
    /// The codes of `frame`.
    pub fn pack(frame: &Frame) -> Self {
        let mut p = Packed::default();
        p.pack_from(frame);
        p
    }

    /// Makes this the codes of `frame`, in this packed frame's memory.
    pub fn pack_from(&mut self, frame: &Frame) {
        self.reshape(frame.format, frame.width, frame.height);
        self.meta = frame.meta;
        for (p, out) in frame.planes.iter().zip(self.planes_mut()) {
            pack_codes(p.data(), frame.format, out);
        }
    }

    /// Gives this packed frame `format` and size, keeping its memory where
    /// it is large enough; the codes are then whatever they were (to be
    /// written whole). Panics if the size's bytes overflow `usize` (no
    /// frame within [`Limits`] does).
    pub fn reshape(&mut self, format: PixelFormat, width: usize, height: usize) {
        let n = format
            .frame_bytes(width, height)
            .expect("a frame within the size limits");
        self.bytes.resize(n, 0);
        (self.format, self.width, self.height) = (format, width, height);
    }

    /// The codes' format.
    pub fn format(&self) -> PixelFormat {
        self.format
    }

    /// The frame's width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The frame's height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// All the codes, plane after plane.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Each plane's codes, to be written.
    pub fn planes_mut(&mut self) -> Vec<&mut [u8]> {
        let bps = self.format.bytes_per_sample();
        let mut rest = &mut self.bytes[..];
        let mut planes = Vec::with_capacity(3);
        for (w, h) in self.format.plane_sizes(self.width, self.height) {
            let (plane, tail) = rest.split_at_mut(w * h * bps);
            planes.push(plane);
            rest = tail;
        }
        planes
    }

    /// The frame these codes stand for (each sample its code).
    pub fn unpack(&self) -> Frame {
        self.unpack_in(None)
    }

    /// [`Packed::unpack`], made in the planes of `spare` (every sample
    /// written), so a video's steady state allocates no plane.
    pub fn unpack_in(&self, spare: Option<Frame>) -> Frame {
        let bps = self.format.bytes_per_sample();
        let sizes = self.format.plane_sizes(self.width, self.height);
        let mut planes = spare.map(|f| f.planes).unwrap_or_default();
        planes.resize_with(sizes.len(), Plane::default);
        let mut at = 0;
        for (plane, (w, h)) in planes.iter_mut().zip(sizes) {
            plane.reshape(w, h);
            unpack_codes(
                &self.bytes[at..][..w * h * bps],
                self.format,
                plane.data_mut(),
            );
            at += w * h * bps;
        }
        Frame {
            format: self.format,
            width: self.width,
            height: self.height,
            planes,
            meta: self.meta,
        }
    }
}

/// The luma of the first frame of the committed carphone sample
/// (176x144, codes), for unit tests.
#[cfg(test)]
pub(crate) fn sample_luma() -> Plane {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/carphone_qcif_30f.y4m");
    let bytes = std::fs::read(path).unwrap();
    let header = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    assert!(bytes[header..].starts_with(b"FRAME\n"));
    let y = &bytes[header + 6..header + 6 + 176 * 144];
    Plane::from_fn(176, 144, |x, j| y[j * 176 + x] as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_sizes_round_chroma_up() {
        let f = PixelFormat::new(Chroma::C420, 8).unwrap();
        assert_eq!(
            f.plane_sizes(175, 143),
            vec![(175, 143), (88, 72), (88, 72)]
        );
        let f = PixelFormat::new(Chroma::C422, 10).unwrap();
        assert_eq!(f.plane_sizes(5, 3), vec![(5, 3), (3, 3), (3, 3)]);
        assert_eq!(f.frame_bytes(5, 3), Some((15 + 18) * 2));
        let f = PixelFormat::new(Chroma::Mono, 8).unwrap();
        assert_eq!(f.plane_sizes(7, 2), vec![(7, 2)]);
    }

    #[test]
    fn frame_bytes_overflow_is_none() {
        let f = PixelFormat::new(Chroma::C444, 16).unwrap();
        assert_eq!(f.frame_bytes(usize::MAX / 2, 3), None);
    }

    #[test]
    fn limits_refuse_huge_frames() {
        let l = Limits::default();
        assert!(l.check_input(4_294_967_296, 4_294_967_296).is_err());
        assert!(l.check_input(1920, 1080).is_ok());
        assert!(l.check_output(1920, 1080, 8).is_ok());
        assert!(l.check_output(8192, 8192, 8).is_err());
        assert!(l.check_output(u64::MAX, 2, 2).is_err());
    }

    #[test]
    fn quantize_rounds_and_clamps() {
        assert_eq!(quantize(1.49, 255.0), 1);
        assert_eq!(quantize(1.5, 255.0), 2);
        assert_eq!(quantize(-3.0, 255.0), 0);
        assert_eq!(quantize(300.0, 255.0), 255);
        assert_eq!(quantize(f32::NAN, 1023.0), 0);
        assert_eq!(quantize(1022.6, 1023.0), 1023);
        assert_eq!(quantize(f32::INFINITY, f32::NAN), 0);
        assert_eq!(quantize(1e30, 1e30), 65535);
    }

    #[test]
    fn unpack_u8_is_the_codes() {
        // Every code, at every offset of a vector, with tails.
        for len in [0, 1, 31, 32, 33, 256, 300] {
            let codes: Vec<u8> = (0..len).map(|i| (i * 7 + len) as u8).collect();
            let mut out = vec![f32::NAN; len];
            unpack_u8(&codes, &mut out);
            let want: Vec<f32> = codes.iter().map(|&c| c as f32).collect();
            assert_eq!(out, want, "{len}");
        }
        let all: Vec<u8> = (0..=255).collect();
        let mut out = vec![0.0; 256];
        unpack_u8(&all, &mut out);
        assert!(out.iter().enumerate().all(|(i, &v)| v == i as f32));
    }

    #[test]
    fn quantize_u8_is_quantize() {
        // Every code's rounding edge, both signs of zero, NaN, infinities,
        // past the top, and lengths that leave a tail for the scalar code.
        let mut src: Vec<f32> = vec![
            -0.0,
            0.0,
            f32::NAN,
            f32::INFINITY,
            -f32::INFINITY,
            1e9,
            -1e9,
        ];
        for c in 0..=256 {
            for d in [-0.5f32, -1e-4, 0.0, 1e-4, 0.4999, 0.5] {
                src.push(c as f32 + d);
            }
        }
        for max in [255.0, 100.0, 0.0] {
            for len in [src.len(), 95, 31, 0] {
                let mut out = vec![7u8; len];
                quantize_u8(&src[..len], max, &mut out);
                for (i, (&o, &v)) in out.iter().zip(&src).enumerate() {
                    assert_eq!(o, quantize(v, max) as u8, "{v} at {i} under {max}");
                }
            }
        }
    }

    #[test]
    fn quantize_matches_the_checked_formula() {
        // The reference: clamp, add a half, checked truncation.
        let reference = |v: f32, max: f32| (v.clamp(0.0, max) + 0.5) as i32 as u16;
        for max in [255.0, 1023.0, 4095.0, 65535.0] {
            for i in -4000..300_000 {
                let v = i as f32 * 0.25 - 3.3;
                assert_eq!(quantize(v, max), reference(v, max), "{v} at {max}");
            }
        }
    }

    #[test]
    fn depth_is_validated() {
        assert!(PixelFormat::new(Chroma::C420, 7).is_err());
        assert!(PixelFormat::new(Chroma::C420, 17).is_err());
        assert_eq!(
            PixelFormat::new(Chroma::C420, 10).unwrap().max_value(),
            1023.0
        );
    }

    #[test]
    fn from_planes_checks_sizes() {
        let f = PixelFormat::new(Chroma::C420, 8).unwrap();
        let ok = vec![Plane::new(3, 3), Plane::new(2, 2), Plane::new(2, 2)];
        assert!(Frame::from_planes(f, 3, 3, ok, FrameMeta::default()).is_ok());
        let bad = vec![Plane::new(3, 3), Plane::new(1, 1), Plane::new(2, 2)];
        assert!(Frame::from_planes(f, 3, 3, bad, FrameMeta::default()).is_err());
    }
}
