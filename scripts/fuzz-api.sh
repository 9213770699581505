#!/usr/bin/env bash
# Fuzzes the REST contract of a cabletwin server from its own OpenAPI spec
# (GET /api/openapi.json) with schemathesis: all checks, a fixed seed, at most
# 30 examples per operation, one worker (about 10 s on 2 cores).
#   scripts/fuzz-api.sh [SERVER_BINARY]   (default target/debug/cabletwin)
# Only 127.0.0.1 is contacted (and PyPI, once, to create the venv).
# Exits non-zero on any schemathesis failure. Reports: target/schemathesis-report/.
set -euo pipefail
bin=$(realpath "${1:-$(dirname "$0")/../target/debug/cabletwin}")
cd "$(dirname "$0")/.."
out=$PWD/target/schemathesis-report
token=fuzz-token
config=$PWD/tests/schemathesis.toml # what the checks take as expected, and why

# The pinned schemathesis in a venv under target/ (scripts/venv.sh).
venv=$(scripts/venv.sh schemathesis)

# The server: simulated plant, sped up, with a token, on a free loopback port.
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
base="http://127.0.0.1:$port"
rm -rf "$out" && mkdir -p "$out" # fresh: no crash cache replayed from an earlier run
# Its journal in the report folder (fresh each run): the fuzzing goes through
# the journal and the audit as an operator's requests would.
# The fuzzer sends about 100 requests a second from one address, over the
# default rate of a client without the operator's token (50 a second):
# --rate-limit lets them through, so each check meets the answer it tests
# rather than the limit's 429 (which the spec lists on every operation;
# server/tests/e2e_abuse.rs floods it).
"$bin" serve --listen "127.0.0.1:$port" --speed 5 --no-spin --token "$token" --viewer-token "$token-viewer" \
  --rate-limit 1000 --journal "$out/journal.sqlite" >"$out/server.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true; wait $server 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do
  curl -fs --noproxy '*' "$base/api/health" >/dev/null 2>&1 && break
  sleep 0.2
done
curl -fs --noproxy '*' "$base/api/health" >/dev/null || { echo "server did not start:"; cat "$out/server.log"; exit 1; }

# GET /api/ws is left out: it answers 101 only to a WebSocket upgrade, which
# schemathesis does not make (every plain GET is a 400 `not_websocket`).
# No proxy; run inside $out so schemathesis' .hypothesis/.schemathesis stay
# there; no example database; hard stop after 10 minutes.
cd "$out"
# /api/health is left out: in fault it answers 503 naming the reason (its
# contract, for a supervisor's probe), which the server-error check counts
# as a crash whatever the config says under `--checks all`; fuzzed faults
# put the cell in fault as they would a real one. e2e/supervision.rs and
# e2e/api.rs hold /api/health to its 200 and 503.
fuzz() { # ARGS...: one schemathesis run with the fixed seed and bounds
  env -u http_proxy -u https_proxy -u HTTP_PROXY -u HTTPS_PROXY -u all_proxy -u ALL_PROXY NO_PROXY='*' \
    timeout 600 "$venv/bin/schemathesis" --config-file "$config" run "$base/api/openapi.json" --url "$base" \
    --checks all --exclude-checks use_after_free --seed 20240601 --max-examples 30 --workers 1 \
    --exclude-path /api/ws --exclude-path /api/health \
    --generation-database none --request-timeout 5 --no-color \
    --report junit --report-dir "$out" "$@"
}
echo "fuzz-api: with the token"
fuzz -H "Authorization: Bearer $token"
echo "fuzz-api: without it (every change must be a documented 401)"
fuzz --exclude-checks positive_data_acceptance
echo "fuzz-api: with the viewer's token (every change must be a documented 403)"
fuzz -H "Authorization: Bearer $token-viewer" --exclude-checks positive_data_acceptance
