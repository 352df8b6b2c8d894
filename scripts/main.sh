#!/usr/bin/env bash
# The README's main command: set up the venv if needed, then run the most complete
# pipeline that needs no trained weights: build the training dataset from ../shared and
# print its statistics, then build the retrieval database from its train split. (There
# is no embedded default model yet; `python -m runtime train` makes one.)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/bootstrap.sh"
cd "$root"
python="${AMD_VENV:-$root/.venv}/bin/python"
"$python" -m runtime build-dataset "$@"
"$python" -m runtime build-db --quiet
