//! The command line (binary only): argument parsing, progress, commands.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};

use flowsr::engine::{Config, FlowChoice, Preset, Tuning};
use flowsr::interp::{self, Method};
use flowsr::io::trim::{Start, Trim};
use flowsr::io::{self, StreamInfo};
use flowsr::observe::Blur;
use flowsr::pipeline::{self, Options};
use flowsr::reconstruct::{ChromaMode, Fusion};
use flowsr::window::Repeats;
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
    /// The EVAL.md protocol on a real HR clip: degrade, upscale with each
    /// method, score (Y-PSNR, Y-SSIM, 8 px crop, every frame) and time.
    Eval(EvalArgs),
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The high-resolution clip (ground truth).
    pub hr: String,
    /// Upscaling factor.
    #[arg(short, long, default_value_t = 2)]
    pub scale: usize,
    /// Degradation: bi (bicubic), bd (Gaussian, sigma 0.4*scale), dec (decimation).
    #[arg(long, value_enum, default_value_t = DegradeArg::Bi)]
    pub degrade: DegradeArg,
    /// Use only the first K frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Show each frame N times (animation on twos is --hold 2; a
    /// variable-rate source padded to a constant rate has such repeats).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = parse_frames)]
    pub hold: u64,
    /// Only these methods (comma-separated names from the table).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Also write a side-by-side crop (truth | Lanczos | flowsr) as PNG here.
    #[arg(long)]
    pub png: Option<String>,
    /// Worker threads (0: one per core; at most 256).
    #[arg(short, long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
    /// Repeated frames rule for every method (see the upscaling --repeats).
    #[arg(long, value_enum, value_name = "RULE")]
    pub repeats: Option<RepeatsArg>,
    /// Overrides for the presets, as upscaling flags in one argument, e.g.
    /// --tune "--flow dis --dynamic 0" (the model follows --degrade).
    #[arg(long, value_name = "FLAGS", allow_hyphen_values = true)]
    pub tune: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DegradeArg {
    Bi,
    Bd,
    Dec,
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
    /// Speed/quality trade-off of the multi-frame SR: fast (2x4 solver
    /// steps, short flow refinement), balanced (3x5), quality (4x8, longer
    /// flow refinement). All use DIS flow; see the SR flags to change any part.
    #[arg(long, value_enum, default_value_t = PresetArg::Balanced)]
    pub preset: PresetArg,
    /// Force single-frame interpolation with this method.
    #[arg(long, value_enum)]
    pub interp: Option<InterpArg>,
    /// Worker threads for the processing stage (0: one per core; at most 256).
    #[arg(short, long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
    /// Stop after N frames (as ffmpeg's -frames:v).
    #[arg(long, value_name = "N", value_parser = parse_frames)]
    pub frames: Option<u64>,
    /// Start at this frame number (250), time in seconds (10s, 2.5s) or
    /// time as [HH:]MM:SS[.ms] (01:30); the frames before it are skipped,
    /// seeking where the input allows.
    #[arg(long, value_name = "WHEN")]
    pub start: Option<Start>,
    /// Repeated frames (a variable-rate source padded to a constant rate,
    /// animation on twos): with near (also a repeat re-encoded by a lossy
    /// codec, within half a code RMS) or exact, the next neighbour of a frame
    /// is the first later frame that is not a repeat (up to 4 ahead); off
    /// (the default) takes the next frame. It gains on fast motion and loses
    /// a little on slow motion (see the README). Output frame count and
    /// order never change.
    #[arg(long, value_enum, value_name = "RULE")]
    pub repeats: Option<RepeatsArg>,
    /// No progress or summary on stderr (errors are still printed).
    #[arg(short, long)]
    pub quiet: bool,
    #[command(flatten)]
    pub sr: SrArgs,

    // Video file outputs (feature `ffmpeg`); used by `open_io`.
    /// Video encoder by FFmpeg name (libx264, libx265, ffv1, ...); default:
    /// libx264 for .mp4/.mkv/.mov, else the container's usual codec.
    #[arg(long, value_name = "NAME", help_heading = "Video files", hide = NO_FFMPEG)]
    pub codec: Option<String>,
    /// Constant rate factor (libx264/libx265 default: 18).
    #[arg(long, value_name = "N", help_heading = "Video files", hide = NO_FFMPEG)]
    pub crf: Option<u32>,
    /// Encoder option, repeatable: `-x preset=slow -x tune=film` (the
    /// encoder's preset; --preset is flowsr's own).
    #[arg(short = 'x', value_name = "KEY=VALUE", value_parser = parse_key_value,
          help_heading = "Video files", hide = NO_FFMPEG)]
    pub encoder_options: Vec<(String, String)>,
    /// Do not copy audio, subtitles, chapters and metadata from the input.
    #[arg(long, help_heading = "Video files", hide = NO_FFMPEG)]
    pub no_copy_streams: bool,
}

/// True when this binary was built without video file support: the
/// options for video file outputs are then left out of `--help` (given
/// anyway, they fail with a message saying how to get it).
const NO_FFMPEG: bool = !cfg!(feature = "ffmpeg");

/// The most worker threads `--threads` accepts: far more than any machine
/// flowsr runs on has cores, far fewer than exhaust the system's.
pub const MAX_THREADS: usize = 256;

/// Parses `--threads`: 0 (one per core) to [`MAX_THREADS`].
fn parse_threads(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= MAX_THREADS => Ok(n),
        Ok(_) => Err(format!(
            "{s} threads is more than the {MAX_THREADS} allowed (0 means one per core)"
        )),
        Err(_) => Err(format!("{s:?} is not a thread count (0 to {MAX_THREADS})")),
    }
}

/// Parses `--frames`: one frame or more.
fn parse_frames(s: &str) -> std::result::Result<u64, String> {
    match s.parse::<u64>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("{s:?} is not a frame count (1 or more)")),
    }
}

/// Parses `-x KEY=VALUE`.
fn parse_key_value(s: &str) -> std::result::Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => Err(format!("expected KEY=VALUE, got {s:?}")),
    }
}

/// Opens the input and the output (the output before any work, so an
/// unwritable path fails at once), with the video file options.
fn open_io(
    args: &UpscaleArgs,
    input: &str,
    output: &str,
    limits: Limits,
) -> Result<(Box<dyn io::Source>, Box<dyn io::Sink>)> {
    let encode = io::EncodeOptions {
        codec: args.codec.clone(),
        crf: args.crf,
        options: args.encoder_options.clone(),
        copy_streams: !args.no_copy_streams,
    };
    let scale = args.scale;
    let output_info = move |info: &StreamInfo| -> Result<StreamInfo> {
        limits.check_output(info.width as u64, info.height as u64, scale as u64)?;
        Ok(info.with_size(info.width * scale, info.height * scale))
    };
    io::open_pair(input, output, limits, &output_info, &encode)
}

/// The multi-frame SR knobs; each overrides the preset's value.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Super-resolution")]
pub struct SrArgs {
    /// How the input was made from the scene: bicubic (antialiased bicubic
    /// downscaling, LR pixel i centred at HR (i+0.5)*s-0.5), gaussian:SIGMA
    /// (Gaussian blur of SIGMA HR pixels), box (block mean), none (plain
    /// decimation: LR pixel i is HR pixel s*i). Reconstruction and the
    /// single-frame grid follow it.
    #[arg(long, value_name = "MODEL", default_value = "bicubic", value_parser = parse_blur)]
    pub blur: Blur,
    /// Optical flow solver: dis (dense inverse search; every preset's, it
    /// measured best in the reconstruction) or variational (Brox/Liu
    /// coarse-to-fine, the most accurate on smooth motion, slower).
    #[arg(long, value_enum)]
    pub flow: Option<FlowArg>,
    /// Initial estimate: the interpolated frame fused with its warped
    /// neighbours by mean, median or robust (similarity-weighted) fusion;
    /// none starts from the interpolated frame alone. Default robust.
    #[arg(long, value_enum)]
    pub fusion: Option<FusionArg>,
    /// Reweighting (outer) iterations of the reconstruction.
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,
    /// Conjugate-gradient steps per outer iteration.
    #[arg(long, value_name = "N")]
    pub cg: Option<usize>,
    /// Total-variation weight (0 turns the TV prior off). Default 0.5
    /// (0.1 with --blur none).
    #[arg(long, value_name = "LAMBDA", value_parser = parse_weight)]
    pub tv: Option<f32>,
    /// Scale (8-bit codes) of the robust data weight; 0 makes the data term
    /// plain least squares. Default 6 (12 with --blur none).
    #[arg(long, value_name = "DELTA", value_parser = parse_weight)]
    pub robust: Option<f32>,
    /// Weight of the dynamic-SR prior (the previous HR output warped onto
    /// the current frame); 0 turns it off. Default 0.05 (0.25 with --blur none).
    #[arg(long, value_name = "WEIGHT", value_parser = parse_weight)]
    pub dynamic: Option<f32>,
    /// Use only the current LR frame in the data term (single-frame
    /// back-projection; the dynamic prior still applies).
    #[arg(long)]
    pub no_neighbours: bool,
    /// Chroma: lanczos (interpolate) or motion (reconstruct with the luma motion).
    #[arg(long, value_enum)]
    pub chroma: Option<ChromaArg>,
    /// Wiener deconvolution of the result by the model's blur:
    /// wiener or wiener:K (noise-to-signal ratio, default 0.01).
    #[arg(long, value_name = "wiener[:K]", value_parser = flowsr::reconstruct::post::parse_deblur)]
    pub deblur: Option<f32>,
    /// Median denoising of the result: median or median:R (radius 1..=5).
    #[arg(long, value_name = "median[:R]", value_parser = flowsr::reconstruct::post::parse_denoise)]
    pub denoise: Option<usize>,
    /// Re-registration: measure the motion again between antialiased views
    /// of HR estimates (the previous output, the current estimate, N times a
    /// prediction of the next frame) and solve again; 0 turns it off.
    /// Default with --blur none: 1 (fast), 2 (balanced), 3 (quality); else 0.
    #[arg(long, value_name = "N")]
    pub register: Option<usize>,
    /// Weight of a prior towards the single-frame interpolation, for pixels
    /// no frame constrains (0 turns it off). Default 0.03 with --blur none,
    /// else 0.
    #[arg(long, value_name = "WEIGHT", value_parser = parse_weight)]
    pub anchor: Option<f32>,
}

/// A weight: a finite number, zero or more.
fn parse_weight(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a weight (a number, 0 or more)")),
    }
}

fn parse_blur(s: &str) -> std::result::Result<Blur, String> {
    s.parse::<Blur>().map_err(|e| e.to_string())
}

impl SrArgs {
    /// The overrides these flags name.
    pub fn tuning(&self) -> Tuning {
        Tuning {
            flow: self.flow.map(|f| match f {
                FlowArg::Variational => FlowChoice::Variational,
                FlowArg::Dis => FlowChoice::Dis,
            }),
            fusion: self.fusion.map(|f| match f {
                FusionArg::None => None,
                FusionArg::Mean => Some(Fusion::Mean),
                FusionArg::Median => Some(Fusion::Median),
                FusionArg::Robust => Some(Fusion::Robust),
            }),
            outer: self.iterations,
            cg: self.cg,
            tv: self.tv,
            robust: self.robust,
            dynamic: self.dynamic,
            neighbours: self.no_neighbours.then_some(false),
            chroma: self.chroma.map(|c| match c {
                ChromaArg::Lanczos => ChromaMode::Lanczos,
                ChromaArg::Motion => ChromaMode::Motion,
            }),
            deblur: self.deblur.map(Some),
            denoise: self.denoise.map(Some),
            register: self.register,
            anchor: self.anchor,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FlowArg {
    Variational,
    Dis,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FusionArg {
    None,
    Mean,
    Median,
    Robust,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RepeatsArg {
    Off,
    Exact,
    Near,
}

impl From<RepeatsArg> for Repeats {
    fn from(r: RepeatsArg) -> Self {
        match r {
            RepeatsArg::Off => Repeats::Off,
            RepeatsArg::Exact => Repeats::Exact,
            RepeatsArg::Near => Repeats::Near,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ChromaArg {
    Lanczos,
    Motion,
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
        Some(Command::Eval(e)) => run_eval(&e),
        None => upscale(&cli.upscale),
    }
}

fn upscale(args: &UpscaleArgs) -> Result<()> {
    let (Some(input), Some(output)) = (args.input.as_deref(), args.output.as_deref()) else {
        return Err(Error::InvalidArgument(
            "an input and an output are needed".into(),
        ));
    };
    interp::check_scale(args.scale)?;
    let limits = Limits::default();
    let config = Config {
        preset: args.preset.into(),
        interp: args.interp.map(Method::from),
        blur: args.sr.blur,
        tuning: args.sr.tuning(),
        repeats: args.repeats.map(Repeats::from),
        ..Config::new(args.scale)
    };
    let engine = config.engine()?;
    let (source, mut sink) = open_io(args, input, output, limits)?;
    let source: Box<dyn io::Source> = if args.start.is_some() || args.frames.is_some() {
        let start = args.start.unwrap_or(Start::Frame(0));
        match Trim::new(source, start, args.frames) {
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
    let out_info = in_info.with_size(in_info.width * args.scale, in_info.height * args.scale);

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
    let regular = std::fs::symlink_metadata(output).is_ok_and(|m| m.is_file());
    let kind = io::kind_of(output).ok();
    if frames_written == 0 && regular && matches!(kind, Some(io::Kind::Y4m | io::Kind::Video)) {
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
    // Frames per second to one decimal (indicatif's {per_sec} shows four).
    let fps = |state: &ProgressState, w: &mut dyn std::fmt::Write| {
        let _ = write!(w, "{:.1} fps", state.per_sec());
    };
    let bar = match info.frame_count {
        Some(n) => ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} frames  {fps}  ETA {eta}")
                .map(|s| s.with_key("fps", fps))
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        None => ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{spinner} {pos} frames  {fps}  {elapsed}")
                .map(|s| s.with_key("fps", fps))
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
    println!("{report}");
    Ok(())
}

fn run_eval(args: &EvalArgs) -> Result<()> {
    use flowsr::eval::{self, Protocol};
    use std::io::Write as _;

    interp::check_scale(args.scale)?;
    let protocol = match args.degrade {
        DegradeArg::Bi => Protocol::Bi,
        DegradeArg::Bd => Protocol::Bd,
        DegradeArg::Dec => Protocol::Dec,
    };
    let mut source = io::open_source(&args.hr, Limits::default())?;
    let mut truth = Vec::new();
    while args.frames.is_none_or(|k| truth.len() < k) {
        match source.read_frame()? {
            Some(f) => truth.push(eval::crop_to_multiple(&f, args.scale)),
            None => break,
        }
    }
    if args.hold > 1 {
        truth = truth
            .iter()
            .flat_map(|f| std::iter::repeat_n(f, args.hold as usize))
            .cloned()
            .collect();
    }
    let Some(first) = truth.first() else {
        return Err(Error::InvalidArgument(format!("{}: no frames", args.hr)));
    };
    let blur = protocol.blur(args.scale);
    let lr: Vec<_> = truth
        .iter()
        .map(|f| eval::degrade(f, args.scale, blur))
        .collect();
    println!(
        "{}: {} frames, {}x{} -> {}x{} -> {}x{}, x{} {} ({blur})",
        args.hr,
        truth.len(),
        first.width,
        first.height,
        lr[0].width,
        lr[0].height,
        first.width,
        first.height,
        args.scale,
        protocol.name()
    );
    println!(
        "Y-PSNR: mean over frames of each frame's PSNR, capped at {} dB (libvmaf's cap)",
        metrics::psnr_cap(first.format.depth)
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Error::InvalidArgument(format!("cannot start threads: {e}")))?;
    let tuning = match &args.tune {
        Some(t) => {
            #[derive(Parser)]
            struct Tune {
                #[command(flatten)]
                sr: SrArgs,
            }
            let words = std::iter::once("tune").chain(t.split_whitespace());
            Tune::try_parse_from(words)
                .map_err(|e| Error::InvalidArgument(format!("--tune: {e}")))?
                .sr
                .tuning()
        }
        None => Tuning::default(),
    };
    let entries: Vec<_> = eval::default_entries(args.scale, protocol)
        .into_iter()
        .filter(|e| args.only.is_empty() || args.only.contains(&e.name))
        .map(|mut e| {
            if e.config.interp.is_none() {
                e.config.tuning = tuning;
            }
            e.config.repeats = args.repeats.map(Repeats::from);
            e
        })
        .collect();
    let mut rows = Vec::new();
    let mut panels: Vec<(String, Vec<flowsr::Frame>)> = Vec::new();
    println!("{}", eval::table(&[]).trim_end());
    for entry in &entries {
        let (row, out) = pool.install(|| eval::run_entry(entry, &truth, &lr))?;
        println!(
            "{}",
            eval::table(std::slice::from_ref(&row))
                .lines()
                .nth(1)
                .unwrap_or("")
        );
        let _ = std::io::stdout().flush();
        if args.png.is_some() && (entry.name == "lanczos" || entry.config.interp.is_none()) {
            panels.push((entry.name.clone(), out));
        }
        rows.push(row);
    }
    if let Some(dir) = &args.png {
        write_panels(dir, &truth, &panels, &rows)?;
    }
    Ok(())
}

/// truth | Lanczos | best preset, a 160x120 crop of the middle frame, as PNG.
fn write_panels(
    dir: &str,
    truth: &[flowsr::Frame],
    panels: &[(String, Vec<flowsr::Frame>)],
    rows: &[flowsr::eval::Row],
) -> Result<()> {
    let k = truth.len() / 2;
    let lanczos = panels.iter().find(|p| p.0 == "lanczos");
    let best = panels.iter().filter(|p| p.0 != "lanczos").max_by(|a, b| {
        let score = |n: &str| rows.iter().find(|r| r.name == n).map_or(0.0, |r| r.psnr_y);
        score(&a.0).total_cmp(&score(&b.0))
    });
    let mut frames = vec![&truth[k]];
    frames.extend(lanczos.map(|p| &p.1[k]));
    frames.extend(best.map(|p| &p.1[k]));
    let (w, h) = (160.min(truth[k].width), 120.min(truth[k].height));
    let (x0, y0) = ((truth[k].width - w) / 2, (truth[k].height - h) / 2);
    let plane = flowsr::eval::side_by_side(&frames, x0, y0, w, h);
    std::fs::create_dir_all(dir).map_err(|e| Error::io(format!("cannot create {dir}"), e))?;
    let path = Path::new(dir).join(format!(
        "side_by_side_{}.png",
        best.map_or("none", |p| p.0.as_str())
    ));
    let bytes: Vec<u8> = plane
        .data()
        .iter()
        .map(|&v| flowsr::frame::quantize(v, 255.0) as u8)
        .collect();
    image::GrayImage::from_raw(plane.width() as u32, plane.height() as u32, bytes)
        .ok_or_else(|| Error::InvalidArgument("panel size".into()))?
        .save(&path)
        .map_err(|e| Error::Image {
            path: path.clone(),
            source: e,
        })?;
    eprintln!("flowsr: wrote {}", path.display());
    Ok(())
}
