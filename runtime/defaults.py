"""Where the shipped default model and retrieval database live (see ``assets/README.md``).

Both sit inside the extension, beside ``runtime/``, so an installed add-on finds them with
no download and no configuration.
"""
from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets"
DEFAULT_CHECKPOINT = ASSETS / "default_model"
DEFAULT_DATABASE = ASSETS / "default_database"
