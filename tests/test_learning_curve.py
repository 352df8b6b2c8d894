"""Learning curves against CPU-hours from a run's CSV logs."""
from __future__ import annotations

import numpy as np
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


def test_the_fits_recover_a_known_curve_and_say_when_it_never_reaches_a_target():
    from runtime.model.learning_curve import PowerLawFit, fit_power_law
    hours = np.linspace(1.0, 12.0, 40)
    known = PowerLawFit(scale=0.05, exponent=0.6, floor=0.02)
    fit = fit_power_law(hours, [known.at(h) for h in hours])
    assert fit.scale == pytest.approx(0.05, rel=1e-3)
    assert fit.exponent == pytest.approx(0.6, rel=1e-3)
    assert fit.floor == pytest.approx(0.02, rel=1e-3)
    assert fit.hours_to(0.01) == float("inf")       # below its floor: never
    assert known.at(fit.hours_to(0.03)) == pytest.approx(0.03, rel=1e-6)
    # Without a floor, a pure power law is a straight line in log-log.
    line = fit_power_law(hours, [0.07 * h ** -0.3 for h in hours], floor=False)
    assert (line.scale, line.exponent, line.floor) == pytest.approx((0.07, 0.3, 0.0))
    assert line.hours_to(0.01) == pytest.approx((0.01 / 0.07) ** (-1 / 0.3))


def test_a_fit_needs_enough_positive_points():
    from runtime.model.learning_curve import fit_power_law
    with pytest.raises(ValueError, match="at least 4 points"):
        fit_power_law([1.0, 2.0], [0.1, 0.05])
    with pytest.raises(ValueError, match="positive"):
        fit_power_law([0.0, 1.0, 2.0, 3.0], [0.1, 0.05, 0.04, 0.03])


def test_the_x0_curve_reads_one_branch_up_to_a_step(tmp_path):
    from runtime.model.learning_curve import x0_curve
    run = _run(tmp_path / "run")
    assert x0_curve(run) == ([230 / 3600], [0.2])
    assert x0_curve(run, branch="reference") == ([230 / 3600], [0.3])
    assert x0_curve(run, last_step=50) == ([], [])


def test_the_extrapolation_benchmark_prints_both_fits_of_the_shipped_curve(capsys, monkeypatch):
    from support import load_benchmark
    monkeypatch.setattr("sys.argv", ["extrapolate.py", "--from-hours", "2"])
    load_benchmark("extrapolate").main()
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 2 h")]
    assert [row.split("|")[2].strip() for row in rows] == ["floor + power law", "power law"]
