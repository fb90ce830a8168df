//! `naoforce replay` as a command: the end of a recording, option and file errors, signals.
//! (No libqi needed: reads go through `naoforce keys`.)

mod replay_support;

use replay_support::*;
use std::process::Command;
use std::time::Duration;

fn keys_json(url: &str, keys: &[&str]) -> serde_json::Value {
    let o = Command::new(BIN)
        .args(["keys", "--url", url, "--json"])
        .args(keys)
        .output()
        .expect("naoforce keys");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("JSON")
}

#[test]
fn end_of_recording_holds_the_last_row_and_logs_it_once() {
    let dir = TempDir::new("replay-end");
    let rec = dir.path("short.csv");
    write_recording(&rec, &["Test/A".to_string()], 13); // 0.2 s
    let (mut replay, url) = spawn_replay(&rec, &[]);
    std::thread::sleep(Duration::from_millis(500));
    for _ in 0..2 {
        let v = keys_json(&url, &["Test/Row", "Test/A", "No/Such"]);
        assert_eq!(v["Test/Row"], 12.0, "{v}");
        assert_eq!(v["Test/A"].as_f64(), Some(cell(0, 12)));
        assert!(v["No/Such"].is_null());
    }
    replay.terminate();
    let st = replay
        .wait_for(Duration::from_secs(10))
        .expect("stops on SIGTERM");
    assert!(st.success());
    let stderr = replay.stderr_text();
    assert_eq!(
        stderr.matches("end of the recording reached").count(),
        1,
        "{stderr}"
    );
}

#[test]
fn sigint_stops_cleanly() {
    let dir = TempDir::new("replay-int");
    let rec = dir.path("r.csv");
    write_recording(&rec, &[], 10);
    let (mut replay, _url) = spawn_replay(&rec, &["--loop"]);
    let _ = Command::new("kill")
        .args(["-INT", &replay.pid().to_string()])
        .status();
    let st = replay
        .wait_for(Duration::from_secs(10))
        .expect("stops on SIGINT");
    assert!(st.success(), "{st:?}");
}

fn fails_with(args: &[&str], needle: &str) {
    let o = Command::new(BIN)
        .arg("replay")
        .args(args)
        .output()
        .expect("run");
    assert!(!o.status.success(), "{args:?} succeeded");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(
        err.trim().lines().count() == 1,
        "one-line error expected: {err}"
    );
    assert!(o.stdout.is_empty(), "nothing on stdout on failure");
}

#[test]
fn bad_options_and_files_are_one_line_errors() {
    let dir = TempDir::new("replay-err");
    let rec = dir.path("r.csv");
    write_recording(&rec, &[], 10);
    let r = rec.to_str().unwrap();
    fails_with(
        &[
            "--recording",
            "/nonexistent/x.csv",
            "--listen",
            "tcp://127.0.0.1:0",
        ],
        "/nonexistent/x.csv",
    );
    fails_with(
        &[
            "--recording",
            r,
            "--listen",
            "tcp://127.0.0.1:0",
            "--speed",
            "0",
        ],
        "speed",
    );
    fails_with(
        &[
            "--recording",
            r,
            "--listen",
            "tcp://127.0.0.1:0",
            "--start",
            "99",
        ],
        "start",
    );
    fails_with(
        &["--recording", r, "--listen", "udp://127.0.0.1:0"],
        "tcp://",
    );
    // the port is taken
    let (_first, url) = spawn_replay(&rec, &[]);
    fails_with(&["--recording", r, "--listen", &url], "failed to listen");
}
