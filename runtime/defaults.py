"""Where the shipped default model, retrieval database and evaluator live (see
``assets/README.md``).

The model and database sit inside the extension, beside ``runtime/``, so an installed
add-on finds them with no download and no configuration. The evaluator is the project's one
fixed yardstick for FID and R-Precision (every report and benchmark measures with it, so
their figures compare); it lives in the repository but not in the extension zip.
"""
from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets"
DEFAULT_CHECKPOINT = ASSETS / "default_model"
DEFAULT_DATABASE = ASSETS / "default_database"
DEFAULT_EVALUATOR = ASSETS / "evaluator"
