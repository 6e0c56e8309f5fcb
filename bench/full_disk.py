#!/usr/bin/env python3
"""Full-disk probe of `glint serve --camera sim` on a small tmpfs (issue #16 items 5 and 6).

Needs root (it mounts a tmpfs of `--size-mib`, default 96 MiB, and unmounts it at the end).
Runs the daemon with its store on that file system and checks, in order:

1. captures until the disk-space reserve refuses one: 507 `insufficient_storage`; reads
   (list, a scene, its rgb.png, status) still 200 and a DELETE still 204;
2. another program fills the disk to the last byte (ENOSPC): reads still 200, DELETE still
   204 (the store's ballast makes room for its index), capture 507, never 500;
3. SIGTERM on the full disk: the process exits within `--stop-bound-s` (default 25 s, below the
   unit's TimeoutStopSec=30s) and frees the store lock;
4. a restart on the still-full disk serves again (health, list, DELETE);
5. once the filler is gone, captures work again, and `glint store check` finds no damage.

    cargo build --release --bin glint      # or --binary target/debug/glint
    sudo python3 bench/full_disk.py

Exit status 0 when every step held. stdlib only; shares bench/load.py's helpers.
"""

import argparse
import http.client
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import TOKEN, free_port, glint_binary, one_request as request  # noqa: E402

STARTUP_TIMEOUT_S = 120.0
# Captures tried before giving up on reaching the reserve.
MAX_CAPTURES = 2000
AUTH = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}



def code_of(body):
    try:
        return json.loads(body)["error"]["code"]
    except (ValueError, KeyError, TypeError):
        return None


class Probe:
    def __init__(self, binary, mount, workdir, args):
        self.binary, self.mount, self.workdir = binary, mount, workdir
        self.port = free_port()
        self.config = workdir / "glint.toml"
        self.config.write_text(
            f'[server]\nlisten = "127.0.0.1:{self.port}"\nauth_token = "{TOKEN}"\n'
            f'drain_timeout_s = 2.0\n[store]\npath = "{mount / "store"}"\n'
            f'min_free_bytes = {args.reserve_mib << 20}\nballast_bytes = {args.ballast_mib << 20}\n'
            f'flush_timeout_s = {args.flush_timeout_s}\n'
        )
        self.log_path = workdir / "server.log"
        self.proc = None
        self.results = []

    def check(self, what, ok, detail=""):
        self.results.append((what, bool(ok), detail))
        print(f"{'ok  ' if ok else 'FAIL'} {what}{': ' + detail if detail else ''}", flush=True)

    def start(self):
        t = time.monotonic()
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            [str(self.binary), "serve", "--config", str(self.config), "--camera", "sim"],
            stdout=log, stderr=subprocess.STDOUT,
        )
        while time.monotonic() - t < STARTUP_TIMEOUT_S:
            if self.proc.poll() is not None:
                return None
            try:
                if request(self.port, "GET", "/api/v1/live/rgb.png")[0] == 200:
                    return time.monotonic() - t
            except (OSError, http.client.HTTPException):
                pass
            time.sleep(0.1)
        return None

    def capture(self):
        return request(self.port, "POST", "/api/v1/capture", b"{}", AUTH)

    def delete(self, sid):
        return request(self.port, "DELETE", f"/api/v1/scenes/{sid}", headers=AUTH)[0]

    def scene_ids(self):
        status, body = request(self.port, "GET", "/api/v1/scenes?limit=500")
        return status, [s["id"] for s in json.loads(body)["scenes"]] if status == 200 else []

    def reads_ok(self, ids):
        codes = [self.scene_ids()[0], request(self.port, "GET", "/api/v1/status")[0]]
        if ids:
            codes.append(request(self.port, "GET", f"/api/v1/scenes/{ids[0]}")[0])
            codes.append(request(self.port, "GET", f"/api/v1/scenes/{ids[0]}/rgb.png")[0])
        return all(c == 200 for c in codes), codes


def fill(path):
    """Writes `path` until the file system is full; bytes written."""
    chunk = b"\0" * (1 << 20)
    written = 0
    with open(path, "wb", buffering=0) as f:
        while True:
            try:
                written += f.write(chunk)
            except OSError:
                break
        # Single bytes into the last partial block.
        while True:
            try:
                written += f.write(b"\0")
            except OSError:
                break
    return written


def run(p, args):
    t = p.start()
    p.check("daemon starts on the tmpfs", t is not None, f"{t:.1f} s" if t else "")
    if t is None:
        return
    # 1. the reserve
    stored, refused = 0, None
    for _ in range(MAX_CAPTURES):
        status, body = p.capture()
        if status == 201:
            stored += 1
            continue
        refused = (status, code_of(body))
        break
    st = os.statvfs(p.mount)
    p.check("the reserve refuses a capture with 507 insufficient_storage",
            refused == (507, "insufficient_storage"),
            f"{stored} scenes stored, then {refused}; {st.f_bavail * st.f_frsize >> 20} MiB free")
    _, ids = p.scene_ids()
    ok, codes = p.reads_ok(ids)
    p.check("reads work at the reserve", ok, str(codes))
    p.check("DELETE works at the reserve", ids and p.delete(ids[-1]) == 204)
    # 2. another program fills the disk
    filler = p.mount / "filler"
    written = fill(filler)
    st = os.statvfs(p.mount)
    p.check("the disk is full", st.f_bavail * st.f_frsize < (1 << 20),
            f"filler {written >> 20} MiB, {st.f_bavail * st.f_frsize} bytes free")
    _, ids = p.scene_ids()
    ok, codes = p.reads_ok(ids)
    p.check("reads work on the full disk", ok, str(codes))
    deletes = [p.delete(i) for i in ids[-3:]]
    p.check("DELETE works on the full disk", deletes == [204] * len(deletes) and deletes,
            str(deletes))
    fill(p.mount / "filler2")  # what the deletes freed, filled again
    status, body = p.capture()
    p.check("capture on the full disk is 507, not 500", status == 507, f"{status} {code_of(body)}")
    # 3. SIGTERM on the full disk
    t = time.monotonic()
    p.proc.send_signal(signal.SIGTERM)
    try:
        rc = p.proc.wait(timeout=args.stop_bound_s)
        took = time.monotonic() - t
        p.check(f"SIGTERM exits within {args.stop_bound_s:g} s on the full disk", True,
                f"{took:.1f} s, exit status {rc}")
    except subprocess.TimeoutExpired:
        p.check(f"SIGTERM exits within {args.stop_bound_s:g} s on the full disk", False, "hangs")
        p.proc.kill()
        p.proc.wait()
    # 4. restart on the full disk
    t = p.start()
    p.check("restart on the full disk serves", t is not None, f"{t:.1f} s" if t else "exited")
    if t is not None:
        _, ids = p.scene_ids()
        ok, codes = p.reads_ok(ids)
        p.check("reads work after the restart on the full disk", ok, str(codes))
        p.check("DELETE works after the restart on the full disk",
                ids and p.delete(ids[-1]) == 204)
        p.proc.send_signal(signal.SIGTERM)
        p.proc.wait(timeout=60)
    # 5. space again
    os.remove(filler)
    os.remove(p.mount / "filler2")
    t = p.start()
    status = p.capture()[0] if t is not None else None
    p.check("with space again captures work", status == 201, str(status))
    if t is not None:
        p.proc.send_signal(signal.SIGTERM)
        p.proc.wait(timeout=60)
    check = subprocess.run([str(p.binary), "store", "check", "--store", str(p.mount / "store")],
                           capture_output=True, text=True)
    p.check("glint store check finds no damage", check.returncode == 0,
            check.stdout.strip().splitlines()[0] if check.stdout.strip() else check.stderr[-300:])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size-mib", type=int, default=96, help="tmpfs size (default 96)")
    ap.add_argument("--reserve-mib", type=int, default=8, help="store.min_free_bytes, MiB")
    ap.add_argument("--ballast-mib", type=int, default=4, help="store.ballast_bytes, MiB")
    ap.add_argument("--flush-timeout-s", type=float, default=5.0, help="store.flush_timeout_s")
    ap.add_argument("--stop-bound-s", type=float, default=25.0, help="SIGTERM exit bound")
    ap.add_argument("--binary", default=None, help="glint binary (default target/release/glint)")
    args = ap.parse_args()
    binary = glint_binary(ap, args.binary)
    if os.geteuid() != 0:
        ap.error("needs root to mount a tmpfs")
    workdir = Path(tempfile.mkdtemp(prefix="glint-full-disk-"))
    mount = workdir / "fs"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={args.size_mib}m", "tmpfs", str(mount)],
                   check=True)
    p = Probe(binary.resolve(), mount, workdir, args)
    try:
        run(p, args)
    finally:
        if p.proc is not None and p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait()
        subprocess.run(["umount", str(mount)], check=False)
    failed = [w for w, ok, _ in p.results if not ok]
    print(f"glint full-disk probe: {len(p.results) - len(failed)}/{len(p.results)} checks hold"
          + (f"; failed: {failed}; log {p.log_path}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
