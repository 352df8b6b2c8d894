"""Learning curves of a training run against CPU-hours: loss and the x0 check.

``loss.csv`` (every ``log_every`` steps) and ``x0_check.csv`` (every checkpoint, written by
``runtime.model.training``) carry the run's accumulated process CPU time, so a run resumed
across sessions and thread settings plots on one axis.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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
        right.legend(fontsize=7, ncol=2)
    right.set_xlabel("CPU-hours")
    right.set_ylabel("held-out x0 MSE (canonical, EMA)")
    figure.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png, dpi=100)
    plt.close(figure)
    return png


def x0_curve(run: str | Path, key: str = "t0", branch: str = "canonical",
             last_step: int | None = None) -> tuple[list[float], list[float]]:
    """(CPU-hours, x0 error at ``key``) of one branch's checkpoints, up to ``last_step``."""
    rows = [r for r in read_rows(Path(run) / "x0_check.csv") if r["branch"] == branch
            and (last_step is None or int(r["step"]) <= last_step)]
    return [float(r["cpu_seconds"]) / 3600 for r in rows], [float(r[key]) for r in rows]


@dataclass(frozen=True)
class PowerLawFit:
    """error(h) = floor + scale · h^-exponent, h in CPU-hours."""
    scale: float
    exponent: float
    floor: float

    def at(self, hours: float) -> float:
        return self.floor + self.scale * hours ** -self.exponent

    def hours_to(self, target: float) -> float:
        """CPU-hours at which the curve reaches ``target`` (inf if its floor is above it)."""
        if target <= self.floor:
            return float("inf")
        return ((target - self.floor) / self.scale) ** (-1.0 / self.exponent)


def fit_power_law(hours, errors, floor: bool = True) -> PowerLawFit:
    """Least-squares fit of a learning curve: with ``floor`` a saturating power law
    (scipy's ``curve_fit``; the floor is what the network and data would stop at), without
    it a straight line in log-log (the floor taken as 0: the optimistic extrapolation)."""
    h = np.asarray(hours, dtype=np.float64)
    y = np.asarray(errors, dtype=np.float64)
    if h.size < (4 if floor else 2) or np.any(h <= 0) or np.any(y <= 0):
        raise ValueError("a learning-curve fit needs positive CPU-hours and errors, "
                         f"at least {4 if floor else 2} points (got {h.size})")
    slope, intercept = np.polyfit(np.log(h), np.log(y), 1)
    line = PowerLawFit(float(np.exp(intercept)), float(-slope), 0.0)
    if not floor:
        return line
    from scipy.optimize import curve_fit
    (scale, exponent, lowest), _ = curve_fit(
        lambda x, a, b, c: c + a * x ** -b, h, y, p0=(line.scale, line.exponent, 0.0),
        bounds=((0.0, 0.0, 0.0), (np.inf, 10.0, float(y.min()))), maxfev=20000)
    return PowerLawFit(float(scale), float(exponent), float(lowest))
