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
from runtime.retarget.retarget import planted_legs, resample, retarget, to_blender
from runtime.motion.skeleton import FOOT_JOINTS, FPS, HUMANML3D
from test_generate_blender import rigify  # noqa: F401  (the fixture)
from support import last_result

FEET = FOOT_JOINTS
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


def _feet_on_rig(bpy, addon, target, joints, heads_of, report, planted=None):
    """Retarget ``joints`` as Generate does (with the legs solved where ``planted``), then
    the world heads of the foot bones and the joints placed the way the retarget places
    them (scale, then one offset)."""
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(FPS), 1.0
    solve = addon.operators._solve_inputs(bpy.context, target)
    moved = resample(joints, FPS, FPS)
    result = retarget(moved, solve.rest, solve.joint_bones, planted=planted)
    addon.actions.write_new_action(bpy.context, solve, result, "AMD planted", 1)
    names = [heads_of[j] for j in range(22)]
    rig = []
    for f in range(len(moved)):
        bpy.context.scene.frame_set(1 + f)
        rig.append([tuple(target.matrix_world @ target.pose.bones[n].head) for n in names])
    rig = np.array(rig)
    placed = to_blender(moved) * result.scale * target.matrix_world.to_scale()[0]
    # One offset for the whole clip, fitted on the planted foot joints: a rig whose hips
    # sit elsewhere relative to its legs (Rigify's) still has to put its feet on the
    # feet's path.
    mask = report.planted[:, [0, 2, 1, 3]]
    offset = (rig[:, FEET] - placed[:, FEET])[mask].mean(0)
    return rig, placed + offset, result.scale


def _check(rig, placed, scale, report, label):
    """Distances (motion metres) of the foot bones from the placed joints on the frames
    where a foot joint holds its place, and the steps (world units) of those bones between
    two such frames."""
    planted = report.planted[:len(rig)][:, [0, 2, 1, 3]]                  # FEET: 7, 8, 10, 11
    error = (np.linalg.norm(rig[:, FEET] - placed[:, FEET], axis=-1) / scale)[planted]
    steps = []
    for channel, joint in enumerate((7, 10, 8, 11)):
        locked = report.planted[:-1, channel] & report.planted[1:, channel]
        step = np.linalg.norm(np.diff(rig[:, joint], axis=0), axis=-1)[locked[:len(rig) - 1]]
        steps.append(step)
    steps = np.concatenate(steps)
    print(f"{label}: planted foot bones vs cleaned joints mean {error.mean() * 100:.2f} cm, "
          f"max {error.max() * 100:.2f} cm, {(error < 0.01).mean():.1%} under 1 cm; steps of "
          f"a planted foot bone under 1 mm {(steps < 1e-3 * scale).mean():.1%}, largest "
          f"{steps.max() / scale * 1000:.2f} mm")
    return error, steps


RIGIFY_DEFORM = {0: "DEF-spine", 1: "DEF-thigh.L", 2: "DEF-thigh.R", 3: "DEF-spine.001",
                 4: "DEF-shin.L", 5: "DEF-shin.R", 6: "DEF-spine.002", 7: "DEF-foot.L",
                 8: "DEF-foot.R", 9: "DEF-spine.003", 10: "DEF-toe.L", 11: "DEF-toe.R",
                 12: "DEF-spine.004", 13: "DEF-shoulder.L", 14: "DEF-shoulder.R",
                 15: "DEF-spine.006", 16: "DEF-upper_arm.L", 17: "DEF-upper_arm.R",
                 18: "DEF-forearm.L", 19: "DEF-forearm.R", 20: "DEF-hand.L", 21: "DEF-hand.R"}


def test_feet_land_on_the_cleaned_joints_on_the_builtin_armature(addon, reference):
    import bpy
    joints, report = _cleaned_reference(reference)
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    names = {j: n for j, n in enumerate(HUMANML3D.names)}
    planted = planted_legs(report.planted)
    rig, placed, scale = _feet_on_rig(bpy, addon, target, joints, names, report, planted)
    error, steps = _check(rig, placed, scale, report, "built-in armature")
    assert len(error) > 50 and error.max() < 0.01
    assert steps.max() < 1e-3 * scale


@pytest.mark.parametrize("generate", [True, False], ids=["generated rig", "metarig"])
def test_planted_feet_land_on_the_cleaned_joints_on_rigify(addon, reference, rigify, generate):
    """Rigify's legs have other proportions than the motion's (thigh to shin to foot):
    directions alone put its feet 3.5 cm (mean, max 9 cm) from the cleaned joints. The leg
    solve (``retarget(planted=...)``) reaches them where a foot is planted."""
    import bpy
    from test_generate_blender import _rigify
    joints, report = _cleaned_reference(reference)
    target = _rigify(bpy, generate=generate)
    bpy.context.scene.amd.target = target
    names = RIGIFY_DEFORM if generate else {
        j: n.removeprefix("DEF-") for j, n in RIGIFY_DEFORM.items()}
    label = "Rigify " + ("rig" if generate else "metarig")
    rig, placed, scale = _feet_on_rig(bpy, addon, target, joints, names, report)
    before, _ = _check(rig, placed, scale, report, f"{label}, directions only")
    rig, placed, scale = _feet_on_rig(bpy, addon, target, joints, names, report,
                                      planted_legs(report.planted))
    error, steps = _check(rig, placed, scale, report, f"{label}, legs solved")
    assert before.mean() > 0.02                     # the proportions differ: it is needed
    # Where Rigify's leg, fully stretched, cannot reach (2 of about 150 planted frames of
    # this clip) the hips come down a little (retarget.MAX_HIPS_DROP at most).
    assert error.mean() < 0.003 and error.max() < 0.01
    assert (steps < 1e-3 * scale).mean() > 0.9


# --------------------------------------------------------------------------- via Generate
def _generate(bpy, addon, target, seconds=6.0, cleanup=True):
    from test_generate_blender import _settings
    settings = _settings(bpy, target, seconds=seconds)
    settings.foot_cleanup = cleanup
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    return last_result()


@pytest.mark.parametrize("kind", ["built-in armature", "Rigify rig"])
def test_generate_puts_planted_feet_on_the_cleaned_joints(addon, rigify, kind):
    """The whole user path: Generate passes the clean-up's planted feet to the retarget,
    so the rig's feet are where the cleaned joints are on the frames they are planted,
    whatever the rig's leg proportions (Rigify's differ from the model's); every other
    bone keeps following the generated directions (test_generate_blender.py)."""
    import bpy
    from test_generate_blender import _check_follows, _check_planted_feet, _rigify
    if kind == "Rigify rig":
        target, heads_of = _rigify(bpy, generate=True), {
            HUMANML3D.names[j]: n for j, n in RIGIFY_DEFORM.items()}
    else:
        bpy.ops.amd.create_armature()
        target, heads_of = bpy.context.scene.amd.target, None
    from runtime.retarget.retarget import MAX_HIPS_DROP
    _, retargeted = _generate(bpy, addon, target)
    angles, _, heads = _check_follows(bpy, addon, target, 1, heads_of=heads_of)
    error = _check_planted_feet(bpy, addon, target, heads, kind)
    drop = retargeted.hips_drop / (retargeted.scale * target.matrix_world.to_scale()[0])
    print(f"{kind}: hips lowered up to {drop.max() * 100:.2f} cm (model scale) on "
          f"{(drop > 0).mean():.0%} of frames, by at most {np.abs(np.diff(drop)).max() * 100:.2f} "
          "cm from one frame to the next")
    assert len(error) > 40
    # The model's legs are longer than Rigify's on some frames (its bone lengths vary):
    # there a stretched leg could not reach its place (4 of 120 planted foot-frames, up to
    # 4.7 cm off), so the hips come down, smoothly and by MAX_HIPS_DROP at most, and past
    # that a planted toe's heel lifts (``leg_ik.heel_lifted``): every planted foot is on
    # its joint (the toe where the toe is planted).
    assert error.max() < 0.01
    assert drop.max() <= MAX_HIPS_DROP + 1e-9 and np.abs(np.diff(drop)).max() < 0.01
    if kind == "built-in armature":
        # The template's proportions: the hips come down only where the model's own leg
        # stretches past them (its bone lengths vary from frame to frame) or a planted
        # foot is held while the hips move on: a few mm with the 9,250-step network, 1.7 cm
        # on this clip with the 17,500-step one, 0.22 cm since the clean-up lifts the heel
        # where its own leg falls short (session 21); half of MAX_HIPS_DROP would show.
        assert drop.max() < 0.01


def test_generate_without_the_clean_up_locks_nothing_but_reaches_the_models_feet(addon):
    """The checkbox off: no foot is locked (the joints are the model's own), but the legs
    are solved onto the generated feet where the model put them down
    (``motion_contacts``), bit for bit that retarget; directions only (the retarget before
    session 18) left the stance after a run hovering 6-9 cm."""
    import bpy
    from runtime.motion.foot_cleanup import motion_contacts
    from runtime.retarget.retarget import planted_at, resample_times
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    result, retargeted = _generate(bpy, addon, target, seconds=2.0, cleanup=False)
    assert result.foot_cleanup is None and result.generated_joints is None
    assert retargeted.legs_solved is not None and retargeted.legs_solved.any()
    solve = addon.operators._solve_inputs(bpy.context, target)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    joints = resample(result.joints, FPS, fps)
    planted = planted_at(motion_contacts(result.features), resample_times(len(joints), FPS, fps))
    plain = retarget(joints, solve.rest, solve.joint_bones,
                     root_motion=bpy.context.scene.amd.root_motion, root_bone=solve.root_bone,
                     floor=solve.floor, fps=fps, planted=planted)
    np.testing.assert_array_equal(retargeted.rotations, plain.rotations)
    np.testing.assert_array_equal(retargeted.locations, plain.locations)
    np.testing.assert_array_equal(retargeted.heads, plain.heads)
