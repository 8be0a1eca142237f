//! Embedding flowsr: frames in from any source, upscaled frames out.
//!
//! ```sh
//! cargo run --release --example embed -- samples/carphone_qcif_30f.y4m target/embed_x2.y4m
//! ```
//!
//! The input is anything [`flowsr::io::open_source`] reads (Y4M, images, and
//! video files with the `ffmpeg` feature); here the frames also pass through
//! the caller's own code (a running mean of the luma, printed at the end) to
//! show that the engine takes frames from wherever they come. Warnings from
//! the library arrive through the `log` facade; a real program installs a
//! logger (env_logger, tracing-log, ...).

use flowsr::engine::{Config, Preset};
use flowsr::io::{open_sink, open_source};
use flowsr::{Frame, Limits, Result};

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        eprintln!("usage: embed INPUT OUTPUT");
        return std::process::ExitCode::from(2);
    };
    match run(input, output) {
        Ok(n) => {
            eprintln!("embed: {n} frames upscaled into {output}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("embed: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(input: &str, output: &str) -> Result<u64> {
    // A validated configuration: a bad value is an error naming the field.
    let engine = Config::new(2).with_preset(Preset::Fast).engine()?;
    let mut source = open_source(input, Limits::default())?;
    let out_info = engine.output_info(source.info())?;
    let mut sink = open_sink(output, &out_info)?;

    // The caller's own frame source: here a reader, seen through an iterator
    // that also looks at each frame on its way in.
    let mut luma_sum = 0.0f64;
    let frames = std::iter::from_fn(|| source.read_frame().transpose()).inspect(|f| {
        if let Ok(f) = f {
            let y = f.luma().data();
            luma_sum += y.iter().map(|&v| v as f64).sum::<f64>() / y.len() as f64;
        }
    });
    let mut written = 0u64;
    for hr in engine.process(frames) {
        let hr: Frame = hr?;
        sink.write_frame(&hr)?;
        written += 1;
    }
    sink.finish()?;
    if written > 0 {
        eprintln!("embed: mean input luma {:.1}", luma_sum / written as f64);
    }
    Ok(written)
}
