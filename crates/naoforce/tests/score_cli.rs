//! `naoforce score`: the figures of hand-made estimate/truth pairs.

mod cli_support;
use cli_support::{naoforce, tmpdir};

use std::path::PathBuf;

/// 10 s at 10 Hz: true −2 N from 3 s; the estimate reaches −1.9 N after 0.5 s (a ramp), with
/// a 0.7 N blip at 1.0 s.
fn write_pair(d: &std::path::Path) -> (PathBuf, PathBuf) {
    let mut est = String::from("time_s,force_x_n,force_y_n,other\n");
    let mut truth = String::from("# truth\ntime_s,fext_x_N,fext_y_N,fext_z_N\n");
    for i in 0..100 {
        let t = i as f64 / 10.0;
        let f_true = if t >= 3.0 { -2.0 } else { 0.0 };
        let f_est = if t >= 3.0 {
            -1.9 * ((t - 3.0) / 0.5).min(1.0)
        } else if (t - 1.0).abs() < 1e-9 {
            0.7
        } else {
            0.0
        };
        est.push_str(&format!("{t},{f_est},0,1\n"));
        truth.push_str(&format!("{t},{f_true},0,0\n"));
    }
    let (e, tr) = (d.join("est.csv"), d.join("truth.csv"));
    std::fs::write(&e, est).unwrap();
    std::fs::write(&tr, truth).unwrap();
    (e, tr)
}

#[test]
fn json_figures_of_a_known_pair() {
    let d = tmpdir("json");
    let (e, t) = write_pair(&d);
    let out = naoforce(&[
        "score",
        "--estimate",
        e.to_str().unwrap(),
        "--truth",
        t.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["onset_s"], 3.0);
    assert_eq!(v["false_detections_before_onset"], 1);
    assert_eq!(v["samples_before_onset"], 30);
    let a = &v["axes"][0];
    assert_eq!(a["axis"], "x");
    // Steady −1.9 vs −2: −5 %.
    assert!((a["steady_error_pct"].as_f64().unwrap() + 5.0).abs() < 1e-9);
    // |−1.9·k − (−2)| ≤ 0.4 from k ≥ 0.842 → t = 3.5 s (samples at 0.1 s: the first in band is 3.5).
    assert!(
        (a["settle_20_s"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "{a}"
    );
    // ±10 % = 0.2 N: −1.9 is inside, reached at 3.5 s as well.
    assert!(
        (a["settle_10_s"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "{a}"
    );
}

#[test]
fn table_and_threshold() {
    let d = tmpdir("table");
    let (e, t) = write_pair(&d);
    let out = naoforce(&[
        "score",
        "--estimate",
        e.to_str().unwrap(),
        "--truth",
        t.to_str().unwrap(),
        "--threshold-n",
        "1.0",
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("false detections before the force: 0 of 30 samples"),
        "{text}"
    );
    assert!(text.contains("x      -2.00"), "{text}");
}

#[test]
fn missing_columns_are_named() {
    let d = tmpdir("missing");
    let (_, t) = write_pair(&d);
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "time_s,fx\n0,1\n").unwrap();
    let out = naoforce(&[
        "score",
        "--estimate",
        bad.to_str().unwrap(),
        "--truth",
        t.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing required column `force_x_n`"), "{err}");
}
