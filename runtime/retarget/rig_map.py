"""Which bone of an armature stands for which of the 22 HumanML3D joints.

``detect_bone_map(bones)`` tries the rigs people actually have, most specific first: the
add-on's own armature, Rigify's generated rig (its FK controls), Rigify's human metarig,
Mixamo (any ``mixamorig*:`` prefix), then a name-and-hierarchy guess for any humanoid
(UE/Bandai/CMU/Character Creator style names). The result is only a starting point: the
panel shows it as an editable list.

Bones arrive as ``(name, parent_name)`` pairs (and, when known, their rest heads), so
this needs no Blender. With heads, the guess never lets two joints sit at one point when
another bone can take one of them: imported mocap rigs have zero-offset bones (CMU's
collars and lower back start where Chest2 and the hips do, Character Creator's pelvis
where its hip does), and a joint there marks no direction of its own.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from ..motion.skeleton import HUMANML3D

JOINTS = HUMANML3D.names


def _sided(table: dict[str, str], left: str, right: str) -> dict[str, str]:
    """Expand ``{"l_hip": "thigh{s}"}`` into both sides with the rig's side suffixes."""
    out = {}
    for joint, pattern in table.items():
        if joint.startswith("l_"):
            out[joint] = pattern.format(s=left)
            out["r_" + joint[2:]] = pattern.format(s=right)
        else:
            out[joint] = pattern
    return out


BUILTIN = {name: name for name in JOINTS}

RIGIFY_METARIG = _sided({
    "pelvis": "spine", "spine1": "spine.001", "spine2": "spine.002", "spine3": "spine.003",
    "neck": "spine.004", "head": "spine.006", "l_hip": "thigh{s}", "l_knee": "shin{s}",
    "l_ankle": "foot{s}", "l_foot": "toe{s}", "l_collar": "shoulder{s}",
    "l_shoulder": "upper_arm{s}", "l_elbow": "forearm{s}", "l_wrist": "hand{s}"}, ".L", ".R")

# The generated rig is driven through its FK controls (the IK/FK switches go to FK). The
# FK spine bones below the torso pivot point down (their heads sit at the pivot end), so
# they cannot stand for a joint: the torso control carries the pelvis and the lower spine.
RIGIFY_RIG = _sided({
    "pelvis": "torso", "spine2": "spine_fk.002", "spine3": "spine_fk.003", "neck": "neck", "head": "head", "l_hip": "thigh_fk{s}",
    "l_knee": "shin_fk{s}", "l_ankle": "foot_fk{s}", "l_foot": "toe_fk{s}",
    "l_collar": "shoulder{s}", "l_shoulder": "upper_arm_fk{s}", "l_elbow": "forearm_fk{s}",
    "l_wrist": "hand_fk{s}"}, ".L", ".R")
RIGIFY_FK_SWITCHES = ("upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L",
                      "thigh_parent.R")

MIXAMO = _sided({
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2",
    "neck": "Neck", "head": "Head", "l_hip": "{s}UpLeg", "l_knee": "{s}Leg",
    "l_ankle": "{s}Foot", "l_foot": "{s}ToeBase", "l_collar": "{s}Shoulder",
    "l_shoulder": "{s}Arm", "l_elbow": "{s}ForeArm", "l_wrist": "{s}Hand"}, "Left", "Right")

PRESETS = (("AMD 22-joint", BUILTIN, None), ("Rigify rig", RIGIFY_RIG, "root"),
           ("Rigify metarig", RIGIFY_METARIG, None), ("Mixamo", MIXAMO, None))


@dataclass(frozen=True)
class BoneMap:
    kind: str                          # which preset matched, or "guessed"
    bones: dict[str, str]              # joint name -> bone name (mapped joints only)
    root: str | None                   # a bone above the hips for root motion, if any


def _mixamo_prefix(names: set[str]) -> str:
    """"mixamorig:", "mixamorig1:", "mixamorig_" or "" (as the FBX or its exporter named it)."""
    for name in names:
        if name.endswith("Hips") and (name == "Hips" or name[:-4].endswith((":", "_"))):
            return name[:-4]
    return ""


# Bones a preset may lack and still be that rig (Mixamo exports without toes exist).
_OPTIONAL = {"l_foot", "r_foot"}


def _root_above(bones: dict[str, str], parents: dict[str, str | None], root: str | None):
    """The preset's root bone when the rig has it (Rigify's ``root`` carries the torso
    through a constraint, not as a parent), else the top bone above the hips, if any."""
    if root is not None and root in parents:
        return root
    hips = bones.get("pelvis")
    chain, p = [], parents.get(hips)
    while p is not None:
        chain.append(p)
        p = parents.get(p)
    return chain[-1] if chain else None


# --------------------------------------------------------------------------- guessing
_SIDE = re.compile(r"(^|[^a-z])(l|left)([^a-z]|$)|^left|left$", re.I)
_RIGHT = re.compile(r"(^|[^a-z])(r|right)([^a-z]|$)|^right|right$", re.I)
# Helper bones that carry a limb's name but are not the limb: IK targets, twist/roll
# and share bones, end nubs.
_HELPER = re.compile(r"^(ik|fk|ctrl|pole|target|mch|twist)|twist|roll|share|end$|nub$")


def _tokens(name: str) -> tuple[str, str | None]:
    """A bone name without prefix and side, lower-case, and its side ('l', 'r' or None)."""
    base = name.rsplit(":", 1)[-1]
    base = re.sub(r"^(mixamorig\d*|def|org|mch|drv|cc_base|bip0?1|b)[_\-. ]", "", base,
                  flags=re.I)
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", base)
    side = "l" if _SIDE.search(spaced) else "r" if _RIGHT.search(spaced) else None
    plain = re.sub(r"(^|[^a-z])(l|r|left|right)([^a-z]|$)", " ", spaced.lower())
    plain = re.sub(r"^(left|right)|(left|right)$", "", plain)
    return re.sub(r"[^a-z0-9]", "", plain), side


# Per joint kind: names that mean it. A whole-name match beats a suffix match, a longer
# suffix a shorter one ("upperleg" is a hip, not a knee, though it ends in "leg").
_LIMB_WORDS = (
    ("foot", ("toebase", "toes", "toe", "ball")),
    ("ankle", ("foot", "ankle")),
    ("knee", ("shin", "calf", "knee", "lowerleg", "leg")),
    ("hip", ("upleg", "upperleg", "thigh", "hip")),
    ("wrist", ("hand", "wrist")),
    ("elbow", ("forearm", "lowerarm", "elbow")),
    ("shoulder", ("upperarm", "arm", "shoulder")),
    ("collar", ("clavicle", "collar", "shoulder")),
)


def _score(plain: str, words) -> int:
    best = 0
    for word in words:
        if plain == word:
            best = max(best, 100 + len(word))
        elif plain.endswith(word):
            best = max(best, len(word))
    return best


def _ancestors(name: str, parents: dict[str, str | None]) -> list[str]:
    out, p = [], parents.get(name)
    while p is not None:
        out.append(p)
        p = parents.get(p)
    return out


def _guess(names: list[str], parents: dict[str, str | None],
           same_place=lambda a, b: False) -> dict[str, str]:
    out: dict[str, str] = {}
    score: dict[str, int] = {}
    info = {n: _tokens(n) for n in names}
    for name in names:
        plain, side = info[name]
        if side is None:
            if plain in ("hips", "pelvis", "hip") and "pelvis" not in out:
                out["pelvis"] = name
            elif re.fullmatch(r"neck(twist)?0*1?", plain) and "neck" not in out:
                out["neck"] = name
            elif plain == "head" and "head" not in out:
                out["head"] = name
            continue
        if _HELPER.search(plain):
            continue
        candidates = [(_score(plain, words), kind) for kind, words in _LIMB_WORDS]
        candidates = [(s, k) for s, k in candidates
                      if s and not (k == "collar" and plain.endswith("arm"))]
        for s, kind in sorted(candidates, reverse=True):
            joint = f"{side}_{kind}"
            if score.get(joint, 0) < s:
                out[joint], score[joint] = name, s
                break
    # "shoulder" names a collar when the same side also has an upper arm.
    for side in "lr":
        upper = out.get(f"{side}_shoulder")
        if upper and info[upper][0].endswith("shoulder"):
            arms = [n for n in names if info[n][1] == side and info[n][0].endswith("arm")
                    and not info[n][0].endswith(("forearm", "lowerarm"))
                    and not _HELPER.search(info[n][0])]
            if arms:
                out[f"{side}_collar"], out[f"{side}_shoulder"] = upper, arms[0]
    # The pelvis is the deepest bone above both thighs and the upper body, whatever its name
    # (Character Creator's Hip carries Pelvis, which carries only the legs).
    top = out.get("neck") or out.get("l_collar") or out.get("head")
    legs = [out.get("l_hip"), out.get("r_hip")]
    if top and all(legs):
        above = [a for a in _ancestors(legs[0], parents)
                 if a in _ancestors(legs[1], parents) and a in _ancestors(top, parents)]
        if above:
            out["pelvis"] = above[0]
    # Spine: the chain between the neck (or the collars' parent) and the pelvis.
    chain, p = [], parents.get(top) if top else None
    while p is not None and p != out.get("pelvis"):
        chain.append(p)
        p = parents.get(p)
    if p == out.get("pelvis") and chain:
        chain.reverse()                              # pelvis side first
        # Of bones at one point keep the upper one (it carries the others): CMU's lower back
        # starts at the hips, its lower neck at Chest2, where the collars branch off.
        kept = []
        for bone in chain:
            if not same_place(bone, kept[-1] if kept else p):
                kept.append(bone)
        if top and kept and same_place(top, kept[-1]):
            kept.pop()
        chain = kept
    if p == out.get("pelvis") and chain:
        picks = {"spine3": chain[-1]}
        if len(chain) >= 2:
            picks["spine1"] = chain[0]
        if len(chain) >= 3:
            picks["spine2"] = chain[len(chain) // 2]
        out.update(picks)
    return out


# Joints that may go unmapped when their bone sits where the joint's parent bone does.
_COLOCATED_OPTIONAL = ("l_collar", "r_collar", "spine1", "spine2", "spine3", "neck", "l_foot",
                       "r_foot")


def _drop_colocated(out: dict[str, str], same_place) -> dict[str, str]:
    """Unmap optional joints whose bone sits at their mapped parent joint's bone."""
    for joint in _COLOCATED_OPTIONAL:
        bone = out.get(joint)
        if bone is None:
            continue
        p = HUMANML3D.parents[HUMANML3D.index(joint)]
        while p >= 0 and JOINTS[p] not in out:
            p = HUMANML3D.parents[p]
        if p >= 0 and same_place(bone, out[JOINTS[p]]):
            del out[joint]
    return out


def _same_place_test(heads: dict[str, tuple] | None, tolerance: float = 0.01):
    """A function telling whether two bones' heads coincide (within ``tolerance`` of the
    rig's size); never, without heads."""
    if not heads:
        return lambda a, b: False
    import numpy as np
    points = np.array(list(heads.values()), np.float64).reshape(-1, 3)
    size = float(np.linalg.norm(points.max(0) - points.min(0))) if len(points) else 0.0
    limit = max(tolerance * size, 1e-9)

    def same(a: str, b: str) -> bool:
        if a not in heads or b not in heads:
            return False
        return float(np.linalg.norm(np.subtract(heads[a], heads[b]))) <= limit
    return same


def detect_bone_map(bones: list[tuple[str, str | None]],
                    heads: dict[str, tuple] | None = None) -> BoneMap:
    """The bone map of a rig given as (name, parent) pairs, optionally with rest heads."""
    names = [n for n, _ in bones]
    parents = dict(bones)
    present = set(names)
    prefix = _mixamo_prefix(present)
    for kind, table, root in PRESETS:
        if kind == "Mixamo":
            table = {j: prefix + b for j, b in table.items()}
        found = {j: b for j, b in table.items() if b in present}
        if set(table) - set(found) <= _OPTIONAL:
            return BoneMap(kind, found, _root_above(found, parents, root))
    same_place = _same_place_test(heads)
    guessed = _drop_colocated(_guess(names, parents, same_place), same_place)
    return BoneMap("guessed", guessed, _root_above(guessed, parents, None))
