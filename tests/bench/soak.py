#!/usr/bin/env python3
"""servodrift soak test: many live streams, report generation and dashboard
readers for a long stretch, with the server killed (SIGKILL) at a fixed
interval and one disk-full episode; afterwards every stream's source file is
compared sample by sample with what the server holds.

    tests/bench/soak.py [--minutes 10] [--streams 16] [--kill-every 30]
                        [--rate 100] [--readers 4] [--report-every 20]
                        [--disk-full-s 20] [--strict]

What runs (all against one `servodrift serve` on fixed loopback ports, its
database on a tmpfs of --tmpfs-mb when run as root, else in a temp dir and
without the disk-full episode):
  * per stream, a logger thread appends lines `t,theta_x,theta_y` to a file
    at --rate lines/s (the samples of `servodrift simulate`, 10 Hz data
    time), and `servodrift feed --follow FILE --table … --gyro …` streams it;
  * a supervisor kills the server with SIGKILL every --kill-every s and
    starts it again at once, as systemd's Restart=always would, timing the
    restart until /readyz answers (ready or not);
  * half-way through, a filler file takes every free byte of the tmpfs for
    --disk-full-s s, then is removed;
  * a thread asks for an acceptance report every --report-every s, and
    --readers threads read run lists, runs and decimated samples as the
    dashboard does, timing each answer.
At the end the loggers stop, the feeds are given time to drain, and each run's
CSV export is compared with its source: samples lost, doubled or altered
(any difference in the stored values) must all be 0, and the database passes
`servodrift check --full`. Exit 1 with --strict when any of that fails.
Figures go to stdout and, as JSON, to build/bench-data/soak.json.
"""

import argparse
import json
import os
import secrets
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def percentile(values, q):
    if not values:
        return None
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


class Server:
    """One `servodrift serve` that can be killed and restarted on the same
    ports and database."""

    def __init__(self, binary, db, http_port, ingest_port, token, log):
        self.binary, self.db, self.token = binary, db, token
        self.http = f"127.0.0.1:{http_port}"
        self.ingest = f"127.0.0.1:{ingest_port}"
        self.log = open(log, "ab")
        self.proc = None
        self.restart_ms = []
        self.failed_starts = 0

    def start(self):
        env = dict(os.environ, SERVODRIFT_ADMIN_TOKEN=self.token)
        self.proc = subprocess.Popen(
            [self.binary, "serve", "--db", self.db, "--http-listen", self.http,
             "--ingest-listen", self.ingest],
            stdout=self.log, stderr=subprocess.STDOUT, env=env)

    def wait_up(self, timeout_s=60):
        """Seconds until /readyz answers at all (200 or 503), or None."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                return None  # exited (e.g. could not start with the disk full)
            try:
                urllib.request.urlopen(f"http://{self.http}/readyz", timeout=1).read()
                return time.monotonic() - t0
            except urllib.error.HTTPError:
                return time.monotonic() - t0
            except OSError:
                time.sleep(0.005)
        return None

    def kill_and_restart(self, between_attempts=lambda: None):
        """SIGKILL, then start again until it answers; `between_attempts` is
        called after each failed start (the soak ends a disk-full episode
        there, so a server that cannot start on a full disk gets its space
        back)."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()
        t0 = time.monotonic()
        while True:
            self.start()
            if self.wait_up() is not None:
                break
            self.failed_starts += 1
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            between_attempts()
            time.sleep(0.5)
        self.restart_ms.append((time.monotonic() - t0) * 1000)

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def http(server, method, path, body=None, timeout=30):
    """(status, body bytes); status 0 when the server could not be reached."""
    req = urllib.request.Request(f"http://{server.http}{path}", method=method,
                                 data=None if body is None else json.dumps(body).encode())
    req.add_header("Authorization", f"Bearer {server.token}")
    if body is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()
    except OSError:
        return 0, b""


def metric_sum(text, name):
    """Sum of every series of a Prometheus metric in /metrics text."""
    return sum(float(line.split()[-1]) for line in text.decode(errors="replace").splitlines()
               if line.startswith(name + "{") or line.startswith(name + " "))


def fill(directory, path):
    """Takes every free byte of the file system of `directory` with `path`."""
    vfs = os.statvfs(directory)
    with open(path, "wb", buffering=0) as f:
        try:
            os.posix_fallocate(f.fileno(), 0, vfs.f_bavail * vfs.f_frsize)
        except OSError:
            pass
        try:  # a file system may keep a few blocks back: write until full
            while True:
                f.write(b"\0" * (1 << 20))
                f.flush()
        except OSError:
            pass


def parse_rows(text):
    """{t_us: (x, y)} and the number of duplicated t among the rows."""
    rows, doubled = {}, 0
    for line in text.splitlines():
        if not line or line[0] == "t":
            continue
        t, x, y = line.split(",")
        key = round(float(t) * 1e6)
        if key in rows:
            doubled += 1
        rows[key] = (float(x), float(y))
    return rows, doubled


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10)
    ap.add_argument("--streams", type=int, default=16)
    ap.add_argument("--kill-every", type=float, default=30, help="seconds between SIGKILLs")
    ap.add_argument("--rate", type=float, default=100, help="lines/s appended per stream")
    ap.add_argument("--readers", type=int, default=4, help="dashboard reader threads")
    ap.add_argument("--report-every", type=float, default=20, help="seconds between reports")
    ap.add_argument("--disk-full-s", type=float, default=20, help="length of the disk-full episode")
    ap.add_argument("--tmpfs-mb", type=int, default=1024)
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    ap.add_argument("--out", default=os.path.join(ROOT, "build", "bench-data", "soak.json"))
    ap.add_argument("--strict", action="store_true")
    a = ap.parse_args()

    binary = os.path.join(a.build, "servodrift")
    if not os.access(binary, os.X_OK):
        sys.exit(f"soak: build {binary} first (cmake --build --preset release)")
    duration = a.minutes * 60
    tmp = tempfile.mkdtemp(prefix="servodrift-soak.")
    disk = os.path.join(tmp, "disk")
    os.makedirs(disk)
    mounted = False
    if os.geteuid() == 0:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={a.tmpfs_mb}m", "tmpfs",
                                  disk]).returncode == 0
    if not mounted:
        print("soak: not root (or mount failed): no tmpfs, no disk-full episode")

    feeds, server = [], None
    try:
        # Sources: `simulate` at 10 Hz data time, starting two days ago, long
        # enough for the whole soak at --rate lines/s.
        lines_needed = int(a.rate * duration * 1.2) + 1000
        days = lines_needed / 10 / 86400
        start = time.time() - 2 * 86400
        sources = []
        for k in range(a.streams):
            path = os.path.join(tmp, f"source-{k}.csv")
            subprocess.run([binary, "simulate", "--days", f"{days:.6f}", "--rate-hz", "10",
                            "--seed", str(1000 + k), "--start", f"{start:.0f}", "--out", path],
                           check=True, stdout=subprocess.DEVNULL)
            with open(path) as f:
                sources.append(f.read().splitlines()[1:])

        server = Server(binary, os.path.join(disk, "lab.db"), free_port(), free_port(),
                        secrets.token_hex(32), os.path.join(tmp, "server.log"))
        server.start()
        if server.wait_up() is None:
            sys.exit("soak: the server did not start; see " + os.path.join(tmp, "server.log"))
        table_tokens = []
        for k in range(a.streams):
            st, body = http(server, "POST", "/api/v1/tables",
                            {"name": f"soak-{k}", "latitude_deg": 45})
            if st != 201:
                sys.exit(f"soak: creating table soak-{k}: {st} {body[:200]!r}")
            table_tokens.append(json.loads(body)["ingest_token"])

        stop = threading.Event()
        written = [0] * a.streams
        live_files = [os.path.join(tmp, f"live-{k}.csv") for k in range(a.streams)]
        for path in live_files:
            with open(path, "w") as f:
                f.write("t,theta_x,theta_y\n")

        def logger():
            # All streams from one thread, in 0.1 s ticks.
            outs = [open(p, "a") for p in live_files]
            t0 = time.monotonic()
            while not stop.is_set():
                due = int((time.monotonic() - t0) * a.rate)
                for k, out in enumerate(outs):
                    n = min(due, len(sources[k])) - written[k]
                    if n > 0:
                        out.write("".join(line + "\n" for line in
                                          sources[k][written[k]:written[k] + n]))
                        out.flush()
                        written[k] += n
                time.sleep(0.1)
            for out in outs:
                out.close()

        for k in range(a.streams):
            log = open(os.path.join(tmp, f"feed-{k}.log"), "wb")
            feeds.append(subprocess.Popen(
                [binary, "feed", "--server", server.ingest, "--table", f"soak-{k}",
                 "--gyro", f"SOAK-{k:02d}", "--new-gyro", "--token", table_tokens[k],
                 "--connect-timeout", "300", "--follow", live_files[k]],
                stdout=log, stderr=subprocess.STDOUT))

        reads = {"ok": [], "unavailable": 0, "unreachable": 0, "other": 0}
        reports = {"ok": 0, "unavailable": 0, "unreachable": 0, "other": 0}
        episode = {"readyz_503": 0, "readyz_checks": 0, "storage_errors": 0.0}
        lock = threading.Lock()

        def reader(seed):
            import random
            rnd = random.Random(seed)
            while not stop.is_set():
                t0 = time.monotonic()
                st, body = http(server, "GET", "/api/v1/runs?limit=50")
                run_ids = []
                if st == 200:
                    run_ids = [r["id"] for r in json.loads(body).get("runs", [])]
                if run_ids:
                    rid = rnd.choice(run_ids)
                    st2, _ = http(server, "GET", f"/api/v1/runs/{rid}")
                    st3, _ = http(server, "GET", f"/api/v1/runs/{rid}/samples?max_points=1000")
                    st = max(st, st2, st3) if 0 not in (st, st2, st3) else 0
                dt = (time.monotonic() - t0) * 1000
                with lock:
                    if st == 200:
                        reads["ok"].append(dt)
                    elif st == 0:
                        reads["unreachable"] += 1
                    elif st == 503:
                        reads["unavailable"] += 1
                    else:
                        reads["other"] += 1
                time.sleep(0.05)

        def reporter():
            while not stop.wait(a.report_every):
                st, _ = http(server, "POST", "/api/v1/reports", {}, timeout=120)
                key = {200: "ok", 201: "ok", 503: "unavailable", 0: "unreachable"}.get(st, "other")
                with lock:
                    reports[key] += 1

        threads = [threading.Thread(target=logger), threading.Thread(target=reporter)]
        threads += [threading.Thread(target=reader, args=(i,)) for i in range(a.readers)]
        for t in threads:
            t.start()

        t_start = time.monotonic()
        next_kill = t_start + a.kill_every
        disk_full_at = t_start + duration / 2 if mounted else None
        filler = os.path.join(disk, "filler")
        full_until = None  # while the disk is full: when it ends

        def end_episode():
            nonlocal full_until
            if full_until is not None and time.monotonic() >= full_until:
                os.remove(filler)
                full_until = None

        next_probe = 0.0
        kills = 0
        while time.monotonic() - t_start < duration:
            now = time.monotonic()
            if disk_full_at is not None and now >= disk_full_at:
                disk_full_at = None
                fill(disk, filler)
                full_until = now + a.disk_full_s
                print(f"  disk full at {now - t_start:.0f} s for {a.disk_full_s:.0f} s")
            elif full_until is not None and now >= full_until:
                end_episode()
            elif full_until is not None and now >= next_probe:
                # The state the server shows while the disk is full.
                next_probe = now + 1
                st, _ = http(server, "GET", "/readyz", timeout=5)
                _, m = http(server, "GET", "/metrics", timeout=5)
                episode["readyz_checks"] += 1
                episode["readyz_503"] += st == 503
                episode["storage_errors"] = max(episode["storage_errors"], metric_sum(
                    m, "servodrift_storage_errors_total"))
            elif now >= next_kill:
                # Kills go on during the episode: a restart on a full disk.
                server.kill_and_restart(end_episode)
                kills += 1
                next_kill += a.kill_every
            else:
                time.sleep(0.05)

        stop.set()
        for t in threads:
            t.join()
        # Drain: every run holds as many samples as its file has lines, or
        # 300 s pass.
        total = sum(written)
        t_drain = time.monotonic()
        run_of = {}
        while time.monotonic() - t_drain < 300:
            st, body = http(server, "GET", "/api/v1/runs?limit=1000")
            if st == 200:
                runs = json.loads(body)["runs"]
                run_of = {r["table"]["name"] if isinstance(r.get("table"), dict) else r["table"]:
                          r for r in runs}
                held = sum(r.get("samples", 0) for r in runs)
                if len(runs) >= a.streams and held >= total:
                    break
            time.sleep(1)
        drain_s = time.monotonic() - t_drain
        for p in feeds:
            p.send_signal(signal.SIGINT)
        feed_rc = [p.wait(timeout=120) for p in feeds]
        feeds = []

        lost = doubled = altered = extra = 0
        for k in range(a.streams):
            with open(live_files[k]) as f:
                src, _ = parse_rows(f.read())
            run = run_of.get(f"soak-{k}")
            got, dup = ({}, 0)
            if run:
                st, body = http(server, "GET",
                                f"/api/v1/runs/{run['id']}/samples?format=csv", timeout=300)
                if st == 200:
                    got, dup = parse_rows(body.decode())
            doubled += dup
            lost += sum(1 for key in src if key not in got)
            extra += sum(1 for key in got if key not in src)
            altered += sum(1 for key, v in src.items()
                           if key in got and (abs(got[key][0] - v[0]) > 5e-10 or
                                              abs(got[key][1] - v[1]) > 5e-10))
        server.stop()
        check = subprocess.run([binary, "check", "--db", server.db, "--full"],
                               capture_output=True, text=True)

        ok_lat = reads["ok"]
        result = {
            "minutes": a.minutes, "streams": a.streams, "rate_lines_per_s": a.rate,
            "samples_written": total, "kills": kills,
            "restart_ms": {"median": statistics.median(server.restart_ms) if server.restart_ms
                           else None, "max": max(server.restart_ms, default=None)},
            "failed_starts": server.failed_starts,
            "disk_full_episode": mounted, "disk_full_s": a.disk_full_s if mounted else 0,
            "readyz_503_during_episode": f"{episode['readyz_503']}/{episode['readyz_checks']}",
            "storage_errors_during_episode": episode["storage_errors"],
            "drain_s": round(drain_s, 1), "feed_exit_codes": feed_rc,
            "lost": lost, "doubled": doubled, "altered": altered, "extra": extra,
            "reports": reports,
            "dashboard_reads": {"ok": len(ok_lat), "p50_ms": percentile(ok_lat, 0.5),
                                "p99_ms": percentile(ok_lat, 0.99),
                                "unavailable_503": reads["unavailable"],
                                "unreachable": reads["unreachable"], "other": reads["other"]},
            "check_full": check.returncode == 0,
        }
        passed = (lost == doubled == altered == extra == 0 and result["check_full"]
                  and all(rc == 0 for rc in feed_rc))
        result["passed"] = passed
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(result, f, indent=1)
        print(f"\n=== soak: {a.streams} streams × {a.rate:.0f} lines/s for {a.minutes:g} min, "
              f"SIGKILL every {a.kill_every:g} s ===")
        print(f"  samples written {total}, lost {lost}, doubled {doubled}, altered {altered}, "
              f"extra {extra}")
        print(f"  kills {kills}, restart to /readyz median "
              f"{result['restart_ms']['median'] or 0:.0f} ms, max "
              f"{result['restart_ms']['max'] or 0:.0f} ms, failed starts {server.failed_starts}")
        if mounted:
            print(f"  disk full {a.disk_full_s:.0f} s: /readyz 503 in "
                  f"{result['readyz_503_during_episode']} checks, storage errors counted "
                  f"{episode['storage_errors']:.0f} (most seen by one server process)")
        d = result["dashboard_reads"]
        print(f"  dashboard reads ok {d['ok']} (p50 {d['p50_ms'] or 0:.0f} ms, p99 "
              f"{d['p99_ms'] or 0:.0f} ms), 503 {d['unavailable_503']}, unreachable "
              f"{d['unreachable']}, other {d['other']}")
        print(f"  reports ok {reports['ok']}, 503 {reports['unavailable']}, unreachable "
              f"{reports['unreachable']}, other {reports['other']}")
        print(f"  drain {drain_s:.1f} s, feed exit codes {sorted(set(feed_rc))}, "
              f"check --full {'ok' if result['check_full'] else 'FAILED: ' + check.stdout}")
        print(f"  {'PASSED' if passed else 'FAILED'}; results: {a.out}")
        return 1 if a.strict and not passed else 0
    finally:
        for p in feeds:
            p.kill()
        if server:
            server.stop()
        if mounted:
            subprocess.run(["umount", "-l", disk])
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
