//! Shared helpers for integration tests: the `aranet` binary, the Python reference interpreter
//! and scratch files.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `aranet` binary with `args`.
pub fn aranet(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aranet"))
        .args(args)
        .output()
        .expect("run aranet")
}

/// Runs the `aranet` binary, asserts it succeeded, and returns its stdout.
pub fn ok(args: &[&str]) -> String {
    let out = aranet(args);
    assert!(
        out.status.success(),
        "aranet {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// The Python interpreter with the reference packages of `tests/python/requirements.txt`.
///
/// `ARANET_PYTHON` wins; otherwise the repository's `.venv` made by `tests/run.sh`.
/// A missing interpreter fails the test: reference checks are never skipped silently.
pub fn python() -> Command {
    let exe = std::env::var_os("ARANET_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"));
    assert!(
        exe.exists(),
        "reference Python not found at {} — run tests/run.sh (it builds the venv) or set ARANET_PYTHON",
        exe.display()
    );
    Command::new(exe)
}

/// The Python interpreter of the PyTorch venv (`tests/python/torch-requirements.txt`).
///
/// `ARANET_TORCH_PYTHON` wins (tests/run.sh sets it from `tests/python/torch-venv.sh`);
/// otherwise the venv's default place, `$ARANET_TORCH_VENV` or `~/.cache/aranet-torch`.
/// A missing interpreter fails the test: parity checks are never skipped silently.
pub fn torch_python() -> Command {
    let exe = std::env::var_os("ARANET_TORCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            std::env::var_os("ARANET_TORCH_VENV")
                .map(PathBuf::from)
                .or_else(|| {
                    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/aranet-torch"))
                })
                .unwrap_or_default()
                .join("bin/python")
        });
    assert!(
        exe.exists(),
        "PyTorch Python not found at {} — run tests/run.sh (it builds the venv with \
         tests/python/torch-venv.sh) or set ARANET_TORCH_PYTHON",
        exe.display()
    );
    Command::new(exe)
}

/// Path of a script in `tests/python/`.
pub fn python_script(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(name)
}

/// Runs a reference script with arguments and returns its stdout, failing on a non-zero exit.
pub fn run_python(script: &str, args: &[&std::ffi::OsStr]) -> String {
    let out = python()
        .arg(python_script(script))
        .args(args)
        .output()
        .expect("spawn python");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}
