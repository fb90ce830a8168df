//! One observer tick: both leg chains (torso ↔ l_sole, torso ↔ r_sole) and the
//! whole-body CoM in the torso and both sole frames. Target: < 2 µs.
//!
//! `cargo bench -p naoforce-kinematics`

use criterion::{Criterion, black_box, criterion_group};
use naoforce_kinematics::{RobotModel, bundled};

fn posture(model: &RobotModel) -> naoforce_kinematics::JointAngles {
    // A bent-knee stance with the arms down and every joint non-zero.
    let mut angles = model.zero_angles();
    for (i, name) in model.joint_names().iter().enumerate() {
        let rad = match name.as_str() {
            "LHipPitch" | "RHipPitch" => -0.4,
            "LKneePitch" | "RKneePitch" => 0.8,
            "LAnklePitch" | "RAnklePitch" => -0.4,
            "LShoulderPitch" | "RShoulderPitch" => 1.4,
            _ => 0.05 * (i as f64 + 1.0).sin(),
        };
        angles.set(i, rad);
    }
    angles
}

fn bench_solve(c: &mut Criterion) {
    for (name, xml) in [
        ("nao-v5", bundled::NAO_V5_URDF),
        ("nao-v6", bundled::NAO_V6_URDF),
    ] {
        let Ok(model) = RobotModel::from_urdf_str(xml, name) else {
            eprintln!("{name}: model failed to load");
            continue;
        };
        let angles = posture(&model);
        c.bench_function(&format!("solve/{name} (both legs + whole-body CoM)"), |b| {
            b.iter(|| model.solve(black_box(&angles)))
        });
    }
    // A user's URDF, e.g. the ROS nao_description model (97 links), when given.
    if let Some(model) = std::env::var_os("NAOFORCE_REFERENCE_URDF")
        .and_then(|path| RobotModel::from_urdf_file(path).ok())
    {
        let angles = posture(&model);
        c.bench_function("solve/NAOFORCE_REFERENCE_URDF", |b| {
            b.iter(|| model.solve(black_box(&angles)))
        });
    }
}

/// The machine is shared (2 cores, parallel builds), so criterion's estimate includes time
/// the bench spent preempted. The fastest of many short batches is the cost of one tick
/// when the bench had a core to itself; printed next to criterion's figures.
fn min_of_batches() {
    const BATCHES: usize = 2_000;
    const PER_BATCH: u32 = 200;
    let mut models: Vec<(String, RobotModel)> = [
        ("nao-v5", bundled::NAO_V5_URDF),
        ("nao-v6", bundled::NAO_V6_URDF),
    ]
    .into_iter()
    .filter_map(|(name, xml)| Some((name.to_owned(), RobotModel::from_urdf_str(xml, name).ok()?)))
    .collect();
    if let Some(model) = std::env::var_os("NAOFORCE_REFERENCE_URDF")
        .and_then(|path| RobotModel::from_urdf_file(path).ok())
    {
        models.push(("NAOFORCE_REFERENCE_URDF".to_owned(), model));
    }
    for (name, model) in &models {
        let angles = posture(model);
        let mut best = std::time::Duration::MAX;
        for _ in 0..BATCHES {
            let start = std::time::Instant::now();
            for _ in 0..PER_BATCH {
                black_box(model.solve(black_box(&angles)));
            }
            best = best.min(start.elapsed());
        }
        println!(
            "solve/{name}: fastest of {BATCHES} batches of {PER_BATCH}: {:.3} µs per tick",
            best.as_secs_f64() * 1e6 / f64::from(PER_BATCH)
        );
    }
}

criterion_group!(benches, bench_solve);

fn main() {
    benches();
    min_of_batches();
    Criterion::default().configure_from_args().final_summary();
}
