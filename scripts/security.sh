#!/usr/bin/env bash
# The security suite's figures of docs/results.md ("Security"): the link
# probes (server/tests/e2e_link_auth.rs) and the floods
# (server/tests/e2e_abuse.rs) with each flood SECONDS long (default 60; CI
# runs the same tests with 10 s floods), reports written to
# docs/results/security_link.json and security_http.json, then
# docs/results.md rendered again. The dev build, as CI's.
#   scripts/security.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
export CABLETWIN_SECURITY_DIR=$PWD/docs/results CABLETWIN_ABUSE_SECONDS=$secs
cargo test -p cabletwin --locked --test e2e_link_auth --test e2e_abuse -- --test-threads 1
python3 scripts/results.py
