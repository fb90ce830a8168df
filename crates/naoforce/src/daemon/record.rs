//! What one tick publishes: the estimate with its intermediates, as one record shared by every
//! sink (NDJSON line, CSV row, ALMemory batch).

use std::fmt::Write as _;

/// The observer's output for one tick, in the daemon's terms.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// Estimated external force, x forward (N).
    pub force_x_n: f64,
    /// Estimated external force, y to the robot's left (N).
    pub force_y_n: f64,
    /// Support state label (`"left"`, `"right"`, `"double"`, … as the observer names it).
    pub support: String,
    /// Walking (true) or standing (false) filter mode.
    pub walking: bool,
    /// The estimate's CSV row without newline, one cell per column of the pipeline's CSV
    /// header (the same columns as `naoforce estimate` writes).
    pub csv_row: String,
    /// The observer's quality bits (0 = nothing to report).
    pub flags: u32,
    /// Names of the quality bits that are set (`"tare_pending"`, `"fsr_saturated"`, …).
    pub quality: Vec<&'static str>,
}

/// One published tick.
#[derive(Clone, Debug)]
pub struct TickRecord {
    /// Index on the tick schedule.
    pub tick: u64,
    /// Sample time (s): robot time from `DCM/Time` when the robot has it, else the daemon's
    /// clock since start.
    pub time_s: f64,
    /// Whether `time_s` is robot time.
    pub robot_time: bool,
    /// Round trip of this tick's read (ms).
    pub rtt_ms: f64,
    pub out: StepOutput,
}

impl TickRecord {
    pub fn force_n(&self) -> f64 {
        self.out.force_x_n.hypot(self.out.force_y_n)
    }

    /// The NDJSON line (without the newline), fields in this order:
    /// `{"tick":…,"time_s":…,"robot_time":…,"force_x_n":…,"force_y_n":…,"force_n":…,
    ///   "support":…,"walking":…,"rtt_ms":…,"estimate":{<csv column>: <cell>, …},"health":{…}}`.
    /// `health_json` is the serialized [`HealthSnapshot`](super::health::HealthSnapshot)
    /// (serialized once per health window, not per line). Cells that parse as finite numbers
    /// become JSON numbers, `true`/`false` booleans, empty or non-finite cells `null`,
    /// anything else a string.
    pub fn to_json_line(&self, columns: &[String], health_json: Option<&str>) -> String {
        let mut out = String::with_capacity(1536);
        out.push_str("{\"tick\":");
        let _ = write!(out, "{}", self.tick);
        out.push_str(",\"time_s\":");
        push_num(&mut out, self.time_s);
        out.push_str(",\"robot_time\":");
        out.push_str(if self.robot_time { "true" } else { "false" });
        out.push_str(",\"force_x_n\":");
        push_num(&mut out, self.out.force_x_n);
        out.push_str(",\"force_y_n\":");
        push_num(&mut out, self.out.force_y_n);
        out.push_str(",\"force_n\":");
        push_num(&mut out, self.force_n());
        out.push_str(",\"support\":");
        push_str(&mut out, &self.out.support);
        out.push_str(",\"walking\":");
        out.push_str(if self.out.walking { "true" } else { "false" });
        out.push_str(",\"flags\":");
        let _ = write!(out, "{}", self.out.flags);
        out.push_str(",\"quality\":[");
        for (i, q) in self.out.quality.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            push_str(&mut out, q);
        }
        out.push(']');
        out.push_str(",\"rtt_ms\":");
        push_num(&mut out, self.rtt_ms);
        out.push_str(",\"estimate\":{");
        for (i, (col, cell)) in columns.iter().zip(self.out.csv_row.split(',')).enumerate() {
            if i > 0 {
                out.push(',');
            }
            push_str(&mut out, col);
            out.push(':');
            push_cell(&mut out, cell);
        }
        out.push('}');
        if let Some(h) = health_json {
            out.push_str(",\"health\":");
            out.push_str(h);
        }
        out.push('}');
        out
    }
}

fn push_num(out: &mut String, x: f64) {
    if x.is_finite() {
        // shortest representation that round-trips; always valid JSON for finite values
        let _ = write!(out, "{x}");
    } else {
        out.push_str("null");
    }
}

fn push_str(out: &mut String, s: &str) {
    match serde_json::to_string(s) {
        Ok(q) => out.push_str(&q),
        Err(_) => out.push_str("null"),
    }
}

fn push_cell(out: &mut String, cell: &str) {
    let c = cell.trim();
    match c {
        "" => out.push_str("null"),
        "true" | "false" => out.push_str(c),
        _ => match c.parse::<f64>() {
            Ok(x) if x.is_finite() => push_num(out, x),
            Ok(_) => out.push_str("null"),
            Err(_) => push_str(out, c),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value as Json;

    fn rec() -> TickRecord {
        TickRecord {
            tick: 7,
            time_s: 1.5,
            robot_time: false,
            rtt_ms: 0.25,
            out: StepOutput {
                force_x_n: -3.0,
                force_y_n: 4.0,
                support: "double".into(),
                walking: false,
                csv_row: "1.5,-3,,NaN,left,true".into(),
                flags: 6,
                quality: vec!["fsr_saturated", "held"],
            },
        }
    }

    #[test]
    fn json_line_carries_force_cells_and_types() {
        let cols: Vec<String> = [
            "time_s",
            "force_x_n",
            "cop_x_m",
            "zmp_x_m",
            "support",
            "saturated",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let line = rec().to_json_line(&cols, None);
        assert!(!line.contains('\n'));
        let v: Json = serde_json::from_str(&line).unwrap();
        assert_eq!(v["tick"], 7);
        assert_eq!(v["force_x_n"], -3.0);
        assert_eq!(v["force_n"], 5.0);
        assert_eq!(v["support"], "double");
        assert_eq!(v["walking"], false);
        assert_eq!(v["flags"], 6);
        assert_eq!(v["quality"], serde_json::json!(["fsr_saturated", "held"]));
        assert_eq!(v["estimate"]["time_s"], 1.5);
        assert_eq!(v["estimate"]["force_x_n"], -3);
        assert!(v["estimate"]["cop_x_m"].is_null());
        assert!(v["estimate"]["zmp_x_m"].is_null());
        assert_eq!(v["estimate"]["support"], "left");
        assert_eq!(v["estimate"]["saturated"], true);
        assert!(v.get("health").is_none());
    }

    #[test]
    fn non_finite_force_is_null_not_invalid_json() {
        let mut r = rec();
        r.out.force_x_n = f64::NAN;
        let v: Json = serde_json::from_str(&r.to_json_line(&[], None)).unwrap();
        assert!(v["force_x_n"].is_null());
    }

    #[test]
    fn fields_come_in_a_stable_order_and_health_is_spliced_in() {
        let line = rec().to_json_line(&["time_s".to_string()], Some(r#"{"ticks":3}"#));
        let order = [
            "\"tick\"",
            "\"time_s\"",
            "\"force_x_n\"",
            "\"support\"",
            "\"estimate\"",
            "\"health\"",
        ];
        let pos: Vec<usize> = order.iter().map(|k| line.find(k).unwrap()).collect();
        assert!(pos.windows(2).all(|w| w[0] < w[1]), "{line}");
        let v: Json = serde_json::from_str(&line).unwrap();
        assert_eq!(v["health"]["ticks"], 3);
    }

    #[test]
    fn cells_that_are_not_json_numbers_are_converted() {
        let mut r = rec();
        r.out.csv_row = ".5,+1,inf,1e-7,a\"b".into();
        let cols: Vec<String> = ["a", "b", "c", "d", "e"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let v: Json = serde_json::from_str(&r.to_json_line(&cols, None)).unwrap();
        assert_eq!(v["estimate"]["a"], 0.5);
        assert_eq!(v["estimate"]["b"], 1.0);
        assert!(v["estimate"]["c"].is_null());
        assert_eq!(v["estimate"]["d"], 1e-7);
        assert_eq!(v["estimate"]["e"], "a\"b");
    }
}
