#!/usr/bin/env bash
# The README's main command: set up the venv if needed, then build the extension, install
# it into a headless Blender, generate a prompt onto the add-on's armature and a Rigify
# rig with the shipped default model, save build/demo/amd_demo.blend and render a preview
# (build/demo/frames/*.png and the contact sheet build/demo/preview.png).
# Arguments go to scripts/blender_demo.py: ["a prompt"] [--seconds S] [--steps N] [--out DIR].
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/bootstrap.sh"
cd "$root"
exec "${AMD_VENV:-$root/.venv}/bin/python" scripts/blender_demo.py "$@"
