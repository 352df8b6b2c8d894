"""Learning curves of a training run against CPU-hours: loss and the x0 check.

``loss.csv`` (every ``log_every`` steps) and ``x0_check.csv`` (every checkpoint, written by
``runtime.model.training``) carry the run's accumulated process CPU time, so a run resumed
across sessions and thread settings plots on one axis.
"""
from __future__ import annotations

import csv
from pathlib import Path


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path) as handle:
        return list(csv.DictReader(handle))


def plot_learning_curves(run: str | Path, png: str | Path) -> Path:
    """One figure, two panels: training loss terms and held-out x0 error per timestep,
    both against CPU-hours."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    run, png = Path(run), Path(png)
    losses = read_rows(run / "loss.csv")
    checks = [r for r in read_rows(run / "x0_check.csv") if r["branch"] == "canonical"]
    if not losses:
        raise ValueError(f"{run / 'loss.csv'} has no rows: nothing to plot")
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    hours = [float(r["cpu_seconds"]) / 3600 for r in losses]
    for key in ("total", "x0", "joints"):
        left.plot(hours, [max(float(r[key]), 1e-8) for r in losses], label=key, lw=0.8)
    left.set_yscale("log")
    left.set_xlabel("CPU-hours")
    left.set_ylabel("training loss (weighted)")
    left.legend(fontsize=7)
    if checks:
        check_hours = [float(r["cpu_seconds"]) / 3600 for r in checks]
        for key in [k for k in checks[0] if k[0] == "t" and k[1:].isdigit()]:
            right.plot(check_hours, [float(r[key]) for r in checks], marker=".", label=key)
        right.axhline(0.01, color="grey", ls="--", lw=0.8, label="target at t=0")
        right.set_yscale("log")
    right.set_xlabel("CPU-hours")
    right.set_ylabel("held-out x0 MSE (canonical, EMA)")
    right.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png, dpi=100)
    plt.close(figure)
    return png
