//! Issue-4 targets on the simulated sessions in tests/data/sim/ (independent MuJoCo physics,
//! NAO V5, noisy sensors, per-robot calibration errors). These assert measured numbers; they
//! fail if the estimator regresses.
mod common;
use common::*;
use naoforce_observer::ObserverConfig;

/// Standing step sessions: (name, axis of the force).
const STEPS: [(&str, usize); 3] = [
    ("stand_pull_back_2N_60hz", 0),
    ("stand_pull_back_2N_100hz", 0),
    ("stand_pull_lat_2N_60hz", 1),
];

#[test]
fn standing_step_meets_targets() {
    let cfg = ObserverConfig::default();
    for (name, axis) in STEPS {
        let s = session(name);
        let est = run(&cfg, &s);
        let sc = score(&s, &est, axis);
        // Steady-state error within ±10 %.
        assert!(
            sc.steady_error_pct.abs() <= 10.0,
            "{name}: steady error {:.1} %",
            sc.steady_error_pct
        );
        // Inside ±20 % within 0.5 s of the step (and staying there).
        assert!(
            sc.settle20_s <= 0.5,
            "{name}: ±20 % after {} s",
            sc.settle20_s
        );
        // No |F| > 0.5 N before the force starts, on either axis.
        for a in 0..2 {
            let sa = score(&s, &est, a);
            let before = if a == axis {
                sa.false_before
            } else {
                // Off-axis: count up to the on-axis onset.
                est.iter()
                    .filter(|e| e.time_s < sc.onset_s)
                    .filter(|e| if a == 0 { e.force_x_n } else { e.force_y_n }.abs() > 0.5)
                    .count()
            };
            assert_eq!(before, 0, "{name}: false detections on axis {a}");
        }
        // Cross-talk: the other axis stays near zero while the force acts.
        let other = score(&s, &est, 1 - axis);
        assert!(
            other.steady_n.abs() < 0.2 * sc.truth_n.abs(),
            "{name}: cross-talk {:.2} N",
            other.steady_n
        );
    }
}

#[test]
fn sway_without_force_has_few_false_detections() {
    let s = session("sway_1Hz_60hz");
    let est = run(&ObserverConfig::default(), &s);
    for axis in 0..2 {
        let sc = score(&s, &est, axis);
        assert!(
            sc.above_half_pct < 5.0,
            "axis {axis}: |F| > 0.5 N on {:.1} % of samples",
            sc.above_half_pct
        );
    }
}

#[test]
fn paper_variant_shows_the_documented_bias_and_default_beats_it() {
    let paper = ObserverConfig::paper();
    let default = ObserverConfig::default();
    let s = session("stand_pull_back_2N_60hz");
    let p = score(&s, &run(&paper, &s), 0);
    let d = score(&s, &run(&default, &s), 0);
    // Literal paper: a large under-estimate of the 2 N pull and ≈ 1.4 N false force before it.
    assert!(
        p.steady_error_pct < -70.0,
        "paper steady error {:.1} %",
        p.steady_error_pct
    );
    assert!(
        p.max_before_n > 1.0,
        "paper false force before the pull {:.2} N",
        p.max_before_n
    );
    assert!(d.steady_error_pct.abs() < p.steady_error_pct.abs() / 5.0);
    assert!(d.false_before < p.false_before);
    // Sway: the paper variant reports a force most of the time, the default almost never.
    let sw = session("sway_1Hz_60hz");
    let ps = score(&sw, &run(&paper, &sw), 0);
    let ds = score(&sw, &run(&default, &sw), 0);
    assert!(ps.above_half_pct > 50.0 && ds.above_half_pct < ps.above_half_pct / 10.0);
}

#[test]
fn each_beyond_paper_switch_matters() {
    // Undo one improvement at a time on the backward pull: every one costs accuracy.
    let s = session("stand_pull_back_2N_60hz");
    let base = score(&s, &run(&ObserverConfig::default(), &s), 0);
    let mut torso_com = ObserverConfig::default();
    torso_com.model.com_source = naoforce_observer::config::ComSource::Torso;
    torso_com.tare.enabled = false;
    let t = score(&s, &run(&torso_com, &s), 0);
    assert!(
        t.false_before > base.false_before,
        "CoM = torso without tare"
    );
    let mut com_lever = ObserverConfig::default();
    com_lever.model.force_height_source = naoforce_observer::config::ForceHeightSource::Com;
    let l = score(&s, &run(&com_lever, &s), 0);
    // Lever = CoM height instead of the force's height over-estimates by h_torso/z_com ≈ 19 %.
    assert!(
        l.steady_error_pct > 12.0,
        "lever = CoM height: {:.1} %",
        l.steady_error_pct
    );
    let mut paper_mass = ObserverConfig::default();
    paper_mass.model.mass_source = naoforce_observer::config::MassSource::Value;
    paper_mass.model.mass_kg = 4.5;
    let m = score(&s, &run(&paper_mass, &s), 0);
    assert!(
        m.steady_error_pct < -10.0,
        "M = 4.5 kg: {:.1} %",
        m.steady_error_pct
    );
}
