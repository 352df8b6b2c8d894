"""The foot clean-up in the add-on: the panel's checkbox reaches the request, and the
cleaned joints are what the rig's foot bones follow, on the add-on's armature and on a
generated Rigify rig (the real add-on, installed from its zip, in headless bpy).

The motion is HumanML3D's reference clip (rigid bones, real contacts), cleaned by the
runtime: the shipped model's skeletons are not rigid, so no rig could put its feet exactly
where the model's are (see test_generate_blender.py), while a rigid motion shows whether the
retarget carries the planted feet over.
"""
import numpy as np
import pytest

from runtime.motion.foot_cleanup import clean_motion
from runtime.retarget.retarget import resample, retarget, to_blender
from runtime.motion.skeleton import HUMANML3D
from test_generate_blender import rigify  # noqa: F401  (the fixture)

FEET = (7, 8, 10, 11)
FRAMES = slice(60, 140)        # a walk with several contacts per foot


def test_checkbox_reaches_the_request_and_the_panel(addon):
    import bpy
    from test_gui import _draw
    settings = bpy.context.scene.amd
    assert settings.foot_cleanup is True
    properties = addon.properties
    assert properties.generation_request(bpy.context).foot_cleanup is not None
    settings.foot_cleanup = False
    assert properties.generation_request(bpy.context).foot_cleanup is None
    assert "foot_cleanup" in {p for p, _ in _draw(bpy, "AMD_PT_generate")["props"]}


def _cleaned_reference(reference):
    features, _ = reference
    cleaned, joints, report = clean_motion(features[FRAMES])
    assert report.runs >= 4
    return joints, report


def _feet_on_rig(bpy, addon, target, joints, heads_of):
    """Retarget ``joints`` as Generate does, then the world heads of the foot bones and
    the joints placed the way the retarget places them (scale, then one offset)."""
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 20, 1.0
    solve = addon.operators._solve_inputs(bpy.context, target)
    moved = resample(joints, 20, 20)
    result = retarget(moved, solve.rest, solve.joint_bones)
    addon.actions.write_new_action(bpy.context, solve, result, "AMD planted", 1)
    names = [heads_of[j] for j in range(22)]
    rig = []
    for f in range(len(moved)):
        bpy.context.scene.frame_set(1 + f)
        rig.append([tuple(target.matrix_world @ target.pose.bones[n].head) for n in names])
    rig = np.array(rig)
    placed = to_blender(moved) * result.scale * target.matrix_world.to_scale()[0]
    # One offset for the whole clip, fitted on the feet: a rig whose hips sit elsewhere
    # relative to its legs (Rigify's) still has to put its feet on the feet's path.
    offset = (rig[:, FEET] - placed[:, FEET]).mean((0, 1))
    return rig, placed + offset, result.scale


def _check(rig, placed, scale, report, label):
    error = np.linalg.norm(rig[:, FEET] - placed[:, FEET], axis=-1) / scale      # motion m
    still = []
    for channel, joint in enumerate((7, 10, 8, 11)):
        locked = report.contacts[:-1, channel] & report.contacts[1:, channel]
        step = np.linalg.norm(np.diff(rig[:, joint], axis=0), axis=-1)[locked[:len(rig) - 1]]
        still.append(np.median(step) if len(step) else 0.0)
    print(f"{label}: foot bones vs cleaned joints mean {error.mean() * 100:.2f} cm, max "
          f"{error.max() * 100:.2f} cm; median step of a planted foot bone "
          f"{max(still) * 1000:.2f} mm")
    return error, still


def test_feet_land_on_the_cleaned_joints_on_the_builtin_armature(addon, reference):
    import bpy
    joints, report = _cleaned_reference(reference)
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    rig, placed, scale = _feet_on_rig(bpy, addon, target, joints,
                                      {j: n for j, n in enumerate(HUMANML3D.names)})
    error, still = _check(rig, placed, scale, report, "built-in armature")
    assert error.max() < 0.01
    assert max(still) < 1e-3


def test_planted_feet_carry_over_to_a_rigify_rig(addon, reference, rigify):
    """Rigify's legs have other proportions than the motion's (thigh to shin to foot), and
    the retarget turns bones, it does not place them, so its feet cannot sit on the joints
    to 1 cm (measured: 3.5 cm mean, max 9 cm); what carries over is that a planted foot
    slides less: median step of a planted foot bone 3.1 mm (the worst foot) against 5.1 mm
    as captured (the rest is the proportions: on the add-on's armature, with the motion's
    own, it is 0)."""
    import bpy
    from test_generate_blender import _rigify
    joints, report = _cleaned_reference(reference)
    target = _rigify(bpy, generate=True)
    bpy.context.scene.amd.target = target
    deform = {0: "DEF-spine", 1: "DEF-thigh.L", 2: "DEF-thigh.R", 3: "DEF-spine.001",
              4: "DEF-shin.L", 5: "DEF-shin.R", 6: "DEF-spine.002", 7: "DEF-foot.L",
              8: "DEF-foot.R", 9: "DEF-spine.003", 10: "DEF-toe.L", 11: "DEF-toe.R",
              12: "DEF-spine.004", 13: "DEF-shoulder.L", 14: "DEF-shoulder.R",
              15: "DEF-spine.006", 16: "DEF-upper_arm.L", 17: "DEF-upper_arm.R",
              18: "DEF-forearm.L", 19: "DEF-forearm.R", 20: "DEF-hand.L", 21: "DEF-hand.R"}
    rig, placed, scale = _feet_on_rig(bpy, addon, target, joints, deform)
    error, still = _check(rig, placed, scale, report, "Rigify rig, cleaned")
    raw = reference[1][FRAMES]
    rig_raw, placed_raw, _ = _feet_on_rig(bpy, addon, target, raw, deform)
    _, still_raw = _check(rig_raw, placed_raw, scale, report, "Rigify rig, as captured")
    assert max(still) < 5e-3 and np.mean(still) < 0.75 * np.mean(still_raw)
    assert error.mean() < 0.05
