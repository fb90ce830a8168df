//! `naoforce kinematics`: what naoforce believes about the robot's geometry for one
//! posture — the pose of each sole in the torso frame, the whole-body CoM in the torso
//! and sole frames, and the total mass.

use anyhow::{Context, bail};
use naoforce_kinematics::{BodyKinematics, ModelOptions, Pose, RobotModel, bundled};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// URDF file to load, or a bundled model name (`nao-v5`, `nao-v6`). Default: the
    /// bundled NAO V5 model.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// A joint angle, radians (repeatable), e.g. `--joint LKneePitch=0.5`. Joints not
    /// given are 0.
    #[arg(long = "joint", value_name = "NAME=RAD")]
    pub joints: Vec<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Link whose frame the results are expressed in.
    #[arg(long, value_name = "LINK", default_value = "torso")]
    pub root_link: String,
    /// Link at the end of the left chain.
    #[arg(long, value_name = "LINK", default_value = "l_sole")]
    pub left_sole_link: String,
    /// Link at the end of the right chain.
    #[arg(long, value_name = "LINK", default_value = "r_sole")]
    pub right_sole_link: String,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let options = ModelOptions {
        root_link: args.root_link.clone(),
        left_tip_link: args.left_sole_link.clone(),
        right_tip_link: args.right_sole_link.clone(),
    };
    let model = load_model(args.urdf.as_deref(), &options)?;
    let mut angles = model.zero_angles();
    for spec in &args.joints {
        let (name, rad) = parse_joint(spec)?;
        match model.joint_index(name) {
            Some(index) => angles.set(index, rad),
            None => match model.mimic_of(name) {
                Some(master) => bail!(
                    "joint \"{name}\" follows \"{master}\" (mimic) in {}; set {master} instead",
                    model.source_name()
                ),
                None => bail!(
                    "unknown joint \"{name}\" in --joint {spec}; the joints of {} are: {}",
                    model.source_name(),
                    model.joint_names().join(", ")
                ),
            },
        }
    }
    let body = model.solve(&angles);
    if args.json {
        let out = to_json(&model, &body);
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", table(&model, &body));
    }
    Ok(ExitCode::SUCCESS)
}

fn load_model(urdf: Option<&Path>, options: &ModelOptions) -> anyhow::Result<RobotModel> {
    match urdf {
        None => RobotModel::from_urdf_str_with(bundled::NAO_V5_URDF, "bundled nao-v5", options)
            .context("failed to load the bundled NAO V5 model"),
        Some(path) => {
            let bundled_xml = (!path.exists())
                .then(|| path.to_str().and_then(bundled::by_name))
                .flatten();
            if let Some(xml) = bundled_xml {
                let name = format!("bundled {}", path.display());
                return RobotModel::from_urdf_str_with(xml, &name, options)
                    .with_context(|| format!("failed to load the {name} model"));
            }
            // The error names the file already.
            Ok(RobotModel::from_urdf_file_with(path, options)?)
        }
    }
}

/// `NAME=RAD` → (name, radians).
fn parse_joint(spec: &str) -> anyhow::Result<(&str, f64)> {
    let Some((name, value)) = spec.split_once('=') else {
        bail!("invalid --joint \"{spec}\": expected NAME=RAD, e.g. LKneePitch=0.5");
    };
    let name = name.trim();
    if name.is_empty() {
        bail!("invalid --joint \"{spec}\": empty joint name (expected NAME=RAD)");
    }
    let rad: f64 = value.trim().parse().map_err(|_| {
        anyhow::anyhow!("invalid --joint \"{spec}\": \"{value}\" is not a number of radians")
    })?;
    if !rad.is_finite() {
        bail!("invalid --joint \"{spec}\": the angle must be finite");
    }
    Ok((name, rad))
}

fn pose_json<A, B>(pose: &Pose<A, B>) -> serde_json::Value {
    let t = pose.translation_m();
    serde_json::json!({
        "translation_m": [t.x, t.y, t.z],
        "rotation": pose.rotation_rows(),
    })
}

fn to_json(model: &RobotModel, body: &BodyKinematics) -> serde_json::Value {
    serde_json::json!({
        "total_mass_kg": model.total_mass_kg(),
        "com_in_torso_m": body.com_in_torso.to_array(),
        "left_sole_in_torso": pose_json(&body.left_sole_in_torso),
        "right_sole_in_torso": pose_json(&body.right_sole_in_torso),
        "com_in_left_sole_m": body.com_in_left_sole.to_array(),
        "com_in_right_sole_m": body.com_in_right_sole.to_array(),
    })
}

fn table(model: &RobotModel, body: &BodyKinematics) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "model {} ({}): {} joints, total mass {:.5} kg",
        model.source_name(),
        model.robot_name(),
        model.joint_names().len(),
        model.total_mass_kg()
    );
    let _ = writeln!(
        s,
        "{:<22}{:>10}{:>10}{:>10}{:>10}{:>10}{:>10}",
        "", "x (m)", "y (m)", "z (m)", "roll", "pitch", "yaw (rad)"
    );
    // Values that print as zero are zero: the table never shows "-0.00000".
    let clean = |v: f64| if v.abs() < 5e-6 { 0.0 } else { v };
    let mut pose_row = |label: &str, t: [f64; 3], rpy: [f64; 3]| {
        let (t, rpy) = (t.map(clean), rpy.map(clean));
        let _ = writeln!(
            s,
            "{label:<22}{:>10.5}{:>10.5}{:>10.5}{:>10.5}{:>10.5}{:>10.5}",
            t[0], t[1], t[2], rpy[0], rpy[1], rpy[2]
        );
    };
    let l = &body.left_sole_in_torso;
    let r = &body.right_sole_in_torso;
    let lt = l.translation_m();
    let rt = r.translation_m();
    pose_row("left sole in torso", [lt.x, lt.y, lt.z], l.rpy());
    pose_row("right sole in torso", [rt.x, rt.y, rt.z], r.rpy());
    let mut point_row = |label: &str, p: [f64; 3]| {
        let p = p.map(clean);
        let _ = writeln!(s, "{label:<22}{:>10.5}{:>10.5}{:>10.5}", p[0], p[1], p[2]);
    };
    point_row("CoM in torso", body.com_in_torso.to_array());
    point_row("CoM in left sole", body.com_in_left_sole.to_array());
    point_row("CoM in right sole", body.com_in_right_sole.to_array());
    s
}

#[cfg(test)]
mod tests {
    use super::parse_joint;

    #[test]
    fn joint_syntax() {
        assert_eq!(
            parse_joint("LKneePitch=0.5").ok(),
            Some(("LKneePitch", 0.5))
        );
        assert_eq!(
            parse_joint(" HeadYaw = -1e-1").ok(),
            Some(("HeadYaw", -0.1))
        );
        assert!(parse_joint("LKneePitch").is_err());
        assert!(parse_joint("=0.5").is_err());
        assert!(parse_joint("LKneePitch=abc").is_err());
        assert!(parse_joint("LKneePitch=inf").is_err());
    }
}
