//! The `[sinks]` section of the configuration: where `naoforce run` publishes.
//!
//! ```toml
//! [sinks.almemory]          # write-back into the robot's ALMemory
//! enabled = true
//! prefix = "NaoForce"       # keys NaoForce/Force/X, NaoForce/Force/Y, ...
//! event = ""                # empty: "<prefix>/ForceDetected"
//! threshold_n = 2.0         # |F| at which the event is raised with 1.0
//! hysteresis_n = 0.5        # raised with 0.0 when |F| < threshold_n - hysteresis_n
//!
//! [sinks.ndjson]            # one JSON line per tick to every TCP subscriber
//! enabled = true
//! listen = "127.0.0.1:9560"
//! queue_lines = 256         # per-subscriber queue; a subscriber that lets it fill is dropped
//!
//! [sinks.csv]               # estimate CSV (same columns as `naoforce estimate`)
//! path = ""                 # empty: no CSV (`--csv FILE` overrides)
//!
//! [sinks.log]               # health summary in the log (tracing, level info)
//! interval_s = 5.0
//! ```

use super::writeback::WriteBackSettings;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SinksConfig {
    pub almemory: AlMemorySinkConfig,
    pub ndjson: NdjsonSinkConfig,
    pub csv: CsvSinkConfig,
    pub log: LogSinkConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlMemorySinkConfig {
    pub enabled: bool,
    pub prefix: String,
    pub event: String,
    pub threshold_n: f64,
    pub hysteresis_n: f64,
}

impl Default for AlMemorySinkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            prefix: "NaoForce".into(),
            event: String::new(),
            threshold_n: 2.0,
            hysteresis_n: 0.5,
        }
    }
}

impl AlMemorySinkConfig {
    pub fn settings(&self) -> WriteBackSettings {
        let prefix = self.prefix.trim_end_matches('/').to_string();
        let event = if self.event.is_empty() {
            format!("{prefix}/ForceDetected")
        } else {
            self.event.clone()
        };
        WriteBackSettings {
            prefix,
            event,
            threshold_n: self.threshold_n,
            hysteresis_n: self.hysteresis_n,
        }
    }

    /// Checks that cannot be expressed in the types.
    pub fn validate(&self) -> Result<(), String> {
        if self.enabled && self.prefix.trim_matches('/').is_empty() {
            return Err("sinks.almemory.prefix must not be empty".into());
        }
        if !(self.threshold_n.is_finite() && self.threshold_n > 0.0) {
            return Err(format!(
                "sinks.almemory.threshold_n must be a positive number of newtons, got {}",
                self.threshold_n
            ));
        }
        if !(self.hysteresis_n.is_finite()
            && self.hysteresis_n >= 0.0
            && self.hysteresis_n < self.threshold_n)
        {
            return Err(format!(
                "sinks.almemory.hysteresis_n must be in [0, threshold_n), got {}",
                self.hysteresis_n
            ));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NdjsonSinkConfig {
    pub enabled: bool,
    pub listen: String,
    pub queue_lines: usize,
}

impl Default for NdjsonSinkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            listen: "127.0.0.1:9560".into(),
            queue_lines: super::ndjson::DEFAULT_QUEUE,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CsvSinkConfig {
    pub path: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSinkConfig {
    pub interval_s: f64,
}

impl Default for LogSinkConfig {
    fn default() -> Self {
        Self { interval_s: 5.0 }
    }
}

impl SinksConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.almemory.validate()?;
        if self.ndjson.queue_lines == 0 {
            return Err("sinks.ndjson.queue_lines must be at least 1".into());
        }
        if !(self.log.interval_s.is_finite() && self.log.interval_s > 0.0) {
            return Err(format!(
                "sinks.log.interval_s must be positive, got {}",
                self.log.interval_s
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The binary's config loader parses TOML; these tests use the same serde derive via JSON.
    #[test]
    fn empty_section_gives_defaults() {
        let c: SinksConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c, SinksConfig::default());
        assert!(c.almemory.enabled);
        assert_eq!(c.almemory.settings().event, "NaoForce/ForceDetected");
        c.validate().unwrap();
    }

    #[test]
    fn partial_override_and_unknown_key() {
        let c: SinksConfig =
            serde_json::from_str(r#"{"almemory": {"prefix": "Lab/", "threshold_n": 3.0}}"#)
                .unwrap();
        assert_eq!(c.almemory.settings().prefix, "Lab");
        assert_eq!(c.almemory.settings().event, "Lab/ForceDetected");
        assert_eq!(c.almemory.hysteresis_n, 0.5);
        assert!(c.ndjson.enabled);
        let e =
            serde_json::from_str::<SinksConfig>(r#"{"ndjson": {"listen_addr": "x"}}"#).unwrap_err();
        assert!(e.to_string().contains("listen_addr"), "{e}");
        let e = serde_json::from_str::<SinksConfig>(r#"{"almemory": {"threshold_n": "2"}}"#)
            .unwrap_err();
        assert!(e.to_string().contains("invalid type"), "{e}");
    }

    #[test]
    fn validation_rejects_nonsense() {
        let mut c = SinksConfig::default();
        c.almemory.hysteresis_n = 5.0;
        assert!(c.validate().unwrap_err().contains("hysteresis_n"));
        let mut c = SinksConfig::default();
        c.almemory.threshold_n = -1.0;
        assert!(c.validate().unwrap_err().contains("threshold_n"));
        let mut c = SinksConfig::default();
        c.ndjson.queue_lines = 0;
        assert!(c.validate().is_err());
    }
}
