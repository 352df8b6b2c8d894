"""Does a timed script happen in its span? The shipped model on a walk and a wave.

For each timing and seed: the right wrist's mean height inside the wave span minus outside
it, the pelvis's horizontal speed inside the walk span and outside it, and the largest
per-frame joint acceleration within half a second of a border against the largest
elsewhere (a pop at the border would show as a ratio well above 1). Optionally plots the
right wrist's and the pelvis's height over time for one seed.

    python benchmarks/timing.py [--seeds 6] [--steps 50] [--json out.json] [--plot out.png]

The foot clean-up is off: these are the model's own joints.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.motion.skeleton import FPS, HUMANML3D  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402
from runtime.text.timing import parse_timing, span_frames  # noqa: E402

TIMINGS = {"walk forward:3,wave:2": "a person walks forward, then waves",
           "wave:2,walk forward:3": "a person waves, then walks forward"}
R_WRIST, PELVIS = HUMANML3D.index("r_wrist"), HUMANML3D.index("pelvis")
BORDER = int(FPS // 2)  # frames either side of a border that count as "near" it


def measure(joints: np.ndarray, timing, total: int) -> dict:
    """The figures of one motion: joints (T, 22, 3) metres."""
    scripts = [span.script for span in timing]
    frames = span_frames(timing, total, FPS)
    wave = np.zeros(total, bool)
    walk = np.zeros(total, bool)
    wave[slice(*frames[scripts.index("wave")])] = True
    walk[slice(*frames[scripts.index("walk forward")])] = True
    wrist = joints[:, R_WRIST, 1]                                            # (T,)
    speed = np.linalg.norm(np.diff(joints[:, PELVIS, [0, 2]], axis=0), axis=1) * FPS  # (T-1,)
    accel = np.linalg.norm(np.diff(joints, 2, axis=0), axis=-1).max(-1) * FPS ** 2  # (T-2,)
    near = np.zeros(total - 2, bool)
    for first, end in frames:
        for border in (first, end):
            if 0 < border < total:
                near[max(0, border - BORDER - 1):border + BORDER - 1] = True
    return {"wrist_in_minus_out": float(wrist[wave].mean() - wrist[~wave].mean()),
            "walk_speed": float(speed[walk[1:]].mean()),
            "other_speed": float(speed[~walk[1:]].mean()),
            "accel_near_border": float(accel[near].max()),
            "accel_elsewhere": float(accel[~near].max())}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--steps", type=int, default=SamplingConfig.steps)
    parser.add_argument("--json", default=None)
    parser.add_argument("--plot", default=None, help="PNG of seed 0's heights over time")
    args = parser.parse_args()
    pipeline = AMDPipeline.from_paths(DEFAULT_CHECKPOINT, DEFAULT_DATABASE)
    report, curves = {}, {}
    for text, prompt in TIMINGS.items():
        timing = parse_timing(text)
        seconds = max(span.end_s for span in timing)
        rows = []
        for seed in range(args.seeds):
            result = pipeline.generate(GenerationRequest(
                prompt, seconds=seconds, timing=timing, foot_cleanup=None,
                sampling=SamplingConfig(steps=args.steps, seed=seed)))
            rows.append(measure(result.joints, timing, len(result.joints)))
            if seed == 0:
                curves[text] = (result.joints, span_frames(timing, len(result.joints), FPS))
        mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        right_sign = sum(r["wrist_in_minus_out"] > 0 for r in rows)
        report[text] = {"mean": mean, "wrist_right_sign": right_sign, "seeds": rows}
        print(f"{text!r}: wrist in-out {mean['wrist_in_minus_out']:+.3f} m "
              f"({right_sign}/{len(rows)} seeds > 0, per seed "
              f"{[round(r['wrist_in_minus_out'], 3) for r in rows]}); pelvis speed walk "
              f"{mean['walk_speed']:.2f} m/s, elsewhere {mean['other_speed']:.2f} m/s; "
              f"max accel near borders {mean['accel_near_border']:.1f}, elsewhere "
              f"{mean['accel_elsewhere']:.1f} m/s^2")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    if args.plot:
        _plot(curves, args.plot)


def _plot(curves, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(curves), 1, figsize=(8, 3 * len(curves)), squeeze=False)
    for ax, (text, (joints, frames)) in zip(axes[:, 0], curves.items()):
        time = np.arange(len(joints)) / FPS
        ax.plot(time, joints[:, R_WRIST, 1], label="right wrist height")
        ax.plot(time, joints[:, PELVIS, 1], label="pelvis height")
        travelled = np.r_[0, np.cumsum(np.linalg.norm(np.diff(joints[:, PELVIS, [0, 2]], axis=0),
                                                      axis=1))]
        distance = ax.twinx()
        distance.plot(time, travelled, "--", color="C2", label="pelvis distance travelled")
        distance.set_ylabel("distance travelled (m)")
        distance.legend(loc="lower left", fontsize=8)
        for span, (first, end) in zip(text.split(","), frames):
            ax.axvspan(first / FPS, end / FPS, alpha=0.12 if "wave" in span else 0.04,
                       color="C3" if "wave" in span else "C2")
            ax.text((first + end) / 2 / FPS, ax.get_ylim()[1] * 0.95, span.split(":")[0],
                    ha="center", va="top")
        ax.set_title(f"{text} (seed 0)")
        ax.set_xlabel("s")
        ax.set_ylabel("height (m)")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    main()
