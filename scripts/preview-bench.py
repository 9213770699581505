#!/usr/bin/env python3
"""Times POST /api/goals/preview against a running cabletwin server while
its control loop runs: N previews of a 5 s move (0.4 m along +x from the
reference, or -x if that leaves the workspace side), one after another.
Prints the server's compute_ms (design, plan and the copy's run on the
blocking pool) and the client's round trip, as p50 / p95 / max.

    python3 scripts/preview-bench.py --url http://127.0.0.1:8080 [-n 50] [--token T] [--json]

With --json, the figures are printed as one JSON object instead (what
docs/results/preview_bench.json keeps).

Standard library only; nothing is queued or moved.
"""

import argparse
import json
import sys
import time
import urllib.request


def call(url, path, body=None, token=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, data=data, method="POST" if data else "GET")
    req.add_header("Content-Type", "application/json")
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.load(r)


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("-n", type=int, default=50)
    ap.add_argument("--token")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--sensing", choices=["noisy", "exact"], default="noisy",
                    help="the preview's sensing (noisy: the default, as the loop runs; exact: the quick preview)")
    a = ap.parse_args()
    ref = call(a.url, "/api/state")["reference"]
    dx = 0.4 if ref[0] <= 0.0 else -0.4
    goal = {"target": [ref[0] + dx, ref[1], ref[2]], "duration": 5.0, "sensing": a.sensing}
    compute, trip = [], []
    for _ in range(a.n):
        t = time.perf_counter()
        p = call(a.url, "/api/goals/preview", goal, a.token)
        trip.append((time.perf_counter() - t) * 1e3)
        if not p.get("feasible"):
            sys.exit(f"preview refused: {p.get('reason')}")
        compute.append(p["compute_ms"])
    goals = call(a.url, "/api/goals")
    if a.json:
        figures = lambda xs: {"p50": pct(xs, 50), "p95": pct(xs, 95), "max": max(xs)}
        print(json.dumps({"previews": a.n, "move_s": 5.0, "planned_duration_s": p["planned_duration"],
                          "samples": len(p["samples"]["time"]), "goals_queued": len(goals),
                          "sensing": a.sensing, "sensed": p.get("sensing"),
                          "compute_ms": figures(compute), "round_trip_ms": figures(trip)}, sort_keys=True))
        return
    print(f"{a.n} previews of a 5 s move, sensing {a.sensing} ({p['planned_duration']} s planned, "
          f"{len(p['samples']['time'])} samples), {len(goals)} goals queued")
    for name, xs in (("compute_ms", compute), ("round trip ms", trip)):
        print(f"  {name:<14} p50 {pct(xs, 50):6.1f}  p95 {pct(xs, 95):6.1f}  max {max(xs):6.1f}")


if __name__ == "__main__":
    main()
