//! Video files through FFmpeg (cargo feature `ffmpeg`).
//!
//! - [`demux`]: [`FfmpegSource`] reads any input FFmpeg recognises (by
//!   content), decodes its best video stream and yields frames whose
//!   `pts` is the stream's own, in the stream's time base.
//! - [`mux`]: [`FfmpegSink`] encodes frames (libx264 by default) into the
//!   container the output's extension names and writes them with their pts.
//! - [`convert`]: pixel formats and sample copies.
//! - [`index`]: a video stream's frames, keyframes and pts from its
//!   packets, for a shard plan.
//! - [`join`]: shard outputs stream-copied into one file, with the input's
//!   other streams.
//!
//! # Copied streams
//!
//! When both ends are files ([`open_pair`]), audio, subtitle and data streams
//! are stream-copied: the source demuxes their packets and hands them,
//! rescaled, straight to the output muxer, which the source and the sink
//! share behind a mutex ([`SharedMuxer`]). They never enter the frame
//! pipeline, so the SR engine never waits for them, and nothing queues them
//! in flowsr: FFmpeg's interleaving queue holds them until the video packets
//! of the same time arrive, and bounds itself (`max_interleave_delta`, 10 s
//! of media). A bounded channel in between would be no better: it could
//! fill while the pipeline waits for video, and deadlock.
//!
//! A source dropped before the end of its input (a run stopped by a signal)
//! hands its demuxer to the muxer, and the sink, when it finishes, copies
//! the rest of the copied streams' packets up to the end of the last video
//! frame it wrote. Without that, a file whose audio is stored after its
//! video (up to a second later in mp4, by design in fragmented mp4) would
//! lose the audio of the frames written, or all of it.
//!
//! # A start (`--start`): the output starts at 0
//!
//! As with `ffmpeg -ss T -i in ... -c:a copy`, an output made from part of
//! its input covers only that part, and starts at time 0. The *origin* is
//! the pts of the first video frame the source delivers after a
//! [`Source::skip`] made before any frame was read (the frame `--start`
//! names; [`FfmpegSource`] records it in the shared muxer's state as it delivers
//! that frame, before the sink can see the frame). Then:
//!
//! - video frames keep their input pts in the pipeline; the sink subtracts
//!   the origin before encoding, so the first frame is at 0;
//! - a copied packet whose pts (dts if it has none) is before the origin is
//!   dropped, and every other one is shifted back by the origin, rescaled
//!   to its stream's time base (rounded down, so nothing goes negative).
//!   A copied audio stream so starts within one of its packets after 0,
//!   never before it (no negative timestamps, which some containers would
//!   "fix" by shifting every stream), and a subtitle that began before the
//!   start is dropped, as ffmpeg does;
//! - the packets the source reads while it skips (from the keyframe it
//!   seeks to, or from the beginning without a seek) are held until the
//!   origin is known, then filtered and shifted like the rest; those before
//!   the last frame decoded are dropped as the skip goes, so the hold stays
//!   a few frames long;
//! - the end is unchanged: copied packets go up to the end of the last
//!   video frame written, in the shifted times.
//!
//! Without a skip there is no origin and nothing is shifted: an input that
//! starts at 0.5 s (MPEG-PS) gives an output that starts at 0.5 s.

pub mod convert;
pub mod demux;
pub mod index;
pub mod join;
pub mod mux;

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use ff::color::{Primaries, Space, TransferCharacteristic};
use ffmpeg_next as ff;

use super::{EncodeOptions, Sink, Source, StreamInfo};
use crate::error::{Error, Result};
use crate::frame::Limits;

pub use demux::FfmpegSource;
pub use mux::FfmpegSink;

/// Initialises FFmpeg once and silences its log (flowsr reports errors
/// itself, in one line).
pub(crate) fn init() -> Result<()> {
    static ONCE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        ff::init().map_err(|e| e.to_string())?;
        ff::log::set_level(ff::log::Level::Fatal);
        Ok(())
    })
    .clone()
    .map_err(|e| Error::Unsupported(format!("cannot initialise FFmpeg: {e}")))
}

/// An FFmpeg error as a flowsr I/O error, with what was being done.
pub(crate) fn av_error(context: impl Into<String>, e: ff::Error) -> Error {
    let kind = match e {
        ff::Error::Other { errno } => std::io::Error::from_raw_os_error(errno).kind(),
        ff::Error::InvalidData => std::io::ErrorKind::InvalidData,
        _ => std::io::ErrorKind::Other,
    };
    Error::io(context, std::io::Error::new(kind, e.to_string()))
}

/// The output muxer, shared by the sink (video packets) and, when streams
/// are copied, the source (every other packet).
pub struct SharedMuxer {
    inner: Mutex<MuxState>,
    /// Signalled when the source lets go of the muxer.
    released: Condvar,
}

pub(crate) struct MuxState {
    pub octx: ff::format::context::Output,
    /// Set once the trailer is written; later packets are dropped.
    pub finished: bool,
    /// True while a source copying streams into this muxer is alive.
    pub source_attached: bool,
    /// The demuxer of a source dropped before its input's end.
    pub rest: Option<RestOfInput>,
    /// Where the output starts in the input, after a skip (see the module
    /// docs); `None`: nothing is shifted.
    pub origin: Option<Origin>,
}

/// The output's time 0 in the input: the pts of the first video frame
/// delivered after a skip, in the video stream's time base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Origin {
    pub ts: i64,
    pub tb: ff::Rational,
}

/// `a` (in `atb`) compared with `b` (in `btb`), exactly, as FFmpeg does.
pub(crate) fn compare_ts(
    a: i64,
    atb: ff::Rational,
    b: i64,
    btb: ff::Rational,
) -> std::cmp::Ordering {
    // SAFETY: a pure function of its four arguments.
    unsafe { ff::ffi::av_compare_ts(a, atb.into(), b, btb.into()) }.cmp(&0)
}

impl Origin {
    /// True if time `t` in `tb` is at or after the origin.
    pub fn is_after(self, t: i64, tb: ff::Rational) -> bool {
        compare_ts(t, tb, self.ts, self.tb).is_ge()
    }

    /// The origin in `tb`, rounded down (exact in the video's own).
    pub fn in_tb(self, tb: ff::Rational) -> i64 {
        // SAFETY: a pure function of its arguments.
        unsafe {
            ff::ffi::av_rescale_q_rnd(
                self.ts,
                self.tb.into(),
                tb.into(),
                ff::ffi::AVRounding::AV_ROUND_DOWN,
            )
        }
    }

    /// `packet`, in `tb`, moved to the output's time; `None` if it is
    /// before the origin (by its pts, else its dts; a packet with neither
    /// is kept as it is).
    pub fn rebase(self, mut packet: ff::Packet, tb: ff::Rational) -> Option<ff::Packet> {
        let Some(t) = packet.pts().or(packet.dts()) else {
            return Some(packet);
        };
        if !self.is_after(t, tb) {
            return None;
        }
        let shift = self.in_tb(tb);
        packet.set_pts(packet.pts().map(|p| p - shift));
        packet.set_dts(packet.dts().map(|d| d - shift));
        Some(packet)
    }
}

/// The input a source left unread, with what to copy from it.
pub(crate) struct RestOfInput {
    pub input: ff::format::context::Input,
    /// The decoded video stream (read past, not copied).
    pub video: usize,
    /// Copied streams: input stream index -> route.
    pub routes: Vec<Option<CopyRoute>>,
}

/// How long a finishing sink waits for a stopped source to let go of its
/// input (a source blocked for good is left behind after it).
const SOURCE_WAIT: Duration = Duration::from_secs(5);

impl SharedMuxer {
    fn new(octx: ff::format::context::Output) -> Arc<Self> {
        Arc::new(SharedMuxer {
            inner: Mutex::new(MuxState {
                octx,
                finished: false,
                source_attached: false,
                rest: None,
                origin: None,
            }),
            released: Condvar::new(),
        })
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, MuxState> {
        // A panic while holding the lock leaves the muxer usable for an
        // error path; keep going with the data.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The lock, once no source is attached (or after [`SOURCE_WAIT`]).
    pub(crate) fn wait_for_source(&self) -> MutexGuard<'_, MuxState> {
        let guard = self.lock();
        match self
            .released
            .wait_timeout_while(guard, SOURCE_WAIT, |m| m.source_attached)
        {
            Ok((g, _)) => g,
            Err(p) => p.into_inner().0,
        }
    }

    /// Called by a source as it is dropped: hands over `rest` (if the input
    /// was not read to its end) and wakes a sink waiting to finish.
    pub(crate) fn release(&self, rest: Option<RestOfInput>) {
        let mut m = self.lock();
        if !m.finished {
            m.rest = rest;
        }
        m.source_attached = false;
        drop(m);
        self.released.notify_all();
    }
}

impl MuxState {
    /// Copies the packets of the copied streams that a dropped source left
    /// unread, up to `end` (in `end_tb`, output time: after the origin's
    /// shift): until every audio stream reached it and some packet did, or
    /// the input ends. Sparse streams (subtitles, data) do not hold it up.
    pub(crate) fn copy_rest(&mut self, end: i64, end_tb: ff::Rational) -> Result<()> {
        let Some(mut rest) = self.rest.take() else {
            return Ok(());
        };
        let video_tb = rest.input.stream(rest.video).map(|s| s.time_base());
        let mut waiting: Vec<bool> = rest
            .routes
            .iter()
            .map(|r| r.is_some_and(|r| r.audio))
            .collect();
        let mut passed_end = false;
        while !passed_end || waiting.contains(&true) {
            let mut read = ff::Packet::empty();
            // The end of the input, or damage: nothing more to copy.
            if read.read(&mut rest.input).is_err() {
                break;
            }
            let i = read.stream();
            let route = rest.routes.get(i).copied().flatten();
            let tb = match route {
                Some(r) => r.in_tb,
                None if i == rest.video => match video_tb {
                    Some(tb) => tb,
                    None => continue,
                },
                None => continue,
            };
            let packet = match self.origin {
                Some(o) => match o.rebase(read, tb) {
                    Some(p) => p,
                    None => continue,
                },
                None => read,
            };
            let at_end = packet
                .dts()
                .or(packet.pts())
                .is_some_and(|t| compare_ts(t, tb, end, end_tb).is_ge());
            passed_end |= at_end;
            let Some(route) = route else { continue };
            if at_end {
                if let Some(w) = waiting.get_mut(i) {
                    *w = false;
                }
                continue;
            }
            write_copied(&mut self.octx, route, packet)?;
        }
        Ok(())
    }
}

/// Writes a packet of a copied stream, rescaled, to the output (already
/// moved by the origin, if there is one).
pub(crate) fn write_copied(
    octx: &mut ff::format::context::Output,
    route: CopyRoute,
    mut packet: ff::Packet,
) -> Result<()> {
    packet.rescale_ts(route.in_tb, route.out_tb);
    packet.set_stream(route.out_index);
    packet.set_position(-1);
    match packet.write_interleaved(octx) {
        Ok(()) => Ok(()),
        // Zero-size packets carry nothing to copy.
        Err(ff::Error::InvalidData) if packet.size() == 0 => Ok(()),
        Err(e) => Err(av_error(
            format!(
                "cannot write a copied packet of input stream {}",
                route.out_index
            ),
            e,
        )),
    }
}

/// One input stream copied to the output.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CopyRoute {
    pub out_index: usize,
    pub in_tb: ff::Rational,
    pub out_tb: ff::Rational,
    /// An audio stream (continuous, unlike subtitles).
    pub audio: bool,
}

/// Opens a file input and a file output, copying the input's other streams.
pub fn open_pair(
    input: &str,
    output: &str,
    limits: Limits,
    output_info: &dyn Fn(&StreamInfo) -> Result<StreamInfo>,
    encode: &EncodeOptions,
) -> Result<(Box<dyn Source>, Box<dyn Sink>)> {
    let mut source = FfmpegSource::open(input, limits)?;
    let out_info = output_info(source.info())?;
    let copy_from = encode.copy_streams.then(|| source.input()).flatten();
    let (sink, routes) = FfmpegSink::create_with(output, &out_info, encode, copy_from)?;
    // Also without copied streams: the source records a start's origin
    // in the muxer's state for the sink.
    source.copy_to(sink.muxer(), routes);
    Ok((Box::new(source), Box::new(sink)))
}

// ITU-T H.273 code points <-> FFmpeg's colour enums. FFmpeg's enum values
// are the H.273 numbers, so the maps are "find the variant with that value".

pub(crate) fn primaries_code(p: Primaries) -> Option<u8> {
    (p != Primaries::Unspecified).then(|| ff::ffi::AVColorPrimaries::from(p) as u8)
}

pub(crate) fn transfer_code(t: TransferCharacteristic) -> Option<u8> {
    (t != TransferCharacteristic::Unspecified)
        .then(|| ff::ffi::AVColorTransferCharacteristic::from(t) as u8)
}

pub(crate) fn matrix_code(s: Space) -> Option<u8> {
    (s != Space::Unspecified).then(|| ff::ffi::AVColorSpace::from(s) as u8)
}

pub(crate) fn primaries_from(code: u8) -> Primaries {
    use Primaries::*;
    [
        BT709, BT470M, BT470BG, SMPTE170M, SMPTE240M, Film, BT2020, SMPTE428, SMPTE431, SMPTE432,
    ]
    .into_iter()
    .find(|&p| primaries_code(p) == Some(code))
    .unwrap_or(Unspecified)
}

pub(crate) fn transfer_from(code: u8) -> TransferCharacteristic {
    use TransferCharacteristic::*;
    [
        BT709,
        GAMMA22,
        GAMMA28,
        SMPTE170M,
        SMPTE240M,
        Linear,
        Log,
        LogSqrt,
        IEC61966_2_4,
        BT1361_ECG,
        IEC61966_2_1,
        BT2020_10,
        BT2020_12,
        SMPTE2084,
        SMPTE428,
        ARIB_STD_B67,
    ]
    .into_iter()
    .find(|&t| transfer_code(t) == Some(code))
    .unwrap_or(Unspecified)
}

pub(crate) fn matrix_from(code: u8) -> Space {
    use Space::*;
    [
        RGB,
        BT709,
        FCC,
        BT470BG,
        SMPTE170M,
        SMPTE240M,
        YCGCO,
        BT2020NCL,
        BT2020CL,
        SMPTE2085,
        ChromaDerivedNCL,
        ChromaDerivedCL,
        ICTCP,
    ]
    .into_iter()
    .find(|&s| matrix_code(s) == Some(code))
    .unwrap_or(Unspecified)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_codes_are_h273() {
        assert_eq!(primaries_code(Primaries::BT709), Some(1));
        assert_eq!(primaries_code(Primaries::BT2020), Some(9));
        assert_eq!(transfer_code(TransferCharacteristic::SMPTE2084), Some(16));
        assert_eq!(matrix_code(Space::SMPTE170M), Some(6));
        assert_eq!(primaries_code(Primaries::Unspecified), None);
        for c in 0..=22u8 {
            if let Some(back) = primaries_code(primaries_from(c)) {
                assert_eq!(back, c);
            }
            if let Some(back) = transfer_code(transfer_from(c)) {
                assert_eq!(back, c);
            }
            if let Some(back) = matrix_code(matrix_from(c)) {
                assert_eq!(back, c);
            }
        }
        assert_eq!(matrix_from(6), Space::SMPTE170M);
    }
}
