//! The issue-4 targets through the whole tool chain: the shipped `nao-v5` config, the
//! `estimate` command and the project's scorer (`--json`), on the simulated sessions in
//! tests/data/sim/. (The observer crate checks the same targets on the library directly.)

use std::path::{Path, PathBuf};
use std::process::Command;

fn sim(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/sim")
        .join(name)
}

fn score(session: &str) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!(
        "naoforce-observer-targets-{session}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_naoforce"))
        .args([
            "estimate",
            "--config",
            "nao-v5",
            "--recording",
            sim(&format!("{session}.csv")).to_str().unwrap(),
            "--truth",
            sim(&format!("{session}.truth.csv")).to_str().unwrap(),
            "--out",
            dir.join("est.csv").to_str().unwrap(),
            "--json",
        ])
        .env_remove("NAOFORCE_LOG")
        .output()
        .expect("run naoforce");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "{session}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("score JSON")
}

#[test]
fn standing_steps_meet_the_targets_with_the_shipped_config() {
    for session in [
        "stand_pull_back_2N_60hz",
        "stand_pull_back_2N_100hz",
        "stand_pull_lat_2N_60hz",
    ] {
        let v = score(session);
        let axes = v["axes"].as_array().expect("axes");
        assert_eq!(axes.len(), 1, "{session}: one axis with a force");
        let a = &axes[0];
        let err = a["steady_error_pct"].as_f64().expect("steady error");
        assert!(err.abs() <= 10.0, "{session}: steady-state error {err} %");
        let s20 = a["settle_20_s"].as_f64().expect("settles to ±20 %");
        assert!(s20 <= 0.5, "{session}: inside ±20 % after {s20} s");
        assert_eq!(
            v["false_detections_before_onset"].as_u64(),
            Some(0),
            "{session}"
        );
    }
}

#[test]
fn sway_meets_the_false_detection_target_with_the_shipped_config() {
    let v = score("sway_1Hz_60hz");
    let pct = v["no_force_detection_pct"].as_f64().expect("share");
    assert!(pct < 5.0, "|F| > 0.5 N on {pct} % of samples");
    assert_eq!(v["no_force_samples"].as_u64(), Some(600));
}
