#!/usr/bin/env python3
"""Measures the OPC UA subscriptions' delivery and what they cost the loop.

Starts the real server (simulated plant, real time, the control loop as
`serve` runs it) on free loopback ports, keeps the robot moving back and
forth over REST, and alternates phases of the same length, --rounds times:

1. no OPC UA client;
2. N clients (default 10), each its own session with a subscription to
   `Reflector` (publishing interval 50 ms, sampling interval 0 = the
   server's minimum, queue 10), counting data-change notifications.

Reports per round the notifications per second per client (min, mean, max
over the clients) and the deadline misses of the control loop in each phase
(`GET /api/timing` before and after). Prints one JSON object with --json. A
measurement for docs/opcua.md, not a test: it asserts nothing. Other load
on the machine shows in the misses of both phases (another cabletwin with a
spinning SCHED_FIFO loop on the same CPU, a build, a test binary): each
phase lists the other processes that used over 5 % of a CPU while it ran
(`others`), so a disturbed round can be told from a quiet one.

    target/asyncua-venv/bin/python scripts/opcua-bench.py [--bin target/debug/cabletwin]
        [--clients 10] [--seconds 30] [--rounds 3] [-- more serve flags]
"""

import argparse
import asyncio
import json
import logging
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

from asyncua import Client

# asyncua's own log (e.g. the session timeout it was granted) is not ours to print.
logging.getLogger("asyncua").setLevel(logging.ERROR)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rest(url, method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, data=data, method=method)
    req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=70) as r:
        return json.loads(r.read() or b"null")


class Mover(threading.Thread):
    """Keeps the robot moving: goals back and forth, one after another."""

    def __init__(self, url, home):
        super().__init__(daemon=True)
        self.url, self.home, self.stop = url, home, threading.Event()

    def run(self):
        k = 0
        while not self.stop.is_set():
            dx = 0.1 if k % 2 == 0 else -0.1
            target = [self.home[0] + dx, self.home[1], self.home[2]]
            g = rest(self.url, "POST", "/api/goals", {"target": target, "duration": 2.0})
            while not self.stop.is_set():
                g = rest(self.url, "GET", f"/api/goals/{g['id']}?wait=5")
                if g["status"] in ("succeeded", "aborted", "canceled"):
                    break
            k += 1


def cpu_times(skip):
    """CPU time (clock ticks) of every process but `skip`, by pid: (comm, ticks)."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) in skip:
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(d.name)] = (comm, int(fields[11]) + int(fields[12]))
    return out


class Others:
    """The other processes that used more than 5 % of a CPU in a phase:
    their load shows in the loop's deadline misses (another cabletwin with
    a spinning SCHED_FIFO loop, a build, a test binary)."""

    def __init__(self, skip):
        self.skip = skip
        self.last, self.t = cpu_times(skip), time.monotonic()

    def since(self):
        now, t = cpu_times(self.skip), time.monotonic()
        hz = os.sysconf("SC_CLK_TCK")
        busy = sorted({comm for pid, (comm, ticks) in now.items()
                       if ticks - self.last.get(pid, (comm, 0))[1] > 0.05 * (t - self.t) * hz})
        self.last, self.t = now, t
        return busy


def timing(url):
    return rest(url, "GET", "/api/timing")["deadline_misses"]


class Counter:
    def __init__(self):
        self.n = 0

    def datachange_notification(self, node, val, data):
        self.n += 1


async def subscribed(endpoint, seconds, clients):
    """N sessions subscribed to Reflector for `seconds`: notifications/s each."""
    sessions, counters = [], []
    for _ in range(clients):
        c = Client(endpoint)
        await c.connect()
        ns = await c.get_namespace_index("urn:cabletwin")
        node = await c.nodes.objects.get_child([f"{ns}:Cell", f"{ns}:Reflector"])
        counter = Counter()
        sub = await c.create_subscription(50, counter)
        await sub.subscribe_data_change(node, queuesize=10, sampling_interval=0)
        sessions.append(c)
        counters.append(counter)
    await asyncio.sleep(1.0)  # every subscription running
    start = [k.n for k in counters]
    t0 = time.monotonic()
    await asyncio.sleep(seconds)
    elapsed = time.monotonic() - t0
    rates = [(k.n - s) / elapsed for k, s in zip(counters, start)]
    for c in sessions:
        await c.disconnect()
    return rates


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/debug/cabletwin")
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("extra", nargs="*", help="more `serve` flags (after --)")
    args = ap.parse_args()

    http, opc = free_port(), free_port()
    url, endpoint = f"http://127.0.0.1:{http}", f"opc.tcp://127.0.0.1:{opc}/"
    work = Path(tempfile.mkdtemp(prefix="cabletwin-opcua-bench-"))
    log = open(work / "server.log", "w")
    proc = subprocess.Popen(
        [args.bin, "serve", "--listen", f"127.0.0.1:{http}", "--opcua", f"127.0.0.1:{opc}",
         "--opcua-pki", str(work / "pki"), *args.extra],
        stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while "OPC UA on" not in (work / "server.log").read_text():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("server did not start:\n" + (work / "server.log").read_text())
            time.sleep(0.2)
        cfg = rest(url, "GET", "/api/config")
        home = [cfg["start"][0], cfg["start"][1], cfg["start"][2] - cfg["l"]]
        mover = Mover(url, home)
        mover.start()
        time.sleep(2.0)

        others = Others({proc.pid, os.getpid()})
        rounds = []
        for _ in range(args.rounds):
            others.since()
            m0 = timing(url)
            time.sleep(args.seconds)
            m1 = timing(url)
            others_without = others.since()
            rates = asyncio.run(subscribed(endpoint, args.seconds, args.clients))
            m2 = timing(url)
            rounds.append({
                "notifications_per_s": {"min": min(rates), "mean": sum(rates) / len(rates), "max": max(rates)},
                "deadline_misses_without": m1 - m0,
                "deadline_misses_with": m2 - m1,
                "others_without": others_without,
                "others_with": others.since(),
            })
        mover.stop.set()
        mover.join(timeout=30)
        report = {"clients": args.clients, "seconds": args.seconds, "rounds": rounds}
        if args.json:
            print(json.dumps(report))
        else:
            print(f"{args.clients} clients subscribed to Reflector, phases of {args.seconds:.0f} s:")
            for k, r in enumerate(rounds, 1):
                n = r["notifications_per_s"]
                quiet = lambda o: "quiet" if not o else "with " + ", ".join(o)  # noqa: E731
                print(f"round {k}: {n['min']:.2f} / {n['mean']:.2f} / {n['max']:.2f} notifications/s "
                      f"(min / mean / max); deadline misses {r['deadline_misses_without']} without the "
                      f"clients ({quiet(r['others_without'])}), {r['deadline_misses_with']} with them "
                      f"({quiet(r['others_with'])})")
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
