"""Retargeting onto rigs the project did not make: BVH files of every family in
../shared/data imported with Blender's own importer at human scale, as a new user would.

Each family breaks a different assumption: CMU's 31 joints put lowerneck and both collars
at Chest2's head; the Character Creator conversions have a rest pose in the file's axes
(legs pointing up), connected hips (under RL_BoneRoot in the 101-joint files) and
zero-offset helper bones; Bandai-Namco's rest pose has the hips at the origin. What must
hold on all of them, measured here independently of the add-on's own checks from what
Blender plays back: no NaN in any key, the lowest foot on the floor (z = 0) within 2 cm,
an upright body that travels along its facing direction, limbs pointing along the
generated bones within 5°, and no bone turning more per frame than its direction changes
(plus the 3° twist pull-back), so no roll flips: no step turns a limb 45° more than its
direction changes (the old retarget did so 144 times in 572 steps on the Bandai rig).

The motion fed to the apply path is real mocap (a Bandai walk, rigid bones,
deterministic); Generate, In-between and Edit Upper Body also run end to end with the
shipped model at a few denoising steps.
"""

import numpy as np
import pytest

from runtime.retarget.hinges import TWIST_RATE
from runtime.retarget.retarget import TWIST_PULL, resample, retarget
from runtime.motion.skeleton import HUMANML3D
from support import last_result

# family: (archive, file inside it, importer scale to metres)
FAMILIES = {
    "cmu-31": ("cmu", "bvh11/resources/131_01.bvh", 0.0254 / 0.45),
    "cc-101": ("cmu", "iclone-cmu/All_BVH/subjects/002/002_01.bvh", 0.01),
    "cc-100": ("cmu", "iclone-cmu/All_BVH/subjects/007/007_03.bvh", 0.01),
    "bandai": ("bandai", "dataset/Bandai-Namco-Research-Motiondataset-2/data/"
               "dataset-2_walk_normal_019.bvh", 0.01),
}
WALK = ("bandai", "dataset/Bandai-Namco-Research-Motiondataset-2/data/"
        "dataset-2_walk_normal_001.bvh")
UPPER_LIMBS = ((1, 4), (2, 5), (16, 18), (17, 19))     # thighs and upper arms
LOWER_LIMBS = ((4, 7), (5, 8), (18, 20), (19, 21))     # shins and forearms
LIMBS = UPPER_LIMBS + LOWER_LIMBS
PROMPT = "a person walks forward, then waves with the right hand"


@pytest.fixture(scope="module")
def walk(extracted_sources):
    """Four seconds of a real Bandai walk: HumanML3D joints (T, 22, 3), 20 fps."""
    from runtime.data.mocap import load_mocap
    key, rel = WALK
    return load_mocap(extracted_sources[key] / rel).joints[:80]


def _import(bpy, sources, family):
    key, rel, scale = FAMILIES[family]
    assert bpy.ops.import_anim.bvh(filepath=str(sources[key] / rel), global_scale=scale) == {"FINISHED"}
    obj = bpy.context.object
    bpy.context.scene.amd.target = obj
    bpy.context.scene.frame_set(1)
    return obj


def _fps(bpy):
    return bpy.context.scene.render.fps / bpy.context.scene.render.fps_base


def _nan_curves(addon, obj) -> int:
    action = obj.animation_data.action
    count = 0
    for fc in addon.keyframes.fcurves_for(action, obj):
        co = np.zeros(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        count += not np.isfinite(co).all()
    return count


def _played(bpy, obj, names, frames):
    """World heads (F, K, 3) and orientations (F, K, 3, 3) as Blender plays them."""
    heads, mats = [], []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        m = np.array(obj.matrix_world)
        turn = np.array(obj.matrix_world.to_3x3().normalized())              # scale dropped
        heads.append([(m @ np.append(np.array(obj.pose.bones[n].head), 1))[:3] for n in names])
        mats.append([turn @ np.array(obj.pose.bones[n].matrix.to_3x3().normalized())
                     for n in names])
    return np.array(heads), np.array(mats)


def _angles(a, b):
    cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _joint_names(mapping):
    """A bone per joint: the mapped one, or the nearest mapped ancestor's."""
    out = []
    for j in range(22):
        k = j
        while HUMANML3D.names[k] not in mapping:
            k = HUMANML3D.parents[k]
        out.append(mapping[HUMANML3D.names[k]])
    return out


def _measure(bpy, addon, obj, frames, target=None, legs_solved=None):
    """Independent figures of what landed: NaN curves, floor error, lean, travel vs facing,
    twist excess and 45° steps, direction errors."""
    mapping, _, _ = addon.rig.bone_map_of(obj)
    heads, mats = _played(bpy, obj, _joint_names(mapping), frames)
    out = {"nan": _nan_curves(addon, obj), "finite": bool(np.isfinite(heads).all())}
    out["floor"] = float(heads[:, [7, 8, 10, 11], 2].min())
    out["lean"] = float(_angles(heads[:, 15] - heads[:, 0], np.array([0, 0, 1.0])).max())
    travel = heads[-1, 0, :2] - heads[0, 0, :2]
    across = heads[:, 1] - heads[:, 2]                                        # right to left hip
    facing = np.cross(across, [0, 0, 1.0]).mean(0)[:2]
    out["travel"] = float(np.linalg.norm(travel))
    out["travel_vs_facing"] = float(_angles(np.append(travel, 0), np.append(facing, 0)))
    # A leg solved onto a planted foot (Retargeted.legs_solved, eased frames included) leaves
    # the generated pose on purpose on those frames: its thigh, shin and foot are measured
    # neither for twist (frame pairs touching a solved frame) nor for direction there.
    from runtime.retarget.retarget import solved_leg_joints
    exempt = solved_leg_joints(legs_solved, len(heads))                     # (T, 22)
    excess, steps = {}, 0
    for j, k in LIMBS:
        rel = np.einsum("tij,tkj->tik", mats[1:, j], mats[:-1, j])
        turn = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        d = heads[:, k] - heads[:, j]
        change = _angles(d[1:], d[:-1])
        unexplained = np.where(exempt[1:, j] | exempt[:-1, j], 0.0, turn - change)
        excess[j] = float(unexplained.max())
        steps += int((unexplained > 45).sum())           # turns the direction does not explain
    out["twist_excess"] = max(excess[j] for j, _ in UPPER_LIMBS)
    out["twist_excess_lower"] = max(excess[j] for j, _ in LOWER_LIMBS)
    out["twist_steps"] = steps
    if target is not None:
        out["direction"] = float(max(np.where(exempt[:, j], 0.0, _angles(
            heads[:, k] - heads[:, j], target[:, k] - target[:, j])).max() for j, k in LIMBS))
    return out


def _assert_landed(m, *, travels=True):
    assert m["nan"] == 0 and m["finite"], m
    assert abs(m["floor"]) < 0.02, m
    assert m["lean"] < 30, m
    # Every limb here is an upper arm, thigh, forearm or shin: where the elbow or knee is
    # bent its twist follows the bend plane, at most TWIST_RATE per frame beyond the rest.
    assert m["twist_excess"] < np.degrees(TWIST_PULL + TWIST_RATE) + 0.5, m
    # A forearm or shin turns with its upper bone and bends about its axis; what is off the
    # hinge moves with the upper bone's lag, so its bound is twice that: no flip.
    assert m["twist_excess_lower"] < 2 * np.degrees(TWIST_PULL + TWIST_RATE) + 0.5, m
    assert m["twist_steps"] == 0, m
    if travels:
        assert m["travel"] > 1.0 and m["travel_vs_facing"] < 20, m
    if "direction" in m:
        assert m["direction"] < 5, m


@pytest.mark.parametrize("family", FAMILIES)
def test_detect_bones_maps_no_two_joints_to_one_point(addon, extracted_sources, family, capfd):
    import bpy
    obj = _import(bpy, extracted_sources, family)
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Warning" not in out, out
    mapping, _, _ = addon.rig.bone_map_of(obj)
    assert not addon.rig.check_bone_map(obj, mapping)
    heads = np.array([obj.data.bones[b].head_local for b in mapping.values()])
    gaps = np.linalg.norm(heads[:, None] - heads[None], axis=-1) + np.eye(len(heads))
    assert gaps.min() > 0.01, family
    if family == "cmu-31":
        assert mapping["spine3"] == "Chest2" and "l_collar" not in mapping
        assert "(spine2, l_collar, r_collar follow their parent joint)" in out


def test_detect_bones_says_when_the_take_stands_unlike_its_rest_pose(addon, extracted_sources,
                                                                     capfd):
    """Character Creator's BVH rest pose lies (root bone along the floor, hips at floor
    level); with the rest pose as the reference its root bone, outside the map, would lie at
    hip height after Generate. Detect Bones says so and names the setting that keeps the
    take's stance; once that is chosen, or on a rig whose frames stand like its rest pose
    (CMU's, whose first frame faces another way: a turn about the vertical is not a tilt),
    it says nothing."""
    import bpy
    obj = _import(bpy, extracted_sources, "cc-101")
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "'RL_BoneRoot' at frame 1 is tilted 90° from the rest pose" in out, out
    assert "'Pose at Frame'" in out
    obj.amd.reference_pose = "FRAME"
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    assert "tilted" not in capfd.readouterr().out
    cmu = _import(bpy, extracted_sources, "cmu-31")
    assert addon.rig.tilted_from_rest(cmu, 1) is None
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    assert "tilted" not in capfd.readouterr().out


@pytest.mark.parametrize("family,reference,root_motion,moved", [
    *[(f, "REST", "HIPS", False) for f in FAMILIES],
    ("cc-101", "FRAME", "HIPS", False), ("bandai", "FRAME", "HIPS", False),
    ("cc-101", "REST", "ROOT", False), ("bandai", "FRAME", "ROOT", False),
    ("bandai", "REST", "HIPS", True), ("cc-101", "FRAME", "HIPS", True)])
def test_real_walk_lands_on_imported_rigs(addon, extracted_sources, walk, family, reference,
                                          root_motion, moved):
    """The apply half of Generate (solve inputs, retarget, keys, the after-write check) on
    real mocap: figures printed per rig, every check independent of the add-on's.
    ``moved``: the armature object turned, scaled and placed off the origin first."""
    import bpy
    obj = _import(bpy, extracted_sources, family)
    if moved:
        obj.location, obj.rotation_euler, obj.scale = (3.0, -2.0, 0.4), (0.0, 0.0, 1.2), (1.3,) * 3
        bpy.context.view_layer.update()
    obj.amd.reference_pose = reference
    bpy.context.scene.amd.root_motion = root_motion
    bpy.ops.amd.detect_bones()
    solve = addon.operators._solve_inputs(bpy.context, obj)
    joints = resample(walk, 20, _fps(bpy))
    result = retarget(joints, solve.rest, solve.joint_bones, floor=solve.floor,
                      root_motion=root_motion, root_bone=solve.root_bone)
    addon.actions.write_new_action(bpy.context, solve, result, "AMD walk", 1)
    frames = 1 + np.arange(len(joints))
    report = addon.operators._checked(bpy.context, solve, result, frames, "done")
    m = _measure(bpy, addon, obj, frames, result.target)
    print(f"{family} ({reference}, {root_motion}{', moved' if moved else ''}): {result.carrier}; " + ", ".join(
        f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in m.items()))
    assert report == "done"
    _assert_landed(m)
    if family == "cc-101":      # connected hips: the root bone above them carries the path
        assert "'RL_BoneRoot'" in result.carrier and "connected" in result.carrier
    if family == "bandai" and root_motion == "ROOT":
        assert result.carrier == "root motion on 'Hips', travel along the floor on 'joint_Root'"
    # every bone is keyed: nothing of the take's pose lingers on unmapped bones
    groups = {fc.group.name for fc in addon.keyframes.fcurves_for(obj.animation_data.action, obj)}
    assert groups == set(obj.pose.bones.keys())


def test_a_bad_landing_is_a_warning_not_success(addon, extracted_sources, walk):
    """The after-write check measures Blender's playback: a bone the maths did not expect
    to move (here a constraint the solve did not know of, added after solving) shows."""
    import bpy
    obj = _import(bpy, extracted_sources, "bandai")
    bpy.ops.amd.detect_bones()
    solve = addon.operators._solve_inputs(bpy.context, obj)
    joints = resample(walk, 20, _fps(bpy))
    result = retarget(joints, solve.rest, solve.joint_bones, floor=0.25)
    solve.floor = 0.0     # as if the floor moved: the feet now land 25 cm above it
    addon.actions.write_new_action(bpy.context, solve, result, "AMD walk", 1)
    level, message = addon.operators._checked(bpy.context, solve, result,
                                              1 + np.arange(len(joints)), "done")
    assert level == {"WARNING"} and "25.0 cm above the floor" in message
    obj.pose.bones["LowerArm_L"].constraints.new("DAMPED_TRACK").target = obj
    obj.pose.bones["LowerArm_L"].constraints[0].subtarget = "Head"
    solve.floor = 0.25
    level, message = addon.operators._checked(bpy.context, solve, result,
                                              1 + np.arange(len(joints)), "done")
    assert level == {"WARNING"} and "l_elbow" in message and "floor" not in message


def _settings(bpy, obj, seconds=4.0):
    s = bpy.context.scene.amd
    s.prompt, s.seconds, s.steps, s.seed, s.target = PROMPT, seconds, 4, 3, obj
    s.use_scripts = False
    return s


@pytest.mark.parametrize("family", ["cmu-31", "cc-101", "bandai"])
def test_generate_inbetween_and_upper_body_on_imported_rigs(addon, extracted_sources, family, capfd):
    """The whole user path with the shipped model: Detect Bones, Generate, In-between and
    Edit Upper Body on the generated action; none may fail, warn or write a NaN."""
    import bpy
    obj = _import(bpy, extracted_sources, family)
    _settings(bpy, obj)
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    capfd.readouterr()
    assert bpy.ops.amd.generate() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Warning" not in out and "Generated" in out, out
    # cc-101's rest pose lies: Generate's report names the reference setting that keeps
    # the take's stance (its root bone standing under the hips), the others' does not
    assert ("Reference Pose 'Pose at Frame'" in out) == (family == "cc-101"), out
    _, retargeted = last_result()
    frames = 1 + np.arange(len(retargeted.rotations))
    m = _measure(bpy, addon, obj, frames, retargeted.target, retargeted.legs_solved)
    print(f"{family} generated: {m}")
    _assert_landed(m, travels=False)
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 30, 60
    for op, prompt in ((bpy.ops.amd.inbetween, "a person jumps"),
                       (bpy.ops.amd.edit_upper_body, "a person waves with both hands")):
        scene.amd.prompt = prompt
        assert op() == {"FINISHED"}
        out = capfd.readouterr().out
        assert "regenerated" in out, out
        # No warning: the after-write trunk check draws the generated trunk with the rig's
        # own spine proportions, so the "jumps" in-between's crouch (whose raw pelvis-to-head
        # lines were 18-22° apart on cc-101's short lower spine) lands within its 10°; and
        # no pop: at these 4 steps the "jumps" in-between's collars collapse, and the
        # chest's three-child fit snapped their line 94° (cc-101) and 111° (bandai) in a
        # frame until the chest kept its roll where its children come together (session 16).
        assert "Warning" not in out, out
        assert _nan_curves(addon, obj) == 0
        m = _measure(bpy, addon, obj, frames)
        assert m["finite"] and m["twist_steps"] == 0 and m["lean"] < 45, m


@pytest.mark.parametrize("family", ["cmu-31", "bandai"])
@pytest.mark.parametrize("plant", [True, False])
def test_an_inbetween_on_an_imported_take_stands_on_the_takes_floor(addon, extracted_sources,
                                                                    family, plant):
    """In-between "walks forward" over frames 60-100 of a take from Blender's BVH importer:
    the rig's feet stay at the height the take's own feet walk at. The canonical motion
    is placed onto the take by one whole-body scale, but CMU's legs are 13% longer against
    its trunk than the template's: with the hips there, the feet went 12-15 cm into the
    floor, Plant Feet on or off (``fit_take_placement`` puts the pelvis at the rig's leg
    height, and the legs reach the generated feet by the same map)."""
    import bpy
    obj = _import(bpy, extracted_sources, family)
    settings = _settings(bpy, obj)
    settings.prompt, settings.steps, settings.foot_cleanup = "a person walks forward", 10, plant
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    mapping, _, _ = addon.rig.bone_map_of(obj)
    feet = [mapping[j] for j in ("l_ankle", "l_foot", "r_ankle", "r_foot") if j in mapping]
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 60, 100
    frames = np.arange(66, 95)                  # inside the range, past the joins

    def lowest():
        return _played(bpy, obj, feet, frames)[0][..., 2].min(1)             # (F,)
    take = lowest()
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    edited = lowest()
    print(f"{family} plant {plant}: take's lowest foot {np.median(take) * 100:.1f} cm, "
          f"in-between's {np.median(edited) * 100:.1f} cm (min {edited.min() * 100:.1f})")
    # Measured: CMU 4.4 / 4.5 cm (Plant Feet on / off) against 4.5, Bandai 4.6 / 4.7
    # against 4.4 (before the planted feet stood on the take's ground, on_the_floor: 4.4 /
    # 3.6 and 5.1 / 4.9); the legs reach the generated feet mapped as the pelvis is
    # (TakePlacement.reach), not the feet of the body lifted whole (15 cm up on CMU).
    assert abs(np.median(edited) - np.median(take)) < 0.015
    assert edited.min() > take.min() - 0.02


def _walk_edit(bpy, addon, sources, family, first=60, last=100):
    """A take of ``family`` imported, its bones detected, "a person walks forward" at 10
    steps, the scene's preview range on ``first..last``: (object, settings, bone map)."""
    obj = _import(bpy, sources, family)
    settings = _settings(bpy, obj)
    settings.prompt, settings.steps = "a person walks forward", 10
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    mapping, _, _ = addon.rig.bone_map_of(obj)
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, first, last
    return obj, settings, mapping


@pytest.mark.parametrize("edited", ["LEGS", "l_leg"])
def test_a_walk_edited_into_a_crouching_take_stands_on_the_takes_floor(addon, extracted_sources,
                                                                       edited):
    """CMU 131_01 crouches around frames 400-440 (the pelvis down to 0.5 m). A Legs edit
    and a left-leg edit walking there fitted the take's per-joint foot differences over
    the crouch, where the placement's linear height map does not hold for the feet, and
    planted the toes below the take's floor (lowest foot 5th percentile -3.5 and -5.9 cm
    against the take's 2.7). The planted feet now stand on the take's ground
    (``TakePlacement.on_the_floor``)."""
    import bpy
    from runtime.motion.skeleton import HUMANML3D
    obj, settings, mapping = _walk_edit(bpy, addon, extracted_sources, "cmu-31", 400, 440)
    feet = [mapping[j] for j in ("l_ankle", "l_foot", "r_ankle", "r_foot") if j in mapping]
    take = _played(bpy, obj, feet, np.arange(300, 541))[0][..., 2].min(1)     # (F,)
    if edited == "LEGS":
        settings.edit_group = "LEGS"
    else:
        settings.edit_group = "CUSTOM"
        for name in ("l_hip", "l_knee", "l_ankle", "l_foot"):
            settings.edit_joints[HUMANML3D.index(name)] = True
    assert bpy.ops.amd.edit_joints() == {"FINISHED"}
    lowest = _played(bpy, obj, feet, np.arange(400, 441))[0][..., 2].min(1)
    floor = np.percentile(take, 5)
    print(f"{edited}: take's floor {floor * 100:.1f} cm, the edit's lowest foot 5th percentile "
          f"{np.percentile(lowest, 5) * 100:.1f} (median {np.median(lowest) * 100:.1f})")
    # Measured: Legs 2.6 (median 3.3), left leg 1.1 (2.9) against the take's 2.7.
    assert abs(np.percentile(lowest, 5) - floor) < 0.02
    assert np.median(lowest) > floor - 0.01


def _stance(bpy, obj, mapping, frames):
    """Per side, the foot's median pitch (degrees, ankle to toe joint) where its toe is
    within 2 cm of its lowest."""
    out = []
    for side in "lr":
        heads = _played(bpy, obj, [mapping[f"{side}_ankle"], mapping[f"{side}_foot"]], frames)[0]
        foot = heads[:, 1] - heads[:, 0]
        pitch = np.degrees(np.arctan2(-foot[:, 2], np.linalg.norm(foot[:, :2], axis=1)))
        down = heads[:, 1, 2] < heads[:, 1, 2].min() + 0.02
        out.append(float(np.median(pitch[down])))
    return np.array(out)


def test_generate_onto_a_cmu_take_stands_its_feet_as_the_take_does(addon, extracted_sources):
    """Generate onto CMU's BVH rig with its take: the stance is the take's (13° and 26°,
    ankle joint to toe joint), not the motions' 40° turned onto the rig (on tiptoe, the
    heels 6 cm up: 40.5° and 43.7° before). The new action remembers the take's stance,
    so Generate again stands the same way instead of re-measuring its own output."""
    import bpy
    obj = _import(bpy, extracted_sources, "cmu-31")
    settings = _settings(bpy, obj)
    settings.prompt, settings.steps, settings.seconds = "a person walks forward", 10, 4.0
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    mapping, _, _ = addon.rig.bone_map_of(obj)
    take = _stance(bpy, obj, mapping, np.arange(1, 241))
    bpy.context.scene.frame_set(1)                   # Generate starts at the current frame
    assert bpy.ops.amd.generate() == {"FINISHED"}
    first = obj.animation_data.action
    generated = _stance(bpy, obj, mapping, np.arange(1, 97))
    print(f"stance pitch: take {take.round(1)}, generated {generated.round(1)}")
    # Measured: take 12.8 / 25.5, generated 13.0 / 25.6.
    assert np.abs(generated - take).max() < 6
    made_here, remembered = addon.actions.remembered_stance(first)
    assert made_here and np.abs(np.degrees(remembered) - take).max() < 3
    assert bpy.ops.amd.generate() == {"FINISHED"}
    again = addon.actions.remembered_stance(obj.animation_data.action)
    assert obj.animation_data.action != first and again[0]
    np.testing.assert_array_equal(again[1], remembered)


def test_an_inbetween_on_a_cmu_take_stands_its_feet_as_the_take_does(addon, extracted_sources):
    """A generated stance pitches the foot 40° (ankle joint to toe joint, the motions'
    skeleton), CMU's BVH rig stands at 13° (left) and 26° (right) in this take: turned
    onto the generated directions, an in-between walked on tiptoe, 37° and 40° with the
    heels 3 cm above the take's (``foot_pitch_offsets``: the feet are pitched by what the
    take's stance differs from the motions')."""
    import bpy
    obj, settings, mapping = _walk_edit(bpy, addon, extracted_sources, "cmu-31")

    take = _stance(bpy, obj, mapping, np.arange(60, 101))
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    edited = _stance(bpy, obj, mapping, np.arange(66, 95))
    print(f"stance pitch: take {take.round(1)}, in-between {edited.round(1)}")
    # Measured: take 12.7 / 26.4, in-between 15.9 / 25.6 (38.5 / 37.4 unpitched).
    assert np.abs(edited - take).max() < 6


@pytest.mark.parametrize("family", ["cc-101", "bandai"])
def test_an_inbetweens_toes_turn_smoothly_on_their_feet(addon, extracted_sources, family):
    """A toe bone rides on its foot and bends up where the ball of the foot is grounded;
    how it stands against its foot changes by at most 30° a frame. Character Creator's
    rest pose lies down, so its toe bones' reference points them up and the bend, about
    the cross of a near-vertical bone with the vertical, rolled them 50-79° a frame (such
    a toe now only rides on its foot); Bandai's right toe, on a foot pointed 60-80° at a
    toe-off, bent about an axis that turned with the heading and flapped 70-87° a frame
    (the bend keeps the axis of the nearest steadier frame there)."""
    import bpy
    obj, settings, mapping = _walk_edit(bpy, addon, extracted_sources, family)
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    bones = [mapping[j] for j in ("l_ankle", "r_ankle", "l_foot", "r_foot")]
    mats = _played(bpy, obj, bones, np.arange(57, 104))[1]                   # (F, 4, 3, 3)
    on_foot = np.einsum("fkji,fkjl->fkil", mats[:, :2], mats[:, 2:])          # (F, 2, 3, 3)
    rel = np.einsum("fkji,fkjl->fkil", on_foot[:-1], on_foot[1:])
    turn = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)))
    print(f"{family}: the toes' largest turn on their feet a frame {turn.max():.0f}°")
    # Measured: cc-101 10°, Bandai 13° (67° and 71° before).
    assert turn.max() < 30


@pytest.mark.parametrize("edit", ["inbetween", "extend", "prepend"])
def test_edits_on_a_character_creator_take_join_without_a_hop(addon, extracted_sources, edit):
    """The 101-joint Character Creator take keeps a quarter turn on its unmapped
    RL_BoneRoot that its hips undo. With the default reference pose (Rest) the new keys
    held the pose the other way (the turn on the hips, RL_BoneRoot's location in other
    axes), and the joins, fading each channel on its own, swung the hips up to 22 cm up
    and 30 cm ahead and back (in-between: 15.9 cm steps against the take's 3.0). Edits now
    keep the unmapped bones as the take has them: the hips move through the joins at the
    take's own pace and height."""
    import bpy
    obj = _import(bpy, extracted_sources, "cc-101")
    settings = _settings(bpy, obj)
    settings.prompt, settings.steps, settings.extend_seconds = "a person walks forward", 10, 2.0
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    assert obj.amd.reference_pose == "REST"
    mapping, _, _ = addon.rig.bone_map_of(obj)
    take_action = obj.animation_data.action
    low, high = addon.actions.keyed_range(take_action)
    scene = bpy.context.scene
    if edit == "inbetween":
        scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 60, 100
        assert bpy.ops.amd.inbetween() == {"FINISHED"}
        frames, take_frames = np.arange(55, 106), np.arange(55, 106)
    elif edit == "extend":
        assert bpy.ops.amd.extend() == {"FINISHED"}
        frames, take_frames = np.arange(high - 5, high + 41), np.arange(high - 45, high + 1)
    else:
        assert bpy.ops.amd.extend(before=True) == {"FINISHED"}
        # The take starts at frame 1: the new action moved later into the scene.
        fps = scene.render.fps / scene.render.fps_base
        new_low = addon.actions.keyed_range(obj.animation_data.action)[0]
        offset = new_low - (low - int(round(settings.extend_seconds * fps)))
        assert offset > 0 and new_low == scene.frame_start
        frames, take_frames = np.arange(low - 40, low + 6) + offset, np.arange(low, low + 46)
    edited = _played(bpy, obj, [mapping["pelvis"]], frames)[0][:, 0]          # (F, 3)
    new_action = obj.animation_data.action
    addon.keyframes.assign_action(obj, take_action)
    take = _played(bpy, obj, [mapping["pelvis"]], take_frames)[0][:, 0]
    addon.keyframes.assign_action(obj, new_action)
    steps = np.linalg.norm(np.diff(edited, axis=0), axis=-1)
    take_steps = np.linalg.norm(np.diff(take, axis=0), axis=-1)
    print(f"{edit}: pelvis steps max {steps.max() * 100:.1f} cm (take {take_steps.max() * 100:.1f}),"
          f" height {edited[:, 2].min() * 100:.1f}..{edited[:, 2].max() * 100:.1f} cm "
          f"(take {take[:, 2].min() * 100:.1f}..{take[:, 2].max() * 100:.1f})")
    # Measured (10 steps, seed 3): in-between 5.2 cm steps, Extend 6.9, Prepend 6.4 (the
    # generated walk is faster than this take's 2.9 cm a frame), the hips at 96.7-105.2
    # cm against the take's 105.2 (the walk's longer strides on the take's flatter feet,
    # foot_pitch_offsets, bring them down up to 8.5 cm); before, 15.0 / 13.8 / 15.3 cm
    # steps and up to 127 cm.
    assert steps.max() < 2.5 * take_steps.max()
    assert edited[:, 2].max() < take[:, 2].max() + 0.05
    assert edited[:, 2].min() > take[:, 2].min() - 0.10


def test_an_inbetween_on_a_120_hz_take_imported_with_scale_fps(addon, extracted_sources):
    """CMU's BVH files are 120 Hz. Blender's importer keys one file frame per scene frame
    by default, so the take plays 5x slow (131_01's pelvis at 0.08 m/s median at 24 fps,
    0.44 with Scale FPS on) and an edit's new frames, read at the scene's rate, would run
    at five times the take's speed; the README says to tick Scale FPS. Its keys then sit
    at fractional frames (1 .. 199.6): an in-between on them finishes with no NaN, and the
    take plays as before outside the range and its joins."""
    import bpy
    key, rel, scale = FAMILIES["cmu-31"]
    assert bpy.ops.import_anim.bvh(filepath=str(extracted_sources[key] / rel),
                                   global_scale=scale, use_fps_scale=True) == {"FINISHED"}
    obj = bpy.context.object
    bpy.context.scene.amd.target = obj
    bpy.context.scene.frame_set(1)
    take = obj.animation_data.action
    keys = np.array([k.co[0] for fc in addon.keyframes.fcurves_for(take, obj)
                     for k in fc.keyframe_points])
    assert (keys % 1 > 0.01).any()                                  # fractional frames
    settings = _settings(bpy, obj)
    settings.prompt, settings.steps = "a person walks forward", 10
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    mapping, _, _ = addon.rig.bone_map_of(obj)
    names = [mapping[j] for j in ("pelvis", "l_ankle", "r_wrist")]
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 30, 60
    outside = np.r_[1:20, 75:190]
    before = _played(bpy, obj, names, outside)[0]
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert obj.animation_data.action is not take and _nan_curves(addon, obj) == 0
    after = _played(bpy, obj, names, outside)[0]
    assert np.abs(after - before).max() < 1e-5


def test_fbx_round_trip_keeps_the_keys(addon, tmp_path):
    """The add-on's animated armature through Blender's FBX exporter and importer: the
    keys survive (same frames, the bones where they were)."""
    import bpy
    from runtime.retarget.retarget import to_blender  # noqa: F401  (runtime importable: same process)
    bpy.ops.amd.create_armature()
    obj = bpy.context.scene.amd.target
    _settings(bpy, obj, seconds=2.0)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    frames = 1 + np.arange(len(last_result()[1].rotations))
    names = list(HUMANML3D.names)
    before, _ = _played(bpy, obj, names, frames)
    path = tmp_path / "amd.fbx"
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.export_scene.fbx(filepath=str(path), use_selection=True,
                                    object_types={"ARMATURE"}, add_leaf_bones=False,
                                    bake_anim=True, bake_anim_simplify_factor=0.0) == {"FINISHED"}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.import_scene.fbx(filepath=str(path)) == {"FINISHED"}
    imported = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    action = imported.animation_data.action
    keyed = {round(k.co[0]) for fc in addon.keyframes.fcurves_for(action, imported)
             for k in fc.keyframe_points}
    assert set(frames) <= keyed
    after, _ = _played(bpy, imported, names, frames)
    error = np.linalg.norm(after - before, axis=-1)
    print(f"FBX round trip: bone heads within {error.max() * 1000:.2f} mm")
    assert error.max() < 0.005


def test_locked_hips_put_the_root_motion_on_the_object(addon, capfd):
    """No bone can carry the path (the only candidate's location is locked): the armature
    object does, with location keys, and the report says so."""
    import bpy
    bpy.ops.amd.create_armature()
    obj = bpy.context.scene.amd.target
    obj.location = (1.0, 2.0, 0.0)
    obj.pose.bones["pelvis"].lock_location = (True, True, True)
    _settings(bpy, obj, seconds=2.0)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "root motion on the armature object" in out and "Warning" not in out, out
    _, retargeted = last_result()
    curves = {(fc.data_path, fc.array_index): fc
              for fc in addon.keyframes.fcurves_for(obj.animation_data.action, obj)}
    assert {("location", i) for i in range(3)} <= set(curves)
    frames = 1 + np.arange(len(retargeted.rotations))
    pelvis, _ = _played(bpy, obj, ["pelvis"], frames)
    np.testing.assert_allclose(pelvis[:, 0], retargeted.target[:, 0], atol=1e-4)
    assert np.abs(np.array([curves["location", 2].evaluate(f) for f in frames])).max() > 0


def test_edits_refuse_an_action_with_non_finite_keys(addon):
    """An action that already holds NaN (from an older version, a script) is refused in
    one line instead of a raw linalg error, and nothing changes."""
    import bpy
    bpy.ops.amd.create_armature()
    obj = bpy.context.scene.amd.target
    _settings(bpy, obj, seconds=3.0)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    action = obj.animation_data.action
    fc = next(fc for fc in addon.keyframes.fcurves_for(action, obj)
              if fc.data_path.endswith('"spine2"].rotation_quaternion'))
    for key in fc.keyframe_points:
        key.co[1] = float("nan")
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 20, 40
    actions = set(bpy.data.actions.keys())
    with pytest.raises(RuntimeError, match=r"non-finite values: spine[23] \(and the bones below\)"):
        bpy.ops.amd.inbetween()
    assert set(bpy.data.actions.keys()) == actions and obj.animation_data.action == action


def test_an_inbetween_from_a_kneel_turns_the_feet_smoothly(addon, extracted_sources, capfd):
    """CMU 131_01 kneels around scene frame 83 (Scale FPS), its toes tucked under the ankles:
    the in-between 80..110 starts from that pose, and each generated foot swings through
    vertical. CMU's rig stands its feet 27° flatter than the model, and pitched by the
    whole offset a vertical foot jumped from one side to the other: the left foot turned
    100-109° about its toe in one frame (QA, session 22), reported as plain success. The
    stance offset now fades out towards vertical (``retarget.stance_pitched``): no foot
    line turns more than 60° a frame (the take's own swings turn up to 26°, the new
    frames' swings 48°), and the report names no pop."""
    import bpy
    key, rel, scale = FAMILIES["cmu-31"]
    assert bpy.ops.import_anim.bvh(filepath=str(extracted_sources[key] / rel),
                                   global_scale=scale, use_fps_scale=True) == {"FINISHED"}
    obj = bpy.context.object
    settings = _settings(bpy, obj, seconds=6.0)
    settings.prompt, settings.seed = "a person walks forward", 0       # (QA's: the defaults
    settings.steps = type(settings).bl_rna.properties["steps"].default  # of a new scene)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    mapping, _, _ = addon.rig.bone_map_of(obj)
    names = [mapping[j] for j in ("pelvis", "l_ankle", "l_foot", "r_ankle", "r_foot")]
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 80, 110
    assert _played(bpy, obj, names, [83])[0][0, 0, 2] < 0.65          # the take kneels there
    capfd.readouterr()
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert "pops there" not in capfd.readouterr().out
    heads = _played(bpy, obj, names, np.arange(79, 112))[0]            # (F, 5, 3)
    for ankle, toe in ((1, 2), (3, 4)):
        foot = heads[:, toe] - heads[:, ankle]
        foot /= np.linalg.norm(foot, axis=-1, keepdims=True)
        turns = np.degrees(np.arccos(np.clip((foot[1:] * foot[:-1]).sum(-1), -1, 1)))
        assert turns.max() < 60, (ankle, turns.max())


def _bandai_walking(bpy, addon, sources, walk, frames: int):
    """A Bandai take imported, its bones detected and the first ``frames`` scene frames of
    the real ``walk`` written onto it as a new action: (object, its solve inputs)."""
    obj = _import(bpy, sources, "bandai")
    bpy.ops.amd.detect_bones()
    solve = addon.operators._solve_inputs(bpy.context, obj)
    joints = resample(walk, 20, _fps(bpy))[:frames]
    result = retarget(joints, solve.rest, solve.joint_bones, floor=0.0)
    addon.actions.write_new_action(bpy.context, solve, result, "AMD walk", 1)
    return obj, solve


def test_the_pop_check_names_a_bone_that_pops_on_the_frames_it_is_given(addon, extracted_sources,
                                                                       walk):
    """``operators.pops_checked``, which the edits run over their whole written range and
    the kept frame on either side (the landing check leaves the joins out): a foot keyed
    120° off on one frame is named with that frame or the next (it turns back there);
    where the frames given leave it out, the outcome is as given."""
    import bpy
    obj, solve = _bandai_walking(bpy, addon, extracted_sources, walk, 24)
    frames = np.arange(1, 25)
    assert addon.operators.pops_checked(bpy.context, solve, "done", frames, None) == "done"
    from mathutils import Quaternion
    foot = obj.pose.bones["Foot_L"]
    bpy.context.scene.frame_set(12)
    path = "rotation_quaternion" if foot.rotation_mode == "QUATERNION" else "rotation_euler"
    if path == "rotation_quaternion":
        foot.rotation_quaternion = foot.rotation_quaternion @ Quaternion((1, 0, 0), np.radians(120))
    else:
        foot.rotation_euler.x += np.radians(120)
    foot.keyframe_insert(path, frame=12)
    level, message = addon.operators.pops_checked(bpy.context, solve, "done", frames, None)
    assert level == {"WARNING"} and message.startswith("done; but bones that turn")
    # (it turns off at 12 and back at 13: the worst of the two is named)
    assert "l_ankle→l_foot" in message and ("at frame 12" in message or "at frame 13" in message)
    assert addon.operators.pops_checked(bpy.context, solve, "done", frames[:10], None) == "done"


def test_an_upper_body_edit_on_a_take_imported_at_blenders_default_scale_says_nothing_of_feet(
        addon, extracted_sources):
    """A CMU BVH imported as Blender's importer imports it (global scale 1: the rig stands
    24 units tall) and its upper body edited: the legs are kept bit for bit, yet the edit
    warned of "a foot 5.2 cm below the kept animation's lowest foot", from the take's own
    dip inside the range measured in units as if they were metres (QA, session 25). Feet
    the edit does not write are not its to check, and the checks measure in the
    character's metres (``retarget.world_units_per_metre``)."""
    import bpy
    key, rel, _ = FAMILIES["cmu-31"]
    assert bpy.ops.import_anim.bvh(filepath=str(extracted_sources[key] / rel)) == {"FINISHED"}
    obj = bpy.context.object
    assert obj.dimensions.z > 20                                    # not metres
    settings, scene = bpy.context.scene.amd, bpy.context.scene
    settings.target, settings.prompt, settings.seed = obj, "a person waves with both hands", 3
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 497, 537
    assert bpy.ops.amd.edit_upper_body() == {"FINISHED"}
    said = " ".join(line for _level, line in addon.jobs.last_notices)
    assert "below the kept animation" not in said, said


def test_edits_on_a_character_creator_take_aim_the_head_through_its_bent_second_neck_bone(
        addon, extracted_sources):
    """Character Creator's neck reaches its head through CC_Base_NeckTwist02, which the
    map leaves out and an edit holds as the take bends it: every In-between and Edit Upper
    Body of 007_03 warned "bones off the generated direction: neck 13°" (QA, session 25),
    a warning on every edit that teaches the user to ignore warnings. The neck now aims
    the head where the bent bone puts it (``retarget._held_offset``)."""
    import bpy
    obj = _import(bpy, extracted_sources, "cc-100")
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    settings, scene = bpy.context.scene.amd, bpy.context.scene
    settings.prompt, settings.seed, settings.range_source = "a person jumps", 0, "PREVIEW"
    take = obj.animation_data.action
    low, high = (int(f) for f in take.frame_range)
    middle = (low + high) // 2
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = middle, middle + 40
    for edit in (bpy.ops.amd.inbetween, bpy.ops.amd.edit_upper_body):
        obj.animation_data.action = take
        assert edit() == {"FINISHED"}
        said = " ".join(line for _level, line in addon.jobs.last_notices)
        assert "off the generated direction" not in said, said


def test_the_edit_check_names_a_foot_that_goes_below_the_kept_animations_floor(
        addon, extracted_sources, walk):
    """``operators.pops_checked(kept_floor=...)``: an edit's floor is its take's, and its joins
    blend bone rotations, which swung a built-in walk's foot 10 cm through it at an
    in-between's end (session 23, reported as success). The body keyed 10 cm down on one
    written frame is named with that frame; the frames as written are not."""
    import bpy
    obj, solve = _bandai_walking(bpy, addon, extracted_sources, walk, 30)
    frames, kept = np.arange(15, 26), np.concatenate([np.arange(1, 15), np.arange(26, 31)])
    feet = [j for j in (7, 8, 10, 11) if j in solve.joint_bones]
    floor = float(addon.rig.landed_joints(bpy.context, obj, solve.rest, solve.joint_bones,
                                          kept)[:, feet, 2].min())
    check = addon.operators.pops_checked
    assert check(bpy.context, solve, "done", frames, None, kept_floor=floor) == "done"
    hips = obj.pose.bones[solve.rest.names[solve.joint_bones[0]]]
    bpy.context.scene.frame_set(20)
    world = obj.matrix_world @ hips.matrix
    world.translation.z -= 0.10
    hips.matrix = obj.matrix_world.inverted() @ world
    hips.keyframe_insert("location", frame=20)
    level, message = check(bpy.context, solve, "done", frames, None, kept_floor=floor)
    assert level == {"WARNING"}
    assert "below the kept animation's lowest foot (frame 20)" in message, message
    depth = float(message.split("a foot goes ")[1].split(" cm")[0])
    assert 7.0 < depth < 12.0, message
    assert check(bpy.context, solve, "done", frames, None) == "done"     # no kept frames
