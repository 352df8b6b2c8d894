"""What a run's learning curve extrapolates to: the held-out x0 error at t = 0 against
CPU-hours, fitted from several starting points, with and without a floor.

    .venv/bin/python benchmarks/extrapolate.py [RUN] [--last-step N] [--target 0.01]

RUN is a training folder or a shipped model (its ``x0_check.csv``; default the shipped
model). ``--last-step`` keeps the constant-rate part of a run whose end was cooled down (a
cool-down bends the curve down once and would read as a faster rate). Prints one markdown
table: per starting hour, the saturating fit (floor + a·h^-b) and the plain power law
(floor 0), what each gives at 2× and 10× the run's hours, and the CPU-hours to the target.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.defaults import DEFAULT_CHECKPOINT  # noqa: E402
from runtime.model.learning_curve import fit_power_law, x0_curve  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--last-step", type=int, default=None)
    parser.add_argument("--key", default="t0", help="x0_check.csv column (t0, t10, ...)")
    parser.add_argument("--target", type=float, default=0.01)
    parser.add_argument("--from-hours", default="1,2,4", help="fit from these CPU-hours on")
    args = parser.parse_args()
    hours, errors = map(np.asarray, x0_curve(args.run, args.key, last_step=args.last_step))
    if hours.size == 0:
        sys.exit(f"{args.run}: no x0_check.csv rows to fit")
    end = float(hours.max())
    print(f"{args.run}: {hours.size} checkpoints, {end:.2f} CPU-hours, x0 {args.key} "
          f"{errors[-1]:.4f} at the last one\n")
    print(f"| fit from | fit | a | b | floor | at {2 * end:.0f} h | at {10 * end:.0f} h "
          f"| CPU-hours to {args.target} |")
    print("|---|---|---|---|---|---|---|---|")
    for start in (float(x) for x in args.from_hours.split(",")):
        kept = hours >= start
        for floor in (True, False):
            name = "floor + power law" if floor else "power law"
            try:
                fit = fit_power_law(hours[kept], errors[kept], floor=floor)
            except (ValueError, RuntimeError) as error:  # too few points, no convergence
                print(f"| {start:g} h | {name} | {error} |")
                continue
            to = fit.hours_to(args.target)
            print(f"| {start:g} h ({int(kept.sum())} points) | "
                  f"{name} | {fit.scale:.4f} | "
                  f"{fit.exponent:.3f} | {fit.floor:.4f} | {fit.at(2 * end):.4f} | "
                  f"{fit.at(10 * end):.4f} | {'never' if to == float('inf') else f'{to:,.0f}'} |")


if __name__ == "__main__":
    main()
