//! The `aranet` command line: one subcommand per job, each a thin layer over the library.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aranet: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
