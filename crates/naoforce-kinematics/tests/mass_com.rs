//! Total mass and whole-body CoM against the published mass tables (nao-facts §3):
//! V5 5.305 kg, V6 ≈ 5.359 kg; V5 CoM in the torso frame (0.0212, 0, -0.0356) m in the
//! zero posture and (0.0122, 0, -0.0507) m in the P1 crouch with the arms down. The
//! published figures are rounded to 1 g and 0.1 mm, hence the tolerances.

use naoforce_kinematics::{RobotModel, bundled};

fn v5() -> RobotModel {
    RobotModel::from_urdf_str(bundled::NAO_V5_URDF, "nao-v5.urdf").expect("V5 loads")
}

fn v6() -> RobotModel {
    RobotModel::from_urdf_str(bundled::NAO_V6_URDF, "nao-v6.urdf").expect("V6 loads")
}

fn posture(model: &RobotModel, joints: &[(&str, f64)]) -> naoforce_kinematics::JointAngles {
    let mut angles = model.zero_angles();
    for &(name, rad) in joints {
        angles.set(model.joint_index(name).expect("joint exists"), rad);
    }
    angles
}

const P1_ARMS_DOWN: &[(&str, f64)] = &[
    ("LHipPitch", -0.4),
    ("LKneePitch", 0.8),
    ("LAnklePitch", -0.4),
    ("RHipPitch", -0.4),
    ("RKneePitch", 0.8),
    ("RAnklePitch", -0.4),
    ("LShoulderPitch", 1.4),
    ("RShoulderPitch", 1.4),
    ("LShoulderRoll", 0.2),
    ("RShoulderRoll", -0.2),
    ("LElbowYaw", -1.2),
    ("RElbowYaw", 1.2),
    ("LElbowRoll", -0.5),
    ("RElbowRoll", 0.5),
];

#[test]
fn total_mass_matches_published_tables() {
    assert!(
        (v5().total_mass_kg() - 5.305).abs() < 5e-4,
        "V5 {}",
        v5().total_mass_kg()
    );
    assert!(
        (v6().total_mass_kg() - 5.359).abs() < 5e-4,
        "V6 {}",
        v6().total_mass_kg()
    );
    // V6 differs from V5 by the head only: 0.65937 - 0.60533 kg.
    assert!((v6().total_mass_kg() - v5().total_mass_kg() - 0.05404).abs() < 1e-9);
    // Legs 2 × 1.20744 kg (nao-facts §3).
    let leg: f64 = v5()
        .link_masses_kg()
        .iter()
        .filter(|(name, _)| {
            [
                "LPelvis",
                "LHip",
                "LThigh",
                "LTibia",
                "LAnklePitch",
                "l_ankle",
            ]
            .contains(&name.as_str())
        })
        .map(|(_, m)| m)
        .sum();
    assert!((leg - 1.20744).abs() < 1e-9, "left leg {leg}");
}

#[test]
fn every_link_with_an_inertial_counts_arms_and_head_included() {
    let model = v5();
    let names: Vec<&str> = model
        .link_masses_kg()
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    for link in [
        "torso", "Neck", "Head", "LBicep", "r_wrist", "l_ankle", "RTibia",
    ] {
        assert!(names.contains(&link), "{link} missing from {names:?}");
    }
    assert_eq!(names.len(), 25);
}

#[test]
fn zero_posture_com_matches_published_value() {
    let model = v5();
    let body = model.solve(&model.zero_angles());
    let c = body.com_in_torso.coords_m();
    assert!((c.x - 0.0212).abs() < 5e-5, "x {}", c.x);
    assert!(c.y.abs() < 1e-12, "y {}", c.y);
    assert!((c.z + 0.0356).abs() < 5e-5, "z {}", c.z);
    // 0.2975 m above the soles (reference README): in the sole frames.
    assert!((body.com_in_left_sole.z() - 0.2975).abs() < 5e-5);
    assert!((body.com_in_right_sole.z() - 0.2975).abs() < 5e-5);
    assert!((body.com_in_left_sole.y() + 0.05).abs() < 1e-12);
    assert!((body.com_in_right_sole.y() - 0.05).abs() < 1e-12);
}

#[test]
fn crouch_arms_down_com_matches_published_value() {
    let model = v5();
    let body = model.solve(&posture(&model, P1_ARMS_DOWN));
    let c = body.com_in_torso.coords_m();
    assert!((c.x - 0.0122).abs() < 5e-5, "x {}", c.x);
    assert!(c.y.abs() < 1e-9, "y {}", c.y);
    assert!((c.z + 0.0507).abs() < 5e-5, "z {}", c.z);
    assert!((body.com_in_left_sole.z() - 0.2663).abs() < 5e-5);
}

#[test]
fn v6_head_moves_the_com_forward_and_up() {
    let (a, b) = (v5(), v6());
    let c5 = a.solve(&a.zero_angles()).com_in_torso.coords_m();
    let c6 = b.solve(&b.zero_angles()).com_in_torso.coords_m();
    // Expected shift from the head alone: Σ m c over both models.
    let m5 = a.total_mass_kg();
    let m6 = b.total_mass_kg();
    let head5 = nalgebra::Vector3::new(-0.00112, 0.0, 0.1265 + 0.05258) * 0.60533;
    let head6 = nalgebra::Vector3::new(0.00109, 0.00146, 0.1265 + 0.05719) * 0.65937;
    let want = (c5 * m5 - head5 + head6) / m6;
    assert!((c6 - want).norm() < 1e-12, "{c6:?} vs {want:?}");
    assert!(c6.x > c5.x && c6.z > c5.z);
}

#[test]
fn head_and_arms_move_the_com() {
    let model = v5();
    let c0 = model.solve(&model.zero_angles()).com_in_torso.coords_m();
    let arms_up = posture(
        &model,
        &[("LShoulderPitch", -1.5), ("RShoulderPitch", -1.5)],
    );
    let c1 = model.solve(&arms_up).com_in_torso.coords_m();
    assert!(
        c1.z > c0.z + 0.005,
        "arms up should raise the CoM: {c0:?} -> {c1:?}"
    );
    let head = posture(&model, &[("HeadPitch", 0.5)]);
    let c2 = model.solve(&head).com_in_torso.coords_m();
    assert!(
        c2.x > c0.x + 0.001,
        "head pitch down should move the CoM forward"
    );
}
