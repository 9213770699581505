#!/usr/bin/env bash
# The venv with the pinned OPC UA client `asyncua` (scripts/venv.sh); prints
# its python. Used by scripts/opcua-e2e.sh, scripts/test.sh
# (examples/pick_and_place_opcua.py) and scripts/opcua-bench.py's runs.
set -euo pipefail
echo "$("$(dirname "$0")/venv.sh" asyncua)/bin/python"
