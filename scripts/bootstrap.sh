#!/usr/bin/env bash
# Creates the project's virtual environment on first use and installs the pinned
# dependencies from requirements.lock. A second run installs nothing: the lock's hash is
# stamped into the venv and compared before pip is called.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="${AMD_VENV:-$root/.venv}"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
want=$(sha256sum "$root/requirements.lock" | cut -d' ' -f1)
stamp="$venv/.amd-requirements.sha256"
stale=0; [ "$(cat "$stamp" 2>/dev/null || true)" = "$want" ] || stale=1
if [ "$stale" = 1 ]; then
  # The venv takes about 2.4 GB (torch, bpy, sentence-transformers): say so before pip
  # stops half-way with "No space left on device" (a CI run once did).
  need_mb="${AMD_BOOTSTRAP_NEED_MB:-2500}"
  where="$venv"
  while [ ! -d "$where" ]; do where=$(dirname "$where"); done
  free_mb=$(df -Pm "$where" | awk 'NR == 2 {print $4}')
  if [ "${free_mb:-0}" -lt "$need_mb" ]; then
    echo "[bootstrap] $where has $free_mb MB free; the environment needs about $need_mb MB:" \
         "free some space (or set AMD_VENV to a folder on a larger disk) and run again" >&2
    exit 1
  fi
fi
if [ ! -x "$venv/bin/python" ]; then
  echo "[bootstrap] creating virtual environment in $venv"
  "$python" -m venv "$venv"
fi
if [ "$stale" = 1 ]; then
  echo "[bootstrap] installing pinned dependencies (first run takes a few minutes)"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r "$root/requirements.lock"
  echo "$want" > "$stamp"
fi
