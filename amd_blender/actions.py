"""Actions on the target armature: the one it has, a new one written from a retarget, and
putting things back when writing fails, so a failed apply leaves the scene as it was."""
from __future__ import annotations

import json
import re
from contextlib import contextmanager

import numpy as np

import bpy

from . import keyframes, rig

# An action made here -> the stance (``stance_pitch``, JSON: radians, or null) of the take it
# was made for, so the next generation or edit on it stands the feet as that take did
# instead of re-measuring its own output (the rig's legs shift the pitch a degree or two,
# and so did every generation after the last).
STANCE = "amd_stance"


def remember_stance(action, stance) -> None:
    action[STANCE] = json.dumps(None if stance is None else [float(x) for x in stance])


def remembered_stance(action):
    """(whether ``action`` was made here with a stance remembered, that stance or None)."""
    if action is None or STANCE not in action:
        return False, None
    stance = json.loads(action[STANCE])
    return True, None if stance is None else np.asarray(stance, np.float64)


# An edited copy -> JSON [the name of the action the chain of edits started from, the name
# the edit gave the copy]: a second edit names its copy from that start, not from the
# first edit's name ("Walk In-between Upper Body Extend Prepend" after four edits).
EDITED = "amd_edited"
# Bytes an ID name holds: 63 before Blender 5.0, 255 since.
_NAME_BYTES = 255 if bpy.app.version >= (5, 0, 0) else 63
# The ".001" Blender appends to a name that is taken.
_BLENDER_SUFFIX = re.compile(r"\.\d{3,}$")


def name_edited_copy(copy, source, label: str) -> None:
    """Name ``copy`` (an edit of ``source``) "<start> <label>": <start> is the action the
    edits began from, unless the animator renamed ``source`` since, whose name then counts
    as the start, without a ".001" Blender gave it because the name was taken (a second
    Generate's edit was "AMD a person walks forward.001 In-between"). Blender adds ".001"
    where the name is taken; <start> is shortened so that the label and that suffix still
    fit Blender's name length."""
    start = source.name
    if (unsuffixed := _BLENDER_SUFFIX.sub("", start)) != start and unsuffixed in bpy.data.actions:
        start = unsuffixed            # Blender's ".001": the name was taken (an animator's
                                      # own "Take.120" with no "Take" beside it stays)
    try:
        first, given = json.loads(source[EDITED]) if EDITED in source else (None, None)
    except (TypeError, ValueError):        # not ours to read: the name as it stands
        first, given = None, None
    if first is not None and source.name == given:
        start = str(first)
    room = max(0, _NAME_BYTES - len(f" {label}.001".encode()))
    start = start.encode()[:room].decode("utf-8", "ignore").rstrip()
    copy.name = f"{start} {label}"
    copy[EDITED] = json.dumps([start, copy.name])


def current_action(target):
    """(action, slot): slot is None before Blender 4.4's layered actions."""
    data = target.animation_data
    if data is None or data.action is None:
        return None, None
    return data.action, getattr(data, "action_slot", None) if keyframes.LAYERED else None


def same_slot(copy, slot):
    """The copied action's counterpart of ``slot`` (a copy gets its own slots)."""
    if slot is None:
        return None
    return next((s for s in copy.slots if s.identifier == slot.identifier), None)


def keyed_range(action) -> tuple[int, int]:
    """First and last keyed frame (``frame_range`` is the manual range when one is set)."""
    frames = getattr(action, "curve_frame_range", None) or action.frame_range
    return int(round(frames[0])), int(round(frames[1]))


def keep_previous(action) -> None:
    """An action the user had on the target stays in the file after we replace it."""
    if action is not None and not action.use_fake_user and action.users <= 1:
        action.use_fake_user = True


def keep_in_file(action) -> None:
    """An action Generate or an edit wrote (once written: ``put_back`` removes a failed one
    by its users) stays in the file until the animator deletes it. Without a fake user, a
    try the animator switched away from to retry from the original had no users left and
    Blender dropped it on save (QA, session 26), while the action it had replaced was
    kept."""
    action.use_fake_user = True


def put_back(target, previous, action, switches) -> None:
    """Undo a failed apply: the previous (action, slot) back, Rigify switches back, ours gone."""
    previous_action, previous_slot = previous
    if previous_action is not None:
        keyframes.assign_action(target, previous_action, slot=previous_slot)
    elif target.animation_data is not None:
        target.animation_data.action = None
    for name, value in switches.items():
        target.pose.bones[name]["IK_FK"] = value
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


@contextmanager
def put_back_on_error(target, previous, action, switches=None, location=None):
    """Inside: writing ``action`` onto ``target``. Any exception puts back what was there
    (``put_back``, and the object's ``location`` when given) before it propagates."""
    try:
        yield
    except BaseException:
        put_back(target, previous, action, switches or {})
        if location is not None:
            target.location = location
        raise


def channel_values(context, solve, retargeted, bones: list[int], frames):
    """(quats, locs) of ``bones`` per frame: the retarget's own, or Blender's solve of them
    for rigs driven through constraints (``solve.evaluate``)."""
    if solve.evaluate:
        return rig.evaluated_channels(context, solve.target, solve.rest, retargeted, bones,
                                      frames)
    return retargeted.rotations[:, bones], retargeted.locations[:, bones]


def write_new_action(context, solve, retargeted, name: str, start: int, stance=None):
    """A new action with the retargeted keys, starting at frame ``start``. Rigs solved by
    the maths get a key on every bone (unmapped ones hold the reference pose), so no pose an
    older action left on a bone lingers; constraint rigs get keys on the solved bones only.
    ``stance``: the take's stance it was made for (``remember_stance``). A ValueError
    (non-finite values) writes nothing and names the target."""
    from ..runtime.retarget.retarget import OBJECT
    target = solve.target
    previous = current_action(target)
    switches = rig.rigify_switches(target) if solve.kind == "Rigify rig" else {}
    moved = tuple(b for b in retargeted.moved if b != OBJECT)
    if solve.evaluate:
        bones = sorted(set(solve.joint_bones.values()) | set(moved))
        located = moved
    else:
        bones = list(range(len(solve.rest.names)))
        located = tuple(b for b in bones if not solve.rest.connected[b])
    location = tuple(target.location)
    action = keyframes.new_action(target, name)
    try:
        with put_back_on_error(target, previous, action, switches, location):
            if switches:
                rig.prepare_rigify(target)
            frames = start + np.arange(len(retargeted.rotations), dtype=np.float64)
            quats, locs = channel_values(context, solve, retargeted, bones, frames)
            channels = rig.channels_for(target, solve.rest, bones, frames, quats, locs, located)
            if retargeted.object_offsets is not None:
                channels += rig.object_channels(frames,
                                                np.asarray(location) + retargeted.object_offsets)
            keyframes.write_channels(action, target, channels)
    except ValueError as error:
        raise ValueError(f"Cannot retarget onto {target.name!r}: {error}") from None
    remember_stance(action, stance)
    keep_previous(previous[0])
    return action
