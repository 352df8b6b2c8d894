"""How an in-between meets the kept animation as Blender plays it, with the session-25 leg
join (``range_edit.legs_joined_to_the_rig``) off, on without holding planted feet (session
25's), and on (today's), side by side on the same calls.

    .venv/bin/python benchmarks/inbetween_joins.py [--seeds 3]

The add-on is built with Blender's own ``extension build``, installed into a temporary
Blender user folder and enabled (as the tests do). On the built-in character's 6-s walk
(seed 3) it in-betweens frames 40-80 ("jumps", "waves with both hands", "turns around");
on takes imported with Blender's BVH importer from ../shared (Bandai walk, CMU 131_01,
Character Creator 002_01) 49 frames mid-take ("turns around", "jumps", "walks forward");
each prompt with seeds 0..N-1. "off" replaces the installed ``legs_joined_to_the_rig``
with one that changes nothing (the session-24 in-between: one retarget, the rotation
joins alone), "no hold" leaves out its hold of feet planted across a border
(``range_edit._held_across`` finds none: session 25's join), "on" is today's. Printed per
rig: the deepest mapped foot joint below the kept animation's lowest (on the imported
takes, of the kept frames within 2 s at 24 fps of the range; cm, mean and worst over the
in-betweens; the add-on warns past 2 cm), the largest joint acceleration within 4 frames
of a border (cm/frame², median and worst), how many in-betweens are smoother or rougher
by over 1 cm/frame² than with the join off, and how far a toe planted across a border
travels (``planted_travel``: median and worst over those contacts, cm).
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


def planted_travel(held_across, kept_contacts, joined: dict, played: np.ndarray,
                   frames: np.ndarray) -> list:
    """Horizontal travel (world cm) of each toe planted across a border (``held_across``,
    the add-on's ``range_edit._held_across``, on the rig's own contacts ``kept_contacts``
    and the new motion's planted weights): over the kept frame next to the border and the
    contact's frames up to the new motion's first lift of that foot, as Blender plays them
    (``played`` (F, K, 3) on scene ``frames``, ``JOINTS`` order). ``joined``: what the
    leg join was given (its window, planted weights and borders; empty: not called). A
    foot on the ground should travel nothing; the join's fade slid such toes 10-25 cm in
    7 frames (QA, session 26)."""
    if not joined:
        return []
    window, planted, i0, i1, span = (joined[k] for k in ("window", "planted", "i0", "i1",
                                                         "span"))
    kept = kept_contacts(window)                                              # (F, 4)
    travels = []
    for side, toe in enumerate((JOINTS.index("l_foot"), JOINTS.index("r_foot"))):
        columns = [2 * side, 2 * side + 1]
        for contact, _fade, near in held_across(kept[:, columns].any(-1),
                                                planted[:, columns].max(-1), i0, i1, span):
            at = np.searchsorted(frames, np.sort(window.frames[np.r_[near, contact]]))
            travels.append(100 * np.linalg.norm(np.diff(played[at, toe, :2], axis=0),
                                                axis=-1).sum())
    return travels


def measured(obj, names, take, first, last, low, high, prompt, seed,
             context: int | None, range_edit, held_across, joined: dict
             ) -> tuple[float, float, list]:
    """(deepest foot below the kept floor, worst border acceleration, planted toes'
    travels) of one in-between of ``first..last``, in world cm (every rig here is built in
    metres); the kept floor is the kept frames' lowest foot within ``context`` frames of
    the range (None: all). ``joined`` is filled by the leg join's spy (``main``)."""
    joined.clear()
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
    return (100 * deepest, 100 * accel[near].max(),
            planted_travel(held_across, range_edit._kept_contacts, joined, after, frames))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    import bpy
    from runtime.data.sources import extract_archives
    from test_retarget_imported import FAMILIES
    range_edit, rig = enabled_addon()
    leg_join, held_across = range_edit.legs_joined_to_the_rig, range_edit._held_across
    given = {}                                # what the leg join was last given

    def unchanged(window, landed, dropped, joints, reach, planted, i0, i1, span):
        return joints, reach, planted

    def spying(join):
        def spy(window, landed, dropped, joints, reach, planted, i0, i1, span):
            given.update(window=window, planted=np.array(planted), i0=i0, i1=i1, span=span)
            return join(window, landed, dropped, joints, reach, planted, i0, i1, span)
        return spy
    variants = (("off", unchanged, held_across), ("no hold", leg_join, lambda *_: []),
                ("on", leg_join, held_across))
    figures = {}                              # (rig, variant) -> [(deepest, border, travels)]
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
        for variant, join, holds in variants:
            range_edit.legs_joined_to_the_rig, range_edit._held_across = spying(join), holds
            figures[name, variant] = [measured(obj, names, take, first, last, low, high,
                                               prompt, seed, context, range_edit,
                                               held_across, given)
                                      for prompt in prompts for seed in range(args.seeds)]
        range_edit.legs_joined_to_the_rig, range_edit._held_across = leg_join, held_across
        print(f"{name}: {len(figures[name, 'on'])} in-betweens each way", flush=True)
    print("\n| rig | leg join | deepest foot below kept floor, mean / worst (cm) | "
          "border acceleration, median / worst (cm/frame²) | smoother / rougher by > 1 | "
          "planted toe's travel across a border, median / worst (cm; contacts) |")
    print("|---|---|---|---|---|---|")
    for name in rigs:
        off = np.array([row[:2] for row in figures[name, "off"]])
        for variant, _, _ in variants:
            x = np.array([row[:2] for row in figures[name, variant]])
            travel = np.array([t for row in figures[name, variant] for t in row[2]])
            change = x[:, 1] - off[:, 1]
            moved = (f"{np.median(travel):.1f} / {travel.max():.1f} ({len(travel)})"
                     if len(travel) else "- (0)")
            print(f"| {name} | {variant} | {x[:, 0].mean():.2f} / {x[:, 0].max():.1f} | "
                  f"{np.median(x[:, 1]):.1f} / {x[:, 1].max():.1f} | "
                  f"{int((change < -1).sum())} / {int((change > 1).sum())} | {moved} |")


if __name__ == "__main__":
    main()
