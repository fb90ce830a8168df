//! The four reference postures of the project's NAO reference data (facts: torso→sole
//! and torso→ankle transforms of the ROS `nao_description` V5 model, printed to 6
//! decimals). The project's own URDFs must reproduce them within 1e-4 (m, and per
//! rotation-matrix entry). Set `NAOFORCE_REFERENCE_URDF` to a copy of that ROS model to
//! check it, loaded as a user would, within 1e-6.

use naoforce_kinematics::{ModelOptions, RobotModel, bundled};

struct Posture {
    name: &'static str,
    /// Joints not listed are 0; RHipYawPitch follows LHipYawPitch.
    joints: &'static [(&'static str, f64)],
    /// torso → l_sole, torso → r_sole, torso → l_ankle, torso → r_ankle:
    /// (translation m, rotation rows).
    frames: [([f64; 3], [[f64; 3]; 3]); 4],
}

const I3: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

const P2_L: [[f64; 3]; 3] = [
    [0.877583, -0.339005, -0.339005],
    [0.339005, 0.938791, -0.061209],
    [0.339005, -0.061209, 0.938791],
];
const P2_R: [[f64; 3]; 3] = [
    [0.877583, 0.339005, -0.339005],
    [-0.339005, 0.938791, 0.061209],
    [0.339005, 0.061209, 0.938791],
];
const P3_L: [[f64; 3]; 3] = [
    [0.931889, -0.214427, -0.292581],
    [0.195958, 0.976343, -0.091405],
    [0.305259, 0.027845, 0.951862],
];
const P3_R: [[f64; 3]; 3] = [
    [0.968074, 0.226661, -0.107044],
    [-0.224711, 0.973961, 0.030102],
    [0.111079, -0.005087, 0.993799],
];

const POSTURES: [Posture; 4] = [
    Posture {
        name: "P0 zero",
        joints: &[],
        frames: [
            ([0.0, 0.05, -0.33301], I3),
            ([0.0, -0.05, -0.33301], I3),
            ([0.0, 0.05, -0.2879], I3),
            ([0.0, -0.05, -0.2879], I3),
        ],
    },
    Posture {
        name: "P1 crouch",
        joints: &[
            ("LHipPitch", -0.4),
            ("LKneePitch", 0.8),
            ("LAnklePitch", -0.4),
            ("RHipPitch", -0.4),
            ("RKneePitch", 0.8),
            ("RAnklePitch", -0.4),
        ],
        frames: [
            ([-0.001129, 0.05, -0.316993], I3),
            ([-0.001129, -0.05, -0.316993], I3),
            ([-0.001129, 0.05, -0.271883], I3),
            ([-0.001129, -0.05, -0.271883], I3),
        ],
    },
    Posture {
        name: "P2 hip yaw-pitch",
        joints: &[("LHipYawPitch", -0.5)],
        frames: [
            ([0.084077, 0.06518, -0.31783], P2_L),
            ([0.084077, -0.06518, -0.31783], P2_R),
            ([0.068784, 0.062419, -0.275481], P2_L),
            ([0.068784, -0.062419, -0.275481], P2_R),
        ],
    },
    Posture {
        name: "P3 asymmetric",
        joints: &[
            ("LHipYawPitch", -0.3),
            ("LHipRoll", 0.1),
            ("LHipPitch", -0.6),
            ("LKneePitch", 1.0),
            ("LAnklePitch", -0.5),
            ("LAnkleRoll", -0.05),
            ("RHipRoll", -0.15),
            ("RHipPitch", -0.2),
            ("RKneePitch", 0.4),
            ("RAnklePitch", -0.1),
            ("RAnkleRoll", 0.12),
        ],
        frames: [
            ([0.062027, 0.078795, -0.297393], P3_L),
            ([0.039156, -0.084681, -0.322846], P3_R),
            ([0.048828, 0.074672, -0.254455], P3_L),
            ([0.034327, -0.083324, -0.278016], P3_R),
        ],
    },
];

/// Largest deviation (translation, rotation entry) over all postures and frames.
fn worst_deviation(xml: &str, source: &str) -> (f64, f64) {
    let soles = RobotModel::from_urdf_str(xml, source).expect("model loads");
    let ankles = RobotModel::from_urdf_str_with(
        xml,
        source,
        &ModelOptions {
            left_tip_link: "l_ankle".into(),
            right_tip_link: "r_ankle".into(),
            ..ModelOptions::default()
        },
    )
    .expect("model loads with ankle tips");
    let (mut worst_t, mut worst_r) = (0.0f64, 0.0f64);
    for posture in &POSTURES {
        let mut poses = Vec::new();
        for model in [&soles, &ankles] {
            let mut angles = model.zero_angles();
            for &(name, rad) in posture.joints {
                let index = model
                    .joint_index(name)
                    .unwrap_or_else(|| panic!("{source}: joint {name} missing"));
                angles.set(index, rad);
            }
            let body = model.solve(&angles);
            poses.push((
                body.left_sole_in_torso.translation_m(),
                body.left_sole_in_torso.rotation_rows(),
            ));
            poses.push((
                body.right_sole_in_torso.translation_m(),
                body.right_sole_in_torso.rotation_rows(),
            ));
        }
        let names = ["l_sole", "r_sole", "l_ankle", "r_ankle"];
        for (k, (t, r)) in poses.iter().enumerate() {
            let (want_t, want_r) = &posture.frames[k];
            for i in 0..3 {
                let dt = (t[i] - want_t[i]).abs();
                worst_t = worst_t.max(dt);
                for j in 0..3 {
                    worst_r = worst_r.max((r[i][j] - want_r[i][j]).abs());
                }
            }
            eprintln!(
                "{source} {} {}: t = [{:.6}, {:.6}, {:.6}]",
                posture.name, names[k], t[0], t[1], t[2]
            );
        }
    }
    (worst_t, worst_r)
}

#[test]
fn own_v5_model_matches_reference_postures_within_1e_4() {
    let (t, r) = worst_deviation(bundled::NAO_V5_URDF, "nao-v5.urdf");
    eprintln!("nao-v5: worst translation deviation {t:.2e} m, rotation entry {r:.2e}");
    assert!(t < 1e-4, "translation off by {t}");
    assert!(r < 1e-4, "rotation entry off by {r}");
}

#[test]
fn own_v6_model_matches_reference_postures_within_1e_4() {
    let (t, r) = worst_deviation(bundled::NAO_V6_URDF, "nao-v6.urdf");
    eprintln!("nao-v6: worst translation deviation {t:.2e} m, rotation entry {r:.2e}");
    assert!(t < 1e-4, "translation off by {t}");
    assert!(r < 1e-4, "rotation entry off by {r}");
}

/// Runs only when `NAOFORCE_REFERENCE_URDF` names a file (e.g. the ROS
/// `nao_description` naoV50 model); otherwise it reports that it was skipped.
#[test]
fn reference_urdf_matches_reference_postures_within_1e_6() {
    let Some(path) = std::env::var_os("NAOFORCE_REFERENCE_URDF") else {
        eprintln!("NAOFORCE_REFERENCE_URDF not set: reference-URDF check skipped");
        return;
    };
    let xml = std::fs::read_to_string(&path).expect("NAOFORCE_REFERENCE_URDF readable");
    let source = std::path::Path::new(&path).display().to_string();
    let (t, r) = worst_deviation(&xml, &source);
    eprintln!("{source}: worst translation deviation {t:.2e} m, rotation entry {r:.2e}");
    assert!(t <= 1e-6, "translation off by {t}");
    assert!(r <= 1e-6, "rotation entry off by {r}");
}
