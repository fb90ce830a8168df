"""naoforce interoperability peer: a real libqi session hosting an "ALMemory".

Run with a Python that has the libqi bindings (pip package qi==3.1.5, libqi 4.0.3):

    $NAOFORCE_QI_PYTHON tests/peers/almemory_peer.py [--max-seconds 120]

The session listens standalone (its own ServiceDirectory, as a NAOqi process
does) on tcp://127.0.0.1:<ephemeral port> and prints that endpoint as the only
line on stdout, e.g. ``tcp://127.0.0.1:41234``. It exits when stdin is closed
(the Rust test harness holds the pipe) or after --max-seconds, whichever
comes first.

The "ALMemory" service uses NAOqi 2.8 method names and signatures for the
methods naoforce needs (getData, getListData, insertData overloads,
insertListData, raiseEvent, subscriber, getDataListName, ...). Action ids are
whatever the binding assigns (alphabetical order of the Python attribute
names) and deliberately differ from a real NAO: clients must look methods up
by name and signature. About 30 keys of mixed types are pre-filled.

Known differences from a real ALMemory: Python floats travel as 'd' and ints
as 'l' inside dynamics (NAOqi's C++ ALValue most likely sends 'f' and 'i');
error texts contain a Python traceback.
"""

import argparse
import os
import sys
import threading

# libqi logs to stdout; keep stdout for the endpoint line only by moving the
# process's fd 1 to stderr before libqi is loaded.
ENDPOINT_OUT = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)

import qi  # noqa: E402

JOINTS = [
    "HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw",
    "LElbowRoll", "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch",
    "LAnklePitch", "LAnkleRoll", "RHipRoll", "RHipPitch", "RKneePitch",
    "RAnklePitch", "RAnkleRoll", "RShoulderPitch", "RShoulderRoll",
    "RElbowYaw", "RElbowRoll",
]


def initial_store():
    store = {}
    for i, joint in enumerate(JOINTS):
        key = "Device/SubDeviceList/%s/Position/Sensor/Value" % joint
        store[key] = round(0.05 * (i - 10), 4)
    for side in ("L", "R"):
        for pos in ("FrontLeft", "FrontRight", "RearLeft", "RearRight"):
            key = "Device/SubDeviceList/%sFoot/FSR/%s/Sensor/Value" % (side, pos)
            store[key] = 0.5 if side == "L" else 0.25
    store["Device/SubDeviceList/Battery/Charge/Sensor/Value"] = 0.75
    store["RobotConfig/Body/Type"] = "nao"
    store["RobotConfig/Body/BaseVersion"] = "V6"
    store["Naoforce/Test/Int"] = 42
    store["Naoforce/Test/Negative"] = -7
    store["Naoforce/Test/Bool"] = True
    store["Naoforce/Test/FloatList"] = [1.5, -2.25, 3.0]
    return store


class Subscriber(object):
    def __init__(self):
        self.signal = qi.Signal("(m)")


class ALMemory(object):
    def __init__(self):
        self._lock = threading.Lock()
        self._store = initial_store()
        self._subscribers = {}

    @qi.nobind
    def _set(self, key, value):
        with self._lock:
            self._store[key] = value
            sub = self._subscribers.get(key)
        if sub is not None:
            sub.signal(value)

    @qi.nobind
    def _get(self, key):
        with self._lock:
            if key not in self._store:
                raise RuntimeError("ALMemory::getData: key not found: %s" % key)
            return self._store[key]

    @qi.bind("m", ("s",), methodName="getData")
    def get_data(self, key):
        return self._get(key)

    @qi.bind("m", ("s", "i"), methodName="getData")
    def get_data_deprecated(self, key, _unused):
        return self._get(key)

    @qi.bind("m", ("m",), methodName="getListData")
    def get_list_data(self, keys):
        with self._lock:
            return [self._store.get(k) for k in keys]

    @qi.bind("[s]", (), methodName="getDataListName")
    def get_data_list_name(self):
        with self._lock:
            return sorted(self._store)

    @qi.bind("[s]", ("s",), methodName="getDataList")
    def get_data_list(self, pattern):
        with self._lock:
            return sorted(k for k in self._store if pattern in k)

    @qi.bind("s", ("s",), methodName="getType")
    def get_type(self, key):
        v = self._get(key)
        return type(v).__name__

    @qi.bind("v", ("s", "i"), methodName="insertData")
    def insert_int(self, key, value):
        self._set(key, value)

    @qi.bind("v", ("s", "f"), methodName="insertData")
    def insert_float(self, key, value):
        self._set(key, value)

    @qi.bind("v", ("s", "s"), methodName="insertData")
    def insert_string(self, key, value):
        self._set(key, value)

    @qi.bind("v", ("s", "m"), methodName="insertData")
    def insert_dynamic(self, key, value):
        self._set(key, value)

    @qi.bind("v", ("m",), methodName="insertListData")
    def insert_list_data(self, pairs):
        for pair in pairs:
            self._set(pair[0], pair[1])

    @qi.bind("v", ("s", "m"), methodName="raiseEvent")
    def raise_event(self, key, value):
        self._set(key, value)

    @qi.bind("v", ("s",), methodName="declareEvent")
    def declare_event(self, key):
        with self._lock:
            self._store.setdefault(key, None)

    @qi.bind("v", ("s",), methodName="removeData")
    def remove_data(self, key):
        with self._lock:
            self._store.pop(key, None)

    @qi.bind("o", ("s",), methodName="subscriber")
    def subscriber(self, key):
        with self._lock:
            sub = self._subscribers.get(key)
            if sub is None:
                sub = Subscriber()
                self._subscribers[key] = sub
            return sub

    @qi.bind("b", (), methodName="ping")
    def ping(self):
        return True

    @qi.bind("s", (), methodName="version")
    def version(self):
        return "2.8-naoforce-peer"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-seconds", type=float, default=120.0)
    ap.add_argument("--separate-session", action="store_true",
                    help="host ALMemory in a second session listening on its own port and "
                         "registered with the first one's ServiceDirectory (like a service "
                         "living in another NAOqi process)")
    args = ap.parse_args()

    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:0")
    endpoint = [e for e in session.endpoints() if e.startswith("tcp://127.0.0.1:")][0]
    memory = ALMemory()
    host = session
    if args.separate_session:
        host = qi.Session()
        host.connect(endpoint)
        host.listen("tcp://127.0.0.1:0")
    host.registerService("ALMemory", memory)
    ENDPOINT_OUT.write(endpoint + "\n")
    ENDPOINT_OUT.flush()

    done = threading.Event()

    def watch_stdin():
        try:
            while sys.stdin.read(1024):
                pass
        except Exception:
            pass
        done.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    done.wait(args.max_seconds)
    if host is not session:
        host.close()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
