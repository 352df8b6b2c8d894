"""Paths and helpers the tests share (importable because pytest.ini puts tests/ on the path)."""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("AMD_SHARED", ROOT.parent / "shared"))
REFERENCE = SHARED / "data" / "humanml3d-reference"

# The add-on as Blender names it once installed from its zip into the default user repo.
ADDON_MODULE = "bl_ext.user_default.amd_blender"


def extension_cli() -> Path:
    """Blender's own extension command line, shipped inside the bpy wheel."""
    import bpy
    cli = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"
    assert cli.is_file(), "Blender's extension CLI is missing from the bpy wheel"
    return cli


def build_extension(out_dir: Path) -> Path:
    """``extension build`` of the repository root; returns the zip."""
    import subprocess
    import sys
    subprocess.run([sys.executable, str(extension_cli()), "build", "--source-dir", str(ROOT),
                    "--output-dir", str(out_dir)], check=True, capture_output=True, text=True)
    zips = list(Path(out_dir).glob("amd_blender-*.zip"))
    assert len(zips) == 1, zips
    return zips[0]
