//! `flowsr train`: a learned filter set from real footage (see
//! `flowsr::learned::train`), written as a filter file.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use std::collections::VecDeque;

use flowsr::engine::{Config, Preset};
use flowsr::eval::{self, Protocol};
use flowsr::frame::{Chroma, FrameMeta, PixelFormat};
use flowsr::learned::{Stage, format, train};
use flowsr::observe::Blur;
use flowsr::window::Pop;
use flowsr::{Error, Frame, Limits, Plane, Result, interp, io};

use crate::args::TrainArgs;

pub fn run(args: &TrainArgs) -> Result<()> {
    interp::check_scale(args.scale)?;
    let protocol = Protocol::from(args.degrade);
    let presets: Vec<Preset> = args.refine.iter().map(|&p| p.into()).collect();
    let stage = match presets.as_slice() {
        [] => Stage::Interp,
        [p] => Stage::Refine(Some(*p)),
        _ => Stage::Refine(None),
    };
    if !presets.is_empty() && args.augment {
        return Err(Error::InvalidArgument(
            "--augment is for single pictures; a refinement trains on each video as it is".into(),
        ));
    }
    if presets.is_empty() && args.pan > 1 {
        return Err(Error::InvalidArgument(
            "--pan makes videos of still pictures for a refinement; add --refine PRESET".into(),
        ));
    }
    let params = train::Params {
        scale: args.scale,
        blur: protocol.blur(args.scale),
        stage,
        base: args.base.into(),
        patch: args.patch,
        angles: args.angles,
        strengths: args.strengths,
        coherences: args.coherences,
        sigma: args.sigma,
        prior: args.prior,
        weigh: args.weigh.into(),
    };
    if args.patch % 2 == 0 || args.patch > flowsr::learned::MAX_PATCH {
        return Err(Error::InvalidArgument(format!(
            "--patch {}: give an odd side up to {}",
            args.patch,
            flowsr::learned::MAX_PATCH
        )));
    }
    let keys = args.angles * args.strengths * args.coherences;
    if args.angles == 0 || args.strengths == 0 || args.coherences == 0 || keys > 4096 {
        return Err(Error::InvalidArgument(format!(
            "--angles {} --strengths {} --coherences {}: each at least 1, at most 4096 keys in all",
            args.angles, args.strengths, args.coherences
        )));
    }
    if !(args.sigma.is_finite() && args.sigma > 0.0 && args.sigma <= 16.0) {
        return Err(Error::InvalidArgument(format!(
            "--sigma {}: give a window of (0, 16] pixels",
            args.sigma
        )));
    }
    let files = input_files(&args.inputs)?;
    let out = Path::new(&args.output);
    for f in &files {
        if same_file(f, out) {
            return Err(Error::InvalidArgument(format!(
                "{} is an input; refusing to overwrite it (choose another output name)",
                out.display()
            )));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Error::InvalidArgument(format!("cannot start threads: {e}")))?;
    let start = Instant::now();
    // Two passes over the inputs, so that no picture is kept: the hash's
    // thresholds from the LR frames, then the sums of every pair.
    let bar = progress(args.quiet, files.len() as u64, "sampling");
    let mut sampler = train::Sampler::new(&params);
    let mut sample = |pair: Picture| {
        sampler.add(&pair.lr, pair.unit);
        Ok(())
    };
    for f in &files {
        each_picture(f, args, &params, &presets, &pool, false, &mut sample)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut trainer = train::Trainer::new(params.clone(), sampler.layout()?)?;
    let bar = progress(args.quiet, files.len() as u64, "training");
    let (mut pictures, mut pixels) = (0usize, 0usize);
    let mut add = |pair: Picture| {
        let Some((cheap, truth)) = &pair.filtered else {
            return Ok(());
        };
        pool.install(|| train::add_pair(&mut trainer, cheap, truth, &pair.lr, pair.unit));
        pictures += 1;
        pixels += truth.data().len();
        Ok(())
    };
    for f in &files {
        each_picture(f, args, &params, &presets, &pool, true, &mut add)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let filters = pool.install(|| trainer.solve())?;
    let bytes = format::encode(&filters);
    std::fs::write(out, &bytes)
        .map_err(|e| Error::io(format!("cannot write {}", out.display()), e))?;
    if !args.quiet {
        eprintln!(
            "flowsr: {} filters ({}x{} taps, {} keys x {} phases) from {} pictures ({:.1} Mpx) of {} inputs, {} bytes to {} in {:.1} s",
            filters.len(),
            args.patch,
            args.patch,
            filters.layout.keys(),
            args.scale * args.scale,
            pictures,
            pixels as f64 / 1e6,
            files.len(),
            bytes.len(),
            out.display(),
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// One training picture: the LR frame the keys are hashed on and, when
/// asked for, the picture to filter and the truth.
struct Picture {
    lr: Plane,
    /// The picture to filter and the truth.
    filtered: Option<(Plane, Plane)>,
    /// 1 / the format's maximum.
    unit: f32,
}

/// Calls `f` with each training picture of the input `file`, in order:
/// with the picture to filter and the truth if `full` (else the LR frame
/// alone, and a refinement runs no preset).
fn each_picture(
    file: &Path,
    args: &TrainArgs,
    params: &train::Params,
    presets: &[Preset],
    pool: &rayon::ThreadPool,
    full: bool,
    f: &mut (dyn FnMut(Picture) -> Result<()> + Send),
) -> Result<()> {
    let name = file.to_string_lossy();
    if !presets.is_empty() {
        // Each preset reads the video again from its start.
        for &preset in presets {
            let mut src = io::open_source(&name, Limits::default())?;
            let run = full.then_some(preset);
            let still = src.info().frame_count == Some(1) && args.pan > 1;
            let mut views = Vec::new();
            if still && let Some(frame) = src.read_frame()? {
                let base = file.file_name().unwrap_or_default().to_string_lossy();
                views = pan_frames(&frame, args.pan as usize, hash_name(&base))?;
            }
            let mut views = views.into_iter();
            let mut next = || {
                if still {
                    Ok(views.next())
                } else {
                    src.read_frame()
                }
            };
            pool.install(|| refine_pictures(&mut next, args, params, run, &mut *f))?;
            if !full {
                // The LR frames are the same for every preset.
                break;
            }
        }
        return Ok(());
    }
    let mut src = io::open_source(&name, Limits::default())?;
    let max = src.info().format.max_value();
    let mut taken = 0u64;
    let mut index = 0u64;
    while args.frames.is_none_or(|k| taken < k) {
        let Some(frame) = src.read_frame()? else {
            break;
        };
        if index % args.every == 0 {
            let y = frame.luma();
            let (w, h) = (y.width(), y.height());
            let mut views = vec![y.clone()];
            if args.augment {
                views.push(Plane::from_fn(w, h, |x, yy| y.get(w - 1 - x, yy)));
                views.push(Plane::from_fn(h, w, |x, yy| y.get(yy, x)));
            }
            for v in &views {
                let picture = pool.install(|| {
                    if full {
                        train::prepare(v, max, params, args.shrink).map(|pair| Picture {
                            lr: pair.lr,
                            filtered: Some((pair.cheap, pair.truth)),
                            unit: pair.unit,
                        })
                    } else {
                        train::degraded(v, max, params, args.shrink).map(|(_, lr)| Picture {
                            lr,
                            filtered: None,
                            unit: 1.0 / max,
                        })
                    }
                });
                if let Some(picture) = picture {
                    f(picture)?;
                }
            }
            taken += 1;
        }
        index += 1;
    }
    Ok(())
}

/// The training pictures of one video for a refinement of `preset`
/// (`None`: the LR frames alone): its first `--frames` x `--every`
/// frames, each reduced by `--shrink` and cropped to a multiple of the
/// scale (the truth), degraded as `flowsr eval` does and run through the
/// preset in order; every `--every`-th output is paired with its truth.
/// Frames are streamed through the engine, so memory does not grow with
/// the video.
fn refine_pictures(
    next: &mut dyn FnMut() -> Result<Option<Frame>>,
    args: &TrainArgs,
    p: &train::Params,
    preset: Option<Preset>,
    f: &mut (dyn FnMut(Picture) -> Result<()> + Send),
) -> Result<()> {
    let mut engine = match preset {
        Some(preset) => Some(
            Config::new(p.scale)
                .with_preset(preset)
                .with_blur(p.blur)
                .engine()?,
        ),
        None => None,
    };
    let limit = args.frames.map(|n| n.saturating_mul(args.every));
    // The inputs not yet output: (truth, LR frame) luma, if paired.
    let mut pending: VecDeque<Option<(Plane, Plane)>> = VecDeque::new();
    let mut read = 0u64;
    let mut unit = 1.0;
    loop {
        if let Some(engine) = engine.as_mut() {
            match engine.pop()? {
                Pop::Ready(out) => {
                    if let Some(Some((truth, lr))) = pending.pop_front() {
                        f(Picture {
                            lr,
                            filtered: Some((out.luma().clone(), truth)),
                            unit,
                        })?;
                    }
                    continue;
                }
                Pop::Done => break,
                Pop::NotYet => {}
            }
        }
        let frame = if limit.is_none_or(|k| read < k) {
            next()?
        } else {
            None
        };
        let Some(frame) = frame else {
            match engine.as_mut() {
                Some(engine) => {
                    engine.flush();
                    continue;
                }
                None => break,
            }
        };
        unit = 1.0 / frame.format.max_value();
        let frame = if args.shrink > 1 {
            eval::degrade(
                &eval::crop_to_multiple(&frame, args.shrink),
                args.shrink,
                Blur::Bicubic,
            )
        } else {
            frame
        };
        let truth = eval::crop_to_multiple(&frame, p.scale);
        let lr = eval::degrade(&truth, p.scale, p.blur);
        let take = read % args.every == 0;
        read += 1;
        match engine.as_mut() {
            Some(engine) => {
                pending.push_back(take.then(|| (truth.luma().clone(), lr.luma().clone())));
                engine.push(lr)?;
            }
            None if take => f(Picture {
                lr: lr.luma().clone(),
                filtered: None,
                unit,
            })?,
            None => {}
        }
    }
    Ok(())
}

/// The whole-pixel step of `--pan`, before `--shrink`.
const PAN_STEP: usize = 4;

/// A still picture's luma as `n` mono frames of a pan across it
/// ([`train::pan`]), the walk seeded by `seed`.
fn pan_frames(frame: &Frame, n: usize, seed: u64) -> Result<Vec<Frame>> {
    let format = PixelFormat::new(Chroma::Mono, frame.format.depth())?;
    Ok(train::pan(frame.luma(), n, PAN_STEP, seed)
        .into_iter()
        .enumerate()
        .map(|(i, view)| Frame {
            format,
            width: view.width(),
            height: view.height(),
            planes: vec![view],
            meta: FrameMeta {
                index: i as u64,
                pts: None,
            },
        })
        .collect())
}

/// FNV-1a of a file's name (not its path): each picture's pan walks its
/// own way, the same wherever the file is.
fn hash_name(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// The inputs, with each directory replaced by the files in it that
/// flowsr reads (sorted by name, not recursive).
fn input_files(inputs: &[String]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for i in inputs {
        let p = Path::new(i);
        if p.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| Error::io(format!("cannot list {i}"), e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && readable(f))
                .collect();
            inside.sort();
            if inside.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "{i}: no pictures or videos flowsr reads in this directory"
                )));
            }
            files.extend(inside);
        } else if p.is_file() {
            files.push(p.to_path_buf());
        } else {
            return Err(Error::InvalidArgument(format!(
                "{i}: no such file or directory"
            )));
        }
    }
    Ok(files)
}

/// True if a directory's file is one flowsr reads: images and Y4M, and
/// with the `ffmpeg` feature the usual video containers.
fn readable(f: &Path) -> bool {
    let ext = f
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let ext = ext.as_deref();
    matches!(ext, Some("png" | "jpg" | "jpeg" | "y4m"))
        || (cfg!(feature = "ffmpeg") && matches!(ext, Some("mp4" | "mkv" | "mov" | "avi" | "webm")))
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn progress(quiet: bool, n: u64, what: &'static str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr()).with_style(
        ProgressStyle::with_template(&format!("{what} {{bar:30}} {{pos}}/{{len}}  ETA {{eta}}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}
