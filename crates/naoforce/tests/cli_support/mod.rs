//! Shared helpers of the CLI integration tests (`config_cli`, `estimate_cli`, `generate_cli`,
//! `score_cli`): run the binary, find repository files, make a scratch folder, check outcomes.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Run `naoforce ARGS…` to completion (log filter from the environment removed).
pub fn naoforce(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_naoforce"))
        .args(args)
        .env_remove("NAOFORCE_LOG")
        .output()
        .expect("run naoforce")
}

/// A file of the repository, by path relative to its root.
pub fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// A fresh scratch folder, unique per test binary (its name), `tag` and process.
pub fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "naoforce-{}-{tag}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Exit status 0; returns stdout.
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "status {:?}, stderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// A failure with exactly one stderr line starting with `naoforce: error: ` and nothing on
/// stdout; returns that line.
pub fn one_line_error(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "expected failure, stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8(out.stderr.clone()).unwrap();
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "stderr: {err}");
    assert!(lines[0].starts_with("naoforce: error: "), "stderr: {err}");
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    lines[0].to_string()
}
