"""How smoothly the built-in character plays what the add-on writes, with the retarget's
session-24 rules off and on, side by side on the same calls.

    .venv/bin/python benchmarks/rig_retargets.py [--generate-seeds 2] [--edit-seeds 3]

The add-on is built with Blender's own ``extension build``, installed into a temporary
Blender user folder and enabled (as the tests do), the built-in character created, and
the operators an animator runs are run headless: Generate (eight prompts, 6 s), then on
a 6-s walk (seed 3) Extend and Prepend by 2 s (four prompts) and In-between over frames
40-80 (three prompts). Every call they make to ``runtime.retarget.retarget.retarget`` is
recorded, and replayed here three ways: "neither" (the session-23 retarget: no body-front
push for a knee on a pointed foot, no mending of shrunken bones; this script switches the
two off by replacing ``retarget._front`` and ``retarget.mended_directions``), "knee front"
and "both" (today's). Printed, per variant and joint group (legs: knees, ankles, toes;
arms: elbows, wrists): the joint-frames whose acceleration (scene rate, motion metres)
passes 15 and 25 cm/frame², the worst, and the calls worse than "neither" by more than
2 cm/frame². The retarget's output is measured, before the add-on's joins and key
writing; the operators' own checks (pops, sunk feet) are what the tests pin. An
In-between's second retarget (session 25: its hips and feet joined to the rig's own kept
ones over the join frames, ``range_edit.legs_joined_to_the_rig``) is left out: it differs
from the first on those frames (and where the hips' drop eases next to them), and there
its output meets the rig's own keys on purpose, not the context frames around it (the
model's reproduction of the kept ones, never written), so measured here it would read as
a jump at each border that Blender never plays.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="amd-bench-"))

from runtime.motion.skeleton import HUMANML3D  # noqa: E402

GENERATE = ("a person walks forward", "a person runs forward", "a person jumps",
            "a person turns around and walks away", "a person walks backward",
            "a person dances", "a person walks forward, waves with the right hand and then bows",
            "a person kicks")
EXTEND = ("a person walks forward", "a person jumps", "a person waves with both hands",
          "a person turns around")
INBETWEEN = ("a person jumps", "a person waves with both hands", "a person turns around")
GROUPS = {"legs": ("l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot"),
          "arms": ("l_elbow", "r_elbow", "l_wrist", "r_wrist")}
VARIANTS = ("neither", "knee front", "both")


def recorded_calls(generate_seeds: int, edit_seeds: int) -> tuple[list, object]:
    """The (args, kwargs) of every retarget call the operators make, and the installed
    add-on's retarget module."""
    import bpy

    from support import install_and_enable
    module = importlib.import_module(install_and_enable() + ".runtime.retarget.retarget")
    calls, real = [], module.retarget

    def recording(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)
    module.retarget = recording
    scene = bpy.context.scene
    try:
        bpy.ops.amd.create_armature()
        target, settings = scene.amd.target, scene.amd
        for prompt in GENERATE:
            for seed in range(generate_seeds):
                settings.prompt, settings.seconds, settings.seed = prompt, 6.0, seed
                scene.frame_set(1)
                bpy.ops.amd.generate()
        settings.prompt, settings.seconds, settings.seed = "a person walks forward", 6.0, 3
        bpy.ops.amd.generate()
        walk = target.animation_data.action
        for before in (False, True):
            for prompt in EXTEND:
                for seed in range(edit_seeds):
                    target.animation_data.action = walk
                    settings.prompt, settings.seed, settings.extend_seconds = prompt, seed, 2.0
                    bpy.ops.amd.extend(before=before, move_into_range=False)
        scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
        for prompt in INBETWEEN:
            for seed in range(edit_seeds):
                target.animation_data.action = walk
                settings.prompt, settings.range_source, settings.seed = prompt, "PREVIEW", seed
                made = len(calls)
                bpy.ops.amd.inbetween()
                del calls[made + 1:]        # its second pass: see the module's docstring
    finally:
        module.retarget = real
    return calls, module


def accelerations(module, calls, variant: str) -> dict[str, list[np.ndarray]]:
    """Per group, each call's joint accelerations (frames - 2, joints), motion metres."""
    front, mended = module._front, module.mended_directions
    if variant != "both":
        module.mended_directions = lambda joints: joints
    if variant == "neither":
        module._front = lambda *args: None
    try:
        out = {group: [] for group in GROUPS}
        for args, kwargs in calls:
            result = module.retarget(*args, **kwargs)
            bones = args[2]
            for group, names in GROUPS.items():
                heads = np.stack([result.heads[:, bones[HUMANML3D.index(n)]] for n in names],
                                 1) / result.scale                           # (T, K, 3)
                out[group].append(np.linalg.norm(heads[2:] - 2 * heads[1:-1] + heads[:-2],
                                                 axis=-1))
        return out
    finally:
        module._front, module.mended_directions = front, mended


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--generate-seeds", type=int, default=2)
    parser.add_argument("--edit-seeds", type=int, default=3)
    args = parser.parse_args()
    calls, module = recorded_calls(args.generate_seeds, args.edit_seeds)
    figures = {v: accelerations(module, calls, v) for v in VARIANTS}
    print(f"\n{len(calls)} retargets on the built-in character (scene rate, cm/frame²)\n")
    print("| variant | group | frames > 15 | frames > 25 | worst | calls worse by > 2 |")
    print("|---|---|---|---|---|---|")
    for variant in VARIANTS:
        for group in GROUPS:
            accs = figures[variant][group]
            flat = np.concatenate([a.ravel() for a in accs])
            worse = sum(a.max() > b.max() + 0.02
                        for a, b in zip(accs, figures["neither"][group]))
            print(f"| {variant} | {group} | {int((flat > 0.15).sum())} | "
                  f"{int((flat > 0.25).sum())} | {flat.max() * 100:.1f} | {worse} |")


if __name__ == "__main__":
    main()
