#!/usr/bin/env python3
"""Soak of `glint serve --camera sim` with kill -9 (issue #16 "Also"; a bounded loopback run).

Runs capture + pick + reads against one store for a fixed time, kills the daemon with SIGKILL
every `--kill-every` seconds and starts it again at once, then checks that every acknowledged
scene (a 201 from POST capture or the `scene` of a 201 from POST picks) and every acknowledged
pick is still there after a last restart, with readable images, and that `glint store check`
finds no damage. Connection errors while the daemon is down are counted, not failures; any 5xx
from a running daemon is a failure.

- reads: open loop at `--rate` req/s (status, scenes, health, picks, a scene's record and its
  rgb.png), `--connections` keep-alive connections;
- captures every `--capture-every` s and picks (sim_instance 0 of the latest acknowledged
  scene) every `--pick-every` s, each with an `Idempotency-Key`: an attempt without an answer
  is retried with the same key until the daemon answers (its result then counts).

    cargo build --release --bin glint      # or --binary target/debug/glint
    python3 bench/soak.py --duration 600 --rate 500 --kill-every 60

Exit status 0 only when nothing acknowledged was lost. stdlib only; shares bench/load.py's
helpers.
"""

import argparse
import http.client
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import (REQUEST_TIMEOUT_S, TOKEN, free_port, glint_binary, one_request as request,  # noqa: E402
                  percentile)

# Seconds to wait for a restarted daemon's first live frame.
STARTUP_TIMEOUT_S = 120.0
# Seconds between retries of an unanswered capture or pick.
RETRY_PAUSE_S = 0.2
# A capture or pick is given up after this many unanswered attempts.
MAX_ATTEMPTS = 50
AUTH = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"



class Daemon:
    """The glint process: started, killed with SIGKILL, started again on the same store."""

    def __init__(self, binary, workdir, port):
        self.binary, self.workdir, self.port = binary, workdir, port
        self.config = workdir / "glint.toml"
        self.config.write_text(
            f'[server]\nlisten = "127.0.0.1:{port}"\nauth_token = "{TOKEN}"\n'
            'drain_timeout_s = 2.0\n'
        )
        self.store = workdir / "store"
        self.log = open(workdir / "server.log", "ab")
        self.proc = None
        self.starts = []  # seconds from spawn to the first live frame

    def start(self):
        t = time.monotonic()
        self.proc = subprocess.Popen(
            [str(self.binary), "serve", "--config", str(self.config), "--camera", "sim",
             "--store", str(self.store)],
            stdout=self.log, stderr=subprocess.STDOUT,
        )
        while True:
            if self.proc.poll() is not None:
                raise SystemExit(f"glint serve exited with {self.proc.returncode}; "
                                 f"log: {self.workdir / 'server.log'}")
            try:
                if request(self.port, "GET", "/api/v1/live/rgb.png")[0] == 200:
                    self.starts.append(time.monotonic() - t)
                    return
            except (OSError, http.client.HTTPException):
                pass
            if time.monotonic() - t > STARTUP_TIMEOUT_S:
                self.proc.kill()
                raise SystemExit(f"no live frame within {STARTUP_TIMEOUT_S} s after a restart")
            time.sleep(0.05)

    def kill9(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None


class Ledger:
    """What the daemon acknowledged, and what went wrong."""

    def __init__(self):
        self.lock = threading.Lock()
        self.scenes = set()
        self.picks = []  # (scene_id, time_unix_ms, next_scene_id)
        self.latest = None
        self.counts = {}
        self.failures = []
        self.read_latency = []

    def count(self, what):
        with self.lock:
            self.counts[what] = self.counts.get(what, 0) + 1

    def fail(self, what):
        with self.lock:
            if len(self.failures) < 50:
                self.failures.append(what)
        self.count("failures")


def reader(port, ledger, schedule, stop):
    conn = None
    while not stop.is_set():
        due = schedule()
        if due is None:
            return
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        with ledger.lock:
            scenes = list(ledger.scenes)
        paths = ["/api/v1/status", "/api/v1/scenes", "/api/v1/health", "/api/v1/picks"]
        if scenes:
            sid = random.choice(scenes)
            paths += [f"/api/v1/scenes/{sid}", f"/api/v1/scenes/{sid}/rgb.png?max_width=64"]
        path = random.choice(paths)
        try:
            if conn is None:
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=REQUEST_TIMEOUT_S)
            conn.request("GET", path)
            r = conn.getresponse()
            r.read()
            ledger.read_latency.append(time.monotonic() - due)
            ledger.count(f"read {r.status}")
            if r.status >= 500:
                ledger.fail(f"GET {path}: {r.status}")
            if r.getheader("connection", "").lower() == "close":
                conn.close()
                conn = None
        except (OSError, http.client.HTTPException):
            ledger.count("read unanswered (daemon down)")
            if conn is not None:
                conn.close()
            conn = None


def code_of(body):
    try:
        return json.loads(body)["error"]["code"]
    except (ValueError, KeyError, TypeError):
        return "?"


def mutate(port, ledger, path, body, stop):
    """POST with an Idempotency-Key until answered; the decoded 201 body, or None."""
    key = str(uuid.uuid4())
    headers = dict(AUTH, **{"Idempotency-Key": key})
    for attempt in range(MAX_ATTEMPTS):
        try:
            status, reply = request(port, "POST", path, json.dumps(body).encode(), headers)
        except (OSError, http.client.HTTPException):
            ledger.count(f"{path} unanswered attempt")
            if stop.is_set() and attempt > 0:
                return None
            time.sleep(RETRY_PAUSE_S)
            continue
        code = "" if status == 201 else f" {code_of(reply)}"
        ledger.count(f"{path} {status}{code}" + (" (retried)" if attempt else ""))
        if status >= 500 and status != 503 and status != 507:
            ledger.fail(f"POST {path}: {status} {reply[:200]!r}")
        return json.loads(reply) if status == 201 else None
    ledger.count(f"{path} given up")
    return None


def capturer(port, ledger, every_s, stop):
    while not stop.wait(every_s):
        scene = mutate(port, ledger, "/api/v1/capture", {"note": "soak"}, stop)
        if scene is not None:
            with ledger.lock:
                ledger.scenes.add(scene["id"])
                ledger.latest = scene["id"]


def picker(port, ledger, every_s, stop):
    while not stop.wait(every_s):
        with ledger.lock:
            latest = ledger.latest
        if latest is None:
            continue
        reply = mutate(port, ledger, "/api/v1/picks", {"scene_id": latest, "sim_instance": 0},
                       stop)
        if reply is not None:
            pick, scene = reply["pick"], reply.get("scene")
            with ledger.lock:
                ledger.picks.append((pick["scene_id"], pick["time_unix_ms"],
                                     pick.get("next_scene_id")))
                if scene is not None:
                    ledger.scenes.add(scene["id"])
                    ledger.latest = scene["id"]


def all_picks(port):
    out, offset = set(), 0
    while True:
        status, body = request(port, "GET", f"/api/v1/picks?offset={offset}&limit=500")
        if status != 200:
            raise SystemExit(f"GET picks: {status}")
        page = json.loads(body)
        for p in page["picks"]:
            out.add((p["scene_id"], p["time_unix_ms"], p.get("next_scene_id")))
        offset += len(page["picks"])
        if not page["picks"] or offset >= page["total"]:
            return out


def verify(daemon, ledger):
    """Lost scenes and picks after a clean restart."""
    lost_scenes, bad_images = [], []
    for sid in sorted(ledger.scenes):
        status, _ = request(daemon.port, "GET", f"/api/v1/scenes/{sid}")
        if status != 200:
            lost_scenes.append((sid, status))
            continue
        status, png = request(daemon.port, "GET", f"/api/v1/scenes/{sid}/rgb.png")
        if status != 200 or not png.startswith(PNG_MAGIC):
            bad_images.append((sid, status))
    stored = all_picks(daemon.port)
    lost_picks = [p for p in ledger.picks if p not in stored]
    dangling = [p for p in ledger.picks if p[2] is not None and p[2] not in ledger.scenes]
    return lost_scenes, bad_images, lost_picks, dangling


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    ap.add_argument("--rate", type=float, default=500.0, help="read requests/s (default 500)")
    ap.add_argument("--kill-every", type=float, default=60.0, help="seconds between kill -9")
    ap.add_argument("--capture-every", type=float, default=1.0, help="seconds between captures")
    ap.add_argument("--pick-every", type=float, default=2.0, help="seconds between picks")
    ap.add_argument("--connections", type=int, default=16, help="read connections")
    ap.add_argument("--binary", default=None, help="glint binary (default target/release/glint)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--seed", type=int, default=16, help="seed of the read mix")
    args = ap.parse_args()
    random.seed(args.seed)
    binary = glint_binary(ap, args.binary)

    workdir = Path(tempfile.mkdtemp(prefix="glint-soak-"))
    daemon = Daemon(binary, workdir, free_port())
    daemon.start()
    ledger = Ledger()
    stop = threading.Event()
    total = int(args.rate * args.duration)
    t0 = time.monotonic() + 0.2
    counter, lock = {"i": 0}, threading.Lock()

    def schedule():
        with lock:
            i = counter["i"]
            if i >= total:
                return None
            counter["i"] = i + 1
        return t0 + i / args.rate

    threads = [threading.Thread(target=reader, args=(daemon.port, ledger, schedule, stop))
               for _ in range(args.connections)]
    threads.append(threading.Thread(target=capturer,
                                    args=(daemon.port, ledger, args.capture_every, stop)))
    threads.append(threading.Thread(target=picker,
                                    args=(daemon.port, ledger, args.pick_every, stop)))
    load_start = os.getloadavg()
    loads = []
    for t in threads:
        t.start()
    kills = 0
    end = t0 + args.duration
    next_kill = t0 + args.kill_every
    while time.monotonic() < end:
        time.sleep(min(1.0, max(0.0, min(next_kill, end) - time.monotonic())))
        loads.append(os.getloadavg()[0])
        if time.monotonic() >= next_kill and time.monotonic() < end:
            daemon.kill9()
            kills += 1
            daemon.start()
            next_kill += args.kill_every
    stop.set()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - t0
    load_end = os.getloadavg()
    # A last kill -9, then a clean start to check against, then a clean stop and the check.
    daemon.kill9()
    kills += 1
    daemon.start()
    lost_scenes, bad_images, lost_picks, dangling = verify(daemon, ledger)
    stop_status = daemon.stop()
    check = subprocess.run([str(binary), "store", "check", "--store", str(daemon.store)],
                           capture_output=True, text=True)

    lat = sorted(ledger.read_latency)
    reads = sum(v for k, v in ledger.counts.items() if k.startswith("read "))
    figures = {
        "command": " ".join(sys.argv), "binary": str(binary), "duration_s": args.duration,
        "elapsed_s": elapsed, "kill9": kills, "restart_s_max": max(daemon.starts),
        "restart_s_mean": sum(daemon.starts) / len(daemon.starts),
        "reads": reads, "read_rate": reads / elapsed,
        "read_p50_ms": percentile(lat, 50) * 1e3, "read_p99_ms": percentile(lat, 99) * 1e3,
        "acknowledged_scenes": len(ledger.scenes), "acknowledged_picks": len(ledger.picks),
        "lost_scenes": lost_scenes, "unreadable_images": bad_images, "lost_picks": lost_picks,
        "picks_with_unacknowledged_next_scene": len(dangling),
        "server_5xx": ledger.failures, "counts": ledger.counts,
        "store_check_status": check.returncode, "store_check": check.stdout[-2000:],
        "sigterm_exit_status": stop_status,
        "loadavg_start": load_start, "loadavg_end": load_end,
        "loadavg_1m_mean": sum(loads) / max(1, len(loads)), "cpus": os.cpu_count(),
    }
    print(json.dumps({k: v for k, v in figures.items() if k != "store_check"}, indent=1))
    ok = not (lost_scenes or bad_images or lost_picks or ledger.failures or check.returncode)
    print(f"glint soak: {elapsed:.0f} s, {kills} kill -9, {reads} reads "
          f"({reads / elapsed:.0f}/s), {len(ledger.scenes)} acknowledged scenes and "
          f"{len(ledger.picks)} picks: {len(lost_scenes)} scenes and {len(lost_picks)} picks "
          f"lost, {len(ledger.failures)} server errors, store check exit "
          f"{check.returncode}: {'PASS' if ok else 'FAIL'}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    if ok:
        shutil.rmtree(workdir, ignore_errors=True)
    else:
        print(f"kept {workdir} (server.log, store)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
