"""Cancel on every operator that samples (the real add-on, installed from its zip, with the
shipped model): the panel's Cancel button (jobs.cancel_current) pressed while the sampler
runs leaves the scene as it was — the same actions, the target's own action with every key
bit for bit, no ghost copies, no job left running.

Generate's own Cancel test lives in test_generate_blender.py; these are the operators that
came after it and share its worker path, each checked on its own so a later change to one
of them cannot lose Cancel unnoticed."""
import threading
import time

import numpy as np
import pytest

from test_generate_blender import _animated_character, _curves

STEPS = 400     # enough sampling steps that the cancel always lands while the job runs


def _cancel_once_running(addon, pressed: list):
    """What the panel's Cancel does, from another thread as the modal timer would, as soon
    as the job reports progress."""
    def press():
        for _ in range(1200):
            job = addon.jobs.current()
            if job is not None and job.fraction > 0:
                pressed.append(addon.jobs.cancel_current())
                return
            time.sleep(0.05)
    threading.Thread(target=press, daemon=True).start()


def _edit_joints(bpy):
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 20, 60
    scene.amd.edit_group = "LEFT_ARM"
    return bpy.ops.amd.edit_joints()


def _range(bpy, operator):
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 20, 60
    scene.amd.range_source = "PREVIEW"
    scene.frame_set(40)
    return operator()


OPERATORS = {
    "edit_joints": _edit_joints,
    "inbetween": lambda bpy: _range(bpy, bpy.ops.amd.inbetween),
    "edit_upper_body": lambda bpy: _range(bpy, bpy.ops.amd.edit_upper_body),
    "extend": lambda bpy: bpy.ops.amd.extend(),
    "prepend": lambda bpy: bpy.ops.amd.extend(before=True),
    "variations": lambda bpy: bpy.ops.amd.generate_variations(),
}


@pytest.mark.parametrize("name", list(OPERATORS))
def test_cancel_leaves_the_scene_unchanged(addon, name):
    import bpy
    target, original = _animated_character(bpy, seconds=4.0)
    settings = bpy.context.scene.amd
    settings.prompt, settings.steps, settings.variations = "a person jumps", STEPS, 2
    settings.extend_seconds = 2.0
    before = _curves(addon, original, target)
    actions = set(bpy.data.actions.keys())
    objects = set(bpy.data.objects.keys())
    pressed = []
    _cancel_once_running(addon, pressed)
    assert OPERATORS[name](bpy) == {"CANCELLED"}
    assert pressed == [True]                      # the cancel hit a running job
    assert set(bpy.data.actions.keys()) == actions
    assert set(bpy.data.objects.keys()) == objects              # no ghosts left behind
    assert target.animation_data.action == original
    after = _curves(addon, original, target)
    assert after.keys() == before.keys()
    for key, value in before.items():
        for a, b in zip(after[key], value):
            np.testing.assert_array_equal(a, b, err_msg=str(key))
    assert addon.jobs.current() is None
    assert not addon.variations.ghosts_of(target)
