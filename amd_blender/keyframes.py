"""Pose-bone animation channels written and read in bulk, on Blender 4.2 to 5.0.

Blender 4.4 made actions layered: an action holds slots, and each slot's F-curves live in a
channelbag on a keyframe strip of a layer; 5.0 removed the legacy ``Action.fcurves``. On 4.2
(and 4.3, where layered actions were experimental) the F-curves hang off the action itself.
The layout is chosen by feature, once, at import.

Keys go in through ``foreach_set`` on whole arrays, never one ``keyframe_insert`` per key:
a generated clip is thousands of keys, and ``benchmarks/keyframes.py`` measures the gap.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import bpy
import numpy as np

# Layered actions as 4.4 shipped them: 4.3's experimental strips had ``channels(handle)``
# instead of ``channelbag(slot, ensure=...)``, and 4.2 has no ``ActionKeyframeStrip``.
_STRIP = getattr(bpy.types, "ActionKeyframeStrip", None)
LAYERED = _STRIP is not None and "channelbag" in _STRIP.bl_rna.functions

# New keys are Blender's own default: BEZIER with AUTO_CLAMPED handles (what a keyframe
# inserted by hand gets). The curve still passes through every sample, so at the keyed
# frames it is as exact as LINEAR, but between samples (a 20 fps clip on a 24 or 30 fps
# scene, motion blur, retimed playback) it moves smoothly instead of kinking at every key,
# clamped handles do not overshoot at turning points, and an animator who thins the keys
# out gets smooth curves back rather than straight segments. LINEAR stays one argument away.
DEFAULT_INTERPOLATION = "BEZIER"
NEW_HANDLE_TYPE = "AUTO_CLAMPED"


def _enum_values(prop: str) -> dict[str, int]:
    """Identifier -> the integer ``foreach_get``/``foreach_set`` use for a Keyframe enum."""
    items = bpy.types.Keyframe.bl_rna.properties[prop].enum_items
    return {item.identifier: item.value for item in items}


_INTERPOLATION = _enum_values("interpolation")
_HANDLE_TYPE = _enum_values("handle_left_type")

# Everything a keyframe stores, as (property, components, dtype): a kept key is rewritten
# from these arrays, so it comes back with the same bits.
_KEY_FIELDS = (
    ("co", 2, np.float32), ("handle_left", 2, np.float32), ("handle_right", 2, np.float32),
    ("interpolation", 1, np.int32), ("handle_left_type", 1, np.int32),
    ("handle_right_type", 1, np.int32), ("type", 1, np.int32), ("easing", 1, np.int32),
    ("back", 1, np.float32), ("amplitude", 1, np.float32), ("period", 1, np.float32),
    ("select_control_point", 1, bool), ("select_left_handle", 1, bool),
    ("select_right_handle", 1, bool),
)

# What a key inserted by ``keyframe_insert`` carries besides its co and interpolation.
# ``keyframe_points.add`` leaves back, amplitude and period at 0, which would make a later
# switch to BACK or ELASTIC interpolation flat; these are Blender's own insert defaults.
_NEW_KEY = {
    "handle_left_type": _HANDLE_TYPE[NEW_HANDLE_TYPE],
    "handle_right_type": _HANDLE_TYPE[NEW_HANDLE_TYPE],
    "type": _enum_values("type")["KEYFRAME"], "easing": _enum_values("easing")["AUTO"],
    "back": 1.70158, "amplitude": 0.8, "period": 4.1,
    "select_control_point": True, "select_left_handle": True, "select_right_handle": True,
}
# What ``keyframe_points.add`` gives a key, whatever the user preferences say (Blender's
# ED_keyframes_add: "ignoring user-preference gives predictable results for API"). Fields
# a new key already has this way are not written again; tests check the result.
_ADDED = {
    "interpolation": _INTERPOLATION["BEZIER"],
    "handle_left_type": _HANDLE_TYPE["AUTO_CLAMPED"],
    "handle_right_type": _HANDLE_TYPE["AUTO_CLAMPED"],
    "type": _NEW_KEY["type"], "easing": _NEW_KEY["easing"],
    "back": 0.0, "amplitude": 0.0, "period": 0.0,
    "select_control_point": True, "select_left_handle": True, "select_right_handle": True,
}


@dataclass(frozen=True, eq=False)
class Channel:
    """One animated property component: ``frames (N,)`` and ``values (N,)``.

    ``group`` is the F-curve group, the bone's name for pose-bone channels, as Blender's own
    keying does."""
    data_path: str
    index: int
    group: str
    frames: np.ndarray  # (N,)
    values: np.ndarray  # (N,)

    def __post_init__(self) -> None:
        frames, values = np.asarray(self.frames), np.asarray(self.values)
        if frames.ndim != 1 or frames.shape != values.shape or frames.size == 0:
            raise ValueError(f"{self.data_path}[{self.index}]: frames {frames.shape} and "
                             f"values {values.shape} must be the same non-empty (N,)")


def pose_bone_path(bone_name: str, prop: str) -> str:
    """``pose.bones["name"].prop``, with quotes and backslashes in the name escaped."""
    return f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{prop}'


def bone_channels(bone_name: str, prop: str, frames, values) -> list[Channel]:
    """The channels of one pose-bone property: ``values (N, C)`` gives C channels."""
    values = np.asarray(values)  # (N, C)
    path = pose_bone_path(bone_name, prop)
    return [Channel(path, i, bone_name, np.asarray(frames), values[:, i])
            for i in range(values.shape[1])]


def new_action(obj: bpy.types.Object, name: str) -> bpy.types.Action:
    """A new action (Blender suffixes ``name`` if it is taken), assigned to ``obj``.

    Never reuses an existing action, so whatever was there before stays intact and can be
    put back with ``assign_action``. Until then it may have no users left, and Blender drops
    such actions when the file is saved: a caller that keeps the new action decides whether
    the old one gets a fake user."""
    action = bpy.data.actions.new(name)
    assign_action(obj, action)  # a fresh action has no slot: the object gets its own
    return action


def assign_action(obj: bpy.types.Object, action: bpy.types.Action | None, *,
                  slot: bpy.types.ActionSlot | None = None) -> None:
    """Make ``action`` the object's action (None clears it).

    On layered actions the object also needs a slot: ``slot`` when given (to put back
    exactly what was there), else the one Blender picked on assignment, else the object's
    own slot, else a new one."""
    anim = obj.animation_data or obj.animation_data_create()
    anim.action = action
    if action is None or not LAYERED:
        return
    if slot is None and anim.action_slot is None:
        slot = _object_slot(action, obj, create=True)
    if slot is not None:
        anim.action_slot = slot


def _object_slot(action, obj, *, create: bool):
    """The slot ``obj`` is animated by in ``action``: its assigned one, else the slot named
    after it; a new one when asked. Never another object's slot, whose keys it would take."""
    anim = obj.animation_data
    if anim is not None and anim.action == action and anim.action_slot is not None:
        return anim.action_slot
    identifier = "OB" + obj.name
    for slot in action.slots:
        if slot.identifier == identifier:
            return slot
    return action.slots.new(id_type="OBJECT", name=obj.name) if create else None


def _ensure_channelbag(action, slot):
    # bpy_extras' action_ensure_channelbag_for_slot does this, but only from 5.0 on.
    layer = action.layers[0] if action.layers else action.layers.new("Layer")
    strip = layer.strips[0] if layer.strips else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def _channelbag(action, obj, *, create: bool):
    from bpy_extras.anim_utils import action_get_channelbag_for_slot
    slot = _object_slot(action, obj, create=create)
    if slot is None:
        return None
    channelbag = action_get_channelbag_for_slot(action, slot)
    if channelbag is None and create:
        channelbag = _ensure_channelbag(action, slot)
    return channelbag


def fcurves_for(action: bpy.types.Action, obj: bpy.types.Object, create: bool = False):
    """The F-curve collection that animates ``obj`` in ``action``: its slot's channelbag
    on layered actions, ``action.fcurves`` on legacy ones; None if absent and not ``create``."""
    if not LAYERED:
        return action.fcurves
    channelbag = _channelbag(action, obj, create=create)
    return None if channelbag is None else channelbag.fcurves


def _read_keys(points) -> dict[str, np.ndarray]:
    n = len(points)
    keys = {}
    for name, width, dtype in _KEY_FIELDS:
        array = np.empty(n * width, dtype)
        points.foreach_get(name, array)
        keys[name] = array.reshape(n, width) if width > 1 else array
    return keys


def _write_span(fcurve, frames: np.ndarray, values: np.ndarray, interpolation: int) -> None:
    """Replace the keys in [frames[0], frames[-1]] with (frames, values); keep the rest.

    Kept keys are written back from what was read, so they keep their bits; new keys get
    what ``keyframe_insert`` would give them. A span after the last key (always so on a new
    curve) is appended, writing only the fields ``add`` does not already set. Otherwise the
    curve is rebuilt whole, in frame order: update() sorts with a bubble sort, which would
    crawl if new keys were left at the end to be moved into place."""
    points = fcurve.keyframe_points
    old = _read_keys(points)
    x = old["co"][:, 0]  # (K,)
    keep = (x < frames[0]) | (x > frames[-1])  # (K,)
    n_keep, n_new = int(keep.sum()), len(frames)
    co = np.stack([frames, values], axis=1)  # (N, 2)
    # The handles are placeholders: update() below computes the auto handles.
    new = {**_NEW_KEY, "interpolation": interpolation, "co": co, "handle_left": co,
           "handle_right": co}

    if not (x >= frames[0]).any():  # nothing at or after the span: append
        kept_at = np.arange(n_keep)
        points.add(n_new)
        fields = ["co"] + [name for name, value in _ADDED.items() if new[name] != value]
        for name in fields:
            added = np.full((n_new,) + old[name].shape[1:], new[name], old[name].dtype)
            points.foreach_set(name, np.concatenate([old[name], added]).ravel())
    else:
        total = n_keep + n_new
        order = np.argsort(np.r_[x[keep], frames], kind="stable")  # (total,) in [kept, new]
        rank = np.empty(total, np.intp)
        rank[order] = np.arange(total)
        kept_at, new_at = rank[:n_keep], rank[n_keep:]
        points.clear()
        points.add(total)
        for name, width, dtype in _KEY_FIELDS:
            array = np.empty((total, width) if width > 1 else total, dtype)
            array[kept_at] = old[name][keep]
            array[new_at] = new[name]
            points.foreach_set(name, array.ravel())
    # update() computes the new keys' auto handles; it also recomputes the auto handles of
    # the kept keys beside the span, which are put back so that kept keys stay bit-exact.
    fcurve.update()
    if n_keep:
        total = n_keep + n_new
        for name in ("handle_left", "handle_right"):
            handles = np.empty(total * 2, np.float32)
            points.foreach_get(name, handles)
            handles = handles.reshape(total, 2)  # (total, 2)
            handles[kept_at] = old[name][keep]
            points.foreach_set(name, handles.ravel())


def shift_keys(action: bpy.types.Action, obj: bpy.types.Object, offset: float) -> None:
    """Move every key of ``obj``'s F-curves in ``action`` ``offset`` frames later, handles
    with them (as Dope Sheet's G over all keys does), and a manual frame range too."""
    fcurves = fcurves_for(action, obj)
    for fcurve in fcurves or ():
        points = fcurve.keyframe_points
        for name in ("co", "handle_left", "handle_right"):
            values = np.empty(len(points) * 2, np.float32)
            points.foreach_get(name, values)
            values[0::2] += offset                           # x is the frame, y the value
            points.foreach_set(name, values)
        # No update(): it would recompute the auto handles beside an edit's new keys,
        # which write_channels put back as they were; a shift leaves every handle right.
    if action.use_frame_range:
        action.frame_end += offset          # end first: the start may not pass the end
        action.frame_start += offset


def write_channels(action: bpy.types.Action, obj: bpy.types.Object,
                   channels: Iterable[Channel], *,
                   interpolation: str = DEFAULT_INTERPOLATION) -> None:
    """Write each channel into ``action`` for ``obj``, creating F-curves (grouped by
    ``channel.group``) as needed.

    Within each channel's frame span [min, max] the old keys are replaced by the new ones;
    every key outside it keeps its co, handles, interpolation and the rest bit-exact, but
    for one less than 0.01 frame from the span's end keys: Blender's curve update merges
    keys that close into the new one (a 120-Hz take imported with Scale FPS keys 79.9997
    beside a range from 80)."""
    code = _INTERPOLATION[interpolation]
    if LAYERED:
        channelbag = _channelbag(action, obj, create=True)
        fcurves, groups = channelbag.fcurves, channelbag.groups
    else:
        fcurves, groups = action.fcurves, None
    for channel in channels:
        frames = np.asarray(channel.frames, np.float32)  # (N,)
        values = np.asarray(channel.values, np.float32)  # (N,)
        order = np.argsort(frames, kind="stable")
        frames, values = frames[order], values[order]
        if np.any(np.diff(frames) == 0):
            raise ValueError(f"{channel.data_path}[{channel.index}]: duplicate frames")
        fcurve = fcurves.find(channel.data_path, index=channel.index)
        if fcurve is None and not LAYERED:
            fcurve = fcurves.new(channel.data_path, index=channel.index,
                                 action_group=channel.group)
        elif fcurve is None:
            # 5.0's fcurves.new takes group_name, 4.4's does not; groups.new works on both.
            fcurve = fcurves.new(channel.data_path, index=channel.index)
            if channel.group:
                fcurve.group = groups.get(channel.group) or groups.new(channel.group)
        _write_span(fcurve, frames, values, code)


def held_around(action: bpy.types.Action, obj: bpy.types.Object, channels: Iterable[Channel],
                first: int, last: int) -> tuple[list[Channel], list[tuple[int, int]]]:
    """``channels`` (new keys on frames ``first..last``) with keys added on the whole frames
    between the range and each curve's nearest old key on either side, at the values the
    curve has there now, so those frames play as before; and the spans so keyed.

    Blender interpolates between a kept key and the range's first new key: on pose-to-pose
    blocking (keys at 40 and 100, an in-between of 50..80) frames 41-49 and 81-99 took the
    new motion's ends, bone heads moving up to 10 cm outside the range asked for (QA,
    session 25). A side with no old key (a hips location keyed once at frame 1), or a
    channel with no curve yet, holds the value it has now at ``first - 1`` / ``last + 1``
    (constant extrapolation then carries it on). The curve is read without its F-modifiers,
    which go on applying on top of the keys."""
    out, spans = [], set()
    for channel in channels:
        fcurve = _fcurve(action, obj, channel.data_path, channel.index)
        before, after = _held_frames(fcurve, first, last)
        if fcurve is not None:
            held_before, held_after = _keyed_values(fcurve, before), _keyed_values(fcurve, after)
        else:
            value = float(obj.path_resolve(channel.data_path)[channel.index])
            held_before, held_after = [value] * len(before), [value] * len(after)
        for frames in (before, after):
            if len(frames):
                spans.add((int(frames[0]), int(frames[-1])))
        out.append(Channel(channel.data_path, channel.index, channel.group,
                           np.r_[before, channel.frames, after],
                           np.r_[held_before, channel.values, held_after]))
    return out, sorted(spans)


def _held_frames(fcurve, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
    """Whole frames (each (n,)) from the curve's last key before ``first`` and up to its
    first key after ``last``, neither included; ``first - 1`` / ``last + 1`` where there is
    no key on that side (or no curve)."""
    if fcurve is None:
        return np.array([first - 1.0]), np.array([last + 1.0])
    keys = np.zeros(2 * len(fcurve.keyframe_points))
    fcurve.keyframe_points.foreach_get("co", keys)
    x = keys[0::2]
    earlier, later = x[x < first], x[x > last]
    before = (np.arange(np.floor(earlier.max()) + 1, first, dtype=np.float64) if len(earlier)
              else np.array([first - 1.0]))
    after = (np.arange(last + 1, np.ceil(later.min()), dtype=np.float64) if len(later)
             else np.array([last + 1.0]))
    return before, after


def _keyed_values(fcurve, frames: np.ndarray) -> list[float]:
    """The curve's keyed values on ``frames``, its F-modifiers muted while it is read (a
    hold key holds the keys' value; the modifiers still apply on top)."""
    muted = [m.mute for m in fcurve.modifiers]
    for m in fcurve.modifiers:
        m.mute = True
    try:
        return [fcurve.evaluate(float(f)) for f in frames]
    finally:
        for m, was in zip(fcurve.modifiers, muted):
            m.mute = was


def _fcurve(action, obj, data_path: str, index: int):
    fcurves = fcurves_for(action, obj)
    return None if fcurves is None else fcurves.find(data_path, index=index)


def read_channel(action: bpy.types.Action, obj: bpy.types.Object, data_path: str,
                 index: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The channel's keys as float32 ``(frames (N,), values (N,))``; None if not animated."""
    fcurve = _fcurve(action, obj, data_path, index)
    if fcurve is None:
        return None
    co = np.empty(len(fcurve.keyframe_points) * 2, np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    co = co.reshape(-1, 2)  # (N, 2)
    return co[:, 0].copy(), co[:, 1].copy()


def evaluate_channel(action: bpy.types.Action, obj: bpy.types.Object, data_path: str,
                     index: int, frames) -> np.ndarray | None:
    """The channel's curve evaluated at ``frames (M,)`` (between keys too); None if not
    animated."""
    fcurve = _fcurve(action, obj, data_path, index)
    if fcurve is None:
        return None
    return np.array([fcurve.evaluate(float(f)) for f in np.asarray(frames).ravel()],
                    np.float64)
