#!/usr/bin/env bash
# Creates the project's virtual environment on first use and installs the pinned
# dependencies from requirements.lock. A second run installs nothing: the lock's hash is
# stamped into the venv and compared before pip is called.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="${AMD_VENV:-$root/.venv}"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
if [ ! -x "$venv/bin/python" ]; then
  echo "[bootstrap] creating virtual environment in $venv"
  "$python" -m venv "$venv"
fi
want=$(sha256sum "$root/requirements.lock" | cut -d' ' -f1)
stamp="$venv/.amd-requirements.sha256"
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "[bootstrap] installing pinned dependencies (first run takes a few minutes)"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r "$root/requirements.lock"
  echo "$want" > "$stamp"
fi
