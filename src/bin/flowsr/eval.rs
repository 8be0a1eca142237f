//! `flowsr eval`: the EVAL.md protocol on a real clip, one table row per
//! method, and an optional side-by-side PNG.

use std::io::Write as _;
use std::path::Path;

use clap::Parser;

use flowsr::engine::{Config, Preset, Tuning};
use flowsr::eval::{self, Protocol};
use flowsr::interp::Method;
use flowsr::learned::Stage;
use flowsr::window::Repeats;
use flowsr::{Error, Limits, Result, interp, io, metrics};

use crate::args::{EvalArgs, SrArgs};

pub fn run(args: &EvalArgs) -> Result<()> {
    interp::check_scale(args.scale)?;
    let protocol = Protocol::from(args.degrade);
    if args.png.is_some() && args.hr.len() > 1 {
        return Err(Error::InvalidArgument(
            "--png takes one clip (each clip would overwrite the panels)".into(),
        ));
    }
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
    let entries = if args.sweep {
        eval::sweep_entries(args.scale, protocol, args.preset.into())?
    } else {
        eval::default_entries(args.scale, protocol)
    };
    let filters = crate::args::filter_file(args.filters.as_deref())?;
    let mut entries = entries;
    let blur = protocol.blur(args.scale);
    match &filters {
        Some(f) if f.stage == Stage::Interp => {
            // The given set replaces the built-in one (or is the only one).
            entries.retain(|e| e.config.interp() != Some(Method::Learned));
            entries.push(eval::Entry {
                name: "learned".into(),
                config: Config::new(args.scale)
                    .with_interp(Some(Method::Learned))
                    .with_blur(blur)
                    .with_filters(Some(f.clone())),
            });
        }
        Some(f) => {
            // A refinement: each preset refined by it.
            entries.retain(|e| !e.config.refine());
            entries
                .extend(Preset::ALL.map(|p| eval::refined(args.scale, blur, p, Some(f.clone()))));
        }
        None => {}
    }
    let names: Vec<&str> = entries.iter().map(|e| e.name.as_str()).collect();
    if let Some(bad) = args.only.iter().find(|n| !names.contains(&n.as_str())) {
        return Err(Error::InvalidArgument(format!(
            "--only {bad:?}: no such method here (these are: {})",
            names.join(", ")
        )));
    }
    let entries: Vec<_> = entries
        .into_iter()
        .filter(|e| args.only.is_empty() || args.only.contains(&e.name))
        .map(|mut e| {
            if e.config.interp().is_none() {
                // A sweep's column names its flow; the other knobs follow --tune.
                let flow = e.config.tuning().flow.or(tuning.flow);
                e.config = e.config.with_tuning(Tuning { flow, ..tuning });
            }
            e.config = e.config.with_repeats(args.repeats.map(Repeats::from));
            e
        })
        .collect();
    for (k, clip) in args.hr.iter().enumerate() {
        if k > 0 {
            println!();
        }
        run_clip(args, clip, protocol, &entries, &pool)?;
    }
    Ok(())
}

/// Reads, degrades and scores one clip with every entry.
fn run_clip(
    args: &EvalArgs,
    clip: &str,
    protocol: Protocol,
    entries: &[eval::Entry],
    pool: &rayon::ThreadPool,
) -> Result<()> {
    let mut source = io::open_source(clip, Limits::default())?;
    let mut truth = Vec::new();
    while args.frames.is_none_or(|k| truth.len() < k) {
        match source.read_frame()? {
            Some(f) => truth.push(eval::crop_to_multiple(&f, args.scale)),
            None => break,
        }
    }
    drop(source);
    if args.hold > 1 {
        truth = truth
            .iter()
            .flat_map(|f| std::iter::repeat_n(f, args.hold as usize))
            .cloned()
            .collect();
    }
    let Some(first) = truth.first() else {
        return Err(Error::InvalidArgument(format!("{clip}: no frames")));
    };
    let blur = protocol.blur(args.scale);
    let lr: Vec<_> = truth
        .iter()
        .map(|f| eval::degrade(f, args.scale, blur))
        .collect();
    println!(
        "{}: {} frames, {}x{} -> {}x{} -> {}x{}, x{} {} ({blur})",
        clip,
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
        metrics::psnr_cap(first.format.depth())
    );
    if args.sweep {
        let grid = match protocol {
            Protocol::Dec => "decimation",
            _ => "centred",
        };
        println!(
            "interpolators on the {grid} grid; each flow estimator inside --preset {}",
            Preset::from(args.preset).name()
        );
    }
    let mut rows = Vec::new();
    let mut panels: Vec<(String, Vec<flowsr::Frame>)> = Vec::new();
    if !args.sweep {
        println!("{}", eval::table(&[]).trim_end());
    }
    for entry in entries {
        let (row, out) = pool.install(|| eval::run_entry(entry, &truth, &lr))?;
        let line = eval::table(std::slice::from_ref(&row));
        let line = line.lines().nth(1).unwrap_or("");
        if args.sweep {
            // The table comes at the end; progress meanwhile.
            eprintln!("flowsr: {line}");
        } else {
            println!("{line}");
        }
        let _ = std::io::stdout().flush();
        if args.png.is_some() && (entry.name == "lanczos" || entry.config.interp().is_none()) {
            panels.push((entry.name.clone(), out));
        }
        rows.push(row);
    }
    if args.sweep {
        print!("{}", eval::sweep_table(&rows));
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
