"""Writing generated motions as BVH: our reader and Blender's own importer read them back."""
import numpy as np
import pytest

from runtime.data.motion_bvh import read_motion_bvh, write_motion_bvh
from runtime.motion.pose import forward_kinematics, local_rotations, rest_offsets, bone_lengths
from runtime.motion.skeleton import HUMANML3D


def _synthetic_motion(frames=30):
    """A rigid-skeleton motion from random joint rotations (no ../shared needed)."""
    from scipy.spatial.transform import Rotation
    quats = Rotation.random(frames * 22, random_state=3).as_quat().reshape(frames, 22, 4)
    local = np.concatenate([quats[..., 3:], quats[..., :3]], axis=-1) * 0.3  # (w, x, y, z)
    local[..., 0] += 0.7  # small rotations, so the pose stays person-like
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    root = np.stack([np.linspace(0, 1, frames), np.full(frames, 0.9), np.zeros(frames)], -1)
    return forward_kinematics(local, root, rest_offsets(HUMANML3D.bone_lengths))


def test_rig_rotations_reproduce_rigid_motion_exactly():
    joints = _synthetic_motion()
    local = local_rotations(joints)
    again = forward_kinematics(local, joints[:, 0], rest_offsets(bone_lengths(joints)))
    assert np.abs(again - joints).max() < 1e-9


def test_bvh_round_trip_synthetic(tmp_path):
    joints = _synthetic_motion()
    path = tmp_path / "motion.bvh"
    write_motion_bvh(path, joints)
    assert np.abs(read_motion_bvh(path) - joints).max() <= 1e-3


def test_bvh_round_trip_reference(tmp_path, reference):
    _, joints = reference
    path = tmp_path / "ref.bvh"
    write_motion_bvh(path, joints)
    again = read_motion_bvh(path)
    assert again.shape == joints.shape
    assert np.abs(again - joints).max() <= 1e-3


def test_rejects_wrong_shapes(tmp_path):
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        write_motion_bvh(tmp_path / "x.bvh", np.zeros((4, 21, 3)))


def test_blender_imports_the_bvh(tmp_path, blender):
    joints = _synthetic_motion()
    path = tmp_path / "motion.bvh"
    write_motion_bvh(path, joints)
    result = blender.ops.import_anim.bvh(filepath=str(path), global_scale=0.01,
                                         update_scene_fps=True, use_fps_scale=False)
    assert result == {"FINISHED"}
    armature = blender.context.object
    assert armature.type == "ARMATURE"
    assert sorted(b.name for b in armature.data.bones) == sorted(HUMANML3D.names)
    assert blender.context.scene.render.fps == 20
    worst = 0.0
    for frame in (1, 15, 30):
        blender.context.scene.frame_set(frame)
        for j, name in enumerate(HUMANML3D.names):
            head = armature.matrix_world @ armature.pose.bones[name].head
            # Blender is Z-up: the importer maps BVH (x, y, z) to (x, -z, y).
            ours = np.array([head.x, head.z, -head.y])
            worst = max(worst, float(np.abs(ours - joints[frame - 1, j]).max()))
    assert worst <= 1e-3
