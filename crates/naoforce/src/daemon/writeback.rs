//! The ALMemory write-back sink: every tick one `insertListData` of the estimate under a
//! configurable prefix, and a `raiseEvent` when |F| crosses a threshold (with hysteresis), so
//! Choregraphe boxes and NAOqi scripts can read or react to the force.
//!
//! Keys written (prefix `NaoForce` by default):
//!
//! | key | type | meaning |
//! | --- | --- | --- |
//! | `<prefix>/Force/X` | float | estimated force, x forward (N) |
//! | `<prefix>/Force/Y` | float | estimated force, y to the robot's left (N) |
//! | `<prefix>/Force/Magnitude` | float | \|F\| (N) |
//! | `<prefix>/Support` | string | support state (`left`, `right`, `double`, …) |
//! | `<prefix>/Walking` | int | 1 walking, 0 standing |
//! | `<prefix>/Detected` | int | 1 while \|F\| is above the threshold (hysteresis state) |
//! | `<prefix>/Time` | float | sample time (s) of this estimate |
//! | `<prefix>/Tick` | int | tick index |
//! | `<prefix>/Flags` | int | the observer's quality bits (0: nothing to report) |
//!
//! Event: `<event>` (default `<prefix>/ForceDetected`) is raised with 1.0 when |F| rises to
//! `threshold_n` or above and with 0.0 when it falls below `threshold_n - hysteresis_n`.
//!
//! The network calls run in their own task: the loop hands each tick's batch over with a
//! non-blocking `try_send` (a batch that finds the queue full is skipped and counted; events
//! have their own queue and are not skipped while it has room), so a slow or failing robot
//! never slows the loop.

use super::health::SinkCounters;
use super::record::TickRecord;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

/// A value written into ALMemory (which stores 4-byte ints and floats and strings).
#[derive(Clone, Debug, PartialEq)]
pub enum MemValue {
    Float(f32),
    Int(i32),
    Str(String),
}

/// The ALMemory operations the write-back needs; implemented over the qi client, and by fakes
/// in tests.
pub trait MemoryPort: Clone + Send + Sync + 'static {
    fn insert_list_data(
        &self,
        pairs: &[(String, MemValue)],
    ) -> impl Future<Output = Result<(), String>> + Send;
    fn raise_event(
        &self,
        key: &str,
        value: &MemValue,
    ) -> impl Future<Output = Result<(), String>> + Send;
}

/// Settings of the write-back (from the `[sinks.almemory]` config section).
#[derive(Clone, Debug, PartialEq)]
pub struct WriteBackSettings {
    pub prefix: String,
    pub event: String,
    pub threshold_n: f64,
    pub hysteresis_n: f64,
}

/// Schmitt trigger on |F|: on at `>= on_n`, off below `off_n`.
#[derive(Clone, Copy, Debug)]
pub struct Hysteresis {
    on_n: f64,
    off_n: f64,
    state: bool,
}

impl Hysteresis {
    pub fn new(threshold_n: f64, hysteresis_n: f64) -> Self {
        let h = hysteresis_n.max(0.0);
        Self {
            on_n: threshold_n,
            off_n: threshold_n - h,
            state: false,
        }
    }

    /// Feed |F|; returns `Some(new_state)` on a change. A non-finite value changes nothing.
    pub fn update(&mut self, magnitude_n: f64) -> Option<bool> {
        if !magnitude_n.is_finite() {
            return None;
        }
        let next = if self.state {
            magnitude_n >= self.off_n
        } else {
            magnitude_n >= self.on_n
        };
        (next != self.state).then(|| {
            self.state = next;
            next
        })
    }

    pub fn state(&self) -> bool {
        self.state
    }

    pub fn reset(&mut self) {
        self.state = false;
    }
}

/// One tick's writes.
#[derive(Clone, Debug, PartialEq)]
pub struct WriteBatch {
    pub pairs: Vec<(String, MemValue)>,
    pub event: Option<(String, MemValue)>,
}

/// Builds the per-tick batch (pure).
#[derive(Clone, Debug)]
pub struct BatchBuilder {
    keys: [String; 9],
    event: String,
    detector: Hysteresis,
}

impl BatchBuilder {
    pub fn new(s: &WriteBackSettings) -> Self {
        let p = s.prefix.trim_end_matches('/');
        let k = |suffix: &str| format!("{p}/{suffix}");
        Self {
            keys: [
                k("Force/X"),
                k("Force/Y"),
                k("Force/Magnitude"),
                k("Support"),
                k("Walking"),
                k("Detected"),
                k("Time"),
                k("Tick"),
                k("Flags"),
            ],
            event: s.event.clone(),
            detector: Hysteresis::new(s.threshold_n, s.hysteresis_n),
        }
    }

    #[cfg(test)]
    pub fn keys(&self) -> &[String] {
        &self.keys
    }

    pub fn build(&mut self, rec: &TickRecord) -> WriteBatch {
        let change = self.detector.update(rec.force_n());
        let f = |x: f64| MemValue::Float(x as f32);
        let vals = [
            f(rec.out.force_x_n),
            f(rec.out.force_y_n),
            f(rec.force_n()),
            MemValue::Str(rec.out.support.clone()),
            MemValue::Int(i32::from(rec.out.walking)),
            MemValue::Int(i32::from(self.detector.state())),
            f(rec.time_s),
            MemValue::Int(i32::try_from(rec.tick).unwrap_or(i32::MAX)),
            MemValue::Int(i32::try_from(rec.out.flags).unwrap_or(i32::MAX)),
        ];
        WriteBatch {
            pairs: self.keys.iter().cloned().zip(vals).collect(),
            event: change.map(|on| {
                (
                    self.event.clone(),
                    MemValue::Float(if on { 1.0 } else { 0.0 }),
                )
            }),
        }
    }

    /// Forget the detector state (after a reconnect the robot's ALMemory may have been reset).
    pub fn reset(&mut self) {
        self.detector.reset();
    }
}

/// The loop's handle on the write-back task.
pub struct WriteBack<M: MemoryPort> {
    data_tx: mpsc::Sender<(M, Vec<(String, MemValue)>)>,
    event_tx: mpsc::Sender<(M, String, MemValue)>,
    task: tokio::task::JoinHandle<()>,
    counters: Arc<SinkCounters>,
}

impl<M: MemoryPort> WriteBack<M> {
    /// Start the task. `call_timeout` bounds each ALMemory call.
    pub fn spawn(counters: Arc<SinkCounters>, call_timeout: Duration) -> Self {
        let (data_tx, data_rx) = mpsc::channel(2);
        let (event_tx, event_rx) = mpsc::channel(64);
        let task = tokio::spawn(run_task(data_rx, event_rx, counters.clone(), call_timeout));
        Self {
            data_tx,
            event_tx,
            task,
            counters,
        }
    }

    /// Hand over one tick's batch; never waits.
    pub fn submit(&self, memory: &M, batch: WriteBatch) {
        if let Some((key, value)) = batch.event
            && self
                .event_tx
                .try_send((memory.clone(), key, value))
                .is_err()
        {
            SinkCounters::add(&self.counters.almemory_skipped, 1);
        }
        if self
            .data_tx
            .try_send((memory.clone(), batch.pairs))
            .is_err()
        {
            SinkCounters::add(&self.counters.almemory_skipped, 1);
        }
    }

    /// Let queued writes finish (bounded by `grace`), then stop the task.
    pub async fn shutdown(self, grace: Duration) {
        let WriteBack {
            data_tx,
            event_tx,
            mut task,
            ..
        } = self;
        drop(data_tx);
        drop(event_tx);
        if tokio::time::timeout(grace, &mut task).await.is_err() {
            task.abort();
        }
    }
}

async fn run_task<M: MemoryPort>(
    mut data_rx: mpsc::Receiver<(M, Vec<(String, MemValue)>)>,
    mut event_rx: mpsc::Receiver<(M, String, MemValue)>,
    counters: Arc<SinkCounters>,
    call_timeout: Duration,
) {
    let mut errors_logged = ErrorGate::new(Duration::from_secs(5));
    let mut data_open = true;
    let mut events_open = true;
    while data_open || events_open {
        tokio::select! {
            biased;
            ev = event_rx.recv(), if events_open => match ev {
                Some((mem, key, value)) => {
                    match tokio::time::timeout(call_timeout, mem.raise_event(&key, &value)).await {
                        Ok(Ok(())) => SinkCounters::add(&counters.events_raised, 1),
                        Ok(Err(e)) => fail(&counters, &mut errors_logged, "raiseEvent", &e),
                        Err(_) => fail(&counters, &mut errors_logged, "raiseEvent", "timed out"),
                    }
                }
                None => events_open = false,
            },
            d = data_rx.recv(), if data_open => match d {
                Some((mem, pairs)) => {
                    match tokio::time::timeout(call_timeout, mem.insert_list_data(&pairs)).await {
                        Ok(Ok(())) => SinkCounters::add(&counters.almemory_writes, 1),
                        Ok(Err(e)) => fail(&counters, &mut errors_logged, "insertListData", &e),
                        Err(_) => fail(&counters, &mut errors_logged, "insertListData", "timed out"),
                    }
                }
                None => data_open = false,
            },
        }
    }
}

fn fail(counters: &SinkCounters, gate: &mut ErrorGate, what: &str, e: &str) {
    SinkCounters::add(&counters.almemory_errors, 1);
    if let Some(suppressed) = gate.allow() {
        tracing::warn!(
            error = %e,
            suppressed,
            "ALMemory write-back: {what} failed (the other sinks carry on)"
        );
    }
}

/// Rate limit for repeated error logs: the first one, then at most one per `every`, reporting
/// how many were suppressed in between.
#[derive(Debug)]
pub struct ErrorGate {
    every: Duration,
    last: Option<tokio::time::Instant>,
    suppressed: u64,
}

impl ErrorGate {
    pub fn new(every: Duration) -> Self {
        Self {
            every,
            last: None,
            suppressed: 0,
        }
    }

    /// `Some(suppressed since the last log)` when this error should be logged.
    pub fn allow(&mut self) -> Option<u64> {
        let now = tokio::time::Instant::now();
        match self.last {
            Some(t) if now.saturating_duration_since(t) < self.every => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::record::StepOutput;
    use std::sync::Mutex;
    use std::sync::atomic::Ordering;

    fn settings() -> WriteBackSettings {
        WriteBackSettings {
            prefix: "NaoForce".into(),
            event: "NaoForce/ForceDetected".into(),
            threshold_n: 2.0,
            hysteresis_n: 0.5,
        }
    }

    fn rec(fx: f64, fy: f64) -> TickRecord {
        TickRecord {
            tick: 3,
            time_s: 1.25,
            robot_time: true,
            rtt_ms: 0.2,
            out: StepOutput {
                force_x_n: fx,
                force_y_n: fy,
                support: "left".into(),
                walking: true,
                csv_row: String::new(),
                flags: 1,
                quality: vec!["tare_pending"],
            },
        }
    }

    #[test]
    fn hysteresis_switches_on_at_threshold_and_off_below_band() {
        let mut h = Hysteresis::new(2.0, 0.5);
        assert_eq!(h.update(1.9), None);
        assert_eq!(h.update(2.0), Some(true));
        assert_eq!(h.update(1.6), None); // inside the band: stays on
        assert_eq!(h.update(2.5), None);
        assert_eq!(h.update(1.49), Some(false));
        assert_eq!(h.update(1.9), None); // below threshold: stays off
        assert_eq!(h.update(f64::NAN), None);
        assert!(!h.state());
    }

    #[test]
    fn batch_has_every_key_and_an_event_only_on_crossings() {
        let mut b = BatchBuilder::new(&settings());
        let batch = b.build(&rec(-1.0, 0.0));
        let keys: Vec<&str> = batch.pairs.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "NaoForce/Force/X",
                "NaoForce/Force/Y",
                "NaoForce/Force/Magnitude",
                "NaoForce/Support",
                "NaoForce/Walking",
                "NaoForce/Detected",
                "NaoForce/Time",
                "NaoForce/Tick",
                "NaoForce/Flags"
            ]
        );
        assert_eq!(batch.pairs[0].1, MemValue::Float(-1.0));
        assert_eq!(batch.pairs[3].1, MemValue::Str("left".into()));
        assert_eq!(batch.pairs[4].1, MemValue::Int(1));
        assert_eq!(batch.pairs[5].1, MemValue::Int(0));
        assert!(batch.event.is_none());
        let on = b.build(&rec(-3.0, 4.0)); // |F| = 5
        assert_eq!(on.pairs[2].1, MemValue::Float(5.0));
        assert_eq!(on.pairs[5].1, MemValue::Int(1));
        assert_eq!(
            on.event,
            Some(("NaoForce/ForceDetected".into(), MemValue::Float(1.0)))
        );
        assert!(b.build(&rec(-3.0, 4.0)).event.is_none());
        let off = b.build(&rec(0.1, 0.0));
        assert_eq!(off.event.unwrap().1, MemValue::Float(0.0));
    }

    #[test]
    fn prefix_trailing_slash_is_ignored() {
        let mut s = settings();
        s.prefix = "Lab/Force/".into();
        let b = BatchBuilder::new(&s);
        assert_eq!(b.keys()[0], "Lab/Force/Force/X");
    }

    #[derive(Clone, Default)]
    struct FakeMemory {
        log: Arc<Mutex<Vec<String>>>,
        fail_inserts: bool,
        delay: Duration,
    }

    impl MemoryPort for FakeMemory {
        async fn insert_list_data(&self, pairs: &[(String, MemValue)]) -> Result<(), String> {
            tokio::time::sleep(self.delay).await;
            if self.fail_inserts {
                return Err("robot said no".into());
            }
            self.log
                .lock()
                .unwrap()
                .push(format!("insert {}", pairs.len()));
            Ok(())
        }
        async fn raise_event(&self, key: &str, value: &MemValue) -> Result<(), String> {
            self.log
                .lock()
                .unwrap()
                .push(format!("event {key} {value:?}"));
            Ok(())
        }
    }

    #[tokio::test]
    async fn task_writes_batches_and_events_and_counts() {
        let counters = Arc::new(SinkCounters::default());
        let wb = WriteBack::<FakeMemory>::spawn(counters.clone(), Duration::from_secs(1));
        let mem = FakeMemory::default();
        let mut b = BatchBuilder::new(&settings());
        wb.submit(&mem, b.build(&rec(5.0, 0.0)));
        tokio::time::sleep(Duration::from_millis(50)).await;
        wb.submit(&mem, b.build(&rec(0.0, 0.0)));
        wb.shutdown(Duration::from_secs(2)).await;
        let log = mem.log.lock().unwrap().clone();
        assert!(log.contains(&"insert 9".to_string()), "{log:?}");
        assert!(log.iter().any(|l| l.contains("ForceDetected Float(1.0)")));
        assert!(log.iter().any(|l| l.contains("ForceDetected Float(0.0)")));
        assert_eq!(counters.almemory_writes.load(Ordering::Relaxed), 2);
        assert_eq!(counters.events_raised.load(Ordering::Relaxed), 2);
    }

    #[tokio::test]
    async fn failures_are_counted_and_a_slow_robot_makes_batches_skip_not_wait() {
        let counters = Arc::new(SinkCounters::default());
        let wb = WriteBack::<FakeMemory>::spawn(counters.clone(), Duration::from_secs(5));
        let slow = FakeMemory {
            delay: Duration::from_millis(200),
            ..Default::default()
        };
        let mut b = BatchBuilder::new(&settings());
        for _ in 0..20 {
            wb.submit(&slow, b.build(&rec(0.0, 0.0)));
        }
        // 20 submits against a queue of 2 with one call in flight: most are skipped
        assert!(counters.almemory_skipped.load(Ordering::Relaxed) >= 15);
        let failing = FakeMemory {
            fail_inserts: true,
            ..Default::default()
        };
        tokio::time::sleep(Duration::from_millis(700)).await;
        wb.submit(&failing, b.build(&rec(0.0, 0.0)));
        wb.shutdown(Duration::from_secs(2)).await;
        assert_eq!(counters.almemory_errors.load(Ordering::Relaxed), 1);
    }
}
