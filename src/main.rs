//! The `aranet` command line: one subcommand per job, each a thin layer over the library.

mod cli;

use clap::Parser;

/// mimalloc rather than the system allocator: each forward frees and reallocates tens of MB of
/// activations, which glibc hands back to the kernel and page-faults in again (D10).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` in mimalloc's `mi_option_e` (the same index in its v2 and v3).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

fn main() -> std::process::ExitCode {
    // Never hand freed pages back to the OS (unless MIMALLOC_PURGE_DELAY says otherwise): with
    // the default 10 ms delay a request arriving after a pause page-faults its activations in
    // again, 2–3× the inference time of a warm one (D10).
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: mi_option_set stores one integer option; any value is valid for this one.
        unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    }
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aranet: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
