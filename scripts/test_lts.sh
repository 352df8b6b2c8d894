#!/usr/bin/env bash
# Runs the test suite on the Blender LTS series (4.5 and 4.2), each in its own virtual
# environment, beside the 5.0 run that scripts/test.sh and CI do.
#
#   scripts/test_lts.sh                          # the whole suite on bpy 4.5.15 and 4.2.23
#   scripts/test_lts.sh tests/test_extension.py  # extra arguments go to pytest
#   AMD_LTS_BPY=4.2.23 scripts/test_lts.sh       # one version only
#
# Each venv gets requirements.lock with its bpy pin swapped for the LTS one (numpy 1.26.4
# from the lock suits them all: bpy 4.5 asks numpy<2,>=1.26, 4.2 asks any numpy). As in
# bootstrap.sh, the hash of what was installed is stamped into the venv, so a second run
# installs nothing. The venvs live under .venv/ (gitignored and left out of the extension
# zip by the manifest); AMD_LTS_VENVS moves them. pytest's output for each version is kept
# in <venv>/pytest.log. Prints one summary line per version; exits non-zero if any failed.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
versions="${AMD_LTS_BPY:-4.5.15 4.2.23}"   # the latest 4.5.x and 4.2.x on PyPI (cp311)
venvs="${AMD_LTS_VENVS:-$root/.venv}"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3

pip() {  # pip VENV ARGS...: that venv's pip, less the warnings about this machine's empty
  local venv=$1; shift  # file:// extra indexes (pip's exit status is kept: pipefail)
  "$venv/bin/python" -m pip "$@" 2>&1 | { grep -v "^WARNING: Location 'file:" || true; }
}

setup() {  # setup VERSION VENV: create and fill the venv unless its stamp says it is done
  local version=$1 venv=$2 requirements want stamp
  requirements=$(grep -viE '^bpy[[:space:]]*==' "$root/requirements.lock"; echo "bpy==$version")
  want=$(printf '%s\n' "$requirements" | sha256sum | cut -d' ' -f1)
  stamp="$venv/.amd-requirements.sha256"
  [ "$(cat "$stamp" 2>/dev/null || true)" = "$want" ] && return 0
  if [ ! -x "$venv/bin/python" ]; then
    echo "[test_lts] creating virtual environment in $venv"
    mkdir -p "$(dirname "$venv")"
    "$python" -m venv "$venv" || return 1
  fi
  echo "[test_lts] installing requirements.lock with bpy==$version (first run takes a few minutes)"
  printf '%s\n' "$requirements" > "$venv/requirements.lts.txt"
  pip "$venv" install --quiet --upgrade pip || return 1
  pip "$venv" install --quiet -r "$venv/requirements.lts.txt" || return 1
  echo "$want" > "$stamp"
}

run_pytest='import os, sys, pytest
rc = pytest.main(sys.argv[1:])
sys.stdout.flush(); sys.stderr.flush()
os._exit(int(rc))'

cd "$root" || exit 1
summaries=() failed=0
for version in $versions; do
  series=$(echo "$version" | cut -d. -f1,2)
  venv="$venvs/lts-bpy$series"
  start=$SECONDS
  if ! setup "$version" "$venv"; then
    summaries+=("bpy $version: install failed ($venv)")
    failed=1
    continue
  fi
  installed=$((SECONDS - start))
  echo "[test_lts] bpy $version: pytest $*"
  start=$SECONDS
  # No cache provider: the LTS runs leave .pytest_cache (the 5.0 run's --lf state) alone.
  # os._exit once pytest has reported: once rigify has been enabled, bpy 4.2 segfaults in
  # its C exit handlers (bpy_class_free after Python is gone) and bpy 4.5 can hang there
  # (its audio delayed-close thread); neither is the add-on's doing, and 5.0 exits cleanly.
  AMD_VENV="$venv" "$venv/bin/python" -c "$run_pytest" -p no:cacheprovider "$@" 2>&1 \
    | tee "$venv/pytest.log"
  rc=${PIPESTATUS[0]}
  took=$((SECONDS - start))
  # pytest's closing line, e.g. "===== 2 failed, 150 passed, 3 skipped in 41.2s =====".
  counts=$(grep -E '^=+ .* in [0-9.]+s( \([0-9:]+\))? =+$' "$venv/pytest.log" \
             | tail -n 1 | sed -E 's/^=+ //; s/ in [0-9.]+s.*$//')
  summaries+=("bpy $version: ${counts:-no pytest summary} (exit $rc; tests ${took}s, set-up ${installed}s)")
  [ "$rc" -eq 0 ] || failed=1
done

echo
printf '%s\n' "${summaries[@]}"
exit "$failed"
