#!/usr/bin/env bash
# Installs what the tests need beyond the Rust toolchain, once: Debian's
# Chromium and ChromeDriver (browser test of the web UI), a TrueType font
# (experiment plots), the browser test's npm packages and, for the REST
# fuzzing and the OPC UA test, Python venvs (scripts/fuzz-api.sh installs
# schemathesis, scripts/opcua-venv.sh the asyncua client).
# Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
need_apt=()
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium chromium-driver)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need_apt+=(fonts-dejavu-core)
command -v node >/dev/null 2>&1 || need_apt+=(nodejs npm)
python3 -m venv --help >/dev/null 2>&1 || need_apt+=(python3-venv)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi
if [ ! -d tests/browser/node_modules ]; then
  echo "setup: npm ci in tests/browser"
  npm ci --prefix tests/browser --no-audit --no-fund --loglevel=error
fi
for v in schemathesis asyncua casadi; do
  scripts/venv.sh "$v" >/dev/null
done
