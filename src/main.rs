//! The `flowsr` command. Parsing and commands live in `cli.rs`; this prints
//! errors as one line with their causes and sets the exit code.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flowsr: error: {}", cli::one_line(&e));
            ExitCode::FAILURE
        }
    }
}
