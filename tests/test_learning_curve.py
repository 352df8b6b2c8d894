"""Learning curves against CPU-hours from a run's CSV logs."""
from __future__ import annotations

import pytest

from runtime.model.learning_curve import plot_learning_curves, read_rows


def _run(folder, checks=True):
    folder.mkdir()
    (folder / "loss.csv").write_text(
        "step,total,x0,joints,velocity,foot_contact,seconds,cpu_seconds\n"
        "50,1.0,0.9,0.05,0.0,0.0,60,110\n100,0.5,0.45,0.03,0.0,0.0,120,230\n")
    if checks:
        (folder / "x0_check.csv").write_text(
            "step,seconds,cpu_seconds,branch,t0,t10,t999\n"
            "100,120,230,canonical,0.2,0.2,0.9\n100,120,230,reference,0.3,0.3,0.9\n")
    return folder


def test_curves_are_drawn_from_the_logs(tmp_path):
    png = plot_learning_curves(_run(tmp_path / "run"), tmp_path / "out" / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert [r["branch"] for r in read_rows(tmp_path / "run" / "x0_check.csv")] == \
        ["canonical", "reference"]
    # A run without checkpoints yet still plots its loss.
    assert plot_learning_curves(_run(tmp_path / "early", checks=False),
                                tmp_path / "early.png").is_file()


def test_a_run_without_a_log_is_an_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no rows"):
        plot_learning_curves(tmp_path / "empty", tmp_path / "x.png")
