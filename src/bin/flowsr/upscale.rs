//! The upscaling command: open both ends, run the pipeline with progress
//! and signals, and report what was written.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use flowsr::engine::{Config, Engine};
use flowsr::interp::{self, Method};
use flowsr::io::trim::{Start, Trim};
use flowsr::io::{self, StreamInfo};
use flowsr::pipeline::{self, Options};
use flowsr::shard::Keep;
use flowsr::window::Repeats;
use flowsr::{Error, Limits, Result};

use crate::args::{FramesArg, InterpArg, RefineArg, UpscaleArgs};
use crate::one_line;
use crate::progress::make_progress;

/// Opens the input and the output (the output before any work, so an
/// unwritable path fails at once), with the video file options.
fn open_io(
    args: &UpscaleArgs,
    engine: &Engine,
    input: &str,
    output: &str,
    limits: Limits,
) -> Result<(Box<dyn io::Source>, Box<dyn io::Sink>)> {
    // A shard keeps the input's times and copies nothing: `flowsr join`
    // copies the other streams once.
    let shard = args.shard.is_some() || matches!(args.frames, Some(FramesArg::Range(..)));
    let encode = io::EncodeOptions {
        codec: args.codec.clone(),
        crf: args.crf,
        options: args.encoder_options.clone(),
        copy_streams: !args.no_copy_streams && !shard,
        keep_times: shard,
    };
    let output_info = |info: &StreamInfo| engine.output_info(info);
    io::open_pair(input, output, limits, &output_info, &encode)
}

pub fn run(args: &UpscaleArgs) -> Result<()> {
    let (Some(input), Some(output)) = (args.input.as_deref(), args.output.as_deref()) else {
        return Err(Error::InvalidArgument(
            "an input and an output are needed".into(),
        ));
    };
    interp::check_scale(args.scale)?;
    let limits = Limits::default();
    let filters = crate::args::filter_file(args.filters.as_deref())?;
    let refine = args.refine == RefineArg::Learned;
    if filters.is_some() && args.interp != Some(InterpArg::Learned) && !refine {
        return Err(Error::InvalidArgument(
            "--filters is the filter set of --interp learned or --refine learned; add one".into(),
        ));
    }
    let config = Config::new(args.scale)
        .with_preset(args.preset.into())
        .with_interp(args.interp.map(Method::from))
        .with_filters(filters)
        .with_refine(refine)
        .with_blur(args.sr.blur)
        .with_tuning(args.sr.tuning())
        .with_repeats(args.repeats.map(Repeats::from));
    let engine = config.engine()?.with_limits(limits);
    let shard = crate::shard::own_range(args, input, output, limits)?;
    let (source, sink) = open_io(args, &engine, input, output, limits)?;
    let mut sink: Box<dyn io::Sink> = match shard {
        Some(s) => Box::new(Keep::new(sink, s.start, s.end)),
        None => sink,
    };
    let (start, count) = match (shard, args.frames) {
        (Some(s), _) => (
            Some(Start::Frame(s.read_start)),
            Some(s.read_end - s.read_start),
        ),
        (None, Some(FramesArg::Count(n))) => (args.start, Some(n)),
        (None, _) => (args.start, None),
    };
    let source: Box<dyn io::Source> = if start.is_some() || count.is_some() {
        let start = start.unwrap_or(Start::Frame(0));
        match Trim::new(source, start, count) {
            Ok(t) => Box::new(t),
            Err(e) => {
                // Nothing was written: leave no output behind.
                let _ = sink.finish();
                remove_if_empty(output, 0);
                return Err(e);
            }
        }
    } else {
        source
    };
    let in_info = source.info().clone();
    let out_info = engine.output_info(&in_info)?;

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .thread_name(|i| format!("flowsr-worker-{i}"))
        .build()
        .map_err(|e| {
            Error::InvalidArgument(format!("cannot start {} threads: {e}", args.threads))
        })?;
    let progress = make_progress(args.quiet, &in_info);
    let stop = stop_on_signals()?;
    let outcome = pipeline::run(
        source,
        sink,
        engine,
        Options {
            capacity: 2,
            pool: Some(Arc::new(pool)),
            stop: Some(stop),
        },
        &mut |_| progress.inc(1),
    );
    progress.finish_and_clear();
    let mut stats = outcome.stats;
    if let Some(s) = shard {
        // The context frames went to the sink and were dropped there.
        stats.frames_written = stats
            .frames_written
            .saturating_sub(s.start - s.read_start)
            .min(s.len());
    }
    if outcome.stopped && outcome.error.is_none() {
        exit_stopped(stats.frames_written, output);
    }
    match outcome.error {
        None => {}
        // The reader of our output went away: that is its choice, not an error.
        Some(e) if e.is_broken_pipe() => return Ok(()),
        Some(e) => {
            remove_if_empty(output, stats.frames_written);
            return Err(Error::InvalidArgument(format!(
                "{}{}",
                one_line(&e),
                if stats.frames_written > 0 {
                    format!(
                        " ({} frames before it were written to {})",
                        stats.frames_written,
                        if output == "-" {
                            "standard output"
                        } else {
                            output
                        }
                    )
                } else {
                    String::new()
                }
            )));
        }
    }
    if !args.quiet {
        if let Some(s) = shard {
            eprintln!(
                "flowsr: shard frames {}..{} (read {}..{})",
                s.start, s.end, s.read_start, s.read_end
            );
        }
        let secs = stats.elapsed.as_secs_f64();
        eprintln!(
            "flowsr: {} frame{}, {}x{} -> {}x{}, {:.2} s ({:.1} fps)",
            stats.frames_written,
            if stats.frames_written == 1 { "" } else { "s" },
            in_info.width,
            in_info.height,
            out_info.width,
            out_info.height,
            secs,
            stats.frames_written as f64 / secs.max(1e-9)
        );
    }
    Ok(())
}

/// The exit status after SIGINT or SIGTERM (128 + 2, as shells report ^C).
const EXIT_STOPPED: i32 = 130;

/// A flag set by the first SIGINT or SIGTERM; a second one exits at once
/// with [`EXIT_STOPPED`], whatever is in flight.
fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // The order matters: the exit is armed only once the flag is set.
        signal_hook::flag::register_conditional_shutdown(sig, EXIT_STOPPED, stop.clone())
            .and_then(|_| signal_hook::flag::register(sig, stop.clone()))
            .map_err(|e| Error::io("cannot install the signal handlers", e))?;
    }
    Ok(stop)
}

/// Ends a run stopped by a signal: the frames done were written and the
/// output finished, so it is a valid stream of them.
fn exit_stopped(frames: u64, output: &str) -> ! {
    eprintln!(
        "flowsr: stopped by a signal; {frames} frames were written to {}",
        if output == "-" {
            "standard output"
        } else {
            output
        }
    );
    std::process::exit(EXIT_STOPPED)
}

/// After a failed run that wrote no frame, removes the Y4M or video file
/// output (it holds only a header, which would pass for a valid empty
/// video; image outputs remove their own first file). Outputs with frames
/// are kept: they are a valid stream of the frames done. Only a regular
/// file is removed, never a device such as /dev/full.
fn remove_if_empty(output: &str, frames_written: u64) {
    let kind = io::kind_of(output).ok();
    if frames_written == 0 && matches!(kind, Some(io::Kind::Y4m | io::Kind::Video)) {
        io::remove_failed_output(output);
    }
}
