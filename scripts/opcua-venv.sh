#!/usr/bin/env bash
# A venv under target/ (git-ignored) with the pinned OPC UA client `asyncua`,
# made once; prints its python. Used by scripts/opcua-e2e.sh, scripts/test.sh
# (examples/pick_and_place_opcua.py) and scripts/opcua-bench.py's runs.
set -euo pipefail
cd "$(dirname "$0")/.."
version=2.1.0
venv=$PWD/target/asyncua-venv
if [ "$("$venv/bin/python" -c 'import importlib.metadata as m; print(m.version("asyncua"))' 2>/dev/null)" != "$version" ]; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install -q "asyncua==$version" >&2
fi
echo "$venv/bin/python"
