//! The command line (binary only): argument parsing, progress, commands.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use flowsr::engine::{Config, Engine, Preset};
use flowsr::interp::{self, Method};
use flowsr::io::{self, StreamInfo};
use flowsr::pipeline::{self, Options};
use flowsr::{Error, Limits, Result, metrics};

/// Streaming video super-resolution.
///
/// Reads Y4M (a file or `-` for stdin) or images (PNG/JPEG, or a numbered
/// pattern like frames/%05d.png) and writes the upscaled video in the format
/// the output name says: `-` or *.y4m for Y4M, *.png or a pattern for PNG.
/// Pipe from and to ffmpeg with `-f yuv4mpegpipe`.
#[derive(Parser, Debug)]
#[command(
    name = "flowsr",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub upscale: UpscaleArgs,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// PSNR and SSIM of TEST against REF, per plane, mean over frames.
    Metrics(MetricsArgs),
}

#[derive(Args, Debug)]
pub struct UpscaleArgs {
    /// Input: a .y4m file, `-` for Y4M on stdin, an image, or a pattern.
    #[arg(required = true)]
    pub input: Option<String>,
    /// Output: a .y4m file, `-` for Y4M on stdout, a .png, or a pattern.
    #[arg(required = true)]
    pub output: Option<String>,
    /// Integer upscaling factor, 2 to 8.
    #[arg(short, long, default_value_t = 2)]
    pub scale: usize,
    /// Speed/quality trade-off (until the multi-frame core lands, every
    /// preset interpolates with Lanczos-3).
    #[arg(long, value_enum, default_value_t = PresetArg::Balanced)]
    pub preset: PresetArg,
    /// Force single-frame interpolation with this method.
    #[arg(long, value_enum)]
    pub interp: Option<InterpArg>,
    /// Worker threads for the processing stage (0: one per core).
    #[arg(short, long, default_value_t = 0)]
    pub threads: usize,
    /// No progress or summary on stderr (errors are still printed).
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct MetricsArgs {
    /// The reference (ground truth) clip.
    pub reference: String,
    /// The clip to score.
    pub test: String,
    /// Pixels cropped from each side of the luma plane before scoring
    /// (chroma: divided by its subsampling).
    #[arg(long, default_value_t = 8)]
    pub crop: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    Fast,
    Balanced,
    Quality,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InterpArg {
    Nearest,
    Bilinear,
    Bicubic,
    Lanczos,
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Fast => Preset::Fast,
            PresetArg::Balanced => Preset::Balanced,
            PresetArg::Quality => Preset::Quality,
        }
    }
}

impl From<InterpArg> for Method {
    fn from(m: InterpArg) -> Self {
        match m {
            InterpArg::Nearest => Method::Nearest,
            InterpArg::Bilinear => Method::Bilinear,
            InterpArg::Bicubic => Method::Bicubic,
            InterpArg::Lanczos => Method::Lanczos3,
        }
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Metrics(m)) => run_metrics(&m),
        None => upscale(&cli.upscale),
    }
}

/// True if both paths name the same existing file.
fn same_file(a: &str, b: &str) -> bool {
    if a == "-" || b == "-" {
        return false;
    }
    match (Path::new(a).canonicalize(), Path::new(b).canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

fn upscale(args: &UpscaleArgs) -> Result<()> {
    let (Some(input), Some(output)) = (args.input.as_deref(), args.output.as_deref()) else {
        return Err(Error::InvalidArgument(
            "an input and an output are needed".into(),
        ));
    };
    interp::check_scale(args.scale)?;
    if same_file(input, output) {
        return Err(Error::InvalidArgument(format!(
            "{output} is also the input; refusing to overwrite it"
        )));
    }
    let limits = Limits::default();
    let config = Config {
        scale: args.scale,
        preset: args.preset.into(),
        interp: args.interp.map(Method::from),
    };
    let engine = Engine::new(config.strategy()?);
    let source = io::open_source(input, limits)?;
    let in_info = source.info().clone();
    limits.check_output(
        in_info.width as u64,
        in_info.height as u64,
        args.scale as u64,
    )?;
    let out_info = in_info.with_size(in_info.width * args.scale, in_info.height * args.scale);
    // Created before any work, so an unwritable output fails at once.
    let sink = io::open_sink(output, &out_info)?;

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
    let stats = outcome.stats;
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
        let secs = stats.elapsed.as_secs_f64();
        eprintln!(
            "flowsr: {} frames, {}x{} -> {}x{}, {:.2} s ({:.1} fps)",
            stats.frames_written,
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

/// After a failed run that wrote no frame, removes the Y4M output file (it
/// holds only a header, which would pass for a valid empty video). Outputs
/// with frames are kept: they are a valid stream of the frames done. Only a
/// regular file is removed, never a device such as /dev/full.
fn remove_if_empty(output: &str, frames_written: u64) {
    let regular = std::fs::symlink_metadata(output).is_ok_and(|m| m.is_file());
    if frames_written == 0 && regular && io::kind_of(output).ok() == Some(io::Kind::Y4m) {
        let _ = std::fs::remove_file(output);
    }
}

/// An error and its `source()` chain on one line: `what: why: why`.
pub fn one_line(e: &dyn std::error::Error) -> String {
    let mut msg = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        msg.push_str(&format!(": {c}"));
        cause = c.source();
    }
    msg
}

fn make_progress(quiet: bool, info: &StreamInfo) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = match info.frame_count {
        Some(n) => ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} frames  {per_sec}  ETA {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        None => ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{spinner} {pos} frames  {per_sec}  {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        ),
    };
    bar.enable_steady_tick(Duration::from_millis(250));
    bar
}

fn run_metrics(args: &MetricsArgs) -> Result<()> {
    let limits = Limits::default();
    let mut reference = io::open_source(&args.reference, limits)?;
    let mut test = io::open_source(&args.test, limits)?;
    let report = metrics::compare(reference.as_mut(), test.as_mut(), args.crop)?;
    print!("{report}");
    Ok(())
}
