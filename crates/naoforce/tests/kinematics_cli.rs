//! `naoforce kinematics`: JSON shape and values, the table, and the one-line errors.

use std::process::{Command, Output};

fn naoforce(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_naoforce"))
        .arg("kinematics")
        .args(args)
        .output()
        .expect("naoforce runs")
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = naoforce(args);
    assert!(
        out.status.success(),
        "naoforce kinematics {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn vec3(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().expect("array");
    assert_eq!(a.len(), 3);
    [0, 1, 2].map(|i| a[i].as_f64().expect("number"))
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn json_has_the_documented_shape() {
    let v = json(&["--json"]);
    let obj = v.as_object().expect("object");
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "com_in_left_sole_m",
            "com_in_right_sole_m",
            "com_in_torso_m",
            "left_sole_in_torso",
            "right_sole_in_torso",
            "total_mass_kg",
        ]
    );
    for pose in ["left_sole_in_torso", "right_sole_in_torso"] {
        let p = v[pose].as_object().expect("pose object");
        assert_eq!(p.len(), 2);
        vec3(&p["translation_m"]);
        let rows = p["rotation"].as_array().expect("rotation rows");
        assert_eq!(rows.len(), 3);
        for row in rows {
            vec3(row);
        }
    }
    // Bundled V5 model, zero posture (published numbers).
    assert!((v["total_mass_kg"].as_f64().unwrap_or(0.0) - 5.305).abs() < 5e-4);
    assert!(close(
        vec3(&v["com_in_torso_m"]),
        [0.0212, 0.0, -0.0356],
        5e-5
    ));
    assert!(close(
        vec3(&v["left_sole_in_torso"]["translation_m"]),
        [0.0, 0.05, -0.33301],
        1e-9
    ));
    assert!(close(
        vec3(&v["right_sole_in_torso"]["translation_m"]),
        [0.0, -0.05, -0.33301],
        1e-9
    ));
    assert!(close(
        vec3(&v["com_in_left_sole_m"]),
        [0.0212, -0.05, 0.2975],
        5e-5
    ));
}

#[test]
fn joints_move_the_soles() {
    // Posture P2 of the reference data: LHipYawPitch -0.5.
    let v = json(&["--urdf", "nao-v5", "--joint", "LHipYawPitch=-0.5", "--json"]);
    let l = &v["left_sole_in_torso"];
    assert!(close(
        vec3(&l["translation_m"]),
        [0.084077, 0.06518, -0.31783],
        1e-4
    ));
    assert!(close(
        vec3(&l["rotation"][0]),
        [0.877583, -0.339005, -0.339005],
        1e-4
    ));
    let r = &v["right_sole_in_torso"];
    assert!(close(
        vec3(&r["translation_m"]),
        [0.084077, -0.06518, -0.31783],
        1e-4
    ));
    // Two joints at once.
    let v = json(&[
        "--joint",
        "LKneePitch=0.8",
        "--joint",
        "LHipPitch=-0.4",
        "--json",
    ]);
    let t = vec3(&v["left_sole_in_torso"]["translation_m"]);
    assert!(t[2] > -0.33 && t[0] < 0.05, "{t:?}");
}

#[test]
fn urdf_file_and_v6_model() {
    let dir = std::env::temp_dir().join(format!("naoforce-kin-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("nao.urdf");
    std::fs::write(&path, naoforce_kinematics::bundled::NAO_V6_URDF).expect("write");
    let v = json(&["--urdf", path.to_str().expect("utf-8 path"), "--json"]);
    assert!((v["total_mass_kg"].as_f64().unwrap_or(0.0) - 5.35939).abs() < 1e-9);
    let v6 = json(&["--urdf", "nao-v6", "--json"]);
    assert_eq!(v, v6);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn table_without_json() {
    let out = naoforce(&["--joint", "HeadYaw=0.2"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for label in [
        "left sole in torso",
        "right sole in torso",
        "CoM in torso",
        "CoM in left sole",
        "total mass 5.30535 kg",
    ] {
        assert!(text.contains(label), "missing {label:?} in\n{text}");
    }
    assert!(!text.contains("-0.00000"), "{text}");
}

fn one_line_error(args: &[&str], needle: &str) {
    let out = naoforce(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("naoforce: error: "), "{err}");
    assert!(err.contains(needle), "{err} should mention {needle}");
}

#[test]
fn errors_are_one_line() {
    one_line_error(&["--joint", "LKneePitch"], "NAME=RAD");
    one_line_error(&["--joint", "LKneePitch=fast"], "not a number");
    one_line_error(&["--joint", "LKneePich=0.1"], "unknown joint \"LKneePich\"");
    one_line_error(&["--joint", "RHipYawPitch=0.1"], "LHipYawPitch");
    one_line_error(
        &["--urdf", "/nonexistent/nao.urdf"],
        "/nonexistent/nao.urdf",
    );
    let dir = std::env::temp_dir().join(format!("naoforce-kin-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("broken.urdf");
    std::fs::write(
        &path,
        "<robot name=\"x\"><joint name=\"j\" type=\"fixed\"><child link=\"a\"/></joint></robot>",
    )
    .expect("write");
    one_line_error(
        &["--urdf", path.to_str().expect("utf-8 path")],
        "joint \"j\"",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
