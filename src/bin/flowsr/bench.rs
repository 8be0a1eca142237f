//! `flowsr bench`: end-to-end throughput of each preset on one clip, by
//! stage, with peak memory and, optionally, ffmpeg's Lanczos beside it in
//! the same run. The clip's frames are read (and timed) once, then each
//! configuration runs over them in memory and its output is packed as Y4M
//! into a sink that keeps nothing (as codes where the engine makes them,
//! as the command line does), so "process" is the engine alone and
//! "write" the cost of serialising its frames.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use flowsr::engine::{Config, Engine};
use flowsr::interp::Method;
use flowsr::io::y4m::Y4mWriter;
use flowsr::io::{Sink, open_source};
use flowsr::window::Pop;
use flowsr::{Error, Frame, Limits, Result, interp};

use crate::args::{BenchArgs, PresetArg};

/// One configuration's timings.
struct Run {
    name: String,
    frames: usize,
    process: Duration,
    /// The engine's own split of `process`.
    stages: flowsr::engine::StageTimes,
    write: Duration,
    /// Peak resident memory during the run, when the system says.
    peak_rss_kib: Option<u64>,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    interp::check_scale(args.scale)?;
    let clip = args.clip.clone().unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/samples/carphone_qcif_30f.y4m").to_string()
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Error::InvalidArgument(format!("cannot start threads: {e}")))?;

    // Read once, timed.
    let t = Instant::now();
    let mut source = open_source(&clip, Limits::default())?;
    let info = source.info().clone();
    let mut frames: Vec<Frame> = Vec::new();
    while args.frames.is_none_or(|k| (frames.len() as u64) < k) {
        match source.read_frame()? {
            Some(f) => frames.push(f),
            None => break,
        }
    }
    let read = t.elapsed();
    if frames.is_empty() {
        return Err(Error::InvalidArgument(format!("{clip}: no frames")));
    }
    let n = frames.len();

    let mut configs: Vec<(String, Config)> = Vec::new();
    let presets = if args.preset.is_empty() && args.interp.is_empty() {
        vec![
            PresetArg::Realtime,
            PresetArg::Fast,
            PresetArg::Balanced,
            PresetArg::Quality,
        ]
    } else {
        args.preset.clone()
    };
    for p in presets {
        let name = format!("{p:?}").to_lowercase();
        let c = Config::new(args.scale)
            .with_preset(p.into())
            .with_blur(args.blur);
        configs.push((name, c));
    }
    for &m in &args.interp {
        let m = Method::from(m);
        let c = Config::new(args.scale)
            .with_interp(Some(m))
            .with_blur(args.blur);
        configs.push((format!("--interp {}", m.name()), c));
    }

    let mut runs = Vec::new();
    for (name, config) in &configs {
        let engine = config.engine()?;
        let out_info = engine.output_info(&info)?;
        let mut sink = Y4mWriter::new(
            Box::new(std::io::sink()),
            &out_info,
            "the bench sink".into(),
        )?;
        reset_peak_rss();
        let (mut process, mut write) = (Duration::ZERO, Duration::ZERO);
        let mut stages = Default::default();
        pool.install(|| -> Result<()> {
            let mut engine = engine;
            // As the command line does: codes where the engine makes them,
            // each output given back once written.
            let packed = sink.takes_packed() && engine.makes_packed();
            // The next frame in (the end of the input for `None`), then
            // every output it completes written.
            let mut step = |engine: &mut Engine, frame: Option<Frame>| -> Result<()> {
                let t = Instant::now();
                match frame {
                    Some(f) => engine.push(f)?,
                    None => engine.flush(),
                }
                process += t.elapsed();
                loop {
                    let t = Instant::now();
                    let made = if packed {
                        engine.pop_packed()?.map(Ok)
                    } else {
                        engine.pop()?.map(Err)
                    };
                    process += t.elapsed();
                    let Pop::Ready(made) = made else {
                        return Ok(());
                    };
                    let t = Instant::now();
                    match made {
                        Ok(p) => {
                            sink.write_packed(&p)?;
                            engine.recycle_packed(p);
                        }
                        Err(f) => {
                            sink.write_frame(&f)?;
                            engine.recycle(f);
                        }
                    }
                    write += t.elapsed();
                }
            };
            for f in &frames {
                step(&mut engine, Some(f.clone()))?;
            }
            step(&mut engine, None)?;
            stages = engine.stage_times();
            sink.finish()
        })?;
        runs.push(Run {
            name: name.clone(),
            frames: n,
            process,
            stages,
            write,
            peak_rss_kib: peak_rss_kib(),
        });
    }
    // ffmpeg's time per frame without its start-up: the difference of a
    // run over all the frames and a run over one, when there are several.
    let ffmpeg = if args.compare_ffmpeg {
        let all = time_ffmpeg(&clip, args.scale, n)?;
        Some(if n > 1 {
            let one = time_ffmpeg(&clip, args.scale, 1)?;
            all.saturating_sub(one).max(Duration::from_micros(1)) * n as u32 / (n as u32 - 1)
        } else {
            all
        })
    } else {
        None
    };
    let threads = pool.current_num_threads();
    report(args, threads, &clip, &info, n, read, &runs, ffmpeg);
    Ok(())
}

/// Wall time of ffmpeg's Lanczos over the first `n` frames of `clip`, Y4M
/// out to a sink that keeps nothing.
fn time_ffmpeg(clip: &str, scale: usize, n: usize) -> Result<Duration> {
    let filter = format!("scale=iw*{scale}:ih*{scale}:flags=lanczos");
    let t = Instant::now();
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i", clip, "-frames:v"])
        .arg(n.to_string())
        .args(["-vf", &filter, "-f", "yuv4mpegpipe", "-y", "/dev/null"])
        .stdin(Stdio::null())
        .status()
        .map_err(|e| Error::io("--compare-ffmpeg: cannot run ffmpeg (is it on PATH?)", e))?;
    let elapsed = t.elapsed();
    if !status.success() {
        return Err(Error::InvalidArgument(format!(
            "--compare-ffmpeg: ffmpeg failed on {clip} ({status})"
        )));
    }
    Ok(elapsed)
}

/// Resets the kernel's peak-RSS mark (Linux: `5` to /proc/self/clear_refs).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident memory since the last reset (Linux `VmHWM`), in KiB.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn ms_per_frame(d: Duration, n: usize) -> f64 {
    d.as_secs_f64() * 1e3 / n.max(1) as f64
}

#[allow(clippy::too_many_arguments)]
fn report(
    args: &BenchArgs,
    threads: usize,
    clip: &str,
    info: &flowsr::io::StreamInfo,
    n: usize,
    read: Duration,
    runs: &[Run],
    ffmpeg: Option<Duration>,
) {
    let size = format!(
        "{}x{} -> {}x{}",
        info.width,
        info.height,
        info.width * args.scale,
        info.height * args.scale
    );
    let cores = std::thread::available_parallelism().map_or(0, |c| c.get());
    // Against ffmpeg's time for the same frames, which decodes and writes
    // too: the read is counted in.
    let ratio =
        |total: Duration| ffmpeg.map(|f| (total + read).as_secs_f64() / f.as_secs_f64().max(1e-9));
    if args.json {
        let esc = |s: &str| s.replace('\\', "\\\\").replace('"', "\\\"");
        for r in runs {
            let total = r.process + r.write;
            println!(
                "{{\"clip\":\"{}\",\"size\":\"{size}\",\"frames\":{},\"threads\":{threads},\
                 \"cores\":{cores},\"config\":\"{}\",\"fps\":{:.3},\"read_ms\":{:.3},\
                 \"process_ms\":{:.3},\"flow_ms\":{:.3},\"reconstruct_ms\":{:.3},\"post_ms\":{:.3},\"write_ms\":{:.3},\"peak_rss_kib\":{},\
                 \"ffmpeg_ratio\":{}}}",
                esc(clip),
                r.frames,
                esc(&r.name),
                r.frames as f64 / total.as_secs_f64().max(1e-9),
                ms_per_frame(read, n),
                ms_per_frame(r.process, r.frames),
                ms_per_frame(r.stages.flow, r.frames),
                ms_per_frame(r.stages.reconstruct, r.frames),
                ms_per_frame(r.stages.post, r.frames),
                ms_per_frame(r.write, r.frames),
                r.peak_rss_kib.map_or("null".into(), |v| v.to_string()),
                ratio(total).map_or("null".into(), |v| format!("{v:.2}")),
            );
        }
        if let Some(f) = ffmpeg {
            println!(
                "{{\"clip\":\"{}\",\"size\":\"{size}\",\"frames\":{n},\"config\":\"ffmpeg lanczos\",\
                 \"fps\":{:.3}}}",
                esc(clip),
                n as f64 / f.as_secs_f64().max(1e-9)
            );
        }
        return;
    }
    println!("{clip}: {n} frames, {size}, x{} {}", args.scale, args.blur);
    println!(
        "{threads} worker threads on {cores} cores; read {:.2} ms/frame \
         (x ffmpeg: read + process + write over ffmpeg's time for the frames)",
        ms_per_frame(read, n)
    );
    println!(
        "{:<20} {:>8} {:>11} {:>8} {:>8} {:>8} {:>9} {:>10} {:>9}",
        "config", "fps", "process ms", "flow", "recon", "post", "write ms", "peak MiB", "x ffmpeg"
    );
    for r in runs {
        let total = r.process + r.write;
        println!(
            "{:<20} {:>8.2} {:>11.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2} {:>10} {:>9}",
            r.name,
            r.frames as f64 / total.as_secs_f64().max(1e-9),
            ms_per_frame(r.process, r.frames),
            ms_per_frame(r.stages.flow, r.frames),
            ms_per_frame(r.stages.reconstruct, r.frames),
            ms_per_frame(r.stages.post, r.frames),
            ms_per_frame(r.write, r.frames),
            r.peak_rss_kib
                .map_or("-".into(), |k| format!("{:.1}", k as f64 / 1024.0)),
            ratio(total).map_or("-".into(), |v| format!("{v:.1}")),
        );
    }
    if let Some(f) = ffmpeg {
        println!(
            "{:<20} {:>8.2}   (decode, scale and write; its start-up taken out)",
            "ffmpeg lanczos",
            n as f64 / f.as_secs_f64().max(1e-9)
        );
    }
}
