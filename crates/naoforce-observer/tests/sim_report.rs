//! Reports (not checks; the checks are in sim_targets.rs): the results table on the simulated
//! sessions and the noise/settling sweep. Run:
//! `cargo test --release -p naoforce-observer --test sim_report -- --ignored --nocapture`.
mod common;
use common::*;
use naoforce_observer::ObserverConfig;
use naoforce_observer::config::EstimatorKind;

#[test]
#[ignore]
fn print_results_table() {
    let kalman = ObserverConfig {
        estimator: EstimatorKind::Kalman,
        ..ObserverConfig::default()
    };
    let variants = [
        ("default", ObserverConfig::default()),
        ("kalman", kalman),
        ("paper", ObserverConfig::paper()),
    ];
    let sessions = [
        ("stand_pull_back_2N_60hz", 0),
        ("stand_pull_back_2N_100hz", 0),
        ("stand_pull_lat_2N_60hz", 1),
        ("sway_1Hz_60hz", 1),
    ];
    println!("{TABLE_HEADER}");
    for (name, cfg) in &variants {
        for (sname, axis) in sessions {
            let s = session(sname);
            let est = run(cfg, &s);
            maybe_dump(name, &s, &est);
            for a in 0..2 {
                let sc = score(&s, &est, a);
                if a == axis || sname.starts_with("sway") {
                    println!("{}", table_row(name, &s, a, &sc));
                }
            }
        }
    }
}

/// Noise / settling trade-off of both estimators (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn sweep_noise_vs_settling() {
    let back = session("stand_pull_back_2N_60hz");
    let sway = session("sway_1Hz_60hz");
    let sd = |est: &[naoforce_observer::Estimate]| {
        let v: Vec<f64> = est
            .iter()
            .filter(|e| e.time_s > 2.0)
            .map(|e| e.force_raw_x_n)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    // Time after the step until the raw estimate first reaches 80 % of it.
    let rise = |est: &[naoforce_observer::Estimate]| {
        est.iter()
            .find(|e| e.time_s >= 1.0 && e.force_raw_x_n < -1.6)
            .map(|e| e.time_s - 1.0)
            .unwrap_or(f64::NAN)
    };
    println!("| estimator | parameter | noise sd N | first 80 % s | sway y |F|>0.5 % |");
    for fc in [1.0, 1.5, 2.0, 3.0, 4.0] {
        // Plain first-order low-pass (two-speed behaviour off).
        let mut c = ObserverConfig::default();
        c.gait.standing_cutoff_hz = fc;
        c.gait.standing_steady_cutoff_hz = fc;
        let e = run(&c, &back);
        let s = score(&sway, &run(&c, &sway), 1);
        println!(
            "| low_pass | {fc} Hz | {:.3} | {:.3} | {:.1} |",
            sd(&e),
            rise(&e),
            s.above_half_pct
        );
    }
    for fc in [2.0, 4.0] {
        // Two-speed low-pass (the default): fc after a change, 0.5 Hz while steady.
        let mut c = ObserverConfig::default();
        c.gait.standing_cutoff_hz = fc;
        let e = run(&c, &back);
        let s = score(&sway, &run(&c, &sway), 1);
        println!(
            "| two-speed low_pass | {fc} Hz / 0.5 Hz steady | {:.3} | {:.3} | {:.1} |",
            sd(&e),
            rise(&e),
            s.above_half_pct
        );
    }
    for q in [0.5, 1.0, 2.0, 4.0] {
        {
            let mut c = ObserverConfig {
                estimator: EstimatorKind::Kalman,
                ..ObserverConfig::default()
            };
            c.kalman.force_process_noise_n_sqrt_s = q;
            let e = run(&c, &back);
            let s = score(&sway, &run(&c, &sway), 1);
            println!(
                "| kalman | q={q} N/√s | {:.3} | {:.3} | {:.1} |",
                sd(&e),
                rise(&e),
                s.above_half_pct
            );
        }
    }
}
