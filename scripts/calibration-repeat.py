#!/usr/bin/env python3
"""Calibrates one mis-specified cell N times through the API, each on a
server of its own: `cabletwin serve --config CONFIG --speed S` (the
simulated plant, `--journal none`, any free port), each with its own noise
seed (`seed = k` added to the config) and its own start (the calibration
posted after 1 + 0.37 k s simulated), `POST /api/calibration {}`, then
`GET /api/calibration/ID` until it has ended. The truth is the config's
`[plant]` table as `GET /api/config` shows it. Prints, per run, its status
and its errors; then the worst error of each parameter over the runs that
succeeded and how many were aborted.

    python3 scripts/calibration-repeat.py --bin target/release/cabletwin \
        --config configs/off-drawing.toml [-n 20] [--speed 10] [--json]

With --json, the figures are printed as one JSON object instead (what
docs/results/calibration_repeat.json keeps).

Standard library only; each server is stopped before the next starts.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import urllib.request


def call(url, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, data=data, method="POST" if data else "GET")
    req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.load(r)
    except urllib.error.HTTPError as e:
        sys.exit(f"{path}: {e.code} {e.read().decode()}")


def start(bin_, config, speed):
    p = subprocess.Popen(
        [bin_, "serve", "--listen", "127.0.0.1:0", "--no-spin", "--journal", "none",
         "--config", config, "--speed", str(speed)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    until = time.time() + 30
    for line in p.stdout:
        m = re.search(r"cabletwin listening on (http://\S+)", line)
        if m:
            # Keep reading the log so the server never blocks on a full pipe.
            import threading
            threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()
            return p, m.group(1).rstrip("/")
        if time.time() > until:
            break
    p.kill()
    sys.exit("the server did not start")


def truth_of(config):
    plant = config.get("plant") or {}
    pick = lambda k: plant.get(k) if plant.get(k) is not None else config[k]
    t = {}
    for i, row in enumerate(pick("pulleys")):
        for k, v in enumerate(row):
            t[f"pulleys[{i}][{k}]"] = v
    for i, v in enumerate(pick("cable_offsets")):
        t[f"cable_offsets[{i}]"] = v
    for k in ("l", "m1", "m2"):
        t[k] = pick(k)
    return t


def one(bin_, config_text, speed, k, timeout_s):
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(f"seed = {k}\n" + config_text)
        path = f.name
    p, url = start(bin_, path, speed)
    try:
        t0 = 1.0 + 0.37 * k
        while call(url, "/api/state")["time"] < t0:
            time.sleep(0.05)
        truth = truth_of(call(url, "/api/config"))
        c = call(url, "/api/calibration", {})
        began = time.time()
        while c["status"] == "running" and time.time() - began < timeout_s:
            c = call(url, f"/api/calibration/{c['id']}?wait=10")
        run = {"seed": k, "status": c["status"], "reason": c.get("reason"),
               "wall_s": round(time.time() - began, 1), "started_s": round(c["started"], 3)}
        r = c.get("result")
        if c["status"] == "succeeded" and r:
            errs = {}
            for prm in r["parameters"]:
                tv = truth[prm["name"]]
                e = prm["identified"] - tv
                errs[prm["name"]] = {"error": e, "sigma": prm["sigma"],
                                     "rel": e / tv if prm["name"] in ("m1", "m2") else None}
            run["duration_s"] = r["duration_s"]
            run["errors"] = errs
        return run
    finally:
        p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
        os.unlink(path)


def summary(runs):
    ok = [r for r in runs if r["status"] == "succeeded" and "errors" in r]
    worst = lambda names, key: max((abs(r["errors"][n][key]) for r in ok for n in names if n in r["errors"]),
                                   default=None)
    pulleys = [f"pulleys[{i}][{k}]" for i in range(3) for k in range(3)]
    zeros = [f"cable_offsets[{i}]" for i in range(3)]
    within3 = sum(1 for r in ok for e in r["errors"].values() if abs(e["error"]) <= 3 * e["sigma"])
    of = sum(len(r["errors"]) for r in ok)
    return {
        "calibrations": len(runs),
        "succeeded": len(ok),
        "aborted": sum(1 for r in runs if r["status"] == "aborted"),
        "worst": {
            "pulleys_m": worst(pulleys, "error"),
            "cable_offsets_m": worst(zeros, "error"),
            "l_m": worst(["l"], "error"),
            "m1_rel": worst(["m1"], "rel"),
            "m2_rel": worst(["m2"], "rel"),
        },
        "within_3_sigma": {"within": within3, "of": of},
        "duration_s": [min((r["duration_s"] for r in ok), default=None),
                       max((r["duration_s"] for r in ok), default=None)],
        "wall_s": max((r["wall_s"] for r in runs), default=None),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--config", required=True)
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--timeout", type=float, default=300.0, help="wall seconds a calibration may take")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    a = ap.parse_args()
    text = open(a.config).read()
    if re.search(r"^\s*seed\s*=", text, re.M):
        sys.exit(f"{a.config}: sets `seed`; each run sets its own")
    runs = []
    for k in range(1, a.n + 1):
        r = one(a.bin, text, a.speed, k, a.timeout)
        runs.append(r)
        if not a.json:
            e = r.get("errors", {})
            print(f"seed {k:2}: {r['status']:<9} {r['wall_s']:6.1f} s wall  " + (
                f"l {e['l']['error'] * 1e6:+.1f} um  m2 {e['m2']['rel'] * 100:+.2f} %" if "l" in e else (r["reason"] or "")),
                file=sys.stderr if a.json else sys.stdout, flush=True)
    s = summary(runs)
    s.update({"config": a.config, "speed": a.speed, "runs": runs})
    if a.json:
        print(json.dumps(s, sort_keys=True))
        return
    print(json.dumps({k: v for k, v in s.items() if k != "runs"}, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
