#!/usr/bin/env bash
# The README's main command: set up the venv if needed, then run the most complete
# pipeline the project has (today: build the training dataset from ../shared and print
# its statistics). Extra arguments go to the dataset builder.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/bootstrap.sh"
cd "$root"
exec "${AMD_VENV:-$root/.venv}/bin/python" -m runtime build-dataset "$@"
