#!/usr/bin/env bash
# The project's whole test suite: unit, property and end-to-end tests of the
# workspace's default members (cargo), the REST contract fuzzed from the
# server's own OpenAPI spec (schemathesis), the OPC UA server against the
# asyncua client, the pick-and-place job over REST and over OPC UA, then the
# web UI in headless Chromium against a running server. One build profile
# (dev) serves all of it, with the same feature set as `cargo run -p
# cabletwin` (docs/development.md, "Build times"). The benchmarks (cargo bench -p
# cabletwin-bench) are not built here.
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS
# Each step's end, in seconds from the start (CI's log shows where the time goes).
step() { echo "test: $1 done at $((SECONDS - t0)) s"; }
scripts/setup.sh
step setup
cargo build --all-targets --locked
step build
cargo test --locked
step "cargo test"
# docs/results.md and the README's table are what docs/results/*.json renders
# (server/tests/results_drift.rs, above, checks that JSON against the code).
python3 scripts/results.py --check
step results
# The planner's min_time legs against the least time a general solver finds
# for a few of them (CasADi/IPOPT from PyPI, in a venv under target/).
scripts/min-time-ref.sh --test target/debug/cabletwin
step min-time-ref
scripts/fuzz-api.sh target/debug/cabletwin
step fuzz-api
# The OPC UA server against a client nobody here wrote (asyncua, from PyPI).
scripts/opcua-e2e.sh target/debug/cabletwin
step opcua-e2e
# A server on a free port at `--speed $1` (further `serve` flags after it);
# sets $port and $server.
serve() {
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  log=$(mktemp)
  journal=$(mktemp -d)/journal.sqlite # a fresh journal per server
  ./target/debug/cabletwin serve --listen "127.0.0.1:$port" --speed "$1" --journal "$journal" "${@:2}" >"$log" 2>&1 &
  server=$!
  trap 'kill $server 2>/dev/null || true; wait $server 2>/dev/null || true' EXIT
  for _ in $(seq 1 100); do
    curl -fs "http://127.0.0.1:$port/api/health" >/dev/null 2>&1 && break
    sleep 0.2
  done
  curl -fs "http://127.0.0.1:$port/api/health" >/dev/null || { echo "server did not start:"; cat "$log"; exit 1; }
}
# The orchestrator example runs the built-in cell's job (sped up 20x) on the
# flat controller, its legs at min_time, and fails if a goal does not
# succeed or a placement misses by over 1 mm.
serve 20 --config configs/flat.toml
python3 examples/pick_and_place.py --url "http://127.0.0.1:$port"
step "pick and place (REST)"
kill $server; wait $server 2>/dev/null || true
# The same job over OPC UA, on a fresh server alike: the same checks, the
# same picks-per-minute line (docs/opcua.md compares the two).
opcua_port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
serve 20 --opcua "127.0.0.1:$opcua_port" --opcua-pki target/opcua-pki
"$(scripts/opcua-venv.sh)" examples/pick_and_place_opcua.py --url "http://127.0.0.1:$port" --opcua "opc.tcp://127.0.0.1:$opcua_port/"
step "pick and place (OPC UA)"
kill $server; wait $server 2>/dev/null || true
# Browser test: a real server on a free port, sped up 5x.
serve 5
CABLETWIN_URL="http://127.0.0.1:$port" node --test tests/browser/
step browser
