//! The command line's arguments (clap): every flag and how it parses, and
//! the conversions into the library's types.

use clap::{Args, Parser, Subcommand, ValueEnum};

use flowsr::engine::{FlowChoice, Preset, Tuning};
use flowsr::interp::Method;
use flowsr::io::trim::Start;
use flowsr::observe::Blur;
use flowsr::reconstruct::post::{DEFAULT_K, DEFAULT_MEDIAN_RADIUS, MAX_MEDIAN_RADIUS};
use flowsr::reconstruct::{ChromaMode, Fusion, Upscaler};
use flowsr::window::Repeats;
use flowsr::{Error, Result};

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
    /// Throughput: each preset (and method) over the clip's frames at its
    /// size, ms per frame by stage (read, process, write), peak memory, and
    /// with --compare-ffmpeg ffmpeg's Lanczos on the same input.
    Bench(BenchArgs),
    /// Cut INPUT into shards for separate runs (machines, batch jobs):
    /// prints each shard's frames and command, and writes the plan as JSON
    /// for `flowsr join`.
    Plan(PlanArgs),
    /// Join shard outputs into one OUTPUT without re-encoding, copying the
    /// input's audio, subtitles and chapters once (video files).
    Join(JoinArgs),
    /// Train a learned filter set (for --interp learned, or with --refine
    /// for --refine learned) on real footage: each picture degraded as
    /// `flowsr eval` does, upscaled (cheaply, or by the preset), and per
    /// hash bucket the least-squares filter back to the truth.
    Train(TrainArgs),
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training pictures and videos (files, or directories of them). Never
    /// the clips you evaluate on.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<String>,
    /// The filter file to write.
    #[arg(short, long, value_name = "FILE")]
    pub output: String,
    /// Upscaling factor.
    #[arg(short, long, default_value_t = 2)]
    pub scale: usize,
    /// The degradation the filters undo: bi (bicubic), bd (Gaussian, sigma
    /// 0.4*scale), dec (decimation), as `flowsr eval`.
    #[arg(long, value_enum, default_value_t = DegradeArg::Bi)]
    pub degrade: DegradeArg,
    /// Reduce every picture by this factor first (bicubic, antialiased):
    /// sharper, video-like truth from large photographs.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = parse_frames_usize)]
    pub shrink: usize,
    /// Take every K-th frame of a video.
    #[arg(long, value_name = "K", default_value_t = 10, value_parser = parse_frames)]
    pub every: u64,
    /// With --refine: each still picture becomes N frames of a camera
    /// panning across it (whole-pixel steps of up to 4 pixels before
    /// --shrink, so sub-pixel after it), run through the preset like a
    /// video; 1 keeps it a single frame.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = parse_frames)]
    pub pan: u64,
    /// At most N frames (after --every) from each input.
    #[arg(long, value_name = "N", value_parser = parse_frames)]
    pub frames: Option<u64>,
    /// Also train on each picture mirrored left to right and transposed
    /// (three times the samples; more for each filter at large scales).
    #[arg(long)]
    pub augment: bool,
    /// The cheap upscale the filters apply to.
    #[arg(long, value_enum, default_value_t = BaseArg::Bicubic)]
    pub base: BaseArg,
    /// Train a refinement (for --refine learned) instead: the filters map
    /// this multi-frame preset's output to the truth. Give several
    /// (comma-separated) for one set shared by them. Each input is a video
    /// run through the preset: --frames consecutive frames of it, every
    /// --every-th output paired.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "PRESET")]
    pub refine: Vec<PresetArg>,
    /// Side of each filter's square patch (odd).
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub patch: usize,
    /// Angle bins of the hash.
    #[arg(long, value_name = "N", default_value_t = 16)]
    pub angles: usize,
    /// Strength bins (at the training data's quantiles).
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub strengths: usize,
    /// Coherence bins (at the training data's quantiles).
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub coherences: usize,
    /// The structure tensor's Gaussian window, in pixels of the LR frame
    /// the keys are hashed on.
    #[arg(long, value_name = "SIGMA", default_value_t = 1.0)]
    pub sigma: f32,
    /// The pull of a rarely seen filter towards its phase's filter, in
    /// samples.
    #[arg(long, value_name = "N", default_value_t = 100.0, value_parser = parse_weight_f64)]
    pub prior: f64,
    /// How much each training picture counts: error (by the inverse of
    /// its mean squared error before filtering, so the fit follows the
    /// mean PSNR and a clip of hard texture does not outweigh the rest) or
    /// equal (every pixel alike: the summed squared error, as sets before
    /// 2026-12-22 were trained).
    #[arg(long, value_enum, default_value_t = WeighArg::Error)]
    pub weigh: WeighArg,
    /// Worker threads (0: one per core; at most 256). The weights do not
    /// depend on it.
    #[arg(short, long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
    /// No progress or summary on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// How much each training picture counts (`flowsr train --weigh`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum WeighArg {
    Error,
    Equal,
}

impl From<WeighArg> for flowsr::learned::train::Weigh {
    fn from(w: WeighArg) -> Self {
        match w {
            WeighArg::Error => Self::Error,
            WeighArg::Equal => Self::Equal,
        }
    }
}

/// The cheap upscale under learned filters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BaseArg {
    /// Nearest neighbour: the filters then see the LR samples themselves.
    Nearest,
    Bilinear,
    Bicubic,
    Lanczos,
}

impl From<BaseArg> for Method {
    fn from(b: BaseArg) -> Self {
        match b {
            BaseArg::Nearest => Method::Nearest,
            BaseArg::Bilinear => Method::Bilinear,
            BaseArg::Bicubic => Method::Bicubic,
            BaseArg::Lanczos => Method::Lanczos3,
        }
    }
}

fn parse_frames_usize(s: &str) -> std::result::Result<usize, String> {
    parse_frames(s).map(|n| n as usize)
}

fn parse_weight_f64(s: &str) -> std::result::Result<f64, String> {
    parse_weight(s).map(f64::from)
}

#[derive(Args, Debug)]
pub struct PlanArgs {
    /// The input every shard will read (a file: video, .y4m or images).
    pub input: String,
    /// Cut into N shards of about equal length.
    #[arg(long, value_name = "N", value_parser = parse_frames,
          required_unless_present = "shard_frames", conflicts_with = "shard_frames")]
    pub shards: Option<u64>,
    /// Cut into shards of about K frames.
    #[arg(long, value_name = "K", value_parser = parse_frames)]
    pub shard_frames: Option<u64>,
    /// Frames each shard reads before its own for dynamic SR to settle
    /// (as the upscaling --warm-up; give the same to every shard).
    #[arg(long, value_name = "K", default_value_t = flowsr::shard::DEFAULT_WARM_UP)]
    pub warm_up: u64,
    /// The repeated-frames rule the shards will run with (it looks
    /// further ahead, so shards read more after their frames).
    #[arg(long, value_enum, value_name = "RULE")]
    pub repeats: Option<RepeatsArg>,
    /// Write the plan (JSON) here, for `flowsr join`.
    #[arg(short, long, value_name = "FILE")]
    pub output: Option<String>,
    /// Print the plan as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct JoinArgs {
    /// The plan from `flowsr plan -o`.
    pub plan: String,
    /// The shard outputs in shard order, then the output.
    #[arg(required = true, num_args = 2.., value_name = "SHARDS... OUTPUT")]
    pub files: Vec<String>,
    /// The input whose other streams are copied (default: the plan's input).
    #[arg(long, value_name = "FILE")]
    pub input: Option<String>,
    /// Do not copy audio, subtitles, chapters and metadata from the input.
    #[arg(long)]
    pub no_copy_streams: bool,
    /// No summary on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// `--frames`: a count (`N`, as ffmpeg's -frames:v) or a range of frame
/// numbers (`A..B`: A up to, not including, B; a shard's frames).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FramesArg {
    Count(u64),
    Range(u64, u64),
}

/// Parses `--frames`: `N` (1 or more) or `A..B` (A < B).
pub fn parse_frames_arg(s: &str) -> std::result::Result<FramesArg, String> {
    if let Some((a, b)) = s.split_once("..") {
        return match (a.parse::<u64>(), b.parse::<u64>()) {
            (Ok(a), Ok(b)) if a < b => Ok(FramesArg::Range(a, b)),
            _ => Err(format!(
                "{s:?} is not a range of frames: give A..B with A < B (frames A to B-1)"
            )),
        };
    }
    parse_frames(s).map(FramesArg::Count)
}

/// `--shard`: `I/N` (shard I of N, from 0) or `I` (of the --plan file).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShardArg {
    pub index: u64,
    pub of: Option<u64>,
}

fn parse_shard(s: &str) -> std::result::Result<ShardArg, String> {
    let bad = || format!("{s:?} is not a shard: give I/N (0/4 is the first of 4) or I with --plan");
    match s.split_once('/') {
        Some((i, n)) => match (i.parse::<u64>(), n.parse::<u64>()) {
            (Ok(i), Ok(n)) if i < n => Ok(ShardArg {
                index: i,
                of: Some(n),
            }),
            (Ok(_), Ok(_)) => Err(format!(
                "{s:?}: shards are numbered from 0, so I is less than N"
            )),
            _ => Err(bad()),
        },
        None => s
            .parse()
            .map(|index| ShardArg { index, of: None })
            .map_err(|_| bad()),
    }
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The clip (default: the committed sample, samples/carphone_qcif_30f.y4m).
    pub clip: Option<String>,
    /// Presets to time (repeatable or comma-separated; default: all four).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub preset: Vec<PresetArg>,
    /// Single-frame methods to time as well (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub interp: Vec<InterpArg>,
    /// Upscaling factor.
    #[arg(short, long, default_value_t = 2)]
    pub scale: usize,
    /// Use only the first K frames (all are read into memory first).
    #[arg(long, value_name = "K", value_parser = parse_frames)]
    pub frames: Option<u64>,
    /// The observation model (as the upscaling --blur).
    #[arg(long, value_name = "MODEL", default_value = "bicubic", value_parser = parse_blur)]
    pub blur: Blur,
    /// Also time `ffmpeg -vf scale=...:flags=lanczos` on the same input
    /// (when ffmpeg is on PATH) and give each run's time as a ratio to it.
    #[arg(long)]
    pub compare_ffmpeg: bool,
    /// One JSON object per line instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (0: one per core; at most 256).
    #[arg(short, long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The high-resolution clips (ground truth), each scored on its own.
    #[arg(required = true, value_name = "HR")]
    pub hr: Vec<String>,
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
    /// Compare the toolbox instead: every interpolator on the protocol's
    /// grid and the multi-frame --preset with each flow estimator, one
    /// table per clip with a row per frame (the seed report's Table 1).
    #[arg(long)]
    pub sweep: bool,
    /// The multi-frame preset of --sweep.
    #[arg(long, value_enum, default_value_t = PresetArg::Fast)]
    pub preset: PresetArg,
    /// The filter file of the `learned` method (from `flowsr train`)
    /// instead of the built-in set.
    #[arg(long, value_name = "FILE")]
    pub filters: Option<String>,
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

impl From<DegradeArg> for flowsr::eval::Protocol {
    fn from(d: DegradeArg) -> Self {
        match d {
            DegradeArg::Bi => Self::Bi,
            DegradeArg::Bd => Self::Bd,
            DegradeArg::Dec => Self::Dec,
        }
    }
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
    /// Speed/quality trade-off of the multi-frame SR: fast (2 reweighting
    /// iterations of 3 CG steps), balanced (3x4), quality (4x5, longer
    /// flow refinement above x2, motion-compensated chroma; under --blur
    /// none each solves 2x3 at most and re-registers), realtime (one
    /// pass: a kernel-regression merge of the window, no solver). All use
    /// DIS flow; see the SR flags to change any part (realtime takes only
    /// --no-neighbours and --dynamic).
    #[arg(long, value_enum, default_value_t = PresetArg::Balanced)]
    pub preset: PresetArg,
    /// Force single-frame interpolation with this method.
    #[arg(long, value_enum)]
    pub interp: Option<InterpArg>,
    /// The filter file of --interp learned or --refine learned (from
    /// `flowsr train`) instead of the built-in set.
    #[arg(long, value_name = "FILE")]
    pub filters: Option<String>,
    /// The last step of a multi-frame preset: learned (filters trained on
    /// that preset's own output, built in for some scales and models, or
    /// --filters FILE from `flowsr train --refine`) or none.
    #[arg(long, value_enum, default_value_t = RefineArg::None)]
    pub refine: RefineArg,
    /// Worker threads for the processing stage (0: one per core; at most 256).
    #[arg(short, long, default_value_t = 0, value_parser = parse_threads)]
    pub threads: usize,
    /// Stop after N frames (as ffmpeg's -frames:v); or A..B: write frames
    /// A to B-1 only, reading the frames around them that the window and
    /// dynamic SR need (see --warm-up), as one shard of a longer run.
    #[arg(long, value_name = "N|A..B", value_parser = parse_frames_arg)]
    pub frames: Option<FramesArg>,
    /// Process one shard of a plan (see `flowsr plan`): I/N is shard I of
    /// N equal ones (from 0), cut as `flowsr plan --shards N` cuts them;
    /// I alone is shard I of the --plan file. Video file shards keep the
    /// input's timestamps and copy no other stream: `flowsr join` puts
    /// them together with the input's audio.
    #[arg(long, value_name = "I/N", value_parser = parse_shard, conflicts_with_all = ["start", "frames"])]
    pub shard: Option<ShardArg>,
    /// The plan file --shard I refers to.
    #[arg(long, value_name = "FILE", requires = "shard")]
    pub plan: Option<String>,
    /// Frames read before a shard's first (--shard, --frames A..B), beyond
    /// the window's own, for dynamic SR to reach the state one long run
    /// has there.
    #[arg(long, value_name = "K", default_value_t = flowsr::shard::DEFAULT_WARM_UP)]
    pub warm_up: u64,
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
pub fn parse_threads(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= MAX_THREADS => Ok(n),
        Ok(_) => Err(format!(
            "{s} threads is more than the {MAX_THREADS} allowed (0 means one per core)"
        )),
        Err(_) => Err(format!("{s:?} is not a thread count (0 to {MAX_THREADS})")),
    }
}

/// Parses `--frames`: one frame or more.
pub fn parse_frames(s: &str) -> std::result::Result<u64, String> {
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
    /// measured best in the reconstruction), variational (Brox/Liu
    /// coarse-to-fine), block[:SIZE[:RANGE]] (block matching, default 8
    /// px blocks searched +-7 px, quarter-pel refinement), lk (pyramidal
    /// Lucas-Kanade), hs (Horn-Schunck), fourier (global rotation and shift
    /// from the spectra) or global:MODEL (translation, similarity, affine or
    /// homography fitted to DIS flow). `flowsr eval --sweep` compares them.
    #[arg(long, value_name = "NAME", value_parser = parse_flow)]
    pub flow: Option<FlowChoice>,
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
    /// Total-variation weight (0 turns the TV prior off). Default 0.25 at
    /// x2, 0.1 above x2 and with --blur none.
    #[arg(long, value_name = "LAMBDA", value_parser = parse_weight)]
    pub tv: Option<f32>,
    /// Scale (8-bit codes) of the robust data weight; 0 makes the data term
    /// plain least squares. Default 6 (12 with --blur none).
    #[arg(long, value_name = "DELTA", value_parser = parse_weight)]
    pub robust: Option<f32>,
    /// Weight of the dynamic-SR prior (the previous HR output warped onto
    /// the current frame); 0 turns it off. Default 0.05 (0.25 with --blur
    /// none); realtime: 0 under --blur bicubic, 0.25 under the others.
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
    #[arg(long, value_name = "wiener[:K]", value_parser = parse_deblur)]
    pub deblur: Option<f32>,
    /// Median denoising of the result: median or median:R (radius 1..=5).
    #[arg(long, value_name = "median[:R]", value_parser = parse_denoise)]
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
    /// What the luma's single-frame pictures (the initial estimate, each
    /// neighbour's picture, the anchor) are made by: interp (Lanczos-3;
    /// bicubic with --blur none) or learned (the built-in --interp learned
    /// filters). Default learned above x2 where they are built in, else
    /// interp.
    #[arg(long, value_enum)]
    pub upscaler: Option<UpscalerArg>,
}

/// A weight: a finite number, zero or more.
fn parse_weight(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a weight (a number, 0 or more)")),
    }
}

pub fn parse_blur(s: &str) -> std::result::Result<Blur, String> {
    s.parse::<Blur>().map_err(|e| e.to_string())
}

impl SrArgs {
    /// The overrides these flags name.
    pub fn tuning(&self) -> Tuning {
        Tuning {
            flow: self.flow,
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
            upscaler: self.upscaler.map(|c| match c {
                UpscalerArg::Interp => Upscaler::Interp,
                UpscalerArg::Learned => Upscaler::Learned,
            }),
        }
    }
}

/// Parses `--flow NAME` (see [`FlowChoice`]'s `FromStr`).
fn parse_flow(s: &str) -> std::result::Result<FlowChoice, String> {
    s.parse::<FlowChoice>()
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
pub enum UpscalerArg {
    Interp,
    Learned,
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
    Realtime,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RefineArg {
    None,
    Learned,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InterpArg {
    Nearest,
    Bilinear,
    Bicubic,
    Lanczos,
    /// Edge-directed (NEDI; scales 2, 4, 8).
    Nedi,
    /// Learned hashed filters over a bicubic upscale (built in for some
    /// scales and models, or --filters FILE from `flowsr train`).
    Learned,
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Fast => Preset::Fast,
            PresetArg::Balanced => Preset::Balanced,
            PresetArg::Quality => Preset::Quality,
            PresetArg::Realtime => Preset::Realtime,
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
            InterpArg::Nedi => Method::Nedi,
            InterpArg::Learned => Method::Learned,
        }
    }
}

/// The filter set in `path` (`--filters`), if one is given.
pub fn filter_file(path: Option<&str>) -> Result<Option<std::sync::Arc<flowsr::learned::Filters>>> {
    path.map(|p| flowsr::learned::format::read(std::path::Path::new(p)).map(std::sync::Arc::new))
        .transpose()
}

/// Parses a deblur option: `wiener` (K = [`DEFAULT_K`]) or `wiener:K` with
/// `0 < K <= 1`; returns K.
pub fn parse_deblur(s: &str) -> Result<f32> {
    let bad = || {
        Error::InvalidArgument(format!(
            "deblur {s:?}: expected wiener or wiener:K with 0 < K <= 1 (e.g. wiener:0.01)"
        ))
    };
    match s {
        "wiener" => Ok(DEFAULT_K),
        _ => match s.strip_prefix("wiener:").map(str::parse::<f32>) {
            Some(Ok(k)) if k > 0.0 && k <= 1.0 => Ok(k),
            _ => Err(bad()),
        },
    }
}

/// Parses a denoise option: `median` (radius [`DEFAULT_MEDIAN_RADIUS`]) or
/// `median:R` with `1 <= R <= 5`; returns the radius.
pub fn parse_denoise(s: &str) -> Result<usize> {
    let bad = || {
        Error::InvalidArgument(format!(
            "denoise {s:?}: expected median or median:R with R from 1 to {MAX_MEDIAN_RADIUS} \
             (a (2R+1)x(2R+1) window)"
        ))
    };
    match s {
        "median" => Ok(DEFAULT_MEDIAN_RADIUS),
        _ => match s.strip_prefix("median:").map(str::parse::<usize>) {
            Some(Ok(r)) if (1..=MAX_MEDIAN_RADIUS).contains(&r) => Ok(r),
            _ => Err(bad()),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_deblur_cases() {
        assert_eq!(parse_deblur("wiener").unwrap(), DEFAULT_K);
        assert_eq!(parse_deblur("wiener:0.05").unwrap(), 0.05);
        assert_eq!(parse_deblur("wiener:1").unwrap(), 1.0);
        for bad in [
            "",
            "wiener:",
            "wiener:0",
            "wiener:-0.1",
            "wiener:2",
            "wiener:x",
            "wiener:NaN",
            "wiener:inf",
            "Wiener",
            "median",
            "wiener0.1",
        ] {
            let e = parse_deblur(bad).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{bad}");
            assert!(e.to_string().contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }

    #[test]
    fn parse_denoise_cases() {
        assert_eq!(parse_denoise("median").unwrap(), 1);
        assert_eq!(parse_denoise("median:1").unwrap(), 1);
        assert_eq!(parse_denoise("median:5").unwrap(), 5);
        for bad in [
            "",
            "median:",
            "median:0",
            "median:6",
            "median:-1",
            "median:1.5",
            "median:x",
            "Median",
            "wiener",
            "median1",
        ] {
            let e = parse_denoise(bad).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{bad}");
            assert!(e.to_string().contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }
}
