"""Which bone of an armature stands for which of the 22 HumanML3D joints.

``detect_bone_map(bones)`` tries the rigs people actually have, most specific first: the
add-on's own armature, Rigify's generated rig (its FK controls), Rigify's human metarig,
Mixamo (any ``mixamorig*:`` prefix), then a name-and-hierarchy guess for any humanoid
(UE/Bandai/CMU/Character Creator style names). The result is only a starting point: the
panel shows it as an editable list.

Bones arrive as ``(name, parent_name)`` pairs, so this needs no Blender.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from .skeleton import HUMANML3D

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

    def missing(self) -> list[str]:
        return [j for j in JOINTS if j not in self.bones]


def _mixamo_prefix(names: set[str]) -> str:
    for name in names:
        if name.endswith("Hips") and (name == "Hips" or name[:-4].endswith(":")):
            return name[:-4]
    return ""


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


def _tokens(name: str) -> tuple[str, str | None]:
    """A bone name without prefix and side, lower-case, and its side ('l', 'r' or None)."""
    base = name.rsplit(":", 1)[-1]
    base = re.sub(r"^(def|org|mch|drv|cc_base|bip0?1|b)[_\-. ]", "", base, flags=re.I)
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", base)
    side = "l" if _SIDE.search(spaced) else "r" if _RIGHT.search(spaced) else None
    plain = re.sub(r"(^|[^a-z])(l|r|left|right)([^a-z]|$)", " ", spaced.lower())
    plain = re.sub(r"^(left|right)|(left|right)$", "", plain)
    return re.sub(r"[^a-z0-9]", "", plain), side


# Per joint kind: names that mean it (checked in order; first hit wins per bone).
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


def _guess(names: list[str], parents: dict[str, str | None]) -> dict[str, str]:
    out: dict[str, str] = {}
    info = {n: _tokens(n) for n in names}
    for name in names:
        plain, side = info[name]
        if side is None:
            if plain in ("hips", "pelvis") and "pelvis" not in out:
                out["pelvis"] = name
            elif plain in ("neck", "neck1", "neck01") and "neck" not in out:
                out["neck"] = name
            elif plain == "head" and "head" not in out:
                out["head"] = name
            continue
        for kind, words in _LIMB_WORDS:
            joint = f"{side}_{kind}"
            if joint in out or not any(plain == w or plain.endswith(w) for w in words):
                continue
            if kind == "collar" and plain.endswith("arm"):
                continue
            out[joint] = name
            break
    # "shoulder" names a collar when the same side also has an upper arm.
    for side in "lr":
        upper = out.get(f"{side}_shoulder")
        if upper and _tokens(upper)[0].endswith("shoulder"):
            arms = [n for n in names if info[n][1] == side and info[n][0].endswith("arm")
                    and not info[n][0].endswith(("forearm", "lowerarm"))]
            if arms:
                out[f"{side}_collar"], out[f"{side}_shoulder"] = upper, arms[0]
    # Spine: the chain between the neck (or the collars' parent) and the pelvis.
    top = out.get("neck") or out.get("l_collar")
    chain, p = [], parents.get(top) if top else None
    while p is not None and p != out.get("pelvis"):
        chain.append(p)
        p = parents.get(p)
    if p == out.get("pelvis") and chain:
        chain.reverse()                              # pelvis side first
        picks = {"spine3": chain[-1]}
        if len(chain) >= 2:
            picks["spine1"] = chain[0]
        if len(chain) >= 3:
            picks["spine2"] = chain[len(chain) // 2]
        out.update(picks)
    return out


def detect_bone_map(bones: list[tuple[str, str | None]]) -> BoneMap:
    names = [n for n, _ in bones]
    parents = dict(bones)
    present = set(names)
    prefix = _mixamo_prefix(present)
    for kind, table, root in PRESETS:
        if kind == "Mixamo":
            table = {j: prefix + b for j, b in table.items()}
        if all(b in present for b in table.values()):
            return BoneMap(kind, dict(table), _root_above(table, parents, root))
    guessed = _guess(names, parents)
    return BoneMap("guessed", guessed, _root_above(guessed, parents, None))
