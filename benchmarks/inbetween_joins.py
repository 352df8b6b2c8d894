"""How an in-between meets the kept animation as Blender plays it, with the session-25 leg
join (``range_edit.legs_joined_to_the_rig``) off and on, side by side on the same calls.

    .venv/bin/python benchmarks/inbetween_joins.py [--seeds 3]

The add-on is built with Blender's own ``extension build``, installed into a temporary
Blender user folder and enabled (as the tests do). On the built-in character's 6-s walk
(seed 3) it in-betweens frames 40-80 ("jumps", "waves with both hands", "turns around");
on takes imported with Blender's BVH importer from ../shared (Bandai walk, CMU 131_01,
Character Creator 002_01) 49 frames mid-take ("turns around", "jumps", "walks forward");
each prompt with seeds 0..N-1. "off" replaces the installed ``legs_joined_to_the_rig``
with one that changes nothing (the session-24 in-between: one retarget, the rotation
joins alone), "on" is today's. Printed per rig: the deepest mapped foot joint below the
kept animation's lowest (on the imported takes, of the kept frames within 2 s at 24 fps of
the range; cm, mean and worst over the in-betweens; the add-on warns past 2 cm) and the
largest joint acceleration within 4 frames of a border (cm/frame², median and worst), and
how many in-betweens are smoother or rougher by over 1 cm/frame² than with the join off.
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

JOINTS = ("l_knee", "r_knee", "l_ankle", "r_ankle", "l_foot", "r_foot", "l_wrist", "r_wrist",
          "pelvis")
FEET = [JOINTS.index(n) for n in ("l_ankle", "r_ankle", "l_foot", "r_foot")]
BUILT_IN = ("a person jumps", "a person waves with both hands", "a person turns around")
IMPORTED = ("a person turns around", "a person jumps", "a person walks forward")
TAKES = ("bandai", "cmu-31", "cc-101")          # tests/test_retarget_imported.FAMILIES
BORDER = 4                                      # frames either side of a border


def enabled_addon():
    """The installed add-on's range_edit and rig modules, after building and enabling it."""
    from support import install_and_enable
    module = install_and_enable()
    return (importlib.import_module(module + ".runtime.retarget.range_edit"),
            importlib.import_module(module + ".amd_blender.rig"))


def measured(obj, names, take, first, last, low, high, prompt, seed,
             context: int | None) -> tuple[float, float]:
    """(deepest foot below the kept floor, worst border acceleration) of one in-between of
    ``first..last``, in world cm (every rig here is built in metres); the kept floor is
    the kept frames' lowest foot within ``context`` frames of the range (None: all)."""
    import bpy
    from test_retarget_imported import _played     # world heads as Blender plays them
    scene, settings = bpy.context.scene, bpy.context.scene.amd
    frames = np.arange(low, high + 1)
    obj.animation_data.action = take
    before = _played(bpy, obj, names, frames)[0]
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = first, last
    settings.prompt, settings.seed, settings.range_source = prompt, seed, "PREVIEW"
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    after = _played(bpy, obj, names, frames)[0]
    obj.animation_data.action = take
    kept = (frames < first) | (frames > last)
    around = kept if context is None else kept & (frames >= first - context) & (
        frames <= last + context)
    floor = before[around][:, FEET, 2].min()
    deepest = floor - after[~kept][:, FEET, 2].min()
    accel = np.linalg.norm(after[2:] - 2 * after[1:-1] + after[:-2], axis=-1)   # (F-2, K)
    centre = frames[1:-1]
    near = (np.abs(centre - first) <= BORDER) | (np.abs(centre - last) <= BORDER)
    return 100 * deepest, 100 * accel[near].max()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    import bpy
    from runtime.data.sources import extract_archives
    from test_retarget_imported import FAMILIES
    range_edit, rig = enabled_addon()
    joined = range_edit.legs_joined_to_the_rig

    def unchanged(window, landed, dropped, joints, reach, planted, i0, i1, span):
        return joints, reach, planted
    figures = {}                              # (rig, variant) -> [(deepest, border)]
    rigs = ["built-in", *TAKES]
    sources = extract_archives(ROOT.parent / "shared" / "data")
    for name in rigs:
        for leftover in list(bpy.data.objects):     # the last rig (factory settings would
            bpy.data.objects.remove(leftover)       # disable the add-on)
        scene = bpy.context.scene
        scene.use_preview_range = False
        if name == "built-in":
            bpy.ops.amd.create_armature()
            obj = scene.amd.target
            scene.amd.prompt, scene.amd.seconds, scene.amd.seed = "a person walks forward", 6.0, 3
            scene.frame_set(1)
            assert bpy.ops.amd.generate() == {"FINISHED"}
            take = obj.animation_data.action
            low, high = 1, scene.frame_end
            first, last, prompts, context = 40, 80, BUILT_IN, None
        else:
            key, rel, scale = FAMILIES[name]
            assert bpy.ops.import_anim.bvh(filepath=str(sources[key] / rel),
                                           global_scale=scale) == {"FINISHED"}
            obj = bpy.context.object
            scene.amd.target = obj
            scene.frame_set(1)
            assert bpy.ops.amd.detect_bones() == {"FINISHED"}
            take = obj.animation_data.action
            low, high = (int(round(f)) for f in take.frame_range)
            high = min(high, low + 240)
            scene.frame_start, scene.frame_end = low, high
            middle = (low + high) // 2
            first, last, prompts, context = middle - 24, middle + 24, IMPORTED, 48
        mapping, _, _ = rig.bone_map_of(obj)
        names = [mapping[n] for n in JOINTS]
        for variant, join in (("off", unchanged), ("on", joined)):
            range_edit.legs_joined_to_the_rig = join
            figures[name, variant] = [measured(obj, names, take, first, last, low, high,
                                               prompt, seed, context)
                                      for prompt in prompts for seed in range(args.seeds)]
        range_edit.legs_joined_to_the_rig = joined
        print(f"{name}: {len(figures[name, 'on'])} in-betweens each way", flush=True)
    print("\n| rig | leg join | deepest foot below kept floor, mean / worst (cm) | "
          "border acceleration, median / worst (cm/frame²) | smoother / rougher by > 1 |")
    print("|---|---|---|---|---|")
    for name in rigs:
        off = np.array(figures[name, "off"])
        for variant in ("off", "on"):
            x = np.array(figures[name, variant])
            change = x[:, 1] - off[:, 1]
            print(f"| {name} | {variant} | {x[:, 0].mean():.2f} / {x[:, 0].max():.1f} | "
                  f"{np.median(x[:, 1]):.1f} / {x[:, 1].max():.1f} | "
                  f"{int((change < -1).sum())} / {int((change > 1).sum())} |")


if __name__ == "__main__":
    main()
