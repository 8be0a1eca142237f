//! Joining shard outputs (video files) into one, without re-encoding.
//!
//! The shards' video packets are stream-copied one shard after the other;
//! each shard's are moved in time so that its first frame lands at the pts
//! the plan recorded for it in the input (whatever time its own file
//! starts at). The input's other streams (audio, subtitles, data), its
//! metadata and chapters are copied once from the input itself, as a
//! single run would have copied them, and packets of both kinds are
//! written in time order, so memory stays a few packets however long the
//! video.
//!
//! Shards must be encoded alike: the same codec, size, pixel format and
//! codec headers (extradata: for H.264, the SPS/PPS), which runs with the
//! same flowsr flags give. Anything else is refused before the output is
//! created, and so is a shard with another number of frames than the plan
//! gives it.

use std::cmp::Ordering;

use ff::Rescale;
use ff::format::context::{Input, Output};
use ffmpeg_next as ff;

use super::demux::video_stream;
use super::mux::add_streams;
use super::{CopyRoute, av_error, compare_ts, init, write_copied};
use crate::error::{Error, Result};
use crate::io::shards::Joined;
use crate::shard::Plan;

/// One shard's file, with what the first pass found. Its input is open
/// only while its packets are copied, so a plan of thousands of shards
/// does not hold thousands of files open.
struct Part {
    path: String,
    input: Option<Input>,
    stream: usize,
    tb: ff::Rational,
    /// Added to each packet's pts and dts (in `tb`).
    shift: i64,
}

/// The facts two shards must share to be one stream.
#[derive(PartialEq, Debug)]
struct Format {
    codec: ff::codec::Id,
    width: i32,
    height: i32,
    format: i32,
    extradata: Vec<u8>,
}

fn format_of(par: &ff::codec::Parameters) -> Format {
    // SAFETY: reads plain fields of the AVCodecParameters the stream owns;
    // extradata is `extradata_size` bytes when not null.
    unsafe {
        let p = &*par.as_ptr();
        let extradata = if p.extradata.is_null() || p.extradata_size <= 0 {
            Vec::new()
        } else {
            std::slice::from_raw_parts(p.extradata, p.extradata_size as usize).to_vec()
        };
        Format {
            codec: par.id(),
            width: p.width,
            height: p.height,
            format: p.format,
            extradata,
        }
    }
}

/// Opens a shard, checks it against the first one and the plan, and finds
/// the shift that puts its first frame at `start_pts` (in `start_tb`).
fn open_part(
    path: &str,
    want_frames: u64,
    (start_pts, start_tb): (i64, ff::Rational),
    rate: ff::Rational,
    first: Option<&Format>,
) -> Result<(Part, Format)> {
    let mut input = open(path)?;
    let (stream, tb, _, _) = video_stream(&input, path)?;
    let format = format_of(
        &input
            .stream(stream)
            .map(|s| s.parameters())
            .ok_or_else(|| Error::Unsupported(format!("{path}: no video stream")))?,
    );
    if let Some(f) = first
        && *f != format
    {
        let what = if f.codec != format.codec {
            format!("codec {:?}, not {:?}", format.codec, f.codec)
        } else if (f.width, f.height) != (format.width, format.height) {
            format!(
                "{}x{}, not {}x{}",
                format.width, format.height, f.width, f.height
            )
        } else if f.format != format.format {
            "another pixel format".to_string()
        } else {
            "other codec headers (another encoder or encoder setting)".to_string()
        };
        return Err(Error::InvalidArgument(format!(
            "{path} is encoded differently from the first shard ({what}); \
             run every shard with the same flags"
        )));
    }
    let mut frames = 0u64;
    let mut first_pts: Option<i64> = None;
    for (s, packet) in input.packets() {
        if s.index() != stream {
            continue;
        }
        frames += 1;
        if let Some(t) = packet.pts().or(packet.dts()) {
            first_pts = Some(first_pts.map_or(t, |f| f.min(t)));
        }
    }
    if frames != want_frames {
        return Err(Error::InvalidArgument(format!(
            "{path} has {frames} frames, but the plan gives its shard {want_frames} \
             (is it the right shard, and did its run finish?)"
        )));
    }
    let Some(first_pts) = first_pts else {
        return Err(Error::Unsupported(format!(
            "{path}: the video packets have no timestamps"
        )));
    };
    let target = start_pts.rescale(start_tb, tb);
    // A shard keeps the input's times (`keep_times`), up to the shift a
    // container may add for its decoding delay: one starting elsewhere is
    // another shard, or from another plan.
    if first_pts.abs_diff(target) as f64 > 0.5 * frame_ticks(tb, rate) {
        return Err(Error::InvalidArgument(format!(
            "{path} starts at {:.3} s, but its shard starts at {:.3} s: give the shard \
             outputs in shard order, from runs with this plan's --shard or --frames",
            first_pts as f64 * f64::from(tb),
            target as f64 * f64::from(tb),
        )));
    }
    let part = Part {
        path: path.to_string(),
        input: None,
        stream,
        tb,
        shift: target - first_pts,
    };
    Ok((part, format))
}

fn open(path: &str) -> Result<Input> {
    ff::format::input(path).map_err(|e| av_error(format!("cannot open {path}"), e))
}

/// Ticks of `tb` in one frame at `rate`.
fn frame_ticks(tb: ff::Rational, rate: ff::Rational) -> f64 {
    f64::from(rate.invert()) / f64::from(tb)
}

/// Joins the shards of `plan` (`shards[i]` is shard i's output) into
/// `output`, copying the other streams of `original` when given (the
/// plan's input, normally). On an error, the output is removed.
pub fn join(
    plan: &Plan,
    shards: &[String],
    output: &str,
    original: Option<&str>,
) -> Result<Joined> {
    init()?;
    let (n, d) = plan.frame_rate.unwrap_or((25, 1));
    let rate = ff::Rational::new(n as i32, d as i32);
    // Frame numbers as times: the plan's pts, or the frame rate's ticks.
    let (start_tb, starts): (ff::Rational, Vec<i64>) = match plan.time_base {
        Some((n, d)) if plan.shards.iter().all(|s| s.start_pts.is_some()) => (
            ff::Rational::new(n, d),
            plan.shards
                .iter()
                .map(|s| s.start_pts.unwrap_or(0))
                .collect(),
        ),
        _ => (
            rate.invert(),
            plan.shards.iter().map(|s| s.start as i64).collect(),
        ),
    };
    let mut parts = Vec::with_capacity(shards.len());
    let mut first: Option<Format> = None;
    for ((path, shard), &start) in shards.iter().zip(&plan.shards).zip(&starts) {
        let (part, format) = open_part(path, shard.len(), (start, start_tb), rate, first.as_ref())?;
        first.get_or_insert(format);
        parts.push(part);
    }
    let mut source = match original {
        Some(p) => {
            let input = open(p)?;
            let (video, ..) = video_stream(&input, p)?;
            Some((input, video))
        }
        None => None,
    };

    let mut octx = ff::format::output(output).map_err(|e| match e {
        ff::Error::Other { errno: 22 } => Error::Unsupported(format!(
            "{output}: FFmpeg knows no container for this file name's extension"
        )),
        e => av_error(format!("cannot create {output}"), e),
    })?;
    let result = write_all(&mut octx, output, &mut parts, source.as_mut());
    drop(octx);
    if result.is_err() {
        crate::io::remove_failed_output(output);
    }
    result
}

fn write_all(
    octx: &mut Output,
    output: &str,
    parts: &mut [Part],
    mut source: Option<&mut (Input, usize)>,
) -> Result<Joined> {
    let first = &mut parts[0];
    let input = first.input.insert(open(&first.path)?);
    let par = input
        .stream(first.stream)
        .map(|s| s.parameters())
        .ok_or_else(|| Error::Unsupported(format!("{}: no video stream", first.path)))?;
    let rate = input.stream(first.stream).map(|s| s.avg_frame_rate());
    let in_tb = first.tb;
    let mut add_video =
        |octx: &mut Output, meta: Option<ff::Dictionary<'static>>| -> Result<usize> {
            let mut ost = octx
                .add_stream(ff::encoder::find(ff::codec::Id::None))
                .map_err(|e| av_error(format!("{output}: cannot add the video stream"), e))?;
            ost.set_parameters(par.clone());
            ost.set_time_base(in_tb);
            if let Some(r) = rate.filter(|r| r.numerator() > 0) {
                ost.set_avg_frame_rate(r);
            }
            if let Some(m) = meta {
                ost.set_metadata(m);
            }
            // SAFETY: a plain integer of a stream the muxer owns; zero lets the
            // muxer pick its own tag for the codec.
            unsafe { (*(*ost.as_mut_ptr()).codecpar).codec_tag = 0 };
            Ok(ost.index())
        };
    let copy_from = source.as_deref().map(|(i, v)| (i, *v));
    let (video_out, routes) = add_streams(octx, output, &mut add_video, copy_from)?;
    let video_tb = octx.stream(video_out).map_or(in_tb, |s| s.time_base());
    let routes: Vec<Option<CopyRoute>> = match source.as_deref() {
        Some((input, _)) => {
            let mut r = vec![None; input.nb_streams() as usize];
            for (i, route) in routes {
                r[i] = Some(route);
            }
            r
        }
        None => Vec::new(),
    };

    let mut done = Joined::default();
    let mut part = 0;
    let mut next_video = next_video_packet(parts, &mut part)?;
    let mut next_copy = match source.as_deref_mut() {
        Some((input, _)) => next_copied(input, &routes)?,
        None => None,
    };
    loop {
        // The earlier of the two, by dts (pts if none), video first on a tie.
        let video_first = match (&next_video, &next_copy) {
            (None, None) => break,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (Some((v, vtb)), Some((c, route))) => {
                let vt = v.dts().or(v.pts()).unwrap_or(i64::MIN);
                let ct = c.dts().or(c.pts()).unwrap_or(i64::MIN);
                compare_ts(vt, *vtb, ct, route.in_tb) != Ordering::Greater
            }
        };
        if video_first {
            if let Some((mut packet, tb)) = next_video.take() {
                packet.rescale_ts(tb, video_tb);
                packet.set_stream(video_out);
                packet.set_position(-1);
                packet
                    .write_interleaved(octx)
                    .map_err(|e| av_error(format!("cannot write to {output}"), e))?;
                done.frames += 1;
            }
            next_video = next_video_packet(parts, &mut part)?;
        } else {
            if let Some((packet, route)) = next_copy.take() {
                write_copied(octx, route, packet)?;
                done.copied += 1;
            }
            next_copy = match source.as_deref_mut() {
                Some((input, _)) => next_copied(input, &routes)?,
                None => None,
            };
        }
    }
    octx.write_trailer()
        .map_err(|e| av_error(format!("cannot finish {output}"), e))?;
    Ok(done)
}

/// The next video packet of the shards, shifted into place, with its time
/// base; moves on to the next shard at the end of one.
fn next_video_packet(
    parts: &mut [Part],
    at: &mut usize,
) -> Result<Option<(ff::Packet, ff::Rational)>> {
    while let Some(p) = parts.get_mut(*at) {
        let input = match &mut p.input {
            Some(i) => i,
            None => p.input.insert(open(&p.path)?),
        };
        let mut packet = ff::Packet::empty();
        match packet.read(input) {
            Ok(()) if packet.stream() == p.stream => {
                packet.set_pts(packet.pts().map(|t| t + p.shift));
                packet.set_dts(packet.dts().map(|t| t + p.shift));
                return Ok(Some((packet, p.tb)));
            }
            Ok(()) => continue,
            Err(ff::Error::Eof) => {
                p.input = None;
                *at += 1;
            }
            Err(e) => return Err(av_error(format!("cannot read {}", p.path), e)),
        }
    }
    Ok(None)
}

/// The next packet of a copied stream of the original input.
fn next_copied(
    input: &mut Input,
    routes: &[Option<CopyRoute>],
) -> Result<Option<(ff::Packet, CopyRoute)>> {
    loop {
        let mut packet = ff::Packet::empty();
        match packet.read(input) {
            Ok(()) => {
                if let Some(route) = routes.get(packet.stream()).copied().flatten() {
                    return Ok(Some((packet, route)));
                }
            }
            Err(ff::Error::Eof) => return Ok(None),
            Err(e) => return Err(av_error("cannot read the input's other streams", e)),
        }
    }
}
