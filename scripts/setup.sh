#!/usr/bin/env bash
# Everything slamdesk needs on a fresh Debian machine with Python 3.11+, Node 20 and apt:
# Debian packages, the Python environment (.venv, pinned by requirements.lock), the numba kernels
# compiled into their cache, the dashboard build.
set -euo pipefail
cd "$(dirname "$0")/.."

# postgresql: the server the cluster tests start a private instance of (tests/pgserver.py)
APT_PACKAGES=(chromium libusb-1.0-0 postgresql)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing Debian packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
echo "setup: installing Python dependencies (requirements.lock)"
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.lock
.venv/bin/python -m pip install -q --no-deps -e .

echo "setup: compiling the kernels (numba, into its cache; about a minute the first time)"
.venv/bin/python scripts/compile_kernels.py

echo "setup: building the dashboard"
npm ci --no-audit --no-fund --loglevel=error
npm run build --silent
echo "setup: done"
