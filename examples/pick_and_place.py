#!/usr/bin/env python3
"""A pick-and-place orchestrator for cabletwin, Python standard library only.

Runs the cell's job over REST against a running server: every payload is
picked where it rests, set down at the spot 120 degrees further round the
vertical axis through the start at the same height, and the robot returns to
the start between payloads; then every payload goes back. Each cycle is one
goal of three legs (grip, release, start), posted with an Idempotency-Key (a
retry after a lost answer queues nothing twice) and followed by long polls.
Each leg is planned at the least time the cable forces allow
(`"profile": "min_time"`) where the server runs the `flat` controller, the
one that tracks such legs (a config with `controller = "flat"`, e.g.
configs/flat.toml); on another controller the legs keep the config's
limits (`--profile default`), and the example says so.

    cargo run -p cabletwin -- serve --config configs/flat.toml &
    python3 examples/pick_and_place.py [--url http://127.0.0.1:8080] [--token T]

Prints each placement; exits 1 if a goal does not succeed or a payload is set
down more than --max-error metres from its spot, 2 if the server cannot be
reached or answers an error.
"""

import argparse
import json
import math
import sys
import urllib.error
import urllib.request
import uuid


class Server:
    def __init__(self, url, token=None, timeout=70.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout

    def request(self, method, path, body=None, headers=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", "Bearer " + self.token)
        for k, v in (headers or {}).items():
            req.add_header(k, v)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return json.loads(r.read() or b"null")
        except urllib.error.HTTPError as e:
            try:
                err = json.loads(e.read())
                detail = f"{err.get('error')}: {err.get('message')}"
            except ValueError:
                detail = e.reason
            raise SystemExit(f"{method} {path}: {e.code} {detail}") from None
        except urllib.error.URLError as e:
            print(f"cannot reach {self.url}: {e.reason}", file=sys.stderr)
            sys.exit(2)

    def get(self, path):
        return self.request("GET", path)


def turned(p, axis, degrees):
    """p turned by `degrees` about the vertical line through `axis`."""
    a = math.radians(degrees)
    x, y = p[0] - axis[0], p[1] - axis[1]
    return [
        axis[0] + x * math.cos(a) - y * math.sin(a),
        axis[1] + x * math.sin(a) + y * math.cos(a),
        p[2],
    ]


def run_goal(server, waypoints, profile):
    """Posts one goal safely and long-polls it until it has finished."""
    key = str(uuid.uuid4())
    goal = server.request(
        "POST",
        "/api/goals",
        {"waypoints": waypoints, "profile": profile},
        {"Idempotency-Key": key},
    )
    while goal["status"] not in ("succeeded", "aborted", "canceled"):
        goal = server.get(f"/api/goals/{goal['id']}?wait=30")
    return goal


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--token", default=None)
    ap.add_argument("--max-error", type=float, default=1e-3, help="metres")
    ap.add_argument(
        "--profile",
        choices=["auto", "min_time", "default"],
        default="auto",
        help="how the legs are timed (auto: min_time on the flat controller, else default)",
    )
    args = ap.parse_args()
    server = Server(args.url, args.token)
    if args.profile == "auto":
        controller = server.get("/api/gains")["controller"]
        args.profile = "min_time" if controller == "flat" else "default"
        print(f"legs timed {args.profile} (the server runs {controller})")

    cfg = server.get("/api/config")
    home = [cfg["start"][0], cfg["start"][1], cfg["start"][2] - cfg["l"]]
    payloads = server.get("/api/payloads")
    if not payloads:
        print("the cell has no payloads")
        return 1
    rest = {p["name"]: p["position"] for p in payloads}
    # There, then back.
    jobs = [(n, turned(rest[n], home, 120.0)) for n in rest]
    jobs += [(n, rest[n]) for n in rest]

    worst, times, failed = 0.0, [], False
    print(f"{'payload':<10} {'target':<28} {'error':>10}")
    for name, spot in jobs:
        now = {p["name"]: p for p in server.get("/api/payloads")}[name]
        goal = run_goal(
            server,
            [
                {"target": now["position"], "action": "grip"},
                {"target": spot, "action": "release"},
                {"target": home},
            ],
            args.profile,
        )
        if goal["status"] != "succeeded":
            print(f"{name:<10} goal {goal['id']} {goal['status']}: {goal['reason']}")
            failed = True
            break
        times.append(goal["finished"] - goal["started"])
        for p in goal["placements"]:
            worst = max(worst, p["error"])
            target = "[" + ", ".join(f"{c:.3f}" for c in p["target"]) + "]"
            mark = "" if p["error"] <= args.max_error else "  MISSED"
            print(f"{p['name']:<10} {target:<28} {p['error'] * 1e6:>7.1f} um{mark}")
    if times:
        mean = sum(times) / len(times)
        print(
            f"{len(times)} cycles, {mean:.2f} s each (simulated), "
            f"{60.0 / mean:.2f} picks/min, worst placement {worst * 1e6:.1f} um"
        )
    return 1 if failed or worst > args.max_error else 0


if __name__ == "__main__":
    sys.exit(main())
