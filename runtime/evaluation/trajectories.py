"""Joint heights over time for a fixed set of prompts, beside real takes of the same actions.

FID and R-Precision did not show the shipped model's flicker, and contact sheets at 1-s
spacing cannot; one joint's height over time does (issue 10). Each prompt gets one row of
the plot: the right wrist (does "waves" raise it above the head and oscillate?), the left
foot (steps, skating) and the pelvis (bows, jumps), for the real take whose caption is
nearest the prompt and for each model's generation; a last column follows the right
wrist's sideways position in the body's frame, because a real wave holds the wrist at one
height and swings it from side to side (``metrics.sway`` sums the swing up; the speed
table has its fore-and-aft swing too, a walk's arm swing). The pelvis' horizontal speed
says whether "runs" travels faster than "walks".
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics
from ..data.dataset import MAX_MOTION_FRAMES
from ..motion.skeleton import FPS, HUMANML3D, UP_AXIS

TRAJECTORY_PROMPTS = ("a person walks forward, waves with the right hand and then bows",
                      "a person waves with the right hand",
                      "a person walks forward",
                      "a person runs forward")
TRACKED_JOINTS = ("r_wrist", "l_foot", "pelvis")
SWAYING_JOINT = "r_wrist"  # the sideways column: a wave's swing
_UP_AXIS = UP_AXIS


@dataclass(frozen=True)
class RealTake:
    prompt: str
    motion_id: str
    caption: str
    similarity: float          # MiniLM cosine between the prompt and the caption
    features: np.ndarray       # (T, D) raw, at most one model window


@dataclass
class TrajectoryRow:
    prompt: str
    real: RealTake
    real_joints: np.ndarray                                   # (T, 22, 3)
    generated: dict[str, np.ndarray] = field(default_factory=dict)  # label -> (T', 22, 3)


def joint_heights(joints, names=TRACKED_JOINTS) -> np.ndarray:
    """Heights over the floor (m) of the named joints: joints (T, 22, 3) -> (T, len(names))."""
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (HUMANML3D.num_joints, 3):
        raise ValueError(f"joints must be (T, {HUMANML3D.num_joints}, 3), got {joints.shape}")
    return joints[:, [HUMANML3D.index(n) for n in names], _UP_AXIS]          # (T, K)


def nearest_real_takes(dataset_root: str | Path, prompts=TRAJECTORY_PROMPTS, *,
                       split: str = "test", max_frames: int = MAX_MOTION_FRAMES) -> list[RealTake]:
    """For each prompt the take of ``split`` whose caption is nearest by MiniLM cosine (ties:
    the first in the split's order), cropped to its first ``max_frames`` frames."""
    from ..data.dataset import MotionDataset
    from ..text.text_encoder import shared_encoder
    data = MotionDataset(dataset_root, split, normalize=False, max_length=max_frames)
    if not len(data):
        raise ValueError(f"the {split} split of {dataset_root} has no motions")
    encoder = shared_encoder()
    captions = encoder.encode([record.caption for _, _, record in data.entries])  # (N, 384)
    similarity = encoder.encode(list(prompts)) @ captions.T                      # (P, N)
    takes = []
    for prompt, row in zip(prompts, similarity):
        best = int(np.argmax(row))
        motion_id, motion, record = data.entries[best]
        takes.append(RealTake(prompt, motion_id, record.caption, float(row[best]),
                              np.asarray(motion[:max_frames], np.float32)))
    return takes


def generate_rows(pipelines: dict, takes: list[RealTake], sampling) -> list[TrajectoryRow]:
    """Each labelled pipeline generates every prompt at its real take's length (one window at
    most) with the same sampling settings and seed."""
    from ..motion.features import recover_joints
    from ..pipeline import GenerationRequest
    rows = [TrajectoryRow(t.prompt, t, recover_joints(t.features.astype(np.float64)))
            for t in takes]
    for label, pipeline in pipelines.items():
        for row in rows:
            frames = min(len(row.real.features), pipeline.window)
            request = GenerationRequest(row.prompt, seconds=frames / FPS, sampling=sampling)
            row.generated[label] = pipeline.generate(request).joints
    return rows


def travel_speeds(rows: list[TrajectoryRow], fps: float = FPS) -> list[dict]:
    """Per prompt and per motion (real, then each label): pelvis horizontal speed in m/s along
    its path and net (first to last frame)."""
    out = []
    for row in rows:
        for label, joints in (("real", row.real_joints), *row.generated.items()):
            out.append({"prompt": row.prompt, "motion": label,
                        "path_speed": metrics.travel_speed(joints, fps=fps),
                        "net_speed": metrics.travel_speed(joints, fps=fps, net=True),
                        "acceleration": metrics.acceleration(joints),
                        "wrist_sway": metrics.sway(metrics.sideways_offset(joints, SWAYING_JOINT),
                                                   fps=fps),
                        "wrist_swing": metrics.sway(metrics.forward_offset(joints, SWAYING_JOINT),
                                                    fps=fps)})
    return out


def speed_table(rows: list[TrajectoryRow], fps: float = FPS) -> str:
    lines = ["| prompt | motion | pelvis speed m/s (path) | (net) | accel cm/frame² "
             "| r_wrist sway cm (sideways) | (fore and aft) |", "|---|---|---|---|---|---|---|"]
    for r in travel_speeds(rows, fps):
        lines.append(f"| {r['prompt']} | {r['motion']} | {r['path_speed']:.2f} | "
                     f"{r['net_speed']:.2f} | {r['acceleration']:.2f} | "
                     f"{100 * r['wrist_sway']:.1f} | {100 * r['wrist_swing']:.1f} |")
    return "\n".join(lines)


def plot_trajectories(rows: list[TrajectoryRow], path: str | Path, fps: float = FPS) -> Path:
    """One row per prompt, one column per tracked joint: height over time of the real take
    (black) and of each generation, then the right wrist's sideways position; the legend
    gives each motion's pelvis speed."""
    if not rows:
        raise ValueError("no trajectories to plot")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    columns = len(TRACKED_JOINTS) + 1
    figure, axes = plt.subplots(len(rows), columns, squeeze=False,
                                figsize=(4.2 * columns, 2.4 * len(rows)))
    for r, row in enumerate(rows):
        motions = [("real: " + row.real.caption, row.real_joints, "black")]
        motions += [(label, joints, colours[i % len(colours)])
                    for i, (label, joints) in enumerate(row.generated.items())]
        for label, joints, colour in motions:
            heights = joint_heights(joints)                                   # (T, 3)
            time = np.arange(len(heights)) / fps
            speed = metrics.travel_speed(joints, fps=fps)
            for c in range(len(TRACKED_JOINTS)):
                axes[r, c].plot(time, heights[:, c], color=colour, linewidth=1.0,
                                label=f"{label[:48]} ({speed:.2f} m/s)" if c == 0 else None)
            sideways = metrics.sideways_offset(joints, SWAYING_JOINT)         # (T,)
            axes[r, -1].plot(time, sideways, color=colour, linewidth=1.0,
                             label=f"sway {100 * metrics.sway(sideways, fps=fps):.1f} cm")
        # The prompt, wrapped, heads the row; each column names its joint.
        axes[r, 0].set_title(textwrap.fill(row.prompt, 58), fontsize=8, loc="left")
        labels = [f"{name} height, m" for name in TRACKED_JOINTS]
        labels.append(f"{SWAYING_JOINT} sideways of pelvis, m")
        for c, text in enumerate(labels):
            axes[r, c].set_xlabel("s", fontsize=7)
            axes[r, c].set_ylabel(text, fontsize=7)
            axes[r, c].tick_params(labelsize=7)
            axes[r, c].ticklabel_format(axis="y", useOffset=False)
        axes[r, 0].legend(fontsize=6, loc="upper right")
        axes[r, -1].legend(fontsize=6, loc="upper right")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path
