"""A libqi-python-hosted ALMemory (loopback only) for naoforce's record tests and benchmark.

    $NAOFORCE_QI_PYTHON tests/peers/replay_libqi_almemory.py [--port 0] [--mode static|wave]
                        [--max-seconds 120]

A standalone `qi.Session` (its own ServiceDirectory, like a NAOqi process) listening on
tcp://127.0.0.1:PORT hosting "ALMemory" with the NAOqi 2.8 method names and signatures the
clients use (getData, getListData, insertData overloads, insertListData, getDataListName).
Prints one line `listening on tcp://127.0.0.1:PORT` when ready, then serves until SIGINT,
SIGTERM, stdin EOF (if --stdin-eof) or --max-seconds.

--mode static: 30 float keys `Bench/Key00..29` and whatever clients insert (benchmark peer).
--mode wave:   every key that is asked for exists: `DCM/Time` is an int (ms since start), any
               other key a float `round(sin(2*pi*0.5*t + phase(key)), 6)`, where t is the time
               since start and phase(key) a deterministic function of the key; keys starting
               with `No/Such` are missing (void in getListData). Used by the record tests.
"""

import argparse
import math
import os
import signal
import sys
import threading
import time
import zlib

# libqi logs to file descriptor 1: keep our own stdout for the result and send libqi's
# output (fd 1) to stderr, so stdout carries only what this script prints.
OUT = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)

import qi  # noqa: E402


def phase(key):
    return (zlib.crc32(key.encode()) % 1000) / 1000.0 * 2.0 * math.pi


class Memory(object):
    def __init__(self, mode):
        self._mode = mode
        self._lock = threading.Lock()
        self._store = {}
        self._t0 = time.monotonic()
        if mode == "static":
            for i in range(30):
                self._store["Bench/Key%02d" % i] = 0.01 * i - 0.15

    @qi.nobind
    def _value(self, key):
        v = self._store.get(key)
        if v is not None or self._mode == "static":
            return v
        if key.startswith("No/Such"):
            return None
        t = time.monotonic() - self._t0
        if key == "DCM/Time":
            return int(t * 1000.0)
        return round(math.sin(2.0 * math.pi * 0.5 * t + phase(key)), 6)

    @qi.bind("m", ("s",), methodName="getData")
    def getData(self, key):
        v = self._value(key)
        if v is None:
            raise RuntimeError("ALMemory::getData: key not found: %s" % key)
        return v

    @qi.bind("m", ("m",), methodName="getListData")
    def getListData(self, keys):
        with self._lock:
            return [self._value(k) for k in keys]

    @qi.bind("[s]", (), methodName="getDataListName")
    def getDataListName(self):
        with self._lock:
            return sorted(self._store)

    @qi.bind("v", ("s", "i"), methodName="insertData")
    def insertData_i(self, key, value):
        with self._lock:
            self._store[key] = value

    @qi.bind("v", ("s", "f"), methodName="insertData")
    def insertData_f(self, key, value):
        with self._lock:
            self._store[key] = value

    @qi.bind("v", ("s", "s"), methodName="insertData")
    def insertData_s(self, key, value):
        with self._lock:
            self._store[key] = value

    @qi.bind("v", ("s", "m"), methodName="insertData")
    def insertData_m(self, key, value):
        with self._lock:
            self._store[key] = value

    @qi.bind("v", ("m",), methodName="insertListData")
    def insertListData(self, pairs):
        with self._lock:
            for key, value in pairs:
                self._store[key] = value


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--mode", choices=["static", "wave"], default="static")
    ap.add_argument("--max-seconds", type=float, default=120.0)
    ap.add_argument("--stdin-eof", action="store_true", help="stop when stdin is closed")
    args = ap.parse_args()

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    if args.stdin_eof:
        def watch():
            sys.stdin.read()
            stop.set()
        threading.Thread(target=watch, daemon=True).start()

    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:%d" % args.port)
    session.registerService("ALMemory", Memory(args.mode))
    url = [e for e in session.endpoints() if e.startswith("tcp://127.0.0.1:")][0]
    print("listening on %s" % url, file=OUT, flush=True)
    deadline = time.monotonic() + args.max_seconds
    while not stop.is_set() and time.monotonic() < deadline:
        stop.wait(0.2)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
