"""libqi-python client used by naoforce's replay-server tests and benchmark (loopback only).

Run with a Python that has the real libqi bindings (pip package qi==3.1.5, libqi 4.0.3):

    $NAOFORCE_QI_PYTHON tests/peers/replay_client.py <command> --url tcp://127.0.0.1:PORT ...

Every command opens real `qi.Session`s, does bounded work (every wait has a timeout, every
loop a count and a deadline) and prints exactly one JSON object on stdout; the Rust tests
parse it and make the assertions. A libqi failure exits non-zero with the error on stderr.

Commands:
  session  one client: resolve ALMemory, poll getListData/getData of --keys --polls times,
           missing key, insertData (float/string/int), insertListData, subscriber + raiseEvent,
           an unknown method, services(); reports what it observed.
  series   getListData of --keys --polls times, --period apart, with the client's clock.
  poll     --clients N sessions in threads polling getListData at --hz for --seconds;
           reports calls, errors and round-trip percentiles per client and overall.
  bench    --calls N back-to-back getListData of --keys (or --nkeys synthetic keys taken from
           getDataListName); reports p50/p90/p99/max in microseconds.
"""

import argparse
import json
import os
import sys
import threading
import time

# libqi logs to file descriptor 1: keep our own stdout for the result and send libqi's
# output (fd 1) to stderr, so stdout carries only what this script prints.
OUT = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)

import qi  # noqa: E402


def loopback_only(url):
    if not (url.startswith("tcp://127.0.0.1:") or url.startswith("tcp://localhost:")):
        raise SystemExit("loopback URLs only")


def connect(url, timeout_s=10.0):
    s = qi.Session()
    fut = s.connect(url, _async=True)
    fut.wait(int(timeout_s * 1000))
    if not fut.isFinished():
        raise RuntimeError("connect to %s timed out" % url)
    if fut.hasError():
        raise RuntimeError("connect to %s failed: %s" % (url, fut.error()))
    return s


def jsonable(v):
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, bytes):
        return v.hex()
    return v


def first_line(e):
    text = str(e)
    return text.splitlines()[0] if text else text


def percentiles(samples_us):
    if not samples_us:
        return {"p50_us": None, "p90_us": None, "p99_us": None, "max_us": None}
    s = sorted(samples_us)

    def q(p):
        i = min(len(s) - 1, max(0, int(round(p * (len(s) - 1)))))
        return s[i]

    return {"p50_us": q(0.5), "p90_us": q(0.9), "p99_us": q(0.99), "max_us": s[-1]}


def cmd_session(args):
    keys = [k for k in args.keys.split(",") if k]
    out = {}
    s = connect(args.url)
    try:
        sd = s.service("ServiceDirectory")
        out["services"] = sorted(i["name"] for i in sd.services())
        mem = s.service("ALMemory")
        mo = mem.metaObject()
        out["almemory_methods"] = sorted({m["name"] for m in mo["methods"].values()})
        polls = []
        for _ in range(args.polls):
            t0 = time.monotonic()
            values = mem.getListData(keys)
            t1 = time.monotonic()
            single = mem.getData(keys[0]) if keys else None
            polls.append({"t0": t0, "t1": t1, "list": jsonable(values), "get_data": jsonable(single)})
            time.sleep(args.period)
        out["polls"] = polls
        out["missing_in_list"] = jsonable(mem.getListData(keys[:1] + ["No/Such/Key"]))
        try:
            mem.getData("No/Such/Key")
            out["missing_get_data_error"] = None
        except RuntimeError as e:
            out["missing_get_data_error"] = first_line(e)
        mem.insertData("Test/Inserted/Float", 1.5)
        mem.insertData("Test/Inserted/String", "hello")
        mem.insertData("Test/Inserted/Int", 42)
        mem.insertListData([["Test/Inserted/A", 0.25], ["Test/Inserted/B", "text"], ["Test/Inserted/C", 7]])
        out["inserted_get_data"] = [
            jsonable(mem.getData("Test/Inserted/Float")),
            jsonable(mem.getData("Test/Inserted/String")),
            jsonable(mem.getData("Test/Inserted/Int")),
        ]
        out["inserted_list"] = jsonable(
            mem.getListData(["Test/Inserted/A", "Test/Inserted/B", "Test/Inserted/C"])
        )
        out["inserted_type"] = mem.getType("Test/Inserted/Float")
        out["data_list_name_has_inserted"] = "Test/Inserted/A" in mem.getDataListName()
        # subscriber + raiseEvent -> the subscriber's `signal` fires
        got = []
        done = threading.Event()

        def cb(value):
            got.append(jsonable(value))
            if len(got) >= 2:
                done.set()

        sub = mem.subscriber("Test/Event")
        link = sub.signal.connect(cb)
        mem.raiseEvent("Test/Event", 1.25)
        mem.raiseEvent("Test/Event", "second")
        done.wait(5.0)
        out["events"] = list(got)
        out["event_value_readable"] = jsonable(mem.getData("Test/Event"))
        sub.signal.disconnect(link)
        # an unknown method: error reply, the connection stays usable
        try:
            mem.call("noSuchMethod::(s)", "x")
            out["unknown_method_error"] = None
        except Exception as e:  # noqa: BLE001 - we report whatever libqi raised
            out["unknown_method_error"] = first_line(e)
        out["after_error_ok"] = jsonable(mem.getListData(keys[:1]))
    finally:
        s.close()
    print(json.dumps(out), file=OUT, flush=True)


def cmd_series(args):
    keys = [k for k in args.keys.split(",") if k]
    s = connect(args.url)
    try:
        mem = s.service("ALMemory")
        out = []
        for _ in range(args.polls):
            t0 = time.monotonic()
            values = mem.getListData(keys)
            t1 = time.monotonic()
            out.append({"t0": t0, "t1": t1, "list": jsonable(values)})
            time.sleep(args.period)
    finally:
        s.close()
    print(json.dumps({"polls": out}), file=OUT, flush=True)


def poller(url, keys, hz, seconds, result, idx, start_barrier):
    entry = {"calls": 0, "errors": 0, "first_error": None, "rtts_us": []}
    result[idx] = entry
    try:
        s = connect(url)
        mem = s.service("ALMemory")
    except Exception as e:  # noqa: BLE001
        entry["errors"] += 1
        entry["first_error"] = first_line(e)
        start_barrier.wait(30)
        return
    try:
        start_barrier.wait(30)
        period = 1.0 / hz
        deadline = time.monotonic() + seconds
        next_t = time.monotonic()
        max_calls = int(hz * seconds) + 10
        while time.monotonic() < deadline and entry["calls"] + entry["errors"] < max_calls:
            t0 = time.perf_counter()
            try:
                mem.getListData(keys)
                entry["rtts_us"].append((time.perf_counter() - t0) * 1e6)
                entry["calls"] += 1
            except Exception as e:  # noqa: BLE001
                entry["errors"] += 1
                if entry["first_error"] is None:
                    entry["first_error"] = first_line(e)
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()
    finally:
        s.close()


def cmd_poll(args):
    keys = [k for k in args.keys.split(",") if k]
    result = [None] * args.clients
    barrier = threading.Barrier(args.clients)
    threads = [
        threading.Thread(target=poller, args=(args.url, keys, args.hz, args.seconds, result, i, barrier), daemon=True)
        for i in range(args.clients)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(args.seconds + 60)
    clients = []
    all_rtts = []
    for r in result:
        r = r or {"calls": 0, "errors": 1, "first_error": "thread did not start", "rtts_us": []}
        all_rtts.extend(r["rtts_us"])
        c = {"calls": r["calls"], "errors": r["errors"], "first_error": r["first_error"]}
        c.update(percentiles(r["rtts_us"]))
        clients.append(c)
    out = {"clients": clients, "calls": len(all_rtts)}
    out.update(percentiles(all_rtts))
    print(json.dumps(out), file=OUT, flush=True)


def cmd_bench(args):
    s = connect(args.url)
    try:
        mem = s.service("ALMemory")
        if args.keys:
            keys = [k for k in args.keys.split(",") if k]
        else:
            keys = sorted(mem.getDataListName())[: args.nkeys]
        for _ in range(min(50, args.calls)):
            mem.getListData(keys)
        rtts = []
        for _ in range(args.calls):
            t0 = time.perf_counter()
            mem.getListData(keys)
            rtts.append((time.perf_counter() - t0) * 1e6)
    finally:
        s.close()
    out = {"calls": len(rtts), "keys": len(keys)}
    out.update(percentiles(rtts))
    print(json.dumps(out), file=OUT, flush=True)


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("session")
    p.add_argument("--url", required=True)
    p.add_argument("--keys", required=True, help="comma-separated ALMemory keys")
    p.add_argument("--polls", type=int, default=10)
    p.add_argument("--period", type=float, default=0.05)
    p = sub.add_parser("series")
    p.add_argument("--url", required=True)
    p.add_argument("--keys", required=True)
    p.add_argument("--polls", type=int, default=10)
    p.add_argument("--period", type=float, default=0.05)
    p = sub.add_parser("poll")
    p.add_argument("--url", required=True)
    p.add_argument("--keys", required=True)
    p.add_argument("--clients", type=int, default=1)
    p.add_argument("--hz", type=float, default=60.0)
    p.add_argument("--seconds", type=float, default=3.0)
    p = sub.add_parser("bench")
    p.add_argument("--url", required=True)
    p.add_argument("--keys", default="")
    p.add_argument("--nkeys", type=int, default=30)
    p.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    loopback_only(args.url)
    if args.command == "poll" and not (1 <= args.clients <= 500):
        raise SystemExit("--clients must be 1..500")
    {"session": cmd_session, "series": cmd_series, "poll": cmd_poll, "bench": cmd_bench}[args.command](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
