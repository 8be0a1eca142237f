//! The `flowsr` command (feature `cli`, on by default): arguments in
//! [`args`], one module per command ([`upscale`], [`eval`], [`metrics`], [`bench`],
//! [`shard`] for plan and join, [`train`]),
//! progress in [`progress`]. This file dispatches, prints errors as one line
//! with their causes and sets the exit code.

mod args;
mod bench;
mod eval;
mod metrics;
mod progress;
mod shard;
mod train;
mod upscale;

use std::process::ExitCode;

use clap::Parser;

use args::{Cli, Command};
use flowsr::Result;

/// Prints the library's warnings (the `log` facade) as
/// `flowsr: warning: ...` on stderr; nothing below warnings.
struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::Level::Warn
    }

    fn log(&self, r: &log::Record) {
        if self.enabled(r.metadata()) {
            let level = match r.level() {
                log::Level::Error => "error",
                _ => "warning",
            };
            eprintln!("flowsr: {level}: {}", r.args());
        }
    }

    fn flush(&self) {}
}

/// Keeps freed memory in the process. glibc's malloc serves large blocks
/// (a 1280x960 plane is 5 MB) from fresh mappings and hands freed heap
/// tops back to the kernel, so every frame faulted its buffers in again
/// and zeroed them: with blocks up to 32 MB from the heap and no trimming,
/// a run reuses its own pages (peak memory is unchanged; it is simply not
/// returned before exit). Measured: --interp lanczos on 300 frames of
/// vtest spent 0.49 s in the kernel, 0.32 s with these settings.
///
/// The worker threads' arenas are separate 64 MB heaps, which glibc unmaps
/// whole once their blocks are freed unless the top pad covers one (its
/// `heap_trim`): with a 64 MB pad they stay too. Fast on 10 frames of
/// 640x480, four alternated runs: 0.60-0.74 s in the kernel and 150-168 k
/// page faults before, 0.29-0.36 s and 69 k (the peak's own pages) after,
/// the same peak RSS.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; it is called before
    // any thread exists, and a refused setting leaves the default.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    static LOG: StderrLog = StderrLog;
    if log::set_logger(&LOG).is_ok() {
        log::set_max_level(log::LevelFilter::Warn);
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flowsr: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// Runs the parsed command line.
fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Metrics(m)) => metrics::run(&m),
        Some(Command::Eval(e)) => eval::run(&e),
        Some(Command::Bench(b)) => bench::run(&b),
        Some(Command::Plan(p)) => shard::plan(&p),
        Some(Command::Join(j)) => shard::join(&j),
        Some(Command::Train(t)) => train::run(&t),
        None => upscale::run(&cli.upscale),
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
