//! One `Observer::step` (kinematics included) on a real sample stream: the 60 Hz backward-pull
//! simulation session, replayed cyclically. Target: ≥ 500 000 steps/s.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use naoforce_kinematics::{RobotModel, bundled};
use naoforce_observer::config::EstimatorKind;
use naoforce_observer::keys::InputLayout;
use naoforce_observer::{Observer, ObserverConfig, Sample};

fn samples(model: &RobotModel, session: &str) -> Vec<Sample> {
    let path = format!(
        "{}/../../tests/data/sim/{session}.csv",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_owned)
        .collect();
    let layout = InputLayout::new(model);
    let Ok(map) = layout.column_map(&header) else {
        return Vec::new();
    };
    let mut joints = model.zero_angles();
    lines
        .filter_map(|l| {
            let row: Vec<f64> = l
                .split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect();
            let values: Vec<Option<f64>> = map
                .iter()
                .map(|m| m.and_then(|c| row.get(c).copied()))
                .collect();
            layout.sample(*row.first()?, &values, &mut joints).ok()
        })
        .collect()
}

fn bench_step(c: &mut Criterion) {
    let Ok(model) = RobotModel::from_urdf_str(bundled::NAO_V5_URDF, "nao-v5.urdf") else {
        return;
    };
    let mut group = c.benchmark_group("observer");
    group.throughput(Throughput::Elements(1));
    // The kinematics alone, for reference (part of every step).
    let data = samples(&model, "sway_1Hz_60hz");
    assert!(!data.is_empty(), "bench data missing");
    let joints = data[0].joints.clone();
    group.bench_function("kinematics_solve", |b| {
        b.iter(|| black_box(model.solve(black_box(&joints))))
    });
    // Sway: the joints change every sample, so every step solves the kinematics.
    // Standing: quantised encoders often repeat and the observer reuses the last solution.
    for (name, session, estimator) in [
        (
            "step_low_pass_sway",
            "sway_1Hz_60hz",
            EstimatorKind::LowPass,
        ),
        ("step_kalman_sway", "sway_1Hz_60hz", EstimatorKind::Kalman),
        (
            "step_low_pass_standing",
            "stand_pull_back_2N_60hz",
            EstimatorKind::LowPass,
        ),
    ] {
        let data = samples(&model, session);
        assert!(!data.is_empty(), "bench data missing");
        let cfg = ObserverConfig {
            estimator,
            ..ObserverConfig::default()
        };
        let Ok(mut obs) = Observer::new(&cfg, model.clone()) else {
            return;
        };
        let mut i = 0usize;
        let mut t_offset = 0.0;
        let period = data.len() as f64 / 60.0;
        let mut sample = data[0].clone();
        group.bench_function(name, |b| {
            b.iter(|| {
                let src = &data[i];
                sample.time_s = src.time_s + t_offset;
                sample.fsr_kg = src.fsr_kg;
                sample.accelerometer = src.accelerometer;
                sample.gyroscope = src.gyroscope;
                sample.angle_rad = src.angle_rad;
                sample
                    .joints
                    .as_mut_slice()
                    .copy_from_slice(src.joints.as_slice());
                i += 1;
                if i == data.len() {
                    i = 0;
                    t_offset += period;
                }
                black_box(obs.step(black_box(&sample)))
            })
        });
    }
    group.finish();

    // The machine is shared: also print the fastest of many short batches (the cost of a step
    // when the bench had a core to itself).
    for (name, session, estimator) in [
        (
            "step_low_pass_sway",
            "sway_1Hz_60hz",
            EstimatorKind::LowPass,
        ),
        ("step_kalman_sway", "sway_1Hz_60hz", EstimatorKind::Kalman),
        (
            "step_low_pass_standing",
            "stand_pull_back_2N_60hz",
            EstimatorKind::LowPass,
        ),
    ] {
        let data = samples(&model, session);
        let cfg = ObserverConfig {
            estimator,
            ..ObserverConfig::default()
        };
        let Ok(mut obs) = Observer::new(&cfg, model.clone()) else {
            return;
        };
        let mut best = f64::INFINITY;
        let batch = 200usize;
        let mut t_offset = 0.0;
        let period = data.len() as f64 / 60.0;
        let mut sample = data[0].clone();
        let mut i = 0usize;
        for _ in 0..2000 {
            let start = std::time::Instant::now();
            for _ in 0..batch {
                let src = &data[i];
                sample.time_s = src.time_s + t_offset;
                sample.fsr_kg = src.fsr_kg;
                sample.accelerometer = src.accelerometer;
                sample.gyroscope = src.gyroscope;
                sample.angle_rad = src.angle_rad;
                sample
                    .joints
                    .as_mut_slice()
                    .copy_from_slice(src.joints.as_slice());
                i += 1;
                if i == data.len() {
                    i = 0;
                    t_offset += period;
                }
                black_box(obs.step(black_box(&sample)));
            }
            best = best.min(start.elapsed().as_secs_f64() / batch as f64);
        }
        println!(
            "observer/{name}: fastest batch of {batch} steps: {:.3} µs/step = {:.0} k steps/s",
            best * 1e6,
            1e-3 / best
        );
    }
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
