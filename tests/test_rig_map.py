"""Bone-map detection on the rigs animators bring: presets and the name-and-hierarchy guess."""
import pytest

from runtime.retarget.retarget import missing_joints
from runtime.retarget.rig_map import BUILTIN, MIXAMO, RIGIFY_METARIG, detect_bone_map
from runtime.motion.skeleton import HUMANML3D


def _sides(pairs, left, right):
    out = []
    for name, parent in pairs:
        if "{s}" in name:
            for s in (left, right):
                out.append((name.format(s=s), parent.format(s=s) if parent else None))
        else:
            out.append((name, parent))
    return out


UE4 = _sides([("root", None), ("pelvis", "root"), ("spine_01", "pelvis"), ("spine_02", "spine_01"),
              ("spine_03", "spine_02"), ("neck_01", "spine_03"), ("head", "neck_01"),
              ("ik_foot_root", "root"), ("ik_foot_{s}", "ik_foot_root"),   # IK helpers first
              ("clavicle_{s}", "spine_03"), ("upperarm_{s}", "clavicle_{s}"),
              ("lowerarm_{s}", "upperarm_{s}"), ("hand_{s}", "lowerarm_{s}"),
              ("upperarm_twist_01_{s}", "upperarm_{s}"), ("thigh_{s}", "pelvis"),
              ("calf_{s}", "thigh_{s}"), ("foot_{s}", "calf_{s}"), ("ball_{s}", "foot_{s}"),
              ("calf_twist_01_{s}", "calf_{s}")], "l", "r")
BANDAI = _sides([("joint_Root", None), ("Hips", "joint_Root"), ("Spine", "Hips"),
                 ("Chest", "Spine"), ("Neck", "Chest"), ("Head", "Neck"),
                 ("Shoulder_{s}", "Chest"), ("UpperArm_{s}", "Shoulder_{s}"),
                 ("LowerArm_{s}", "UpperArm_{s}"), ("Hand_{s}", "LowerArm_{s}"),
                 ("UpperLeg_{s}", "Hips"), ("LowerLeg_{s}", "UpperLeg_{s}"),
                 ("Foot_{s}", "LowerLeg_{s}"), ("Toes_{s}", "Foot_{s}")], "L", "R")
CMU = _sides([("Hips", None), ("Chest", "Hips"), ("Chest2", "Chest"), ("Neck", "Chest2"),
              ("Head", "Neck"), ("{s}Hip", "Hips"), ("{s}Knee", "{s}Hip"),
              ("{s}Ankle", "{s}Knee"), ("{s}Toe", "{s}Ankle"), ("{s}Collar", "Chest2"),
              ("{s}Shoulder", "{s}Collar"), ("{s}Elbow", "{s}Shoulder"),
              ("{s}Wrist", "{s}Elbow")], "Left", "Right")
CC = _sides([("CC_Base_BoneRoot", None), ("CC_Base_Hip", "CC_Base_BoneRoot"),
             ("CC_Base_Pelvis", "CC_Base_Hip"), ("CC_Base_Waist", "CC_Base_Hip"),
             ("CC_Base_Spine01", "CC_Base_Waist"), ("CC_Base_Spine02", "CC_Base_Spine01"),
             ("CC_Base_NeckTwist01", "CC_Base_Spine02"),
             ("CC_Base_NeckTwist02", "CC_Base_NeckTwist01"), ("CC_Base_Head", "CC_Base_NeckTwist02"),
             ("CC_Base_{s}_Clavicle", "CC_Base_Spine02"),
             ("CC_Base_{s}_Upperarm", "CC_Base_{s}_Clavicle"),
             ("CC_Base_{s}_Forearm", "CC_Base_{s}_Upperarm"),
             ("CC_Base_{s}_Hand", "CC_Base_{s}_Forearm"),
             ("CC_Base_{s}_ElbowShareBone", "CC_Base_{s}_Forearm"),
             ("CC_Base_{s}_Thigh", "CC_Base_Pelvis"), ("CC_Base_{s}_Calf", "CC_Base_{s}_Thigh"),
             ("CC_Base_{s}_Foot", "CC_Base_{s}_Calf"), ("CC_Base_{s}_ToeBase", "CC_Base_{s}_Foot"),
             ("CC_Base_{s}_ThighTwist01", "CC_Base_{s}_Thigh")], "L", "R")


def _from_table(table, prefix=""):
    parents = dict(zip(HUMANML3D.names, HUMANML3D.parents))
    return [(prefix + table[j], prefix + table[HUMANML3D.names[parents[j]]] if parents[j] >= 0
             else None) for j in HUMANML3D.names]


@pytest.mark.parametrize("bones, expect", [
    (UE4, dict(pelvis="pelvis", spine1="spine_01", spine2="spine_02", spine3="spine_03",
               neck="neck_01", l_collar="clavicle_l", l_shoulder="upperarm_l",
               l_elbow="lowerarm_l", r_wrist="hand_r", l_hip="thigh_l", r_knee="calf_r",
               l_ankle="foot_l", l_foot="ball_l")),
    (BANDAI, dict(pelvis="Hips", spine1="Spine", spine3="Chest", neck="Neck", head="Head",
                  l_collar="Shoulder_L", l_shoulder="UpperArm_L", l_elbow="LowerArm_L",
                  l_hip="UpperLeg_L", l_knee="LowerLeg_L", r_ankle="Foot_R", r_foot="Toes_R")),
    (CMU, dict(pelvis="Hips", spine1="Chest", spine3="Chest2", l_collar="LeftCollar",
               l_shoulder="LeftShoulder", r_elbow="RightElbow", l_hip="LeftHip",
               l_knee="LeftKnee", l_ankle="LeftAnkle", l_foot="LeftToe")),
    (CC, dict(pelvis="CC_Base_Hip", neck="CC_Base_NeckTwist01", head="CC_Base_Head",
              spine1="CC_Base_Waist", spine3="CC_Base_Spine02", l_collar="CC_Base_L_Clavicle",
              l_shoulder="CC_Base_L_Upperarm", l_elbow="CC_Base_L_Forearm",
              l_hip="CC_Base_L_Thigh", l_knee="CC_Base_L_Calf", l_foot="CC_Base_L_ToeBase")),
], ids=["ue4", "bandai", "cmu", "character-creator"])
def test_guess_maps_common_humanoid_rigs(bones, expect):
    found = detect_bone_map(bones)
    assert found.kind == "guessed"
    for joint, bone in expect.items():
        assert found.bones.get(joint) == bone, joint
    indices = {HUMANML3D.names.index(j): 0 for j in found.bones}
    assert missing_joints(indices) == []
    assert len(set(found.bones.values())) == len(found.bones)      # no bone twice


def test_presets_are_recognised_first():
    assert detect_bone_map(_from_table(BUILTIN)).kind == "AMD 22-joint"
    assert detect_bone_map(_from_table(RIGIFY_METARIG)).kind == "Rigify metarig"
    for prefix in ("mixamorig:", "mixamorig1:", "mixamorig_", ""):
        found = detect_bone_map(_from_table(MIXAMO, prefix))
        assert found.kind == "Mixamo" and found.bones["pelvis"] == prefix + "Hips", prefix


def test_mixamo_without_toes_is_still_mixamo():
    bones = [b for b in _from_table(MIXAMO, "mixamorig:") if "ToeBase" not in b[0]]
    found = detect_bone_map(bones)
    assert found.kind == "Mixamo" and "l_foot" not in found.bones
    assert found.bones["l_hip"] == "mixamorig:LeftUpLeg"


def test_root_is_the_bone_above_the_hips():
    assert detect_bone_map(UE4).root == "root"
    assert detect_bone_map(CMU).root is None


# CMU's 31-joint skeleton as Blender's BVH importer builds it from 131_01.bvh (heads in
# metres at import scale 0.0564): lowerback starts at the hips, lowerneck and both collars
# where Chest2 does.
CMU_31_HEADS = {
    "Hips": (0, 0, 0), "LHipJoint": (0, 0, 0), "LeftHip": (0.07, -0.04, -0.093),
    "LeftKnee": (0.211, -0.04, -0.479), "LeftAnkle": (0.345, -0.04, -0.847),
    "LeftToe": (0.353, -0.165, -0.87), "RHipJoint": (0, 0, 0), "RightHip": (-0.067, -0.04, -0.093),
    "RightKnee": (-0.206, -0.04, -0.475), "RightAnkle": (-0.341, -0.04, -0.845),
    "RightToe": (-0.35, -0.155, -0.872), "lowerback": (0, 0, 0), "Chest": (-0.001, 0, 0.112),
    "Chest2": (-0.002, 0, 0.224), "lowerneck": (-0.002, 0, 0.224), "Neck": (-0.002, -0.006, 0.315),
    "Head": (-0.002, -0.007, 0.406), "LeftCollar": (-0.002, 0, 0.224),
    "LeftShoulder": (0.171, 0.001, 0.307), "LeftElbow": (0.171, 0.001, 0.068),
    "LeftWrist": (0.171, 0.001, -0.117), "RightCollar": (-0.002, 0, 0.224),
    "RightShoulder": (-0.162, 0.013, 0.299), "RightElbow": (-0.162, 0.013, 0.047),
    "RightWrist": (-0.162, 0.013, -0.147)}
CMU_31 = [("Hips", None), ("LHipJoint", "Hips"), ("LeftHip", "LHipJoint"),
          ("LeftKnee", "LeftHip"), ("LeftAnkle", "LeftKnee"), ("LeftToe", "LeftAnkle"),
          ("RHipJoint", "Hips"), ("RightHip", "RHipJoint"), ("RightKnee", "RightHip"),
          ("RightAnkle", "RightKnee"), ("RightToe", "RightAnkle"), ("lowerback", "Hips"),
          ("Chest", "lowerback"), ("Chest2", "Chest"), ("lowerneck", "Chest2"),
          ("Neck", "lowerneck"), ("Head", "Neck"), ("LeftCollar", "Chest2"),
          ("LeftShoulder", "LeftCollar"), ("LeftElbow", "LeftShoulder"),
          ("LeftWrist", "LeftElbow"), ("RightCollar", "Chest2"),
          ("RightShoulder", "RightCollar"), ("RightElbow", "RightShoulder"),
          ("RightWrist", "RightElbow")]


def test_colocated_bones_do_not_stand_for_two_joints():
    """Names alone map spine3 to lowerneck and the collars to bones at Chest2's head: three
    joints at one point, which mark no direction. With the heads, the upper of co-located
    spine bones is kept and the collars (no better bone) stay unmapped."""
    by_name = detect_bone_map(CMU_31).bones
    assert by_name["spine3"] == "lowerneck" and by_name["l_collar"] == "LeftCollar"
    found = detect_bone_map(CMU_31, heads=CMU_31_HEADS).bones
    assert found["spine3"] == "Chest2" and found["spine1"] == "Chest"
    assert "l_collar" not in found and "r_collar" not in found and "spine2" not in found
    assert found["l_shoulder"] == "LeftShoulder" and found["neck"] == "Neck"
    assert not missing_joints({HUMANML3D.index(j): 0 for j in found})
    points = [CMU_31_HEADS[b] for b in found.values()]
    assert len(set(points)) == len(points)                  # no two joints at one point
