"""Edit Joints (any body part on a range), Extend and Prepend, on the shared worker.

Both run like In-between (``operators._GenerationOperator``: a worker thread, progress,
Cancel, one undo step) and work on a copy of the action: every key of the joints they keep
and every key outside what they write stays bit for bit.

Extend continues the action after its last key (Prepend: before its first) by
``Extend By`` seconds: the model sees the last (first) two seconds of the animation as
kept frames and generates the rest of its window, and the new keys join the kept ones like
the in-between's borders (offset blending from the kept keys' own continuation).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

import bpy

from . import actions, keyframes, rig
from . import operators as ops
from ..runtime.motion.skeleton import FPS, PELVIS


def edited_joints(settings) -> tuple[int, ...]:
    """The joint indices the panel's Joints setting names (a preset, or the ticked ones)."""
    from ..runtime.model.joint_groups import joints_of
    if settings.edit_group == "CUSTOM":
        picked = tuple(j for j in range(22) if settings.edit_joints[j])
        if not picked:
            raise ops.UserError("Tick at least one joint to edit (Joints: Custom)")
        return picked
    return joints_of([settings.edit_group.lower()])


class AMD_OT_edit_joints(ops._GenerationOperator, bpy.types.Operator):
    """Regenerate the chosen joints on the selected frame range from the prompt; every
    other joint keeps its keys exactly, the root path too unless the legs are edited (the
    result is a copy of the action)"""
    bl_idname = "amd.edit_joints"
    bl_label = "Edit Joints"

    def plan(self, context) -> ops.Plan:
        from ..runtime.model.joint_groups import PRESETS
        settings = context.scene.amd
        joints = edited_joints(settings)
        group = settings.edit_group.lower()
        label = PRESETS[group][0] if group in PRESETS else "Joints"
        return ops._edit_plan(context, label, upper_body=False, joints=joints)


# --------------------------------------------------------------------------- extend
def _extend_plan(context, before: bool, move_into_range: bool = True) -> ops.Plan:
    from ..runtime.model.extend import MIN_CONTEXT
    label = "Prepend" if before else "Extend"
    request = ops._request(context)
    settings = context.scene.amd
    target = ops._target(context)
    solve = ops._solve_inputs(context, target, for_edit=True)
    ops.require_rigify_fk(solve, target)
    model = ops._model_paths(context)
    action = target.animation_data.action if target.animation_data else None
    if action is None:
        raise ops.UserError(f"{target.name!r} has no action to {label.lower()}; Generate one "
                            "first")
    low, high = actions.keyed_range(action)
    fps = solve.fps
    if (high - low) * FPS / fps < MIN_CONTEXT + 1:
        raise ops.UserError(f"The action of {target.name!r} is too short to continue: key a "
                            "few frames first")
    new = max(1, int(round(settings.extend_seconds * fps)))                 # scene frames
    first, last = (low - new, low - 1) if before else (high + 1, high + new)
    read, guides, held = ops._read_window(context, solve, first, last, low, high,
                                          ops.model_window(model))
    window, features, original = read.frames, read.features, read.joints
    kept = len(features)
    if before:    # model frame N is scene frame `low`
        generated = math.ceil(new * FPS / fps)
        origin = low - generated * fps / FPS
    else:         # model frame 0 is the window's first scene frame
        generated = max(1, math.ceil((last - window[0]) * FPS / fps) + 1 - kept)
        origin = float(window[0])
    request = replace(request, seconds=generated / FPS)
    frames = np.arange(first, last + 1, dtype=np.float64)
    times = (frames - origin) * FPS / fps                         # model frames
    mapped = sorted(solve.joint_bones)
    written = {solve.joint_bones[j] for j in mapped}
    from ..runtime.retarget.retarget import root_carrier
    carrier = root_carrier(solve.rest, solve.joint_bones[PELVIS])
    written = sorted(written | ({carrier} if carrier >= 0 else set()))
    names = [solve.rest.names[b] for b in written]
    border = [low, low + 1] if before else [high, high - 1]
    near_far = rig.evaluated_basis(context, target, names, border)
    eulers = rig.evaluated_eulers(context, target, names, border[0])
    remembered = actions.remembered_stance(action)
    # The new frames keep the border frame's twist and unmapped relations.
    hold, held = ({b: np.repeat(g[:1] if before else g[-1:], len(frames), axis=0)
                   for b, g in source.items()} for source in (guides, held))

    def work(job):
        from ..runtime.motion.foot_cleanup import motion_contacts
        from ..runtime.retarget.retarget import fit_take_placement, interpolate_at, retarget
        decided = ops._decided(job, request, model)
        pipeline = ops._loader(job, model.checkpoint, model.database, None)()
        result = pipeline.extend(features, decided, before=before, on_step=job.step)
        keep = slice(generated, generated + kept) if before else slice(0, kept)
        new_frames = slice(0, generated) if before else slice(kept, None)
        contacts = motion_contacts(read.features)
        placement = fit_take_placement(result.joints[keep], original, contacts)
        # The new frames only are retargeted; their planted feet sit at the same times.
        planted = ops.feet_to_reach(result, times)
        reach, _ = placement.on_the_floor(interpolate_at(placement.reach(result.joints), times),
                                          planted)
        return result, retarget(interpolate_at(placement(result.joints), times), solve.rest,
                                solve.joint_bones, in_rig_space=True, guides=hold,
                                held=held, fps=fps, planted=planted, reach=reach,
                                kept_floor=read.kept_floor,
                                foot_pitch=ops.foot_pitch(
                                    ops.edit_stance(remembered, original, contacts), result,
                                    new_frames))

    def apply(context, output):
        from ..runtime.retarget.range_edit import join_one_side
        result, retargeted = output
        target = solve.resolve(context)
        previous = actions.current_action(target)
        copy = previous[0].copy()
        actions.name_edited_copy(copy, previous[0], label)
        try:
            keyframes.assign_action(target, copy, slot=actions.same_slot(copy, previous[1]))
            quats, locs = actions.channel_values(context, solve, retargeted, written, frames)
            quats, locs = join_one_side(quats, locs, near_far[0], near_far[1],
                                        int(round(ops.JOIN_SECONDS * fps)), at_end=before)
            keyframes.write_channels(copy, target, rig.channels_for(
                target, solve.rest, written, frames, quats, locs, retargeted.moved,
                previous_eulers=eulers))
        except ValueError as error:   # non-finite values: nothing is written
            actions.put_back(target, previous, copy, {})
            raise ops.UserError(f"{label} cannot retarget onto {target.name!r}: {error}") from None
        except BaseException:
            actions.put_back(target, previous, copy, {})
            raise
        actions.keep_previous(previous[0])
        ops._remember_scripts(context, result, request, len(frames) / fps)
        scene = context.scene
        offset = later_into_the_scene(first, scene.frame_start) if move_into_range else 0
        if offset:
            keyframes.shift_keys(copy, target, offset)
        start, end = first + offset, last + offset
        # A moved take's last key moves with it, and stays in the scene if it was; the
        # scene grows to play it all, and says so (as Generate does).
        grown = ops.scene_grown(scene, start, max(end, high + offset if offset else end))
        message = (f"{label}: frames {start}..{end} of {target.name!r} generated into action "
                   f"{copy.name!r} ({len(written)} bones; the original action is kept)"
                   + grown)
        if offset:
            message += (f"; the new action starts {offset} frames later than the original, "
                        f"at frame {start}, because no scene can start before frame 0")
        span = int(round(ops.JOIN_SECONDS * fps))
        core = np.arange(len(frames) - span) if before else np.arange(span, len(frames))
        if len(core):
            checked = replace(retargeted, target=retargeted.target[core],
                              legs_solved=None if retargeted.legs_solved is None
                              else retargeted.legs_solved[core])
            message = ops._checked(context, solve, checked, frames[core] + offset, message,
                                   floor=False, path=True, joints=mapped, pops=False)
        # Pops over every new frame and the take's frame it joins, its feet against the
        # floor of the kept frames it continues (as the edits check).
        joined = np.append(frames, frames[-1] + 1) if before else np.insert(frames, 0, frames[0] - 1)
        message = ops.pops_checked(context, solve, message, joined + offset, mapped,
                                   kept_floor=read.kept_floor)
        actions.keep_in_file(copy)                # last: a step that raised leaves it unkept
        return _before_the_scene(message, start)
    return ops.Plan(label, work, apply)


def later_into_the_scene(first: int, scene_start: int) -> int:
    """Frames to move a new action later so that its first frame ``first`` plays: 0 when it
    is at or after frame 0, else up to the scene's start (frame 1 in a new file), so a
    Prepend before a take at frame 1 starts where the scene does."""
    return 0 if first >= 0 else max(scene_start, 0) - first


def _before_the_scene(outcome, first: int):
    """``outcome`` (a message, or (level, message) from ``_checked``), as a warning where
    the new frames start before frame 0: a scene cannot start earlier, so Blender never
    plays them (a Prepend on a take that starts at frame 1 wrote -47..0 and said so as
    plain success)."""
    if first >= 0:
        return outcome
    return ops.with_problems(outcome, [
        f"frames {first}..-1 lie before frame 0, where no scene can start, so they never "
        "play: move the action later (Dope Sheet: select all keys, G)"])


class AMD_OT_extend(ops._GenerationOperator, bpy.types.Operator):
    """Continue the target's action after its last key (or before its first) for Extend By
    seconds from the prompt; every existing key is kept (the result is a copy)"""
    bl_idname = "amd.extend"
    bl_label = "Extend"

    before: bpy.props.BoolProperty(
        name="Prepend", description="Generate before the first key instead of after the last",
        default=False)
    move_into_range: bpy.props.BoolProperty(
        name="Move Into the Scene",
        description="When prepended frames would lie before frame 0, where no scene can "
                    "start and Blender never plays them, move the new action later so that "
                    "it starts at the scene's start (the original action is kept as it was)",
        default=True)

    @classmethod
    def description(cls, _context, properties) -> str:
        if properties.before:
            return ("Generate motion before the first key of the target's action for Extend "
                    "By seconds, leading into it; every existing key is kept")
        return ("Continue the target's action after its last key for Extend By seconds; "
                "every existing key is kept")

    def plan(self, context) -> ops.Plan:
        return _extend_plan(context, self.before, self.move_into_range)


classes = (AMD_OT_edit_joints, AMD_OT_extend)
register, unregister = bpy.utils.register_classes_factory(classes)
