"""libqi-python client for naoforce's daemon tests (loopback only): reads what `naoforce run`
wrote back into ALMemory, the way a NAOqi script on the robot would.

    $NAOFORCE_QI_PYTHON tests/peers/run_readback.py --url tcp://127.0.0.1:PORT \
        [--prefix NaoForce] [--event NaoForce/ForceDetected] [--watch-seconds S]

Opens a real `qi.Session`, resolves "ALMemory" with session.service(), reads the daemon's keys
with getListData and getData, and (with --watch-seconds) subscribes to the force event and to
the <prefix>/Force/X key with ALMemory.subscriber() for S seconds, counting the signals it
receives (it writes the line `subscribed` to stderr once both subscriptions are made). Prints exactly one JSON object on stdout:

    {"values": {"NaoForce/Force/X": -1.98, ...}, "getData_x": -1.98,
     "changes_seen": 118, "events": [1.0], "x_series": [...]}

A libqi failure exits non-zero with the error on stderr. Every wait is bounded.
"""

import argparse
import json
import os
import sys
import threading
import time

# libqi logs to fd 1: keep our stdout for the result only.
OUT = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)

import qi  # noqa: E402

SUFFIXES = [
    "Force/X",
    "Force/Y",
    "Force/Magnitude",
    "Support",
    "Walking",
    "Detected",
    "Time",
    "Tick",
    "Flags",
]


def connect(url, timeout_s=10.0):
    if not (url.startswith("tcp://127.0.0.1:") or url.startswith("tcp://localhost:")):
        raise SystemExit("loopback URLs only")
    s = qi.Session()
    fut = s.connect(url, _async=True)
    fut.wait(int(timeout_s * 1000))
    if not fut.isFinished():
        raise RuntimeError("connect to %s timed out" % url)
    if fut.hasError():
        raise RuntimeError("connect to %s failed: %s" % (url, fut.error()))
    return s


def plain(v):
    if isinstance(v, (bytes, bytearray)):
        return v.decode("utf-8", "replace")
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--prefix", default="NaoForce")
    ap.add_argument("--event", default=None)
    ap.add_argument("--watch-seconds", type=float, default=0.0)
    a = ap.parse_args()
    event = a.event or (a.prefix + "/ForceDetected")
    keys = ["%s/%s" % (a.prefix, s) for s in SUFFIXES]

    session = connect(a.url)
    mem = session.service("ALMemory")

    lock = threading.Lock()
    events = []
    x_series = []
    subs = []
    if a.watch_seconds > 0:
        ev_sub = mem.subscriber(event)
        ev_sub.signal.connect(lambda v: (lock.acquire(), events.append(plain(v)), lock.release()))
        x_sub = mem.subscriber(keys[0])
        x_sub.signal.connect(lambda v: (lock.acquire(), x_series.append(plain(v)), lock.release()))
        subs = [ev_sub, x_sub]
        # tell the test we are listening (stderr: stdout is for the result)
        sys.stderr.write("subscribed\n")
        sys.stderr.flush()
        deadline = time.time() + min(a.watch_seconds, 60.0)
        while time.time() < deadline:
            time.sleep(0.05)

    values = mem.getListData(keys)
    try:
        get_x = mem.getData(keys[0])
    except RuntimeError as e:  # missing key: libqi raises
        get_x = None
        print("getData failed: %s" % e, file=sys.stderr)
    with lock:
        result = {
            "values": {k: plain(v) for k, v in zip(keys, values)},
            "getData_x": plain(get_x),
            "changes_seen": len(x_series),
            "events": list(events),
            "x_series": list(x_series[-50:]),
        }
    del subs
    OUT.write(json.dumps(result) + "\n")
    OUT.flush()
    session.close()


if __name__ == "__main__":
    main()
