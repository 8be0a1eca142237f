//! Scale-out: `flowsr plan` (cut an input into shards), the shard of an
//! upscaling run (`--shard`, `--frames A..B`) and `flowsr join`.

use flowsr::io::shards;
use flowsr::shard::{Context, Plan, Shard, Split};
use flowsr::window::MAX_LOOKAHEAD;
use flowsr::{Error, Limits, Result};

use crate::args::{FramesArg, JoinArgs, PlanArgs, RepeatsArg, UpscaleArgs};

/// The context a shard reads, from the flags that decide it.
fn context(repeats: Option<RepeatsArg>, warm_up: u64) -> Context {
    let lookahead = match repeats {
        Some(RepeatsArg::Exact | RepeatsArg::Near) => MAX_LOOKAHEAD as u64,
        Some(RepeatsArg::Off) | None => 0,
    };
    Context::for_window(lookahead, warm_up)
}

/// The shard an upscaling run processes, if it is one.
pub fn own_range(
    args: &UpscaleArgs,
    input: &str,
    output: &str,
    limits: Limits,
) -> Result<Option<Shard>> {
    let ctx = context(args.repeats, args.warm_up);
    let is_shard = args.shard.is_some() || matches!(args.frames, Some(FramesArg::Range(..)));
    if is_shard && flowsr::io::kind_of(output)? == flowsr::io::Kind::Image {
        // An image sequence numbers its files from 1 in every run, so the
        // shards would write over each other's names.
        return Err(Error::InvalidArgument(format!(
            "a shard writes a .y4m or video file for `flowsr join`, not images ({output}); \
             join the shards, then turn the joined file into images"
        )));
    }
    if let Some(FramesArg::Range(start, end)) = args.frames {
        if args.start.is_some() {
            return Err(Error::InvalidArgument(
                "--frames A..B names its frames itself; leave out --start".into(),
            ));
        }
        return Ok(Some(Shard {
            index: 0,
            start,
            end,
            read_start: start.saturating_sub(ctx.before),
            read_end: end.saturating_add(ctx.after),
            start_pts: None,
        }));
    }
    let Some(which) = args.shard else {
        return Ok(None);
    };
    let plan = match (&args.plan, which.of) {
        (Some(_), Some(_)) => {
            return Err(Error::InvalidArgument(
                "--shard I/N cuts the input itself; with --plan give --shard I".into(),
            ));
        }
        (None, None) => {
            return Err(Error::InvalidArgument(
                "--shard I needs the --plan file it refers to (or give --shard I/N)".into(),
            ));
        }
        (Some(file), None) => read_plan(file)?,
        (None, Some(n)) => Plan::new(input, &shards::index(input, limits)?, Split::Shards(n), ctx)?,
    };
    let count = plan.shards.len();
    plan.shards
        .get(which.index as usize)
        .copied()
        .map(Some)
        .ok_or_else(|| {
            Error::InvalidArgument(format!(
                "there is no shard {}: the plan has {count} (numbered from 0{})",
                which.index,
                if which.of.is_some_and(|n| n as usize > count) {
                    ", fewer than asked because the input has fewer frames"
                } else {
                    ""
                }
            ))
        })
}

fn read_plan(path: &str) -> Result<Plan> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("cannot read the plan {path}"), e))?;
    Plan::from_json(&text).map_err(|e| Error::InvalidArgument(format!("{path}: {e}")))
}

/// `flowsr plan`.
pub fn plan(args: &PlanArgs) -> Result<()> {
    let split = match (args.shards, args.shard_frames) {
        (Some(n), _) => Split::Shards(n),
        (None, Some(k)) => Split::Frames(k),
        (None, None) => {
            return Err(Error::InvalidArgument(
                "say how to cut: --shards N or --shard-frames K".into(),
            ));
        }
    };
    let index = shards::index(&args.input, Limits::default())?;
    let plan = Plan::new(
        &args.input,
        &index,
        split,
        context(args.repeats, args.warm_up),
    )?;
    if let Some(out) = &args.output {
        let same = |a: &str, b: &str| matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(x), Ok(y)) if x == y);
        if same(&args.input, out) {
            return Err(Error::InvalidArgument(format!(
                "{out} is the input; refusing to overwrite it with the plan"
            )));
        }
        std::fs::write(out, plan.to_json() + "\n")
            .map_err(|e| Error::io(format!("cannot write the plan to {out}"), e))?;
    }
    if args.json {
        println!("{}", plan.to_json());
        return Ok(());
    }
    let mut flags = String::new();
    if args.warm_up != flowsr::shard::DEFAULT_WARM_UP {
        flags.push_str(&format!(" --warm-up {}", args.warm_up));
    }
    if let Some(r) = args.repeats {
        flags.push_str(&format!(" --repeats {}", format!("{r:?}").to_lowercase()));
    }
    let keys = if index.keyframes.is_empty() {
        "every frame a keyframe".to_string()
    } else {
        format!("{} keyframes", index.keyframes.len())
    };
    println!(
        "{}: {} frames{}, {keys}; {} shards, each reading {} frames before and {} after its own",
        args.input,
        plan.frames,
        plan.frame_rate
            .map_or(String::new(), |(n, d)| format!(" at {n}/{d} fps")),
        plan.shards.len(),
        plan.context.before,
        plan.context.after
    );
    let ext = match flowsr::io::kind_of(&args.input) {
        Ok(flowsr::io::Kind::Video) => std::path::Path::new(&args.input)
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("mkv")
            .to_string(),
        _ => "y4m".to_string(),
    };
    println!("{:>5}  {:>17}  {:>17}  command", "shard", "frames", "reads");
    for s in &plan.shards {
        println!(
            "{:>5}  {:>17}  {:>17}  flowsr {} shard-{}.{ext} --frames {}..{}{flags} [flags]",
            s.index,
            format!("{}..{}", s.start, s.end),
            format!("{}..{}", s.read_start, s.read_end),
            shell_word(&args.input),
            s.index,
            s.start,
            s.end
        );
    }
    if let Some(out) = &args.output {
        println!(
            "plan written to {out}; join with: flowsr join {} shard-0.{ext} ... shard-{}.{ext} OUTPUT",
            shell_word(out),
            plan.shards.len() - 1
        );
    }
    Ok(())
}

/// `s` quoted for a POSIX shell when it needs it.
fn shell_word(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:%+,".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// `flowsr join`.
pub fn join(args: &JoinArgs) -> Result<()> {
    let plan = read_plan(&args.plan)?;
    let Some((output, parts)) = args.files.split_last() else {
        return Err(Error::InvalidArgument(
            "give the shard outputs and then the output".into(),
        ));
    };
    let original = match (&args.input, args.no_copy_streams) {
        (_, true) => None,
        (Some(i), false) => Some(i.clone()),
        // The plan's input, if it is still there and has streams to copy.
        (None, false) => (std::fs::metadata(&plan.input).is_ok()
            && flowsr::io::kind_of(&plan.input).ok() == Some(flowsr::io::Kind::Video))
        .then(|| plan.input.clone()),
    };
    let original =
        original.filter(|_| flowsr::io::kind_of(output).ok() == Some(flowsr::io::Kind::Video));
    let done = shards::join(&plan, parts, output, original.as_deref(), Limits::default())?;
    if !args.quiet {
        eprintln!(
            "flowsr: joined {} shards, {} frames{} into {output}",
            parts.len(),
            done.frames,
            match &original {
                Some(o) => format!(", {} packets of other streams from {o}", done.copied),
                None => String::new(),
            }
        );
    }
    Ok(())
}
