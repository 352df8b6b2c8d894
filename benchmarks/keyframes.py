"""Time writing a generated clip's keys: ``keyframes.write_channels`` (bulk ``foreach_set``)
against one ``pose_bone.keyframe_insert`` per bone, property and frame, side by side.

    .venv/bin/python benchmarks/keyframes.py [--frames 200] [--bones 22] [--repeats 3]

The clip is what the generator hands over: a rotation quaternion for every bone and a
location for the root on every frame. Prints the best of ``--repeats`` seconds for each way,
the ratio, and checks that both give the same curves (keys and values between keys).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import bpy
import numpy as np

# keyframes.py needs only bpy and numpy, so it is loaded from its file: importing it as
# ``amd_blender.keyframes`` would run the add-on package's __init__, whose relative imports
# reach up into the extension's root package.
_PATH = Path(__file__).resolve().parents[1] / "amd_blender" / "keyframes.py"
_SPEC = importlib.util.spec_from_file_location("amd_keyframes", _PATH)
keyframes = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = keyframes
_SPEC.loader.exec_module(keyframes)

CHECK_FRAMES = (1.0, 37.5, 100.0, 163.25)  # on keys and between them


def build_rig(name: str, bones: list[str]) -> bpy.types.Object:
    armature = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, armature)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for i, bone_name in enumerate(bones):
        bone = armature.edit_bones.new(bone_name)
        bone.head, bone.tail = (0.0, 0.0, 0.1 * i), (0.0, 0.0, 0.1 * i + 0.1)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def clip(n_frames: int, n_bones: int, seed: int = 0):
    """Smooth random motion: quaternions (T, J, 4) and root location (T, 3)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_frames)[:, None, None]  # (T, 1, 1)
    phase, speed = rng.uniform(0, 2 * np.pi, (2, 1, n_bones, 4))  # (1, J, 4) each
    quats = np.cos(phase + 6.0 * speed * t)  # (T, J, 4)
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    location = np.cumsum(rng.normal(0.0, 0.02, (n_frames, 3)), axis=0)  # (T, 3)
    return quats.astype(np.float32), location.astype(np.float32)


def channels(bones, frames, quats, location) -> list:
    result = keyframes.bone_channels(bones[0], "location", frames, location)
    for j, name in enumerate(bones):
        result += keyframes.bone_channels(name, "rotation_quaternion", frames, quats[:, j])
    return result


def write_bulk(obj, bones, frames, quats, location) -> bpy.types.Action:
    action = keyframes.new_action(obj, "bulk")
    keyframes.write_channels(action, obj, channels(bones, frames, quats, location))
    return action


def write_per_key(obj, bones, frames, quats, location) -> bpy.types.Action:
    action = keyframes.new_action(obj, "per key")
    pose_bones = [obj.pose.bones[name] for name in bones]
    for t, frame in enumerate(frames):
        frame = float(frame)
        pose_bones[0].location = location[t]
        pose_bones[0].keyframe_insert("location", frame=frame)
        for j, pose_bone in enumerate(pose_bones):
            pose_bone.rotation_quaternion = quats[t, j]
            pose_bone.keyframe_insert("rotation_quaternion", frame=frame)
    return action


def best_of(repeats: int, write, obj, *data) -> tuple[float, bpy.types.Action]:
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        action = write(obj, *data)
        seconds.append(time.perf_counter() - start)
    return min(seconds), action


def compare(bulk, per_key, obj_bulk, obj_key, channel_list) -> tuple[float, bool]:
    """Largest value gap at CHECK_FRAMES over all channels, and whether the keys match."""
    gap, same_keys = 0.0, True
    for channel in channel_list:
        path, index = channel.data_path, channel.index
        a = keyframes.evaluate_channel(bulk, obj_bulk, path, index, CHECK_FRAMES)
        b = keyframes.evaluate_channel(per_key, obj_key, path, index, CHECK_FRAMES)
        gap = max(gap, float(np.abs(a - b).max()))
        keys_a = keyframes.read_channel(bulk, obj_bulk, path, index)
        keys_b = keyframes.read_channel(per_key, obj_key, path, index)
        same_keys &= all(np.array_equal(x, y) for x, y in zip(keys_a, keys_b))
    return gap, same_keys


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--bones", type=int, default=22)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bones = ["pelvis"] + [f"joint.{j:02d}" for j in range(1, args.bones)]
    frames = np.arange(1, args.frames + 1, dtype=np.float32)  # (T,)
    quats, location = clip(args.frames, args.bones)
    data = (bones, frames, quats, location)
    obj_bulk, obj_key = build_rig("bulk rig", bones), build_rig("per-key rig", bones)

    bulk_s, bulk = best_of(args.repeats, write_bulk, obj_bulk, *data)
    key_s, per_key = best_of(args.repeats, write_per_key, obj_key, *data)
    channel_list = channels(*data)
    gap, same_keys = compare(bulk, per_key, obj_bulk, obj_key, channel_list)

    n_keys = len(channel_list) * args.frames
    print(f"Blender {bpy.app.version_string}, layered actions: {keyframes.LAYERED}")
    print(f"{args.frames} frames x {args.bones} bones (4 quaternion + 3 root location): "
          f"{len(channel_list)} channels, {n_keys} keys; best of {args.repeats}")
    print(f"  write_channels (bulk)      {bulk_s:8.4f} s")
    print(f"  keyframe_insert (per key)  {key_s:8.4f} s")
    print(f"  ratio                      {key_s / bulk_s:8.1f} x")
    print(f"  same keys: {same_keys}; largest value gap at frames {CHECK_FRAMES}: {gap:.3g}")
    if not same_keys or gap > 1e-6:
        sys.exit("the two ways disagree")


if __name__ == "__main__":
    main()
