//! The command line (binary only): argument parsing, progress, commands.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::Arc;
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
    /// Only these methods (comma-separated names from the table).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Also write a side-by-side crop (truth | Lanczos | flowsr) as PNG here.
    #[arg(long)]
    pub png: Option<String>,
    /// Worker threads (0: one per core).
    #[arg(short, long, default_value_t = 0)]
    pub threads: usize,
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
        Some(Command::Eval(e)) => run_eval(&e),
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
        preset: args.preset.into(),
        interp: args.interp.map(Method::from),
        ..Config::new(args.scale)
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
    let outcome = pipeline::run(
        source,
        sink,
        engine,
        Options {
            capacity: 2,
            pool: Some(Arc::new(pool)),
        },
        &mut |_| progress.inc(1),
    );
    progress.finish_and_clear();
    let stats = outcome.stats;
    match outcome.error {
        None => {}
        // The reader of our output went away: that is its choice, not an error.
        Some(e) if e.is_broken_pipe() => return Ok(()),
        Some(e) => {
            return Err(Error::InvalidArgument(format!(
                "{e}{}",
                if stats.frames_written > 0 {
                    format!(
                        " ({} frames before it were written to {output})",
                        stats.frames_written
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Error::InvalidArgument(format!("cannot start threads: {e}")))?;
    let entries: Vec<_> = eval::default_entries(args.scale, protocol)
        .into_iter()
        .filter(|e| args.only.is_empty() || args.only.contains(&e.name))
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
