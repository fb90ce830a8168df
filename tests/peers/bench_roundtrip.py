"""Round-trip comparison: `naoforce keys --repeat` vs a libqi-python client loop.

Both clients talk to the same libqi-python ALMemory server
(tests/peers/almemory_peer.py), read the same 30 keys with getListData, and
make the same number of back-to-back calls (default 2000). Prints both
medians (microseconds) and the ratio naoforce / libqi-python.

    $NAOFORCE_QI_PYTHON tests/peers/bench_roundtrip.py \
        --naoforce target/release/naoforce [--calls 2000]

Everything runs on 127.0.0.1; the server is stopped at the end (it also
exits by itself after --max-seconds). With --url (and --keys-csv) it measures
an already running server instead, e.g. `naoforce replay`.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))

JOINTS = [
    "HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw",
    "LElbowRoll", "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch",
    "LAnklePitch", "LAnkleRoll", "RHipRoll", "RHipPitch", "RKneePitch",
    "RAnklePitch", "RAnkleRoll", "RShoulderPitch", "RShoulderRoll",
    "RElbowYaw", "RElbowRoll",
]
KEYS = ["Device/SubDeviceList/%s/Position/Sensor/Value" % j for j in JOINTS]
KEYS += ["Device/SubDeviceList/%sFoot/FSR/%s/Sensor/Value" % (s, p)
         for s in ("L", "R") for p in ("FrontLeft", "FrontRight", "RearLeft", "RearRight")]
KEYS += ["Device/SubDeviceList/Battery/Charge/Sensor/Value"]
assert len(KEYS) == 30, len(KEYS)


def start_server(max_seconds):
    proc = subprocess.Popen(
        [sys.executable, os.path.join(HERE, "almemory_peer.py"), "--max-seconds", str(max_seconds)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("tcp://"):
            return proc, line.strip()
    proc.kill()
    raise SystemExit("server did not start")


def python_loop(url, calls):
    # libqi logs to stdout: send fd 1 to stderr while the client runs, keep
    # the original stdout for the JSON result.
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        return _python_loop(url, calls)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _python_loop(url, calls):
    import qi
    session = qi.Session()
    session.connect(url)
    mem = session.service("ALMemory")
    mem.getListData(KEYS)  # warm-up, resolves the method
    samples = []
    for _ in range(calls):
        t0 = time.perf_counter()
        mem.getListData(KEYS)
        samples.append((time.perf_counter() - t0) * 1e6)
    session.close()
    samples.sort()
    return samples


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--naoforce", required=True, help="path to the naoforce binary (release)")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--max-seconds", type=float, default=300)
    ap.add_argument("--url", help="benchmark an already running server (e.g. `naoforce replay`) "
                    "instead of starting the libqi-python ALMemory peer")
    ap.add_argument("--keys-csv", help="take the 30 keys from this recording's header "
                    "(columns after time_s) instead of the peer's keys")
    args = ap.parse_args()

    global KEYS
    if args.keys_csv:
        with open(args.keys_csv) as f:
            header = next(line for line in f if not line.startswith("#"))
        KEYS = header.strip().split(",")[1:31]
    if args.url:
        server, url = None, args.url
    else:
        server, url = start_server(args.max_seconds)
    try:
        out = subprocess.run([args.naoforce, "keys", "--url", url, "--repeat", str(args.calls)] + KEYS,
                             capture_output=True, text=True, timeout=args.max_seconds)
        if out.returncode != 0:
            raise SystemExit("naoforce failed: " + out.stderr)
        rust = json.loads(out.stdout)
        py = python_loop(url, args.calls)
    finally:
        if server is not None:
            server.stdin.close()
            try:
                server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                server.kill()

    py_p50 = statistics.median(py)
    print(json.dumps({
        "calls": args.calls,
        "keys": len(KEYS),
        "url": url,
        "naoforce_p50_us": rust["p50_us"],
        "naoforce_p90_us": rust["p90_us"],
        "naoforce_p99_us": rust["p99_us"],
        "libqi_python_p50_us": round(py_p50, 1),
        "libqi_python_p90_us": round(py[int(0.9 * len(py)) - 1], 1),
        "libqi_python_p99_us": round(py[int(0.99 * len(py)) - 1], 1),
        "ratio_p50_naoforce_over_libqi_python": round(rust["p50_us"] / py_p50, 3),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
