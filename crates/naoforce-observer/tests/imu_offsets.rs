//! Per-unit IMU calibration (`observer.imu.accelerometer_offset_m_s2`, `angle_offset_rad`):
//! a robot whose accelerometer and AngleX/AngleY read with a known bias, once the bias is
//! configured, gives the estimate of an unbiased robot.

mod common;

use common::{Session, run, session};
use naoforce_observer::ObserverConfig;

const ACC_BIAS: [f64; 3] = [0.35, -0.25, 0.4];
const ANGLE_BIAS: [f64; 2] = [0.03, -0.04];

fn biased(s: &Session) -> Session {
    let acc = ["X", "Y", "Z"]
        .map(|a| format!("Device/SubDeviceList/InertialSensor/Accelerometer{a}/Sensor/Value"));
    let ang =
        ["X", "Y"].map(|a| format!("Device/SubDeviceList/InertialSensor/Angle{a}/Sensor/Value"));
    let col = |name: &str| {
        s.sensors
            .header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let acc_cols: Vec<usize> = acc.iter().map(|n| col(n)).collect();
    let ang_cols: Vec<usize> = ang.iter().map(|n| col(n)).collect();
    let mut rows = s.sensors.rows.clone();
    for r in &mut rows {
        for (c, b) in acc_cols.iter().zip(ACC_BIAS) {
            r[*c] += b;
        }
        for (c, b) in ang_cols.iter().zip(ANGLE_BIAS) {
            r[*c] += b;
        }
    }
    Session {
        name: format!("{} (biased IMU)", s.name),
        sensors: common::Csv {
            header: s.sensors.header.clone(),
            rows,
        },
        truth: common::Csv {
            header: s.truth.header.clone(),
            rows: s.truth.rows.clone(),
        },
    }
}

fn max_force_diff(a: &[naoforce_observer::Estimate], b: &[naoforce_observer::Estimate]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            (x.force_x_n - y.force_x_n)
                .abs()
                .max((x.force_y_n - y.force_y_n).abs())
        })
        .fold(0.0, f64::max)
}

#[test]
fn configured_imu_offsets_cancel_a_known_bias() {
    let s = session("stand_pull_back_2N_60hz");
    let b = biased(&s);
    // The whole-body default, and the paper variant (no tare to hide the bias).
    for base in [ObserverConfig::default(), ObserverConfig::paper()] {
        let reference = run(&base, &s);

        let uncalibrated = run(&base, &b);
        let mut calibrated_cfg = base.clone();
        calibrated_cfg.imu.accelerometer_offset_m_s2 = ACC_BIAS;
        calibrated_cfg.imu.angle_offset_rad = ANGLE_BIAS;
        let calibrated = run(&calibrated_cfg, &b);

        let off = max_force_diff(&reference, &uncalibrated);
        let on = max_force_diff(&reference, &calibrated);
        assert!(
            off > 0.05,
            "the injected bias should change the estimate (max diff {off} N)"
        );
        assert!(
            on < 1e-6,
            "configured offsets should cancel the bias (max diff {on} N)"
        );
    }
}

#[test]
fn non_finite_offsets_are_rejected() {
    let model = common::v5_model();
    let mut cfg = ObserverConfig::default();
    cfg.imu.angle_offset_rad = [f64::NAN, 0.0];
    assert!(naoforce_observer::Observer::new(&cfg, model).is_err());
}
