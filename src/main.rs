//! The `aranet` command line: one subcommand per job, each a thin layer over the library.

mod cli;

use clap::Parser;

/// mimalloc rather than the system allocator: each forward frees and reallocates tens of MB of
/// activations, which glibc hands back to the kernel and page-faults in again (D10).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
