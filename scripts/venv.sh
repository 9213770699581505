#!/usr/bin/env bash
# One of the test suite's pinned Python venvs under target/ (git-ignored),
# made once from the package index; prints its directory.
#   scripts/venv.sh schemathesis   the REST fuzzer (scripts/fuzz-api.sh)
#   scripts/venv.sh asyncua        the OPC UA client (scripts/opcua-venv.sh)
#   scripts/venv.sh casadi         CasADi/IPOPT and numpy (scripts/min-time-ref.sh)
# The pins live here only. Callers at the same time are serialised by a lock
# per venv, so scripts/setup.sh can make them in the background (.ci/run)
# while another script asks for one: it waits, then finds it made.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  schemathesis) pins=("schemathesis==4.32.5") ;;
  asyncua) pins=("asyncua==2.1.0") ;;
  casadi) pins=("casadi==3.8.2" "numpy==2.4.6") ;;
  *)
    echo "usage: scripts/venv.sh schemathesis|asyncua|casadi (got '${1:-}')" >&2
    exit 2
    ;;
esac
venv=$PWD/target/$1-venv
mkdir -p target
exec 9>"$venv.lock"
flock 9
# Made when every pinned version is what it imports.
check='import importlib.metadata as m, sys
sys.exit(any(m.version(p.split("==")[0]) != p.split("==")[1] for p in sys.argv[1:]))'
if ! "$venv/bin/python" -c "$check" "${pins[@]}" 2>/dev/null; then
  echo "venv: making target/$1-venv (${pins[*]})" >&2
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q "${pins[@]}" >&2
fi
echo "$venv"
