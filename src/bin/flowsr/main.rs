//! The `flowsr` command (feature `cli`, on by default): arguments in
//! [`args`], one module per command ([`upscale`], [`eval`], [`metrics`]),
//! progress in [`progress`]. This file dispatches, prints errors as one line
//! with their causes and sets the exit code.

mod args;
mod eval;
mod metrics;
mod progress;
mod upscale;

use std::process::ExitCode;

use clap::Parser;

use args::{Cli, Command};
use flowsr::Result;

fn main() -> ExitCode {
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
