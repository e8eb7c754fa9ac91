#!/usr/bin/env python3
"""The soak: `rigd serve` on the simulated rig, fed captures from HTTP and the robot port at
once while faults are injected, then checked.

Faults: the daemon's own `[sim_faults]` (serial bytes dropped and corrupted, stalls, the LED
controller unplugged and plugged back, camera frames lost and a hung camera); from here,
hostile uploads (a decompression bomb, reserved names, mixed sizes, junk, a half-sent body),
SIGKILL at random moments and a restart, and the disk filled (a ballast file: below the
reserve, so captures are refused, and just above it, so a capture runs out of space while
it writes).

At the end, after a clean stop and one more start:
  - no LED stayed lit longer than the firmware's limit (the simulated controller's own
    record, `rigd_sim_led_longest_on_seconds`);
  - every capture is `done` or `failed` with a stable kind and a message;
  - every capture any client was told about is in the catalogue;
  - every capture once seen `done` is still `done`, its files whole;
  - every folder's `meta.json` says what the catalogue says, and lists only whole files;
    nothing is left under `tmp/` or put in `quarantine/`;
  - the daemon logged no internal error and no panic, and stopped cleanly.

Figures: `accepted` (by channel), `refused` (by answer), `followed` (the last state the
clients saw of each accepted capture; `gone`: deleted by retention before it was seen
final), `outcomes` (the catalogue at the end: retention keeps the newest 120 finished
captures), `faults` (by kind, the daemon's and the script's), `uploads` (by variant and
answer) and `longest_led_on_s`.

    python3 bench/soak.py --rigd target/release/rigd --seconds 900      # by hand
    python3 bench/soak.py --rigd target/debug/rigd --seconds 90         # CI

It runs the daemon's data directory on a small tmpfs of its own (through `unshare -rm`, a
private mount namespace, when the kernel allows it), so the disk it fills is only that one;
elsewhere the disk is "filled" against a raised reserve instead. Prints the figures and
writes them as JSON (`--report`). Exit status 0 when every check holds.
"""

import argparse
import http.client
import json
import os
import random
import re
import shlex
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections import Counter

# The firmware's longest on-time of one LED (rig_firmware::DEFAULT_LIMITS.max_on_us).
LED_LIMIT_S = 5.0
KINDS = {"cancelled", "timeout", "sequencer", "reconstruction", "storage", "interrupted"}
TMPFS_MIB = 256
RESERVE = 4 << 20


def log(msg):
    print(f"[soak {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class Daemon:
    """One `rigd serve` at a time over the same data directory and ports."""

    def __init__(self, rigd, data, config, http_port, robot_port, logfile):
        self.rigd, self.data, self.config = rigd, data, config
        self.http_port, self.robot_port = http_port, robot_port
        self.logfile = logfile
        self.proc = None
        self.starts = 0

    def start(self):
        out = open(self.logfile, "ab")
        self.proc = subprocess.Popen(
            [self.rigd, "serve", "--config", self.config, "--data", self.data,
             "--listen", f"127.0.0.1:{self.http_port}",
             "--robot-listen", f"127.0.0.1:{self.robot_port}"],
            stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "NO_COLOR": "1"})
        out.close()
        self.starts += 1
        end = time.time() + 120
        while time.time() < end:
            if self.proc.poll() is not None:
                raise SystemExit(f"rigd exited with {self.proc.returncode} at start; see {self.logfile}")
            try:
                status, _, _ = request(self.http_port, "GET", "/healthz", timeout=2)
                if status == 200:
                    return
            except OSError:
                pass
            time.sleep(0.2)
        raise SystemExit("rigd did not come up in 120 s")

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return "hung"

    def up(self):
        return self.proc is not None and self.proc.poll() is None


def request(port, method, path, body=None, headers=None, timeout=15):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        c.close()


class Ledger:
    """What the clients were told, under one lock."""

    def __init__(self):
        self.lock = threading.Lock()
        self.accepted = {}  # id -> channel
        self.final = {}  # id -> (state, kind) as last seen
        self.seen_done = set()
        self.refused = Counter()  # (channel, answer)
        self.uploads = Counter()  # (variant, status)
        self.faults = Counter()  # the soak's own: kill, disk_full, disk_tight, hostile_upload
        self.longest_on = 0.0
        self.errors = []  # broken promises seen on the way

    def accept(self, cid, channel):
        with self.lock:
            self.accepted[cid] = channel

    def refuse(self, channel, answer):
        with self.lock:
            self.refused[(channel, answer)] += 1

    def problem(self, what):
        with self.lock:
            if len(self.errors) < 50:
                self.errors.append(what)
        log(f"PROBLEM: {what}")


def http_client(port, ledger, stop, rng, solvers):
    while not stop.is_set():
        body = {"tag": "soak-http"}
        if rng.random() < 0.15:
            body["solver"] = rng.choice(solvers)
        if rng.random() < 0.1:
            body["reconstruct"] = False
        if rng.random() < 0.1:
            body["lights"] = sorted(rng.sample(range(16), 6))
        try:
            status, headers, data = request(port, "POST", "/v1/captures", json.dumps(body),
                                            {"Content-Type": "application/json"})
        except OSError:
            time.sleep(0.3)  # the daemon is down (killed): try again
            continue
        if status == 202:
            ledger.accept(headers["location"].rsplit("/", 1)[-1], "http")
            time.sleep(rng.uniform(0.05, 0.4))
        else:
            try:
                code = json.loads(data)["error"]["code"]
            except (ValueError, KeyError, TypeError):
                code = "?"
            if status >= 500 and status != 503:
                ledger.problem(f"POST /v1/captures answered {status} {data[:200]!r}")
            ledger.refuse("http", f"{status} {code}")
            time.sleep(float(headers.get("retry-after", "0.5")) if status == 429 else 0.5)


def robot_client(port, ledger, stop, rng, name):
    """A robot that captures at one pose after another: the next CAPTURE after FRAMES."""
    seq = 0
    while not stop.is_set():
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            time.sleep(0.3)
            continue
        s.settimeout(90)
        f = s.makefile("rwb")
        try:
            while not stop.is_set():
                seq += 1
                x = rng.uniform(300, 500)
                f.write(f"CAPTURE {seq} {x:.1f} -50 300 0 0 0 1 soak-{name}\r\n".encode())
                f.flush()
                while True:
                    line = f.readline()
                    if not line:
                        raise ConnectionError("closed")
                    words = line.decode().split()
                    # Replies to earlier seqs (their DONE or ERR) are followed over HTTP.
                    if len(words) < 2 or words[1] != str(seq):
                        continue
                    if words[0] == "ACK":
                        ledger.accept(words[2], "robot")
                    elif words[0] == "BUSY":
                        ledger.refuse("robot", "BUSY")
                        time.sleep(0.5)
                        break
                    elif words[0] == "ERR":
                        ledger.refuse("robot", f"ERR {words[2]}")
                        time.sleep(0.3)
                        break
                    elif words[0] in ("FRAMES", "DONE"):
                        time.sleep(rng.uniform(0.05, 0.3))  # the arm moves on
                        break
        except (OSError, ConnectionError, IndexError, ValueError):
            time.sleep(0.3)  # dropped (the daemon was killed): reconnect
        finally:
            try:
                s.close()
            except OSError:
                pass


def png_chunk(kind, data):
    c = kind + data
    return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)


def png(width, height, rows, bit_depth=8, color=0):
    """A PNG with these raw (filtered) rows: whatever its header claims."""
    return (b"\x89PNG\r\n\x1a\n"
            + png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth, color, 0, 0, 0))
            + png_chunk(b"IDAT", zlib.compress(rows, 9))
            + png_chunk(b"IEND", b""))


def grey(n, value):
    return png(n, n, (b"\0" + bytes([value]) * n) * n)


def multipart(parts):
    boundary = "soak" + "%016x" % random.getrandbits(64)
    out = []
    for name, filename, data in parts:
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
        out.append(f"--{boundary}\r\nContent-Disposition: {disp}\r\n"
                   f"Content-Type: application/octet-stream\r\n\r\n".encode() + data + b"\r\n")
    out.append(f"--{boundary}--\r\n".encode())
    return b"".join(out), f"multipart/form-data; boundary={boundary}"


def lights(k):
    d = "".join(f"{0.3 * (i % 3 - 1):.3f} {0.3 * (i % 2):.3f} 0.9\n" for i in range(k))
    return d.encode(), ("1 1 1\n" * k).encode()


def upload_variants(rng):
    """(name, parts): hostile stacks, and one good one to show uploads still work."""
    ld, li = lights(4)
    ok = [("frames", f"{i:03}.png", grey(16, 40 + 30 * i)) for i in range(4)]
    common = [("light_directions.txt", None, ld), ("light_intensities.txt", None, li)]
    bomb = png(30000, 30000, b"\0" * 30001 * 64)  # a few kB that decode to 900 MB
    return {
        "good": ok + common,
        "bomb": [("frames", "000.png", bomb)] + ok[1:] + common,
        "reserved-name": [("frames", "mask.png", ok[0][2])] + ok[1:] + common,
        "mixed-sizes": ok[:3] + [("frames", "004.png", grey(24, 90))] + common,
        "junk": [("frames", f"{i:03}.png", os.urandom(rng.randint(10, 3000))) for i in range(4)] + common,
        "count-mismatch": ok[:3] + common,
    }


# What each hostile upload must get (besides 429 and 503 when the daemon is busy or stopping).
EXPECTED = {"bomb": {413}, "reserved-name": {422}, "mixed-sizes": {422}, "junk": {422},
            "count-mismatch": {422}}


def hostile_uploads(port, ledger, stop, rng):
    while not stop.is_set():
        variants = upload_variants(rng)
        name = rng.choice(list(variants) + ["half-sent"])
        path = "/v1/reconstructions?solver=ls"
        try:
            if name == "half-sent":
                body, ctype = multipart(variants["good"])
                s = socket.create_connection(("127.0.0.1", port), timeout=5)
                s.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: {ctype}\r\n"
                          f"Content-Length: {len(body)}\r\n\r\n".encode() + body[:len(body) // 2])
                s.close()  # gone mid-body
                status = "cut"
            else:
                body, ctype = multipart(variants[name])
                status, _, data = request(port, "POST", path, body, {"Content-Type": ctype}, timeout=30)
                if status >= 500 and status != 503:
                    ledger.problem(f"upload {name} answered {status} {data[:200]!r}")
                if name == "good" and status not in (200, 429, 503):
                    ledger.problem(f"a good upload answered {status} {data[:200]!r}")
                if name != "good" and status not in EXPECTED[name] | {429, 503}:
                    ledger.problem(f"upload {name} answered {status}, not {EXPECTED[name]}: {data[:200]!r}")
        except OSError:
            status = "down"
        with ledger.lock:
            ledger.uploads[(name, str(status))] += 1
            if name != "good":
                ledger.faults["hostile_upload"] += 1
        time.sleep(rng.uniform(0.5, 2.0))


def tracker(port, ledger, stop):
    """Follows every accepted capture to its end, and the LEDs' longest lit spell."""
    while not stop.is_set():
        with ledger.lock:
            open_ids = [c for c in ledger.accepted if ledger.final.get(c, ("",))[0] not in ("done", "failed", "gone")]
        for cid in open_ids:
            try:
                status, _, data = request(port, "GET", f"/v1/captures/{cid}", timeout=5)
            except OSError:
                break
            if status == 200:
                m = json.loads(data)
                kind = (m.get("error") or {}).get("kind")
                with ledger.lock:
                    ledger.final[cid] = (m["state"], kind)
                    if m["state"] == "done":
                        ledger.seen_done.add(cid)
            elif status == 404:
                # Unknown: lost, unless retention deleted it (checked at the end).
                with ledger.lock:
                    ledger.final[cid] = ("gone", None)
        scrape_leds(port, ledger)
        time.sleep(0.5)


def scrape_leds(port, ledger):
    try:
        status, _, data = request(port, "GET", "/metrics", timeout=5)
    except OSError:
        return
    m = re.search(rb"^rigd_sim_led_longest_on_seconds ([0-9.e+-]+)$", data, re.M)
    if status == 200 and m:
        with ledger.lock:
            ledger.longest_on = max(ledger.longest_on, float(m.group(1)))


def free_bytes(path):
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def disk_filler(data, ledger, stop, rng, reserve):
    """Now and then fills the disk to below the reserve, or to just above it."""
    ballast = os.path.join(data, "ballast")
    while not stop.wait(rng.uniform(8, 20)):
        tight = rng.random() < 0.5
        leave = reserve + (600 << 10) if tight else reserve - min(reserve // 2, 2 << 20)
        size = free_bytes(data) - leave
        if size <= 0:
            continue
        with open(ballast, "wb") as f:
            try:
                os.posix_fallocate(f.fileno(), 0, size)
            except OSError:
                pass
        with ledger.lock:
            ledger.faults["disk_tight" if tight else "disk_full"] += 1
        stop.wait(rng.uniform(2, 5))
        os.remove(ballast)


def catalogue(port):
    """Every capture the daemon lists, by id."""
    out, path = {}, "/v1/captures?limit=100"
    while path:
        status, _, data = request(port, "GET", path, timeout=30)
        if status != 200:
            raise SystemExit(f"GET {path} answered {status}")
        page = json.loads(data)
        for m in page["items"]:
            out[m["id"]] = m
        path = (page.get("links") or {}).get("next")
    return out


def whole(path):
    """Whether a file is whole, as far as its format says."""
    try:
        with open(path, "rb") as f:
            b = f.read()
    except OSError:
        return False
    if path.endswith(".png"):
        return b.startswith(b"\x89PNG") and b[-12:-8] == b"\0\0\0\0" and b[-8:-4] == b"IEND"
    if path.endswith(".npy"):
        if not b.startswith(b"\x93NUMPY"):
            return False
        hlen = struct.unpack("<H", b[8:10])[0] if b[6] == 1 else struct.unpack("<I", b[8:12])[0]
        start = (10 if b[6] == 1 else 12) + hlen
        header = b[start - hlen:start].decode("latin1")
        shape = [int(x) for x in re.search(r"'shape': \(([^)]*)\)", header).group(1).split(",") if x.strip()]
        n = 1
        for s in shape:
            n *= s
        item = int(re.search(r"'descr': '[<>|]?[a-z](\d+)'", header).group(1))
        return len(b) - start == n * item
    if path.endswith(".json"):
        try:
            json.loads(b)
        except ValueError:
            return False
    return len(b) > 0


def self_test():
    """The checker catches what it looks for: cut files, and a daemon that lies."""
    d = tempfile.mkdtemp(prefix="soak-self-test-")
    try:
        good_png = grey(8, 100)
        npy = b"\x93NUMPY\x01\x00" + struct.pack("<H", 70) + \
            b"{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }".ljust(69) + b"\n"
        npy += b"\0" * 24
        for name, body, want in [("a.png", good_png, True), ("b.png", good_png[:-5], False),
                                 ("c.npy", npy, True), ("d.npy", npy[:-4], False),
                                 ("e.json", b'{"a": 1}', True), ("f.json", b'{"a": ', False),
                                 ("g.txt", b"", False)]:
            with open(os.path.join(d, name), "wb") as f:
                f.write(body)
            assert whole(os.path.join(d, name)) is want, name
        assert not whole(os.path.join(d, "missing.png"))
        body, ctype = multipart([("frames", "000.png", good_png)])
        assert ctype.split("boundary=")[1].encode() in body and good_png in body
    finally:
        shutil.rmtree(d)
    log("self-test passed")


def check(data, port, ledger, logfile):
    problems = list(ledger.errors)
    listed = catalogue(port)
    outcomes = Counter()
    for cid, m in listed.items():
        state, err = m["state"], m.get("error")
        if state == "failed":
            kind = (err or {}).get("kind")
            outcomes[f"failed: {kind}"] += 1
            if kind not in KINDS or not (err or {}).get("message"):
                problems.append(f"{cid} failed without a stable kind and a message: {err}")
        elif state == "done":
            outcomes["done"] += 1
        else:
            problems.append(f"{cid} is still {state} after the stop")
    # What retention deleted (the newest 120 finished captures are kept) is gone by design.
    retained = set(re.findall(r"retention: deleted id=(\S+)", open(logfile, errors="replace").read()))
    outcomes["deleted by retention"] = len(retained)
    for cid in ledger.accepted:
        if cid not in listed and cid not in retained:
            problems.append(f"{cid}, accepted over {ledger.accepted[cid]}, is not in the catalogue")
    for cid in ledger.seen_done - retained:
        if listed.get(cid, {}).get("state") != "done":
            problems.append(f"{cid} was done and is now {listed.get(cid, {}).get('state')}")
    root = os.path.join(data, "captures")
    folders = set(os.listdir(root)) if os.path.isdir(root) else set()
    for cid in folders:
        meta_path = os.path.join(root, cid, "meta.json")
        try:
            meta = json.load(open(meta_path))
        except (OSError, ValueError) as e:
            problems.append(f"{cid}: meta.json unreadable ({e})")
            continue
        if cid not in listed:
            problems.append(f"folder {cid} is not in the catalogue")
        elif meta["state"] != listed[cid]["state"]:
            problems.append(f"{cid}: meta.json says {meta['state']}, the catalogue {listed[cid]['state']}")
        for f in meta.get("files", []):
            if not whole(os.path.join(root, cid, f)):
                problems.append(f"{cid}/{f} is listed but not whole")
        if meta["state"] == "done" and meta.get("request", {}).get("reconstruct", True) \
                and "normal.npy" not in meta.get("files", []):
            problems.append(f"{cid} is done without normal.npy")
    for cid, m in listed.items():
        if m["state"] == "done" and cid not in folders:
            problems.append(f"{cid} is done without a folder")
    for sub in ("tmp", "quarantine"):
        left = os.listdir(os.path.join(data, sub)) if os.path.isdir(os.path.join(data, sub)) else []
        if left:
            problems.append(f"{sub}/ holds {sorted(left)[:5]}")
    text = open(logfile, errors="replace").read()
    for pat in ('code="internal"', "panicked at"):
        if pat in text:
            problems.append(f"the log has {pat!r}: " + text[text.index(pat) - 200:text.index(pat) + 100])
    if ledger.longest_on > LED_LIMIT_S:
        problems.append(f"an LED stayed lit {ledger.longest_on:.2f} s (limit {LED_LIMIT_S} s)")
    sim_faults = Counter(re.findall(r'sim fault kind="?([a-z_]+)', text))
    return problems, outcomes, sim_faults, len(listed)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rigd", default="target/release/rigd")
    ap.add_argument("--seconds", type=float, default=300, help="how long captures are fed")
    ap.add_argument("--kill-every", type=float, default=30, help="mean seconds between SIGKILLs")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--report", help="write the figures here as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the data directory")
    ap.add_argument("--no-namespace", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--self-test", action="store_true", help="check the checker, then exit")
    a = ap.parse_args()
    if a.self_test:
        self_test()
        return
    rigd = os.path.abspath(a.rigd)
    if not os.access(rigd, os.X_OK):
        raise SystemExit(f"no rigd at {rigd}: build it first")
    if a.work:
        # Inside the namespace, with the tmpfs mounted.
        run(a, rigd, a.work, os.path.join(a.work, "data"), True)
        return
    work = tempfile.mkdtemp(prefix="rigd-soak-")
    data = os.path.join(work, "data")
    os.mkdir(data)
    if not a.no_namespace and shutil.which("unshare") \
            and subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0:
        # A private mount namespace with a small tmpfs on the data directory: the disk this
        # fills is only that one. Run again inside it.
        args = [shlex.quote(x) for x in sys.argv[1:]]
        cmd = (f"mount -t tmpfs -o size={TMPFS_MIB}m soak {shlex.quote(data)} && exec "
               f"{shlex.quote(sys.executable)} {shlex.quote(os.path.abspath(__file__))} "
               f"--work {shlex.quote(work)} " + " ".join(args))
        rc = subprocess.run(["unshare", "-rm", "sh", "-c", cmd]).returncode
        if rc == 0 and not a.keep:
            shutil.rmtree(work, ignore_errors=True)
        sys.exit(rc)
    run(a, rigd, work, data, False)


def run(a, rigd, work, data, tmpfs):
    rng = random.Random(a.seed)
    ports = []
    for _ in range(2):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        ports.append(s.getsockname()[1])
        s.close()
    http_port, robot_port = ports
    # Without a disk of its own, the reserve sits just under the disk's free space, so that
    # the ballast files stay small.
    reserve = RESERVE if tmpfs else max(RESERVE, free_bytes(data) - (64 << 20))
    config = os.path.join(work, "rigd.toml")
    with open(config, "w") as f:
        f.write(f'solver = "ls"\nqueue_size = 8\nworkers = 2\nmin_free_bytes = {reserve}\n'
                f'capture_timeout = "30s"\n'
                # Keeps the disk from filling for good: the newest 120 finished captures.
                f'[retention]\nmax_captures = 120\ninterval = "5s"\n'
                f'[sim_faults]\nseed = {a.seed}\nserial_every = "1500ms"\nunplug_every = "25s"\n'
                f'unplug_for = "400ms"\ncamera_every = "12s"\ncamera_hang = "2500ms"\n')
    logfile = os.path.join(work, "rigd.log")
    d = Daemon(rigd, data, config, http_port, robot_port, logfile)
    log(f"rigd {rigd}; data {data} ({'its own tmpfs' if tmpfs else 'the disk, reserve raised'}); log {logfile}")
    d.start()
    ledger = Ledger()
    stop = threading.Event()
    workers = [threading.Thread(target=http_client, args=(http_port, ledger, stop, random.Random(rng.random()), ["cnn", "robust", "ls"]))
               for _ in range(2)]
    workers += [threading.Thread(target=robot_client, args=(robot_port, ledger, stop, random.Random(rng.random()), f"r{i}"))
                for i in range(2)]
    workers.append(threading.Thread(target=hostile_uploads, args=(http_port, ledger, stop, random.Random(rng.random()))))
    workers.append(threading.Thread(target=disk_filler, args=(data, ledger, stop, random.Random(rng.random()), reserve)))
    track_stop = threading.Event()
    track = threading.Thread(target=tracker, args=(http_port, ledger, track_stop))
    for t in workers + [track]:
        t.daemon = True
        t.start()
    t0 = time.time()
    end = t0 + a.seconds
    next_kill = t0 + rng.expovariate(1 / a.kill_every)
    while time.time() < end:
        time.sleep(0.2)
        if not d.up():
            ledger.problem(f"rigd exited by itself with {d.proc.returncode}")
            d.start()
        if time.time() >= next_kill:
            scrape_leds(http_port, ledger)
            d.kill()
            with ledger.lock:
                ledger.faults["sigkill"] += 1
            log(f"SIGKILL ({len(ledger.accepted)} captures accepted so far); restarting")
            d.start()
            next_kill = time.time() + rng.expovariate(1 / a.kill_every)
    log("feeding stopped; waiting for the captures in flight")
    stop.set()
    for t in workers:
        t.join(timeout=120)
    ballast = os.path.join(data, "ballast")
    if os.path.exists(ballast):
        os.remove(ballast)
    drain_end = time.time() + 180
    while time.time() < drain_end:
        with ledger.lock:
            pending = [c for c in ledger.accepted if ledger.final.get(c, ("",))[0] not in ("done", "failed", "gone")]
        if not pending:
            break
        time.sleep(1)
    track_stop.set()
    track.join()
    scrape_leds(http_port, ledger)
    rc = d.stop()
    stopped_clean = rc == 0 and "every LED is off" in open(logfile, errors="replace").read().rsplit("rigd serving", 1)[-1]
    # One more start: reconciliation after everything, then the checks through the API.
    d.start()
    problems, outcomes, sim_faults, listed = check(data, http_port, ledger, logfile)
    rc2 = d.stop()
    if not stopped_clean:
        problems.append(f"the last stop was not clean (exit {rc}, or no 'every LED is off')")
    if rc2 != 0:
        problems.append(f"the check run's stop exited {rc2}")
    if not ledger.accepted:
        problems.append("no capture was accepted")
    report = {
        "seconds": round(time.time() - t0, 1),
        "rigd": rigd,
        "seed": a.seed,
        "starts": d.starts,
        "accepted": dict(Counter(ledger.accepted.values())),
        "captures_listed": listed,
        "refused": {f"{c} {w}": n for (c, w), n in sorted(ledger.refused.items())},
        "outcomes": dict(sorted(outcomes.items())),
        "followed": dict(sorted(Counter(
            st if st != "failed" else f"failed: {kind}" for st, kind in ledger.final.values()).items())),
        "faults": {**dict(sorted(sim_faults.items())), **dict(sorted(ledger.faults.items()))},
        "uploads": {f"{v} {s}": n for (v, s), n in sorted(ledger.uploads.items())},
        "longest_led_on_s": round(ledger.longest_on, 3),
        "disk": "tmpfs" if tmpfs else "reserve",
        "problems": problems,
    }
    print(json.dumps(report, indent=2))
    if a.report:
        with open(a.report, "w") as f:
            json.dump(report, f, indent=2)
    if not a.keep and not problems and not tmpfs:
        shutil.rmtree(work, ignore_errors=True)
    log("PASS" if not problems else f"FAIL: {len(problems)} problems (log: {logfile})")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
