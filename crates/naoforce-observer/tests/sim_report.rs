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

/// Writes docs/observer-step-comparison.svg: estimates of the estimators on the 60 Hz backward
/// pull and the sway session (run with `--ignored`).
#[test]
#[ignore]
fn write_comparison_figure() {
    let back = session("stand_pull_back_2N_60hz");
    let sway = session("sway_1Hz_60hz");
    let mut plain = ObserverConfig::default();
    plain.gait.standing_steady_cutoff_hz = plain.gait.standing_cutoff_hz;
    let kalman = ObserverConfig {
        estimator: EstimatorKind::Kalman,
        ..ObserverConfig::default()
    };
    let variants: [(&str, &str, ObserverConfig); 4] = [
        ("paper (literal)", "#d62728", ObserverConfig::paper()),
        ("plain 4 Hz low-pass", "#ff7f0e", plain),
        ("Kalman (LIPM + force)", "#2ca02c", kalman),
        ("default (two-speed)", "#1f77b4", ObserverConfig::default()),
    ];
    let (w, h) = (900.0, 620.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    // Two panels: (session, axis, title, y range).
    let panels = [
        (
            &back,
            0usize,
            "stand_pull_back_2N_60hz: force_x_n (truth −2 N from 1 s)",
            -3.0,
            2.0,
            40.0,
        ),
        (
            &sway,
            1usize,
            "sway_1Hz_60hz: force_y_n (no force; deadband ±0.5 N)",
            -2.5,
            2.5,
            340.0,
        ),
    ];
    for (s, axis, title, y0, y1, top) in panels {
        let (left, pw, ph) = (60.0, 620.0, 230.0);
        let t_end = s.sensors.rows.last().map(|r| r[0]).unwrap_or(1.0);
        let px = |t: f64| left + pw * t / t_end;
        let py = |v: f64| top + ph * (y1 - v.clamp(y0, y1)) / (y1 - y0);
        svg += &format!(
            "<rect x=\"{left}\" y=\"{top}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"#888\"/>\n<text x=\"{left}\" y=\"{}\">{title}</text>\n",
            top - 8.0
        );
        let mut v = y0.ceil();
        while v <= y1 {
            let y = py(v);
            svg += &format!(
                "<line x1=\"{left}\" x2=\"{}\" y1=\"{y}\" y2=\"{y}\" stroke=\"#eee\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{v:.0} N</text>\n",
                left + pw,
                left - 4.0,
                y + 4.0
            );
            v += 1.0;
        }
        let mut t = 0.0;
        while t <= t_end + 1e-9 {
            svg += &format!(
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{t:.0} s</text>\n",
                px(t),
                top + ph + 14.0
            );
            t += 1.0;
        }
        let truth_t = s.truth.col("time_s");
        let truth_f = s.truth.col(if axis == 0 { "fext_x_N" } else { "fext_y_N" });
        let pts: Vec<String> = truth_t
            .iter()
            .zip(&truth_f)
            .map(|(t, f)| format!("{:.1},{:.1}", px(*t), py(*f)))
            .collect();
        svg += &format!(
            "<polyline fill=\"none\" stroke=\"black\" stroke-width=\"2\" stroke-dasharray=\"5,3\" points=\"{}\"/>\n",
            pts.join(" ")
        );
        for (_, color, cfg) in &variants {
            let est = run(cfg, s);
            let pts: Vec<String> = est
                .iter()
                .map(|e| {
                    let f = if axis == 0 { e.force_x_n } else { e.force_y_n };
                    format!("{:.1},{:.1}", px(e.time_s), py(f))
                })
                .collect();
            svg += &format!(
                "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"1.3\" points=\"{}\"/>\n",
                pts.join(" ")
            );
        }
    }
    // Legend.
    let mut y = 60.0;
    svg += "<text x=\"700\" y=\"45\">legend</text>\n<line x1=\"700\" x2=\"730\" y1=\"60\" y2=\"60\" stroke=\"black\" stroke-width=\"2\" stroke-dasharray=\"5,3\"/><text x=\"736\" y=\"64\">truth</text>\n";
    for (name, color, _) in &variants {
        y += 18.0;
        svg += &format!(
            "<line x1=\"700\" x2=\"730\" y1=\"{y}\" y2=\"{y}\" stroke=\"{color}\" stroke-width=\"2\"/><text x=\"736\" y=\"{}\">{name}</text>\n",
            y + 4.0
        );
    }
    svg += "</svg>\n";
    let out = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs/observer-step-comparison.svg");
    std::fs::write(&out, svg).expect("write figure");
}
