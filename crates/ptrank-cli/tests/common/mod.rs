//! Helpers shared by the `ptrank` binary's end-to-end tests.

#![allow(clippy::unwrap_used, dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs the built `ptrank` binary.
pub fn ptrank(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ptrank")).args(args).output().expect("run ptrank")
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts success (showing stderr otherwise) and returns stdout.
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}
