//! What one tick publishes: the estimate with its intermediates, as one record shared by every
//! sink (NDJSON line, CSV row, ALMemory batch).

use super::health::HealthSnapshot;
use serde_json::{Map, Number, Value as Json};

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

    /// The NDJSON line (without the newline):
    /// `{"tick":…,"time_s":…,"robot_time":…,"force_x_n":…,"force_y_n":…,"force_n":…,
    ///   "support":…,"walking":…,"rtt_ms":…,"estimate":{<csv column>: <cell>, …},"health":{…}}`.
    /// Cells that parse as numbers become JSON numbers (non-finite ones `null`), `true`/`false`
    /// booleans, an empty cell `null`, anything else a string.
    pub fn to_json_line(&self, columns: &[String], health: Option<&HealthSnapshot>) -> String {
        let mut m = Map::new();
        m.insert("tick".into(), Json::from(self.tick));
        m.insert("time_s".into(), num(self.time_s));
        m.insert("robot_time".into(), Json::Bool(self.robot_time));
        m.insert("force_x_n".into(), num(self.out.force_x_n));
        m.insert("force_y_n".into(), num(self.out.force_y_n));
        m.insert("force_n".into(), num(self.force_n()));
        m.insert("support".into(), Json::String(self.out.support.clone()));
        m.insert("walking".into(), Json::Bool(self.out.walking));
        m.insert("rtt_ms".into(), num(self.rtt_ms));
        let mut est = Map::new();
        for (col, cell) in columns.iter().zip(self.out.csv_row.split(',')) {
            est.insert(col.clone(), cell_json(cell));
        }
        m.insert("estimate".into(), Json::Object(est));
        if let Some(h) = health {
            m.insert(
                "health".into(),
                serde_json::to_value(h).unwrap_or(Json::Null),
            );
        }
        Json::Object(m).to_string()
    }
}

fn num(x: f64) -> Json {
    Number::from_f64(x).map_or(Json::Null, Json::Number)
}

fn cell_json(cell: &str) -> Json {
    let c = cell.trim();
    if c.is_empty() {
        return Json::Null;
    }
    match c {
        "true" => return Json::Bool(true),
        "false" => return Json::Bool(false),
        _ => {}
    }
    if let Ok(i) = c.parse::<i64>() {
        return Json::from(i);
    }
    match c.parse::<f64>() {
        Ok(x) => num(x),
        Err(_) => Json::String(c.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
