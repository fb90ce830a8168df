"""Replay-server benchmark, side by side in one run (loopback only). See docs/replay.md.

    NAOFORCE_QI_PYTHON=target/qi-venv/bin/python python3 tests/peers/replay_bench.py

(any Python 3 runs this script; the libqi clients and the libqi-hosted ALMemory run under
$NAOFORCE_QI_PYTHON, default target/qi-venv/bin/python). It builds the release binary (skip with
--no-build), writes a 30-key recording, starts `naoforce replay` and a libqi-python-hosted
ALMemory with the same 30 keys, then measures, with 30 keys and --calls (2000) getListData
calls each, the p50 round trip of:

  (a) a libqi-python client against `naoforce replay`  vs  against the libqi-hosted ALMemory
      (server-side target: <= 0.5x);
  (b) `naoforce keys --repeat N` vs a libqi-python client, both against `naoforce replay`
      (client-side target: <= 0.25x);
  (c) capacity: how many clients polling at 60 Hz the server sustains with p99 < 2 ms
      (crates/naoforce-transport/tests/server_capacity.rs, our raw Rust client; --no-capacity
      skips it).

Each (a)/(b) measurement is repeated --rounds times, interleaved, and the median of the p50s is
reported. Prints a table and one JSON line with every figure.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
KEYS = ["Bench/Key%02d" % i for i in range(30)]


def log(*a):
    print("[bench]", *a, file=sys.stderr, flush=True)


def start_listening(cmd, timeout_s=30.0, env=None):
    """Starts cmd, waits for its `listening on URL` line (bounded); returns (proc, url)."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            break
        if line.startswith("listening on "):
            return p, line.split()[2]
    p.kill()
    raise SystemExit("no 'listening on' line from %s" % cmd)


def run_json(cmd, timeout_s=300.0, env=None):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
    if out.returncode != 0:
        raise SystemExit("%s failed (%d):\n%s" % (cmd, out.returncode, out.stderr[-2000:]))
    lines = [l for l in out.stdout.splitlines() if l.startswith("{")]
    return [json.loads(l) for l in lines]


def write_recording(path, seconds=10.0, hz=60.0):
    with open(path, "w") as f:
        f.write("# naoforce replay benchmark: 30 keys\n")
        f.write("time_s," + ",".join(KEYS) + "\n")
        n = int(seconds * hz)
        for r in range(n):
            t = r / hz
            f.write("%.6f," % t + ",".join("%.6f" % (0.01 * i + 0.001 * (r % 100)) for i in range(30)) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--no-capacity", action="store_true")
    ap.add_argument("--naoforce", default=os.path.join(ROOT, "target", "release", "naoforce"))
    ap.add_argument("--capacity-seconds", type=float, default=3.0)
    args = ap.parse_args()
    qi_py = os.environ.get("NAOFORCE_QI_PYTHON", os.path.join(ROOT, "target", "qi-venv", "bin", "python"))
    if not os.path.exists(qi_py):
        raise SystemExit("no libqi Python at %s (set NAOFORCE_QI_PYTHON or run tests/run.sh once)" % qi_py)
    if not args.no_build:
        log("cargo build --release -p naoforce")
        subprocess.run(["cargo", "build", "--release", "-p", "naoforce"], cwd=ROOT, check=True)
    client = os.path.join(ROOT, "tests", "peers", "replay_client.py")
    host = os.path.join(ROOT, "tests", "peers", "replay_libqi_almemory.py")
    procs = []
    results = {"calls": args.calls, "keys": len(KEYS), "rounds": args.rounds}
    with tempfile.TemporaryDirectory() as tmp:
        rec = os.path.join(tmp, "bench.csv")
        write_recording(rec)
        try:
            replay, replay_url = start_listening(
                [args.naoforce, "replay", "--recording", rec, "--listen", "tcp://127.0.0.1:0", "--loop"])
            procs.append(replay)
            libqi, libqi_url = start_listening(
                [qi_py, host, "--port", "0", "--mode", "static", "--max-seconds", "1800"])
            procs.append(libqi)
            log("naoforce replay at", replay_url, "; libqi-hosted ALMemory at", libqi_url)
            keys_arg = ",".join(KEYS)
            a_replay, a_libqi, b_keys = [], [], []
            for r in range(args.rounds):
                for label, url, sink in (("libqi client -> naoforce replay", replay_url, a_replay),
                                         ("libqi client -> libqi ALMemory", libqi_url, a_libqi)):
                    res = run_json([qi_py, client, "bench", "--url", url, "--keys", keys_arg,
                                    "--calls", str(args.calls)])[-1]
                    sink.append(res["p50_us"])
                    log("round %d %-34s p50 %7.1f us  p99 %8.1f us" % (r + 1, label, res["p50_us"], res["p99_us"]))
                res = run_json([args.naoforce, "keys", "--url", replay_url, "--repeat", str(args.calls)] + KEYS)[-1]
                b_keys.append(res["p50_us"])
                log("round %d %-34s p50 %7.1f us  p99 %8.1f us" % (r + 1, "naoforce keys -> naoforce replay",
                                                                   res["p50_us"], res["p99_us"]))
            results["a_libqi_client_vs_replay_p50_us"] = statistics.median(a_replay)
            results["a_libqi_client_vs_libqi_almemory_p50_us"] = statistics.median(a_libqi)
            results["a_ratio"] = results["a_libqi_client_vs_replay_p50_us"] / results["a_libqi_client_vs_libqi_almemory_p50_us"]
            results["b_naoforce_keys_vs_replay_p50_us"] = statistics.median(b_keys)
            results["b_ratio"] = results["b_naoforce_keys_vs_replay_p50_us"] / results["a_libqi_client_vs_replay_p50_us"]
            if not args.no_capacity:
                env = dict(os.environ, NAOFORCE_BENCH_URL=replay_url,
                           NAOFORCE_BENCH_SECONDS=str(args.capacity_seconds))
                log("capacity (60 Hz clients, p99 < 2 ms) against", replay_url)
                lines = run_json(["cargo", "test", "--release", "-q", "-p", "naoforce-transport", "--test",
                                  "server_capacity", "--", "--ignored", "--nocapture"], timeout_s=1800, env=env)
                for l in lines:
                    if "clients" in l:
                        log("  %4d clients: p50 %5.0f us  p99 %6.0f us  max %6.0f us  late ticks %d" % (
                            l["clients"], l["p50_us"], l["p99_us"], l["max_us"], l["late_ticks"]))
                results["c_levels"] = [l for l in lines if "clients" in l]
                results["c_capacity_clients_p99_under_2ms"] = lines[-1].get("capacity_clients_p99_under_2ms")
        finally:
            for p in procs:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
    print("(a) p50 libqi client: naoforce replay %.0f us vs libqi ALMemory %.0f us -> %.2fx (target <= 0.5x)" % (
        results["a_libqi_client_vs_replay_p50_us"], results["a_libqi_client_vs_libqi_almemory_p50_us"], results["a_ratio"]))
    print("(b) p50 vs naoforce replay: naoforce keys %.0f us vs libqi client %.0f us -> %.2fx (target <= 0.25x)" % (
        results["b_naoforce_keys_vs_replay_p50_us"], results["a_libqi_client_vs_replay_p50_us"], results["b_ratio"]))
    if "c_capacity_clients_p99_under_2ms" in results:
        print("(c) capacity: %s clients at 60 Hz with p99 < 2 ms" % results["c_capacity_clients_p99_under_2ms"])
    print(json.dumps(results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
