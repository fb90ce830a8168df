//! Capacity benchmark of the qi server (not a test: `#[ignore]`d, prints figures).
//!
//! N clients, each its own TCP connection, poll `getListData` of 30 keys at 60 Hz (ticks spread
//! evenly over the period); for N = 25, 50, 100, 200, ... the round-trip percentiles are
//! measured for a few seconds, until p99 exceeds 2 ms or N reaches the maximum, then the limit
//! is bisected. The machine may be shared with other work, so a level counts as failed only if
//! two consecutive attempts both have p99 >= 2 ms.
//!
//! Against a running `naoforce replay` (what tests/peers/replay_bench.py does):
//!
//! ```sh
//! NAOFORCE_BENCH_URL=tcp://127.0.0.1:PORT cargo test --release -p naoforce-transport \
//!     --test server_capacity -- --ignored --nocapture
//! ```
//!
//! Without `NAOFORCE_BENCH_URL` an in-process server (same process, same cores) is used.
//! Each level prints one JSON line `{"clients": N, "calls": .., "p50_us": .., "p99_us": ..,
//! "max_us": .., "late_ticks": ..}`, the last line `{"capacity_clients_p99_under_2ms": N}`.

mod server_util;

use naoforce_transport::frame::{Address, Flags, MessageType};
use naoforce_transport::meta::MetaObject;
use naoforce_transport::server::{MapBackend, ServerConfig};
use naoforce_transport::value::{CodecOptions, Value};
use server_util::*;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

const KEYS: usize = 30;
const HZ: f64 = 60.0;
const P99_LIMIT_US: f64 = 2000.0;

fn keys() -> Vec<String> {
    (0..KEYS).map(|i| format!("Bench/Key{i:02}")).collect()
}

/// One client: connect, authenticate, resolve ALMemory and getListData by name, then poll.
async fn client(addr: SocketAddr, phase: Duration, run_for: Duration) -> (Vec<f64>, u64) {
    let mut c = RawClient::connect(addr).await;
    c.authenticate().await;
    let body = enc("(s)", &Value::Tuple(vec![s("ALMemory")]));
    let info = c.call(Address::new(1, 1, 100), &body).await;
    let info = dec("(sIsI[s]ss)", &info.payload);
    let service = match info
        .as_list()
        .and_then(|f| f.get(1))
        .and_then(Value::as_i64)
    {
        Some(x) => x as u32,
        None => panic!("no ALMemory service id"),
    };
    let m = c
        .call(Address::new(service, 1, 2), &0u32.to_le_bytes())
        .await;
    let mo = MetaObject::decode(&m.payload, &CodecOptions::default()).expect("metaObject");
    let action = mo.method("getListData", "(m)").expect("getListData").uid;
    let arg = Value::dynamic(Value::List(keys().iter().map(|k| s(k)).collect()));
    let body = enc("(m)", &Value::Tuple(vec![arg]));
    let addr = Address::new(service, 1, action);

    let period = Duration::from_secs_f64(1.0 / HZ);
    let start = tokio::time::Instant::now() + phase;
    let mut ticker = tokio::time::interval_at(start, period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let end = start + run_for;
    let mut rtts = Vec::with_capacity((run_for.as_secs_f64() * HZ) as usize + 2);
    let mut late = 0u64;
    loop {
        let tick = ticker.tick().await;
        if tick >= end {
            break;
        }
        if tokio::time::Instant::now() - tick > period / 2 {
            late += 1;
        }
        let t0 = Instant::now();
        let id = c.send(MessageType::Call, addr, Flags::NONE, &body).await;
        let m = c.answer(id).await;
        assert_eq!(m.header.ty, MessageType::Reply);
        rtts.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    (rtts, late)
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1);
    sorted[i]
}

/// Runs `n` clients for `run_for`; prints the level's line; returns p99 in µs.
async fn level(addr: SocketAddr, n: usize, run_for: Duration) -> f64 {
    let mut tasks = Vec::with_capacity(n);
    for i in 0..n {
        // spread the clients' ticks evenly over one period, after a 0.5 s warm-up
        let phase = Duration::from_secs_f64(0.5 + i as f64 / n as f64 / HZ);
        tasks.push(tokio::spawn(client(addr, phase, run_for)));
    }
    let mut all = Vec::new();
    let mut late = 0;
    for t in tasks {
        let (r, l) = t.await.expect("client task");
        all.extend(r);
        late += l;
    }
    all.sort_by(f64::total_cmp);
    let p99 = pct(&all, 0.99);
    println!(
        "{{\"clients\": {n}, \"calls\": {}, \"p50_us\": {:.0}, \"p99_us\": {:.0}, \"max_us\": {:.0}, \"late_ticks\": {late}}}",
        all.len(),
        pct(&all, 0.5),
        p99,
        all.last().copied().unwrap_or(f64::NAN)
    );
    p99
}

#[test]
#[ignore = "benchmark: run with --ignored --nocapture (see the file's docs)"]
fn capacity_60hz_clients() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let mut _local = None;
        let addr: SocketAddr = match std::env::var("NAOFORCE_BENCH_URL") {
            Ok(url) => url
                .trim_start_matches("tcp://")
                .parse()
                .expect("NAOFORCE_BENCH_URL=tcp://IP:PORT"),
            Err(_) => {
                let backend = MapBackend::with(
                    keys()
                        .into_iter()
                        .enumerate()
                        .map(|(i, k)| (k, Value::Float(i as f32 * 0.01))),
                );
                let srv = TestServer::start(Arc::new(backend), ServerConfig::default()).await;
                let a = srv.addr;
                _local = Some(srv);
                a
            }
        };
        let seconds: f64 = std::env::var("NAOFORCE_BENCH_SECONDS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(4.0);
        let max_clients: usize = std::env::var("NAOFORCE_BENCH_MAX_CLIENTS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(800);
        // double until p99 >= 2 ms, then bisect to within 1/8
        let mut good = 0usize;
        let mut bad: Option<usize> = None;
        let mut n = 25usize;
        for _ in 0..14 {
            if n > max_clients || n == 0 {
                break;
            }
            let mut p99 = level(addr, n, Duration::from_secs_f64(seconds)).await;
            if p99 >= P99_LIMIT_US {
                // The machine is shared: a level fails only if a second attempt fails too.
                p99 = p99.min(level(addr, n, Duration::from_secs_f64(seconds)).await);
            }
            if p99 < P99_LIMIT_US {
                good = n;
            } else {
                bad = Some(n);
            }
            n = match bad {
                None => n * 2,
                Some(b) if b.saturating_sub(good) <= (good / 8).max(5) => break,
                Some(b) => (good + b) / 2,
            };
        }
        let capacity = good;
        println!("{{\"capacity_clients_p99_under_2ms\": {capacity}}}");
    });
}
