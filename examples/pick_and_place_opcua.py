#!/usr/bin/env python3
"""The pick-and-place job of examples/pick_and_place.py, driven over OPC UA.

The same job as the REST orchestrator: every payload is picked where it
rests, set down at the spot 120 degrees further round the vertical axis
through the start at the same height, and the robot returns to the start
between payloads; then every payload goes back. A PLC speaks OPC UA, so each
cycle is three `MoveTo` calls on the `Cell` object (grip at the payload,
release at the spot, the start), queued at once as one REST goal's three
legs would be, each followed with `GoalStatus` until it has finished.

The cell's layout (the start, the payloads' rest positions) and the record
of each placement are read from the REST API, read-only: a PLC has the
layout in its program, and the placement error is what the goal records
(`GET /api/goals/{id}`, as the REST example reads it), beside the
`FinalError` that `GoalStatus` answers.

    cargo run -p cabletwin -- serve --opcua 127.0.0.1:4840 &
    pip install asyncua
    python3 examples/pick_and_place_opcua.py [--opcua opc.tcp://127.0.0.1:4840/]
        [--url http://127.0.0.1:8080] [--token T]

With --token the calls are made as the operator (a UserName identity whose
password is the token). Prints each placement and the same summary line as
the REST example; exits 1 if a goal does not succeed or a payload is set
down more than --max-error metres from its spot, 2 if the server cannot be
reached or refuses a call.
"""

import argparse
import asyncio
import json
import logging
import math
import sys
import urllib.error
import urllib.request

from asyncua import Client, ua

NAMESPACE = "urn:cabletwin"
FINISHED = ("succeeded", "aborted", "canceled")

# asyncua's own log (e.g. the session timeout it was granted) is not ours to print.
logging.getLogger("asyncua").setLevel(logging.ERROR)


def rest(url, path):
    try:
        with urllib.request.urlopen(url.rstrip("/") + path, timeout=30) as r:
            return json.loads(r.read())
    except (urllib.error.URLError, OSError) as e:
        print(f"cannot read {url}{path}: {e}", file=sys.stderr)
        sys.exit(2)


def turned(p, axis, degrees):
    """p turned by `degrees` about the vertical line through `axis`."""
    a = math.radians(degrees)
    x, y = p[0] - axis[0], p[1] - axis[1]
    return [
        axis[0] + x * math.cos(a) - y * math.sin(a),
        axis[1] + x * math.sin(a) + y * math.cos(a),
        p[2],
    ]


class Cell:
    """The `Cell` object's methods."""

    def __init__(self, node, ns):
        self.node, self.ns = node, ns

    async def move_to(self, target, action=""):
        """Queues a goal (Duration 0: the planner picks); its id."""
        try:
            return await self.node.call_method(
                f"{self.ns}:MoveTo",
                ua.Variant([float(c) for c in target], ua.VariantType.Double),
                ua.Variant(0.0, ua.VariantType.Double),
                ua.Variant(action, ua.VariantType.String),
            )
        except ua.UaStatusCodeError as e:
            raise SystemExit(f"MoveTo {target} {action!r} refused: {e}") from None

    async def status(self, goal):
        return await self.node.call_method(f"{self.ns}:GoalStatus", ua.Variant(goal, ua.VariantType.UInt64))

    async def wait(self, goal, poll=0.02):
        """GoalStatus until the goal has finished: (status, reason, final error)."""
        while True:
            status, reason, final_error = await self.status(goal)
            if status in FINISHED:
                return status, reason, final_error
            await asyncio.sleep(poll)


async def run(args):
    cfg = rest(args.url, "/api/config")
    home = [cfg["start"][0], cfg["start"][1], cfg["start"][2] - cfg["l"]]
    payloads = rest(args.url, "/api/payloads")
    if not payloads:
        print("the cell has no payloads")
        return 1
    rest_at = {p["name"]: p["position"] for p in payloads}
    # There, then back.
    jobs = [(n, turned(rest_at[n], home, 120.0)) for n in rest_at]
    jobs += [(n, rest_at[n]) for n in rest_at]

    client = Client(args.opcua)
    if args.token:
        client.set_user("operator")
        client.set_password(args.token)
    try:
        await client.connect()
    except (OSError, ua.UaError, asyncio.TimeoutError) as e:
        print(f"cannot connect to {args.opcua}: {e}", file=sys.stderr)
        return 2
    try:
        ns = await client.get_namespace_index(NAMESPACE)
        cell = Cell(await client.nodes.objects.get_child(f"{ns}:Cell"), ns)
        worst, final_worst, times, failed = 0.0, 0.0, [], False
        print(f"{'payload':<10} {'target':<28} {'error':>10}")
        for name, spot in jobs:
            now = {p["name"]: p for p in rest(args.url, "/api/payloads")}[name]
            # One cycle: grip, release, back to the start; queued at once.
            goals = [
                await cell.move_to(now["position"], "grip"),
                await cell.move_to(spot, "release"),
                await cell.move_to(home),
            ]
            outcomes = [await cell.wait(g) for g in goals]
            bad = [(g, o) for g, o in zip(goals, outcomes) if o[0] != "succeeded"]
            if bad:
                for g, (status, reason, _) in bad:
                    print(f"{name:<10} goal {g} {status}: {reason}")
                failed = True
                break
            record = [rest(args.url, f"/api/goals/{g}") for g in goals]
            # From the grip goal's start to the return's end: what one REST
            # goal of three legs takes, the waits between the goals included.
            times.append(record[-1]["finished"] - record[0]["started"])
            final_worst = max(final_worst, outcomes[1][2])
            for p in record[1]["placements"]:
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
            print(f"GoalStatus FinalError at the releases: worst {final_worst * 1e6:.1f} um")
        return 1 if failed or max(worst, final_worst) > args.max_error else 0
    finally:
        await client.disconnect()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--opcua", default="opc.tcp://127.0.0.1:4840/")
    ap.add_argument("--url", default="http://127.0.0.1:8080", help="the REST API, for the layout and the record")
    ap.add_argument("--token", default=None)
    ap.add_argument("--max-error", type=float, default=1e-3, help="metres")
    return asyncio.run(run(ap.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
