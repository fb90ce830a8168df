//! Prints the results table on the simulated sessions (run with `--nocapture`).
mod common;
use common::*;
use naoforce_observer::ObserverConfig;
use naoforce_observer::config::EstimatorKind;

#[test]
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
