//! Helpers for the end-to-end tests: finding the real `learner` and `worker` binaries
//! and running them.
//!
//! `cargo test --workspace` builds both binaries (the learner and worker packages
//! have integration tests of their own, which makes cargo build them) next to this
//! crate's test executables, in `target/<profile>/`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The path of a workspace binary (`learner` or `worker`) of the current profile.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the tests with `cargo test --workspace --release`, which builds it",
        path.display()
    );
    path
}

/// The workspace root (configs live in `configs/`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Runs a binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(binary(name))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("spawning the binary")
}

/// Runs a binary, asserting success, and returns its stdout.
pub fn run_ok(name: &str, args: &[&str]) -> String {
    let out = run(name, args);
    assert!(
        out.status.success(),
        "{name} {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}
