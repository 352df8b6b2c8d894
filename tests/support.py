"""Paths and helpers the tests share (importable because pytest.ini puts tests/ on the path)."""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("AMD_SHARED", ROOT.parent / "shared"))
REFERENCE = SHARED / "data" / "humanml3d-reference"
