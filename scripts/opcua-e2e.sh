#!/usr/bin/env bash
# The OPC UA server tried with a client nobody here wrote: the Python
# `asyncua` package (pinned) against the real server binary on free loopback
# ports (tests/opcua/e2e.py: browse, read, subscribe, the methods, the
# operator's identity, an encrypted channel with a trusted client
# certificate, start-up failures).
#   scripts/opcua-e2e.sh [SERVER_BINARY]   (default target/debug/cabletwin)
# Only 127.0.0.1 is contacted (and PyPI, once, to create the venv).
# Exits non-zero if a check fails. The venv (target/asyncua-venv) is also
# what scripts/test.sh runs examples/pick_and_place_opcua.py with.
set -euo pipefail
bin=$(realpath "${1:-$(dirname "$0")/../target/debug/cabletwin}")
cd "$(dirname "$0")/.."
python=$(scripts/opcua-venv.sh)
env -u http_proxy -u https_proxy -u HTTP_PROXY -u HTTPS_PROXY -u all_proxy -u ALL_PROXY NO_PROXY='*' \
  timeout 900 "$python" tests/opcua/e2e.py --bin "$bin"
