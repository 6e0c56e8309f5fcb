#!/usr/bin/env python3
"""Bounded loopback load on `glint serve --camera sim` (issue #6 item 8; a benchmark, not a test).

Starts the release binary with a temp config and store on a free 127.0.0.1 port, waits for the
first live frame, then drives the chosen GET routes at a constant total rate for a fixed time
while the simulated camera streams (and, optionally, a capture every few seconds). Reports
p50/p90/p99/max latency per route, errors, achieved rate, the server's RSS over the run, and
the machine's load average (other work on the machine skews every figure).

Open loop: request i is due at t0 + i/rate whatever happened to earlier requests, and its
latency is measured from that due time, so a stalled server shows up as latency instead of
silently lowering the offered rate (no coordinated omission). `sched lag` reports how late the
client itself sent (its own CPU starvation), so client and server delay can be told apart.
Each worker thread keeps one keep-alive HTTP/1.1 connection.

    cargo build --release --bin glint
    python3 bench/load.py --rate 500 --duration 60 --routes status,scenes

Pose queries while the worker reasons (issue 15 item 9): with the routes `next-pick` or `poses`
the script first captures once and waits for that scene's poses; a capture every 2 s then
keeps the reasoning worker busy for the whole run (a pile takes longer than 2 s, so the queue
stays full and drops the oldest waiting scene):

    python3 bench/load.py --rate 500 --duration 60 --routes next-pick,poses,status --capture-every 2

`--reason-priority idle|nice` sets the server's `[reason] priority` (how the reasoning threads
give way; run both back to back to compare them on the same machine state).

stdlib only.
"""

import argparse
import http.client
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ROUTES = {
    "status": "/api/v1/status",
    "scenes": "/api/v1/scenes",
    "health": "/api/v1/health",
    "metrics": "/metrics",
    "live-rgb": "/api/v1/live/rgb.png",
    # Pose queries (issue 15 item 9): the robot's next pick on the newest scene, and the poses
    # of the first posed scene ({posed} is filled in once the worker has stored poses).
    "next-pick": "/api/v1/next-pick",
    "poses": "/api/v1/scenes/{posed}/poses",
}
# Answers that are not errors besides 2xx: next-pick on a scene the worker has not finished
# yet is 409 `no_pose_results`, on a tote with nothing pickable 409 `nothing_pickable`; both
# are what a robot is meant to get (it waits for SSE `poses_ready`), counted per code.
ACCEPTED = {"next-pick": {409}}
# Seconds to wait for the worker's first poses before the pose-query load starts.
POSES_TIMEOUT_S = 600.0
TOKEN = "load-benchmark-token-0123456789abcdef"
# Seconds to wait for the server's first live frame.
STARTUP_TIMEOUT_S = 120.0
# Per-request socket timeout, seconds (a request slower than this counts as an error).
REQUEST_TIMEOUT_S = 10.0
# RSS sampling period, seconds.
RSS_PERIOD_S = 0.25


def glint_binary(ap, given):
    """The glint binary: `given`, else release/glint under $CARGO_TARGET_DIR or target."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    binary = Path(given) if given else target / "release" / "glint"
    if not binary.is_file():
        ap.error(f"no binary at {binary}: cargo build --release --bin glint")
    return binary


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_kib(pid):
    """(VmRSS, VmHWM) of `pid` in KiB, from /proc/<pid>/status."""
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(rest.split()[0])
    return out.get("VmRSS", 0), out.get("VmHWM", 0)


def percentile(sorted_values, q):
    """Nearest-rank percentile of an ascending list (q in 0..100)."""
    if not sorted_values:
        return float("nan")
    k = math.ceil(q / 100.0 * len(sorted_values)) - 1
    return sorted_values[max(0, min(len(sorted_values) - 1, k))]


def one_request(port, method, path, body=None, headers=None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=REQUEST_TIMEOUT_S)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def start_server(binary, camera, workdir, reason_priority=None):
    port = free_port()
    config = workdir / "glint.toml"
    reason = f'[reason]\npriority = "{reason_priority}"\n' if reason_priority else ""
    config.write_text(
        f'[server]\nlisten = "127.0.0.1:{port}"\nauth_token = "{TOKEN}"\ndrain_timeout_s = 2.0\n'
        + reason
    )
    log = open(workdir / "server.log", "wb")
    proc = subprocess.Popen(
        [str(binary), "serve", "--config", str(config), "--camera", camera,
         "--store", str(workdir / "store")],
        stdout=log, stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while True:
        if proc.poll() is not None:
            raise SystemExit(f"glint serve exited with {proc.returncode}; log: {workdir / 'server.log'}")
        try:
            status, _ = one_request(port, "GET", "/api/v1/live/rgb.png")
            if status == 200:
                return proc, port
        except OSError:
            pass
        if time.monotonic() > deadline:
            proc.kill()
            raise SystemExit(f"no live frame within {STARTUP_TIMEOUT_S} s")
        time.sleep(0.1)


class Recorder:
    """Per-route latencies (s), error counts and the client's own send lag."""

    def __init__(self):
        self.lock = threading.Lock()
        self.latency = {}
        self.errors = {}
        self.error_kinds = {}
        self.lag = []
        self.last_done = {}
        self.statuses = {}

    def add(self, route, latency_s, ok, kind=None, lag_s=None, status=None):
        done = time.monotonic()
        with self.lock:
            if status is not None:
                per = self.statuses.setdefault(route, {})
                per[status] = per.get(status, 0) + 1
            self.latency.setdefault(route, []).append(latency_s)
            self.last_done[route] = max(done, self.last_done.get(route, done))
            if not ok:
                self.errors[route] = self.errors.get(route, 0) + 1
                self.error_kinds[kind] = self.error_kinds.get(kind, 0) + 1
            if lag_s is not None:
                self.lag.append(lag_s)


def worker(port, schedule, rec, stop):
    conn = None
    while not stop.is_set():
        job = schedule()
        if job is None:
            break
        due, route, path = job
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        sent = time.monotonic()
        ok, kind, status = False, None, None
        try:
            if conn is None:
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=REQUEST_TIMEOUT_S)
            conn.request("GET", path)
            r = conn.getresponse()
            r.read()
            status = r.status
            ok = 200 <= r.status < 300 or r.status in ACCEPTED.get(route, ())
            kind = None if ok else f"HTTP {r.status}"
            if r.getheader("connection", "").lower() == "close":
                conn.close()
                conn = None
        except (OSError, http.client.HTTPException) as e:
            kind = type(e).__name__
            if conn is not None:
                conn.close()
            conn = None
        rec.add(route, time.monotonic() - due, ok, kind, sent - due, status)
    if conn is not None:
        conn.close()


def capturer(port, every_s, t0, end, rec, stop):
    k = 1
    while not stop.is_set():
        due = t0 + k * every_s
        if due >= end:
            return
        stop.wait(max(0.0, due - time.monotonic()))
        if stop.is_set():
            return
        ok, kind = False, None
        try:
            status, _ = one_request(
                port, "POST", "/api/v1/capture", body=b"{}",
                headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"},
            )
            ok = status == 201
            kind = None if ok else f"HTTP {status}"
        except (OSError, http.client.HTTPException) as e:
            kind = type(e).__name__
        rec.add("capture", time.monotonic() - due, ok, kind)
        k += 1


def wait_for_poses(port):
    """Captures once and waits until the worker stored poses for that scene; returns its id."""
    status, body = one_request(
        port, "POST", "/api/v1/capture", body=b"{}",
        headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"},
    )
    if status != 201:
        raise SystemExit(f"capture for the first poses failed: HTTP {status} {body[:200]!r}")
    scene = json.loads(body)["id"]
    deadline = time.monotonic() + POSES_TIMEOUT_S
    while time.monotonic() < deadline:
        status, body = one_request(port, "GET", f"/api/v1/scenes/{scene}")
        if status == 200 and json.loads(body).get("has_poses"):
            return scene
        time.sleep(0.5)
    raise SystemExit(f"scene {scene} got no poses within {POSES_TIMEOUT_S} s (is reasoning on?)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=500.0, help="total requests/s (default 500)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of load (default 60)")
    ap.add_argument("--routes", default="status,scenes",
                    help=f"comma list of {','.join(ROUTES)} (round robin; default status,scenes)")
    ap.add_argument("--capture-every", type=float, default=5.0,
                    help="seconds between POST /api/v1/capture (0: none; default 5)")
    ap.add_argument("--connections", type=int, default=16,
                    help="worker threads, one keep-alive connection each (default 16)")
    ap.add_argument("--camera", default="sim", help="glint serve --camera (default sim)")
    ap.add_argument("--binary", default=None,
                    help="glint binary (default $CARGO_TARGET_DIR or target, release/glint)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    ap.add_argument("--reason-priority", choices=["idle", "nice"], default=None,
                    help="[reason] priority of the server (default: the server's default, idle)")
    args = ap.parse_args()

    try:
        paths = [(r, ROUTES[r]) for r in args.routes.split(",") if r]
    except KeyError as e:
        ap.error(f"unknown route {e}; choose from {', '.join(ROUTES)}")
    if not paths or args.rate <= 0 or args.duration <= 0 or args.connections < 1:
        ap.error("need at least one route, a positive rate and duration, and one connection")
    binary = glint_binary(ap, args.binary)

    workdir = Path(tempfile.mkdtemp(prefix="glint-load-"))
    proc, port = start_server(binary, args.camera, workdir, args.reason_priority)
    if any("{posed}" in path or route == "next-pick" for route, path in paths):
        t_wait = time.monotonic()
        posed = wait_for_poses(port)
        print(f"first poses: scene {posed} after {time.monotonic() - t_wait:.1f} s", flush=True)
        paths = [(r, path.replace("{posed}", str(posed))) for r, path in paths]
    rec = Recorder()
    stop = threading.Event()
    rss = []  # (t, VmRSS KiB, VmHWM KiB)
    loads = []
    try:
        rss.append((0.0, *rss_kib(proc.pid)))
        total = int(args.rate * args.duration)
        t0 = time.monotonic() + 0.2
        end = t0 + args.duration
        counter = {"i": 0}
        lock = threading.Lock()

        def schedule():
            with lock:
                i = counter["i"]
                if i >= total:
                    return None
                counter["i"] = i + 1
            route, path = paths[i % len(paths)]
            return t0 + i / args.rate, route, path

        threads = [threading.Thread(target=worker, args=(port, schedule, rec, stop), daemon=True)
                   for _ in range(args.connections)]
        if args.capture_every > 0:
            threads.append(threading.Thread(
                target=capturer, args=(port, args.capture_every, t0, end, rec, stop), daemon=True))
        load_start = os.getloadavg()
        for t in threads:
            t.start()
        next_load = t0
        while any(t.is_alive() for t in threads):
            now = time.monotonic()
            rss.append((now - t0, *rss_kib(proc.pid)))
            if now >= next_load:
                loads.append(os.getloadavg()[0])
                next_load = now + 5.0
            if now > end + 2 * REQUEST_TIMEOUT_S:
                stop.set()
            time.sleep(RSS_PERIOD_S)
        finished = time.monotonic()
        load_end = os.getloadavg()
        rss.append((finished - t0, *rss_kib(proc.pid)))
    finally:
        stop.set()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    elapsed = finished - t0
    result = {"command": " ".join(sys.argv), "binary": str(binary), "rate": args.rate,
              "duration_s": args.duration, "connections": args.connections,
              "capture_every_s": args.capture_every, "elapsed_s": elapsed, "routes": {}}
    print(f"glint load: {args.rate:g} req/s for {args.duration:g} s over {args.connections} "
          f"keep-alive connections, routes {args.routes}, capture every {args.capture_every:g} s")
    print(f"{'route':<10}{'requests':>9}{'errors':>8}{'req/s':>9}"
          f"{'p50 ms':>9}{'p90 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    all_lat = []
    get_done = max((rec.last_done.get(r, t0) for r, _ in paths), default=t0)
    for route in [r for r, _ in paths] + (["capture"] if args.capture_every > 0 else []):
        if route in result["routes"]:
            continue
        lat = sorted(rec.latency.get(route, []))
        if route != "capture":
            all_lat.extend(lat)
        row = {"requests": len(lat), "errors": rec.errors.get(route, 0),
               "rate": len(lat) / max(1e-9, rec.last_done.get(route, t0) - t0),
               **{f"p{q}_ms": percentile(lat, q) * 1e3 for q in (50, 90, 99)},
               "max_ms": (lat[-1] * 1e3) if lat else float("nan")}
        row["statuses"] = rec.statuses.get(route, {})
        result["routes"][route] = row
        print(f"{route:<10}{row['requests']:>9}{row['errors']:>8}{row['rate']:>9.1f}"
              f"{row['p50_ms']:>9.2f}{row['p90_ms']:>9.2f}{row['p99_ms']:>9.2f}{row['max_ms']:>9.1f}")
    for route, per in sorted(rec.statuses.items()):
        codes = ", ".join(f"{code}: {n}" for code, n in sorted(per.items()))
        print(f"  {route} answers: {codes}")
    all_lat.sort()
    errors = sum(rec.errors.values())
    lag = sorted(rec.lag)
    result.update({
        "get_requests": len(all_lat), "errors": errors, "error_kinds": rec.error_kinds,
        "get_window_s": get_done - t0,
        "achieved_get_rate": len(all_lat) / max(1e-9, get_done - t0),
        "sched_lag_p50_ms": percentile(lag, 50) * 1e3, "sched_lag_p99_ms": percentile(lag, 99) * 1e3,
        "rss_start_mib": rss[0][1] / 1024, "rss_peak_mib": max(r[1] for r in rss) / 1024,
        "rss_end_mib": rss[-1][1] / 1024, "vm_hwm_mib": rss[-1][2] / 1024,
        "loadavg_start": load_start, "loadavg_end": load_end,
        "loadavg_1m_mean": sum(loads) / len(loads) if loads else float("nan"),
        "cpus": os.cpu_count(),
    })
    print(f"GET total: {result['get_requests']} requests, achieved "
          f"{result['achieved_get_rate']:.1f} req/s (offered {args.rate:g}) over "
          f"{result['get_window_s']:.1f} s; errors (all routes): {errors} {rec.error_kinds or ''}")
    print(f"client sched lag: p50 {result['sched_lag_p50_ms']:.2f} ms, "
          f"p99 {result['sched_lag_p99_ms']:.2f} ms (how late the client itself sent)")
    print(f"server RSS: start {result['rss_start_mib']:.1f} MiB, peak {result['rss_peak_mib']:.1f} MiB, "
          f"end {result['rss_end_mib']:.1f} MiB (VmHWM {result['vm_hwm_mib']:.1f} MiB)")
    print(f"load average (1/5/15 min): start {' '.join(f'{x:.2f}' for x in load_start)}, "
          f"end {' '.join(f'{x:.2f}' for x in load_end)}, 1-min mean during run "
          f"{result['loadavg_1m_mean']:.2f} on {result['cpus']} CPUs")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
