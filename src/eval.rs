//! The quality protocol of `shared/EVAL.md`, end to end: degrade a real HR
//! clip to LR with a stated observation model, upscale it back with each
//! method, and score every output frame against the truth (Y-PSNR and
//! Y-SSIM, 8-pixel crop) beside its speed.
//!
//! Protocols: `bi` (bicubic antialiased downscaling, centred grid), `bd`
//! (Gaussian blur of sigma `0.4 * s` HR pixels, i.e. 1.6 at x4 and 0.8 at
//! x2, sampled at the block centres) and `dec` (one pixel of every s x s
//! block, the top-left one). LR samples are rounded to the clip's depth,
//! like the reference tools. Every frame is upscaled and scored.

use std::time::Instant;

use crate::engine::{Config, FlowChoice, Preset, Tuning};
use crate::error::{Error, Result};
use crate::frame::{Frame, Plane, quantize};
use crate::interp::Method;
use crate::learned::Stage;
use crate::metrics::{self, FrameScore};
use crate::observe::{self, Blur};
use crate::strategy::StageTimes;

/// A degradation protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Protocol {
    Bi,
    Bd,
    Dec,
}

impl Protocol {
    /// The observation model of this protocol at `scale`.
    pub fn blur(self, scale: usize) -> Blur {
        match self {
            Protocol::Bi => Blur::Bicubic,
            Protocol::Bd => Blur::Gaussian(0.4 * scale as f64),
            Protocol::Dec => Blur::None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Protocol::Bi => "bi",
            Protocol::Bd => "bd",
            Protocol::Dec => "dec",
        }
    }
}

/// Crops `frame` to the largest size whose luma and chroma divide by `scale`.
pub fn crop_to_multiple(frame: &Frame, scale: usize) -> Frame {
    let (sx, sy) = frame.format.chroma().subsampling();
    let w = frame.width / (scale * sx) * scale * sx;
    let h = frame.height / (scale * sy) * scale * sy;
    let planes = frame
        .planes
        .iter()
        .zip(frame.format.plane_sizes(w, h))
        .map(|(p, (pw, ph))| Plane::from_fn(pw, ph, |x, y| p.get(x, y)))
        .collect();
    Frame {
        width: w,
        height: h,
        planes,
        ..frame.clone()
    }
}

/// Degrades an HR frame (sizes must divide by `scale`) to LR with `blur`,
/// rounding samples to the frame's depth.
pub fn degrade(frame: &Frame, scale: usize, blur: Blur) -> Frame {
    let (lw, lh) = (frame.width / scale, frame.height / scale);
    let max = frame.format.max_value();
    let planes = frame
        .planes
        .iter()
        .zip(frame.format.plane_sizes(lw, lh))
        .map(|(p, (pw, ph))| observe::degrade_rounded(p, pw, ph, scale, blur, max))
        .collect();
    Frame {
        width: lw,
        height: lh,
        planes,
        ..frame.clone()
    }
}

/// One method under test.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: String,
    pub config: Config,
}

/// Every single-frame method that takes `scale`: the kernels, and NEDI
/// at the powers of two.
fn interpolators(scale: usize) -> impl Iterator<Item = Method> {
    let nedi = crate::interp::nedi::supports(scale).then_some(Method::Nedi);
    Method::ALL.into_iter().chain(nedi)
}

/// A single-frame entry: `method` on the grid of `blur` (the centred grid
/// when `None`, as ffmpeg), named with `suffix`.
fn single_frame(scale: usize, method: Method, blur: Option<Blur>, suffix: &str) -> Entry {
    let config = Config::new(scale).with_interp(Some(method));
    Entry {
        name: format!("{}{suffix}", method.name()),
        config: match blur {
            Some(b) => config.with_blur(b),
            None => config,
        },
    }
}

/// The methods `flowsr eval` compares by default: the interpolators on
/// the centred grid (what ffmpeg does), bicubic and NEDI on the protocol's
/// own grid under `dec`, and each preset with the protocol's model.
pub fn default_entries(scale: usize, protocol: Protocol) -> Vec<Entry> {
    let blur = protocol.blur(scale);
    let mut v: Vec<Entry> = interpolators(scale)
        .map(|m| single_frame(scale, m, None, ""))
        .collect();
    if protocol == Protocol::Dec {
        v.extend(
            interpolators(scale)
                .filter(|&m| matches!(m, Method::Bicubic | Method::Nedi))
                .map(|m| single_frame(scale, m, Some(blur), " (dec grid)")),
        );
    }
    if crate::learned::shipped::has(scale, blur, Stage::Interp) {
        // The built-in learned filters, on the model's grid.
        v.push(single_frame(scale, Method::Learned, Some(blur), ""));
    }
    v.extend(Preset::ALL.map(|p| Entry {
        name: p.name().into(),
        config: Config::new(scale).with_preset(p).with_blur(blur),
    }));
    v.extend(
        Preset::ALL
            .into_iter()
            .filter(|&p| crate::learned::shipped::has(scale, blur, Stage::Refine(Some(p))))
            .map(|p| refined(scale, blur, p, None)),
    );
    v
}

/// `preset` with the learned refinement (`filters`, or the built-in set),
/// named `preset+refine`.
pub fn refined(
    scale: usize,
    blur: Blur,
    preset: Preset,
    filters: Option<std::sync::Arc<crate::learned::Filters>>,
) -> Entry {
    Entry {
        name: format!("{}+refine", preset.name()),
        config: Config::new(scale)
            .with_preset(preset)
            .with_blur(blur)
            .with_refine(true)
            .with_filters(filters),
    }
}

/// The methods of `flowsr eval --sweep`, the seed report's Table 1
/// widened: every single-frame interpolator on the protocol's own grid
/// (the centred grid under `bi` and `bd`, the decimation grid under
/// `dec`), then the multi-frame `preset` with each flow estimator
/// ([`FlowChoice::sweep`]), named by the estimator. The realtime preset
/// has its own flow and cannot take another: an error.
pub fn sweep_entries(scale: usize, protocol: Protocol, preset: Preset) -> Result<Vec<Entry>> {
    if preset == Preset::Realtime {
        return Err(Error::InvalidArgument(
            "--sweep compares flow estimators inside an iterative preset; realtime has \
             its own flow (use fast, balanced or quality)"
                .into(),
        ));
    }
    let blur = protocol.blur(scale);
    let mut v: Vec<Entry> = interpolators(scale)
        .map(|m| single_frame(scale, m, Some(blur), ""))
        .collect();
    for flow in FlowChoice::sweep() {
        v.push(Entry {
            name: flow.name(),
            config: Config::new(scale)
                .with_preset(preset)
                .with_blur(blur)
                .with_tuning(Tuning {
                    flow: Some(flow),
                    ..Tuning::default()
                }),
        });
    }
    Ok(v)
}

/// A sweep's table in the shape of the seed's Table 1: a row per frame
/// (Y-PSNR, dB), a column per method, then the mean, the SSIM, the
/// end-to-end fps and the motion stage's fps (frames per second of flow
/// time; `-` for single-frame methods).
pub fn sweep_table(rows: &[Row]) -> String {
    let width = |r: &Row| r.name.len().max(8);
    let mut s = format!("{:<6}", "frame");
    for r in rows {
        s.push_str(&format!(" {:>w$}", r.name, w = width(r)));
    }
    s.push('\n');
    let frames = rows.iter().map(|r| r.frame_psnr.len()).max().unwrap_or(0);
    for k in 0..frames {
        s.push_str(&format!("{:<6}", k + 1));
        for r in rows {
            match r.frame_psnr.get(k) {
                Some(p) => s.push_str(&format!(" {:>w$.3}", p, w = width(r))),
                None => s.push_str(&format!(" {:>w$}", "-", w = width(r))),
            }
        }
        s.push('\n');
    }
    let line = |label: &str, f: &dyn Fn(&Row) -> String| {
        let mut l = format!("{label:<6}");
        for r in rows {
            l.push_str(&format!(" {:>w$}", f(r), w = width(r)));
        }
        l.push('\n');
        l
    };
    s.push_str(&line("mean", &|r| format!("{:.3}", r.psnr_y)));
    s.push_str(&line("SSIM", &|r| format!("{:.4}", r.ssim_y)));
    s.push_str(&line("fps", &|r| format!("{:.2}", r.fps)));
    s.push_str(&line("flow", &|r| {
        if r.flow_secs > 0.0 {
            format!("{:.2}", r.frames as f64 / r.flow_secs)
        } else {
            "-".into()
        }
    }));
    s
}

/// Scores of one method.
#[derive(Clone, Debug)]
pub struct Row {
    pub name: String,
    /// Mean over frames of each frame's Y-PSNR.
    pub psnr_y: f64,
    pub ssim_y: f64,
    /// Frames per second, end to end (all stages, all planes).
    pub fps: f64,
    pub frames: usize,
    /// Each frame's Y-PSNR, in order.
    pub frame_psnr: Vec<f64>,
    /// Time in the motion stage (flows and their confidences), zero for
    /// single-frame methods.
    pub flow_secs: f64,
}

/// Runs `config` over the LR frames, returning the HR outputs in order.
pub fn upscale_all(config: &Config, lr: &[Frame]) -> Result<Vec<Frame>> {
    upscale_timed(config, lr).map(|(out, _)| out)
}

/// [`upscale_all`], with the time each stage took.
pub fn upscale_timed(config: &Config, lr: &[Frame]) -> Result<(Vec<Frame>, StageTimes)> {
    let mut process = config.engine()?.process(lr.iter().cloned().map(Ok));
    let out: Vec<Frame> = process.by_ref().collect::<Result<_>>()?;
    let times = process.stage_times();
    if out.len() != lr.len() {
        return Err(Error::Mismatch(format!(
            "{} frames in, {} out",
            lr.len(),
            out.len()
        )));
    }
    Ok((out, times))
}

/// Mean Y-PSNR and Y-SSIM of `test` against `truth`, 8-pixel crop.
pub fn score(truth: &[Frame], test: &[Frame]) -> Result<(f64, f64)> {
    score_frames(truth, test).map(|(psnr, ssim, _)| (psnr, ssim))
}

/// [`score`], with each frame's Y-PSNR.
pub fn score_frames(truth: &[Frame], test: &[Frame]) -> Result<(f64, f64, Vec<f64>)> {
    let mut acc = metrics::Accumulator::new();
    let mut each = Vec::with_capacity(test.len());
    for (t, x) in truth.iter().zip(test) {
        let s: FrameScore = metrics::score_frame(t, x, 8)?;
        each.push(s.planes[0].psnr);
        acc.push(&s)?;
    }
    let report = acc.report();
    let y = report
        .luma()
        .ok_or_else(|| Error::Mismatch("no luma scores".into()))?;
    Ok((y.psnr, y.ssim.unwrap_or(f64::NAN), each))
}

/// Runs one entry: upscale, time, score.
pub fn run_entry(entry: &Entry, truth: &[Frame], lr: &[Frame]) -> Result<(Row, Vec<Frame>)> {
    let start = Instant::now();
    let (mut out, times) = upscale_timed(&entry.config, lr)?;
    let secs = start.elapsed().as_secs_f64();
    // Scored as written: rounded and clamped to the clip's depth.
    for f in &mut out {
        let max = f.format.max_value();
        for p in &mut f.planes {
            p.data_mut()
                .iter_mut()
                .for_each(|v| *v = quantize(*v, max) as f32);
        }
    }
    let (psnr_y, ssim_y, frame_psnr) = score_frames(truth, &out)?;
    Ok((
        Row {
            name: entry.name.clone(),
            psnr_y,
            ssim_y,
            fps: lr.len() as f64 / secs.max(1e-9),
            frames: lr.len(),
            frame_psnr,
            flow_secs: times.flow.as_secs_f64(),
        },
        out,
    ))
}

/// The result table, one method a line.
pub fn table(rows: &[Row]) -> String {
    let mut s = format!(
        "{:<20} {:>9} {:>7} {:>8}\n",
        "method", "Y-PSNR", "Y-SSIM", "fps"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<20} {:>9.3} {:>7.4} {:>8.2}\n",
            r.name, r.psnr_y, r.ssim_y, r.fps
        ));
    }
    s
}

/// A side-by-side grey crop (one panel per frame given) of a region of
/// the luma planes, for looking at the difference.
pub fn side_by_side(frames: &[&Frame], x0: usize, y0: usize, w: usize, h: usize) -> Plane {
    let gap = 4;
    let mut out = Plane::filled(frames.len() * (w + gap) - gap, h, 0.0);
    for (k, f) in frames.iter().enumerate() {
        let p = f.luma();
        let scale = 255.0 / f.format.max_value();
        for y in 0..h {
            for x in 0..w {
                let v = p.get_clamped((x0 + x) as isize, (y0 + y) as isize) * scale;
                out.set(k * (w + gap) + x, y, v);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Chroma, FrameMeta, PixelFormat};

    fn frame(w: usize, h: usize) -> Frame {
        let fmt = PixelFormat::new(Chroma::C420, 8).unwrap();
        let mut f = Frame::new(fmt, w, h, FrameMeta::default());
        for (k, p) in f.planes.iter_mut().enumerate() {
            let pw = p.width();
            p.data_mut()
                .iter_mut()
                .enumerate()
                .for_each(|(i, v)| *v = ((i % pw) * 3 + i / pw + k * 40) as f32 % 256.0);
        }
        f
    }

    #[test]
    fn crop_and_degrade_sizes() {
        let f = crop_to_multiple(&frame(175, 143), 2);
        assert_eq!((f.width, f.height), (172, 140));
        let lr = degrade(&f, 2, Blur::Bicubic);
        assert_eq!((lr.width, lr.height), (86, 70));
        assert_eq!(lr.planes[1].width(), 43);
        assert!(lr.planes[0].data().iter().all(|v| v.fract() == 0.0));
    }

    #[test]
    fn dec_then_nearest_on_dec_grid_is_exact_on_kept_pixels() {
        let f = frame(32, 16);
        let lr = degrade(&f, 2, Blur::None);
        let cfg = Config::new(2)
            .with_interp(Some(Method::Bicubic))
            .with_blur(Blur::None);
        let out = upscale_all(&cfg, std::slice::from_ref(&lr)).unwrap();
        for y in (0..16).step_by(2) {
            for x in (0..32).step_by(2) {
                assert!((out[0].luma().get(x, y) - f.luma().get(x, y)).abs() < 1e-3);
            }
        }
    }
}
