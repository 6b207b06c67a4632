#!/usr/bin/env bash
# One-shot, idempotent set-up on a fresh Debian 12 / Python 3.11 machine:
# apt packages for headless EGL rendering, a virtualenv in .venv, pinned Python packages,
# gymnasium-robotics (Shadow Hand asset files only) and metaworld (object files only) with --no-deps.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3

need_apt=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri chromium; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
# node + npm install the 3D viewer's JavaScript (package.json); any node already on PATH will do
command -v npm >/dev/null 2>&1 || need_apt+=(nodejs npm)
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}"
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev]"
.venv/bin/python -m pip install -q --no-deps gymnasium-robotics==1.4.2
# Meta-World's object files (source 'metaworld'); never imported, and it pins mujoco==3.3.0, hence --no-deps
.venv/bin/python -m pip install -q --no-deps metaworld==3.1.2
.venv/bin/python -c "import ragrasp.hand.assets as a; a.gymnasium_robotics_assets()"
# the 3D grasp viewer's three.js, exactly as package-lock.json pins it (copied next to the pages that use it)
.venv/bin/python -c "from ragrasp.viewer.assets import three_dir; three_dir()" >/dev/null 2>&1 \
  || npm ci --no-audit --no-fund --loglevel=error
echo "setup: ok ($(.venv/bin/python --version), $(.venv/bin/python -c 'import mujoco,torch,prefect; print("mujoco", mujoco.__version__, "torch", torch.__version__, "prefect", prefect.__version__)'))"
