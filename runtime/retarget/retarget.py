"""Generated 22-joint motion onto any armature: bone rotations, root path, feet, checks.

The armature arrives as plain arrays (``RigRest``: rest and reference heads and
orientations in armature space, parents, the object's world matrix), so this module
knows nothing of Blender and runs in tests without it. Blender's pose convention is
reproduced exactly: a bone's posed matrix is ``M_parent · (Rest_parent⁻¹ · Rest_bone) · Basis``.

The method, per frame:

* joint positions go from HumanML3D's Y-up, +Z-forward frame to Blender's Z-up,
  -Y-forward *world* frame, are scaled by the rig's leg length (in world units) over the
  motion's, and are taken into armature space through the object's matrix, so an
  object's scale, rotation or placement changes nothing in the world;
* every mapped bone gets a *delta* rotation from its *reference pose* (the rest pose, or
  the pose at a chosen frame, e.g. the T-pose of an imported take whose rest pose lies
  down): a bone with several mapped children (pelvis, chest) the least-squares rotation
  (Kabsch) taking its reference child directions onto the current ones, a bone with one
  the shortest arc from where its parent's delta puts the child, with the twist about
  the bone chosen closest to the previous frame's (and pulled back towards the parent's
  at most ``TWIST_PULL`` per frame), a leaf its parent's delta; an upper arm or thigh
  takes its twist from the elbow's or knee's bend plane where that is bent, and the
  forearm or shin then bends about that hinge (``hinges``). At the reference
  directions every delta is the identity, whatever the bone axes, rolls or rest pose;
* children at no distance from their joint (co-located bones) and any other degenerate
  case fall back to the parent's delta: every rotation is defined and finite;
* unmapped bones keep their reference relation to their parent, so extra spine, twist,
  helper or root bones ride along;
* root motion goes to the hips bone when it can translate, otherwise to its nearest
  ancestor that can, otherwise to the armature object (``Retargeted.carrier`` says which);
* one constant vertical offset puts the lowest foot of the whole clip on the scene's
  floor (world z = ``floor``); with planted feet, a foot joint that the rig's leg,
  pointed along the generated directions, would put below the generated clip's lowest
  foot is solved onto its generated place like a planted one first
  (``below_generated_floor``), so no such frame sets that offset.

``landing_problems`` checks what a rig did with it (feet on the floor, body upright, bone
directions) from heads measured after writing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..motion.skeleton import HML_TO_BLENDER, HUMANML3D, to_blender, to_humanml3d  # noqa: F401
from ..motion.skeleton import REQUIRED_JOINTS, missing_joints  # noqa: F401 (re-exported)
from ..motion.skeleton import (CONTACT_JOINTS, FOOT_JOINTS, FPS, HEAD, LEFT_LEG, PELVIS,
                              RIGHT_LEG, STANDING_FOOT_PITCH)
from ..motion.bone_directions import mended_directions
from ..motion.leg_ik import (bend_direction, facing, heel_lifted, pitch_of,  # noqa: F401
                             pitched, soft_extension, soft_start)     # (pitched re-exported)
from . import hinges
from .rotations import axis_angle as _axis_angle, shortest_arc as _shortest_arc, unit as _unit

ROOT_MOTION_CHOICES = ("HIPS", "ROOT")
OBJECT = -1                      # Retargeted.moved entry: the armature object carries the path
# Most a bone's twist is pulled back towards its parent's per frame: continuity first, so
# a frame never turns a bone more than its change of direction plus this.
TWIST_PULL = np.radians(3.0)
# Most a forearm or shin turns about itself per frame beyond its change of direction: it
# turns with its upper bone (TWIST_PULL plus the hinge's TWIST_RATE) and bends about the
# upper bone's hinge axis, so what is off the hinge moves with the upper bone's lag, as
# much again.
LOWER_TWIST_STEP = 2 * (TWIST_PULL + hinges.TWIST_RATE)
# A child closer than this fraction of the leg length marks no direction (co-located bones).
COLOCATED = 0.02
# A bone with several children (the chest: neck and collars; the pelvis: hips and spine)
# takes its roll about its children's mean direction from their spread (the Kabsch fit)
# only as far as they are spread as they usually are in the motion: fully from
# SPREAD_TRUSTED of the motion's median spread, not at all below SPREAD_IGNORED. In real
# motion those children ride rigidly on their parent (the spread never changes); the
# model's collars came within 2.4 cm of each other (10 cm usually, spread 15-43% of the
# median for eight frames) in a jump in-between, where the fit spun the chest 94-111°.
SPREAD_IGNORED, SPREAD_TRUSTED = 0.7, 0.9
FIT_WEIGHT = 100.0               # a trusted frame's pull to the fit's roll against the roll's turn
# What landing_problems accepts.
FLOOR_TOLERANCE = 0.02           # metres
DIRECTION_TOLERANCE = 5.0        # degrees
UPRIGHT_TOLERANCE = 10.0         # degrees
# A bone whose direction turns by more than this between two frames pops: a real take's
# fastest limbs turn a few tens of degrees a frame; the model's raw joints, where a short
# bone shrinks (runtime.evaluation.metrics.bone_stretch), turned a jump in-between's collar
# 110° in one frame (session 15).
POP_TOLERANCE = 90.0             # degrees between neighbouring frames
STANCE_FADE = 45.0               # degrees from the horizontal where a stance offset starts to fade
# Two children of one bone whose reference heads are closer than this fraction of the leg
# length draw no line worth checking (cc-101's collar heads: a few centimetres of sway
# turned their line 94° in a frame without a visible pop).
SIBLING_LINE = 0.1
# A planted foot the rig's leg cannot reach (its legs are proportionally shorter than the
# generated skeleton's on that frame, as Rigify's are) brings the hips down, by at most
# MAX_HIPS_DROP motion metres (scaled to the rig like the motion), and past that a leg
# short of its planted toe lifts the heel (``leg_ik.heel_lifted``), as the foot clean-up's
# legs do. 6 cm until session 21, when the clean-up's own drop was cut from 5 cm to 2:
# the two added up, and a Bandai walk in-between sank 6.6 cm below the take's lowest.
MAX_HIPS_DROP = 0.02
HIPS_DROP_EASE = 0.3             # seconds the drop eases in and out over
# A free foot joint that the rig's leg would put more than this (motion metres) below the
# generated clip's lowest foot joint is solved onto its generated place like a planted one.
# The generated bones stretch and shrink from frame to frame (``metrics.bone_stretch``),
# and the rig's do not: on one frame of a run the rig's foot came 5 cm below the generated
# one, and the clip's one floor offset, set there, left the feet 6-10 cm above the floor
# for the whole stance after it (Bandai, CMU and the built-in armature alike).
BELOW_FLOOR_TOLERANCE = 0.01
# Contact frames a take needs for a foot joint's difference or a foot's pitch to be
# measured on them alone (``fit_take_placement``, ``foot_pitch_offsets``): a fifth of a
# second at the model's 20 fps.
MIN_CONTACT_FRAMES = 4
REACH = 0.999                    # share of thigh + shin a leg is asked to stretch to
# A toe's bone has no joint to point at, so it rides on the foot; where the ball of the
# foot (the toe joint) is on the ground, it bends up instead of pitching below its
# reference pitch against the floor, as toes do when the heel lifts (riding on the
# foot, the built-in character's toes went 4 cm into the floor at a run's toe-off).
# Fully below TOE_GROUNDED of the leg length above the clip's lowest foot joint, not at
# all above TOE_FREE (a kick's pointed foot keeps its toes in line).
TOE_GROUNDED, TOE_FREE = 0.06, 0.18
# A toe bone more than this many degrees from the horizontal in the reference pose has no
# standing pitch to keep and rides on the foot: Character Creator's rest pose lies down
# (its toe bones point up, 84°) and Bandai's right toe bone is built pointing up (90°), and
# there the bend, about the cross of a near-vertical bone with the vertical, swung its
# axis from frame to frame (the toes rolled 50-79° a frame, flapped 54° on Bandai).
TOE_REFERENCE_PITCH_LIMIT = 60.0


@dataclass(frozen=True)
class RigRest:
    """An armature in armature space, bones ordered parents first.

    ``heads``/``orientations`` are the rest pose (``Bone.head_local``/``matrix_local``),
    which Blender's channels are relative to; ``reference_*`` the pose retargeting starts
    from (default: the rest pose). ``movable``: the bone's location can carry root motion
    (not connected, not locked). ``matrix_world``: the object's 4×4 world matrix."""
    names: tuple[str, ...]
    parents: tuple[int, ...]         # index into names, -1 for a root bone
    heads: np.ndarray                # (B, 3)
    orientations: np.ndarray         # (B, 3, 3) rest rotation (matrix_local's 3×3, unit axes)
    connected: tuple[bool, ...]      # use_connect: such a bone cannot be translated
    reference_heads: np.ndarray | None = None          # (B, 3)
    reference_orientations: np.ndarray | None = None   # (B, 3, 3)
    matrix_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    movable: tuple[bool, ...] | None = None

    def __post_init__(self):
        for b, p in enumerate(self.parents):
            if p >= b:
                raise ValueError(f"bone {self.names[b]!r} comes before its parent")
        if self.reference_heads is None:
            object.__setattr__(self, "reference_heads", np.asarray(self.heads, np.float64))
        if self.reference_orientations is None:
            object.__setattr__(self, "reference_orientations",
                               np.asarray(self.orientations, np.float64))
        if self.movable is None:
            object.__setattr__(self, "movable", tuple(not c for c in self.connected))
        object.__setattr__(self, "matrix_world", np.asarray(self.matrix_world, np.float64))

    def index(self, name: str) -> int:
        return self.names.index(name)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        m = self.matrix_world
        return np.asarray(points) @ m[:3, :3].T + m[:3, 3]

    def to_armature(self, points: np.ndarray) -> np.ndarray:
        m = np.linalg.inv(self.matrix_world)
        return np.asarray(points) @ m[:3, :3].T + m[:3, 3]

    def armature_direction(self, world: np.ndarray) -> np.ndarray:
        """A world direction (3,) in armature space, per world unit (the object may be
        scaled or turned)."""
        return np.linalg.solve(self.matrix_world[:3, :3], np.asarray(world, np.float64))

    @property
    def up(self) -> np.ndarray:
        """The world's up (z) in armature space, unit length (3,)."""
        return _unit(self.armature_direction([0.0, 0.0, 1.0]))

    @property
    def object_scale(self) -> float:
        return float(abs(np.linalg.det(self.matrix_world[:3, :3])) ** (1 / 3))


@dataclass
class Retargeted:
    rotations: np.ndarray            # (T, B, 4) basis quaternions (w, x, y, z), sign-continuous
    locations: np.ndarray            # (T, B, 3) basis locations of every bone
    world: np.ndarray                # (T, B, 3, 3) posed orientations, armature space
    heads: np.ndarray                # (T, B, 3) posed heads, armature space
    moved: tuple[int, ...]           # bones whose location channels carry the root motion
    scale: float                     # armature units per motion metre
    carrier: str = ""                # which bone (or the object) carries the root motion, and why
    object_offsets: np.ndarray | None = None   # (T, 3) world shift of the object (moved has OBJECT)
    target: np.ndarray | None = None           # (T, 22, 3) the generated joints, world space
    floor: float = 0.0
    legs_solved: np.ndarray | None = None      # (T, 2) frames whose left/right leg solve_legs turned
    hips_drop: np.ndarray | None = None        # (T,) world units the hips came down (hips_drop)
    foot_pitch: np.ndarray | None = None       # (2,) radians added to the feet's pitch (retarget)


def _kabsch(rest: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) best taking rest directions (K, 3) onto current ones (T, K, 3)."""
    import torch

    from ..motion.pose import kabsch
    return kabsch(torch.from_numpy(np.ascontiguousarray(rest)),
                  torch.from_numpy(np.ascontiguousarray(current))).numpy()


def _twist_angle(rotation: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angles (T,) of rotations (T, 3, 3) that turn about unit ``axis`` (T, 3)."""
    r = rotation
    skew = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1]], -1) / 2
    return np.arctan2((skew * axis).sum(-1), (np.trace(r, axis1=-2, axis2=-1) - 1) / 2)


def _continuous_twist(swing: np.ndarray, directions: np.ndarray,
                      pull: float = TWIST_PULL, target: np.ndarray | None = None,
                      weight: np.ndarray | None = None) -> np.ndarray:
    """Rotations (T, 3, 3) that point the bone like ``swing`` does (along ``directions``
    (T, 3)) with the twist about the bone closest to the previous frame's.

    Carrying the previous frame along the shortest arc to the new direction changes the
    bone by exactly its change of direction (parallel transport); the swing (shortest arc
    from the parent) may differ from that by a twist ``g_t``, and near a half turn it
    flips. The offset from the swing, θ, follows θ_t = u - clip(u, ±step) with
    u = θ_{t-1} - g_t and step = ``twist_step(change of direction, pull)``: the whole
    frame turns by at most its change of direction plus ``pull``, and the twist is back to
    the parent's when the flips stop.

    ``target`` (T,): the offset a hinge's bend plane asks for (``hinges.twist_to_plane``),
    trusted ``weight`` (T,). θ then moves from u towards ``weight`` of the way from 0 to
    it, by at most ``pull`` plus ``weight`` of ``hinges.TWIST_RATE`` per frame: a bone
    never snaps round, and with no weight this is the rule above."""
    d = _unit(directions)
    frames = len(swing)
    if frames < 2 and target is None:
        return swing
    g, change = _transported_twists(swing, d)
    theta = np.zeros(frames)
    for t in range(frames):
        u = 0.0 if t == 0 else (theta[t - 1] - g[t - 1] + np.pi) % (2 * np.pi) - np.pi
        if target is None:
            step = 0.0 if t == 0 else twist_step(change[t - 1], pull)
            theta[t] = u - min(max(u, -step), step)
            continue
        w = weight[t]
        wanted = w * ((target[t] - u + np.pi) % (2 * np.pi) - np.pi) - (1 - w) * u
        # A bend plane's twist keeps its own rate: with twist_step here the opposed-rest
        # test's thighs twisted more than their swing on 15 frames instead of 10.
        step = pull + w * (hinges.TWIST_RATE - pull)
        theta[t] = u + (wanted if t == 0 else min(max(wanted, -step), step))
    return _axis_angle(d, theta) @ swing


def _spread(directions: np.ndarray) -> np.ndarray:
    """How far apart unit directions (..., K, 3) are: the largest singular value of their
    spread about their mean (0 when they all point the same way)."""
    centred = directions - directions.mean(-2, keepdims=True)
    return np.linalg.svd(centred, compute_uv=False)[..., 0]


def _spread_fit(rest_dirs: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) of a bone with several children: taking its rest child
    directions (K, 3) onto the current ones (T, K, 3) (Kabsch), with the roll about the
    children's mean direction trusted by how spread the children are against the
    motion's median (``SPREAD_IGNORED``, ``SPREAD_TRUSTED``). Where they come together
    the fit's roll is ill-defined and swings (by 85-111° a frame where the model's
    collars met, and back): there the roll follows the trusted frames on either side,
    spread evenly over the frames between them (``_smooth_offsets``), so the chest turns
    at a steady rate instead of spinning."""
    fit = _kabsch(rest_dirs, current)                                         # (T, 3, 3)
    if len(fit) < 2 or not np.isfinite(fit).all():
        return fit
    axis = fit @ _unit(rest_dirs.mean(0))                                     # (T, 3)
    spread = _spread(current)                                                 # (T,)
    ratio = spread / max(float(np.median(spread)), 1e-9)
    trust = np.clip((ratio - SPREAD_IGNORED) / (SPREAD_TRUSTED - SPREAD_IGNORED), 0.0, 1.0)
    if trust.min() >= 1.0:
        return fit
    g, _ = _transported_twists(fit, axis)
    return _axis_angle(axis, _smooth_offsets(g, FIT_WEIGHT * trust)) @ fit


def _smooth_offsets(g: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Offsets θ (T,) about the axis from a fit whose roll turns by ``g`` (T-1,) beyond
    the axis's own turn from frame to frame: those minimising Σ weight·θ² (stay on the
    fit where it is trusted) + Σ (θ_t − θ_{t−1} + g_{t−1})² (the roll's own turn per
    frame). A tridiagonal system (numpy alone: Blender ships no scipy), solved by the
    Thomas algorithm; a small floor on the weight keeps it defined where no frame is
    trusted."""
    frames = len(weight)
    w = np.maximum(weight, 1e-6)
    c = np.concatenate([[0.0], g, [0.0]])           # c[t]: the turn from frame t-1 to t
    diag = w + np.r_[1.0, np.full(frames - 2, 2.0), 1.0]
    rhs = c[1:] - c[:-1]                            # -c_t + c_{t+1} (c is 0 past the ends)
    # Thomas algorithm on -θ_{t-1} + diag_t θ_t - θ_{t+1} = rhs_t.
    scaled, solved = np.zeros(frames), np.zeros(frames)
    scaled[0], solved[0] = -1.0 / diag[0], rhs[0] / diag[0]
    for t in range(1, frames):
        denominator = diag[t] + scaled[t - 1]
        scaled[t] = -1.0 / denominator
        solved[t] = (rhs[t] + solved[t - 1]) / denominator
    theta = np.zeros(frames)
    theta[-1] = solved[-1]
    for t in range(frames - 2, -1, -1):
        theta[t] = solved[t] - scaled[t] * theta[t + 1]
    return theta


def _transported_twists(swing: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame step, the twist (T-1,) about unit ``d`` (T, 3) of ``swing`` (T, 3, 3) from
    the previous frame's carried along the shortest arc to the new direction, and the
    direction's change (T-1,) in radians."""
    carried = _shortest_arc(d[:-1], d[1:]) @ swing[:-1]                     # (T-1, 3, 3)
    g = _twist_angle(swing[1:] @ np.swapaxes(carried, -1, -2), d[1:])        # (T-1,)
    change = np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1.0, 1.0))        # (T-1,)
    return g, change


def twist_step(change: float, extra: float) -> float:
    """The most a bone may twist about itself on a frame whose direction turns by
    ``change`` (radians) for the whole frame's rotation to stay within ``change + extra``.

    The frame's rotation is the shortest arc (by ``change``, about an axis square to the
    bone) then a twist δ about the bone; their axes are square, so the whole turns by α
    with cos(α/2) = cos(change/2) cos(δ/2). A still bone may twist by ``extra``; one that
    swings fast may twist more for the same bound, and one that flips (a half turn) is
    turned through half a turn whatever its twist, so it may take any: its twist lands at
    once instead of unwinding over the next frames (a forearm flipped by the network spun
    24° a frame for 5 frames after it)."""
    if change + extra >= np.pi:
        return np.pi
    return float(2 * np.arccos(min(1.0, np.cos((change + extra) / 2) / np.cos(change / 2))))


def _mapped_children(joint_bones: dict[int, int]) -> dict[int, list[int]]:
    """Nearest mapped descendants of each mapped joint along the HumanML3D tree."""
    out: dict[int, list[int]] = {j: [] for j in joint_bones}
    for j in joint_bones:
        p = _mapped_parent(j, joint_bones)
        if p >= 0:
            out[p].append(j)
    return out


def _mapped_parent(j: int, joint_bones) -> int:
    p = HUMANML3D.parents[j]
    while p >= 0 and p not in joint_bones:
        p = HUMANML3D.parents[p]
    return p


def _leg_length(points: np.ndarray) -> float:
    """Mean of both legs' hip-knee-ankle length for (..., 22, 3) positions."""
    total = 0.0
    for leg in (LEFT_LEG, RIGHT_LEG):
        segs = np.linalg.norm(points[..., leg[1:], :] - points[..., leg[:-1], :], axis=-1)
        total += float(segs.sum(-1).mean())
    return total / 2


def _rest_joints(rest: RigRest, joint_bones: dict[int, int]) -> np.ndarray:
    """The mapped joints' reference heads (22, 3), zeros for unmapped joints."""
    points = np.zeros((HUMANML3D.num_joints, 3))
    for j, b in joint_bones.items():
        points[j] = rest.reference_heads[b]
    return points


def world_units_per_metre(rest: RigRest, joint_bones: dict[int, int]) -> float:
    """World units a metre is on this rig, for the checks' distances: its legs in the
    reference pose (in the world, object scale included) against HumanML3D's template
    legs, as ``retarget`` scales a motion onto it. A BVH imported at Blender's default
    scale stands 24 units tall (14 units a metre), so each centimetre the checks said was
    a fourteenth of one of the character's (a kept foot read 5.2 "cm" under an edit's
    floor). A rig within a factor of two of that is taken as built in metres (a child, a
    giant, Bandai's shorter legs): 1, so the figures are the scene's own centimetres, as
    an animator measures them; 1 too where a leg has no bones."""
    if not all(j in joint_bones for j in LEFT_LEG + RIGHT_LEG):
        return 1.0
    points = rest.to_world(_rest_joints(rest, joint_bones))       # the legs' are all mapped
    lengths = np.asarray(HUMANML3D.bone_lengths)
    template = float(np.mean([lengths[list(leg[1:])].sum() for leg in (LEFT_LEG, RIGHT_LEG)]))
    ratio = max(_leg_length(points), 1e-9) / template
    return 1.0 if 0.5 <= ratio <= 2.0 else ratio


def directing_children(rest: RigRest, joint_bones: dict[int, int]) -> dict[int, list[int]]:
    """Per mapped joint, the mapped children whose reference head is far enough from the
    joint's to mark a direction (co-located ones mark none)."""
    heads = rest.reference_heads
    tiny = COLOCATED * max(_leg_length(_rest_joints(rest, joint_bones)), 1e-9)
    return {j: [k for k in kids if np.linalg.norm(heads[joint_bones[k]] - heads[joint_bones[j]]) > tiny]
            for j, kids in _mapped_children(joint_bones).items()}


def joint_deltas(joints: np.ndarray, rest: RigRest, joint_bones: dict[int, int],
                 guides: dict[int, np.ndarray] | None = None,
                 foot_pitch=None, held: dict[int, np.ndarray] | None = None
                 ) -> dict[int, np.ndarray]:
    """Delta rotation (T, 3, 3) from the reference pose of every mapped joint's bone, for
    positions (T, 22, 3) already in the rig's armature space.

    ``guides``: bone -> (T, 3, 3) armature-space orientations the bone has now (an edit's
    existing animation); a single-child bone then turns from that pose, not from its
    parent's, so it keeps the twist the animation gives it. Upper arms and thighs take
    their twist from the elbow's and knee's bend plane where those are bent, about the
    hinge axis the rig's reference pose, or the guiding animation, has
    (``runtime.retarget.hinges``); forearms and shins then only bend from there.
    ``foot_pitch`` (2,): radians added to the left and right foot's pitch
    (``foot_pitch_offsets``). ``held``: the unmapped bones' relations an edit keeps
    (``held_relations``); a single-child bone whose child hangs from it through such bones
    aims that child's head, where they put it, at the generated joint (``_held_offset``)."""
    guides = guides or {}
    pitch = _foot_pitches(foot_pitch)
    up = rest.up
    children = directing_children(rest, joint_bones)
    frames = len(joints)
    deltas: dict[int, np.ndarray] = {}
    heads = rest.reference_heads

    guide = {j: guides[b] @ rest.reference_orientations[b].T
             for j, b in joint_bones.items() if b in guides}                      # deltas
    guided_pairs = {upper: (guide[upper], guide[joint]) for upper, joint, _, _ in hinges.CHAINS
                    if upper in guide and joint in guide}
    bending = {h.upper: h for h in hinges.hinges({j: heads[b] for j, b in joint_bones.items()},
                                                 children, guided_pairs)}
    bent = {h.joint: h for h in bending.values()}
    for j in [j for j in range(HUMANML3D.num_joints) if j in joint_bones]:  # parents first
        parent = _mapped_parent(j, joint_bones)
        inherited = deltas[parent] if parent >= 0 else np.broadcast_to(np.eye(3), (frames, 3, 3))
        kids = children[j]
        head = heads[joint_bones[j]]
        current = joints[:, kids] - joints[:, j:j + 1]                          # (T, K, 3)
        if j in pitch:
            current = stance_pitched(current, up, pitch[j])
        if len(kids) > 1:
            rest_dirs = _unit(np.stack([heads[joint_bones[k]] - head for k in kids]))
            deltas[j] = _spread_fit(rest_dirs, _unit(current))
        elif len(kids) == 1 and j in bent:
            # A forearm or shin starts from its upper bone as the guiding animation has it
            # bent (no guide: as at the reference), bends about the upper bone's hinge axis
            # to the new bend, and takes the shortest arc for what is left off the hinge:
            # its twist is its upper bone's, never a flip.
            hinge = bent[j]
            pair = guided_pairs.get(hinge.upper)
            base = inherited if pair is None else inherited @ np.swapaxes(pair[0], -1, -2) @ pair[1]
            offset = heads[joint_bones[kids[0]]] - head
            base = hinges.bend_about_hinge(base, hinges.carried(deltas[hinge.upper], hinge.axis),
                                           joints[:, j] - joints[:, hinge.upper], base @ offset,
                                           current[:, 0])
            # Its twist may turn by as much as its upper bone's plus as much again for
            # what is off the hinge (``LOWER_TWIST_STEP``), no more: starting from a guiding
            # animation whose own leg jumped (a leg solved onto a planted foot while the
            # 4-step model's knee jumped) the bend would otherwise turn the shin about
            # itself by 45 degrees in a frame (cc-101's in-between).
            deltas[j] = _continuous_twist(_shortest_arc(base @ offset, current[:, 0]) @ base,
                                          current[:, 0], pull=LOWER_TWIST_STEP)
        elif len(kids) == 1:
            base = guide.get(j, inherited)
            offset = _held_offset(rest, joint_bones[j], joint_bones[kids[0]], held or {})
            predicted = (base @ offset if offset.ndim == 1
                         else np.einsum("tij,tj->ti", base, offset))            # (T, 3)
            swing = _shortest_arc(predicted, current[:, 0]) @ base
            target = weight = None
            if j in bending:             # an upper arm or thigh: its twist from the bend plane
                hinge = bending[j]
                lower = joints[:, hinge.end] - joints[:, kids[0]]               # (T, 3)
                target, weight = hinges.twist_to_plane(swing, hinge, current[:, 0], lower,
                                                       deltas.get(hinge.body, inherited))
            deltas[j] = _continuous_twist(swing, current[:, 0], target=target, weight=weight)
        elif j in (HUMANML3D.feet_left[1], HUMANML3D.feet_right[1]):
            deltas[j] = _grounded_toe(inherited, rest, joint_bones, joints, j)
        else:
            deltas[j] = np.array(inherited)
        if not np.isfinite(deltas[j]).all():     # e.g. an all-zero Kabsch input: keep the parent's
            deltas[j] = np.where(np.isfinite(deltas[j]), deltas[j], np.array(inherited))
    return deltas


def _held_offset(rest: RigRest, bone: int, child: int, held: dict[int, np.ndarray]):
    """The offset (3,, or (T, 3) where ``held`` turns a bone between) from ``bone``'s head
    to ``child``'s, reference pose, armature space, with the unmapped bones between them
    in the relations ``held`` gives them. Character Creator's neck reaches its head through
    an unmapped second neck bone the take bends: aimed by the reference pose's offset, every
    edit of a 007_03 take put the head 13° off the generated neck (QA, session 25)."""
    heads, ref = rest.reference_heads, rest.reference_orientations
    chain = [child]
    while rest.parents[chain[-1]] not in (bone, -1):
        chain.append(rest.parents[chain[-1]])
    chain = chain[::-1]                                   # the bones between, then the child
    if rest.parents[chain[0]] != bone or not any(b in held for b in chain[:-1]):
        return heads[child] - heads[bone]
    # Walk down in the bone's own frame: each head sits at its parent's local offset.
    relation = np.eye(3)                                  # the parent's orientation, own frame
    offset, parent = np.zeros(3), bone
    for b in chain:
        local = ref[parent].T @ (heads[b] - heads[parent])           # in the parent's frame
        offset = offset + np.einsum("...ij,j->...i", relation, local)
        if b != child:
            turn = held[b] if b in held else ref[parent].T @ ref[b]
            relation = relation @ turn
        parent = b
    return np.einsum("ij,...j->...i", ref[bone], offset)


def stance_pitch(joints: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Radians (2,: left, right) below the horizontal of the ankle-to-toe joints (T, 22,
    3, HumanML3D axes) where the toe is on the ground (``contacts`` (T, 4,
    CONTACT_JOINTS)), the median; NaN for a side with fewer than ``MIN_CONTACT_FRAMES``."""
    held = np.asarray(contacts, bool)
    out = np.full(2, np.nan)
    for side, (ankle, toe) in enumerate((HUMANML3D.feet_left, HUMANML3D.feet_right)):
        down = held[:, 2 * side + 1]
        if down.sum() >= MIN_CONTACT_FRAMES:
            out[side] = float(np.median(pitch_of(joints[down, toe] - joints[down, ankle])))
    return out


def foot_pitch_offsets(take: np.ndarray, motion: np.ndarray | None = None) -> np.ndarray:
    """``retarget(foot_pitch=...)``: radians (2,) to pitch each generated foot by so it
    stands as the rig's take does, from the take's ``stance_pitch`` ``take`` and the
    generated motion's ``motion`` (where it has none, the motions' usual
    ``STANDING_FOOT_PITCH``); 0 for a side the take does not show.

    The bones turn onto the generated directions, and for the foot that carries the
    motion's skeleton into the rig: the model stands its ankle joint 40° above the toe
    joint, CMU's BVH rig stands at 13° (its ankle joint sits lower in the foot), so a
    generation or an edit on a CMU take stood on tiptoe, the heels 3-6 cm up. Against the
    generated motion's own stance, not the usual one: so a rig whose take was generated
    here keeps its stance, generation after generation, instead of drifting by the
    model's few degrees each time."""
    motion = np.full(2, np.nan) if motion is None else np.asarray(motion, np.float64)
    motion = np.where(np.isfinite(motion), motion, np.radians(STANDING_FOOT_PITCH))
    take = np.asarray(take, np.float64)
    return np.where(np.isfinite(take), take - motion, 0.0)


def stance_pitched(vectors: np.ndarray, up: np.ndarray, radians: float) -> np.ndarray:
    """Feet (ankle to toe, (..., 3)) ``pitched`` by a stance offset of ``radians``
    (``foot_pitch_offsets``), the offset whole up to ``STANCE_FADE`` degrees from the
    horizontal and fading (smoothstep) to none at straight down or up. A vertical foot has
    no heading: pitched by the whole offset, a foot passing through vertical (a kneel's
    tucked toes on a CMU take, whose stance offset is -27°) jumped from one side to the
    other, 100-109° in one frame. Over the 45° of the fade an offset up to 30° keeps the
    turned pitch rising with the foot's own."""
    angle = np.abs(pitch_of(vectors, up))
    x = np.clip((angle - np.radians(STANCE_FADE)) / np.radians(90.0 - STANCE_FADE), 0.0, 1.0)
    return pitched(vectors, up, radians * (1.0 - x * x * (3.0 - 2.0 * x)))


def _foot_pitches(foot_pitch) -> dict[int, float]:
    """{ankle joint: radians} of ``foot_pitch`` (2,) or None, zeros left out."""
    if foot_pitch is None:
        return {}
    return {ankle: float(d) for ankle, d in zip((HUMANML3D.feet_left[0], HUMANML3D.feet_right[0]),
                                                np.asarray(foot_pitch, np.float64)) if d}


def _grounded_toe(inherited: np.ndarray, rest: RigRest, joint_bones: dict[int, int],
                  joints: np.ndarray, toe: int) -> np.ndarray:
    """The delta (T, 3, 3) of toe joint ``toe``'s bone: its foot's ``inherited``, turned up
    about the floor's horizontal where that pitches the bone below its reference pitch,
    by as much of the difference as the ball of the foot is grounded (``TOE_GROUNDED``,
    ``TOE_FREE``; ``joints`` (T, 22, 3) in armature space). A bone that stands steeper
    than ``TOE_REFERENCE_PITCH_LIMIT`` in the reference pose rides on the foot."""
    up = rest.up                                                             # armature space
    along = _unit(rest.reference_orientations[joint_bones[toe]][:, 1])       # the bone's Y axis
    if abs(along @ up) > np.sin(np.radians(TOE_REFERENCE_PITCH_LIMIT)):
        return np.array(inherited)
    now = inherited @ along                                                   # (T, 3)
    lowest = (joints[:, list(FOOT_JOINTS)] @ up).min()
    height = (joints[:, toe] @ up - lowest) / max(_leg_length(_rest_joints(rest, joint_bones)), 1e-9)
    grounded = np.clip((TOE_FREE - height) / (TOE_FREE - TOE_GROUNDED), 0.0, 1.0)  # (T,)
    below = np.arcsin(np.clip(along @ up, -1, 1)) - np.arcsin(np.clip(now @ up, -1, 1))
    axis = np.cross(now, up)                                                  # (T, 3)
    width = np.linalg.norm(axis, axis=-1)
    angle = np.where(width > 1e-6, grounded * np.maximum(below, 0.0), 0.0)   # (T,)
    axis = axis / np.maximum(width, 1e-12)[:, None]
    # Within 30° of vertical (a foot pointed 60-80° at a toe-off) the cross turns with any
    # small change of heading, and the bend about it swung the toe 70-87° a frame (Bandai):
    # there the bend keeps the axis of the nearest frame whose bone is further from it.
    steady = np.flatnonzero(width >= 0.5)
    if 0 < len(steady) < len(axis):
        frames = np.arange(len(axis))
        nearest = steady[np.abs(frames[:, None] - steady[None]).argmin(1)]    # (T,)
        axis = axis[nearest]                       # a steady frame's nearest is itself
    return _axis_angle(axis, angle) @ inherited


def _heads(rest: RigRest, joint_bones: dict[int, int], deltas: dict[int, np.ndarray],
           heads: np.ndarray, chain: tuple[int, ...]) -> list[np.ndarray]:
    """Heads (T, 3) of the bones of joints ``chain`` (hip, knee, ankle[, toe]) from the
    hip's head in ``heads`` and ``deltas``: each head is its parent joint's head plus the
    parent's delta applied to the reference offset (unmapped bones in between turn with
    their parent, as ``propagate_unmapped`` has them)."""
    ref = rest.reference_heads
    out = [heads[:, joint_bones[chain[0]]]]
    for parent, child in zip(chain[:-1], chain[1:]):
        offset = ref[joint_bones[child]] - ref[joint_bones[parent]]
        out.append(out[-1] + deltas[parent] @ offset)
    return out


def _partial(turn: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3): ``weight (T,)`` of each rotation's angle about its axis."""
    r = turn
    skew = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1]], -1) / 2                     # sin(angle) axis
    sin = np.linalg.norm(skew, axis=-1)
    angle = np.arctan2(sin, np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))
    axis = np.where((sin > 1e-12)[:, None], skew / np.maximum(sin, 1e-12)[:, None], [1.0, 0, 0])
    angle = np.where(sin > 1e-12, angle, 0.0)
    return _axis_angle(axis, angle * weight)


@dataclass
class LegGoal:
    """Where one leg of the rig is sent (``leg_goals``), armature space."""
    chain: tuple[int, ...]           # joints hip, knee, ankle[, toe] that have bones
    thigh: float                     # the rig's own lengths
    shin: float
    weight: np.ndarray               # (T,) how much the leg is solved
    ankle: np.ndarray                # (T, 3) where the ankle goes
    toe: np.ndarray                  # (T, 3) what the foot points at
    toe_weight: np.ndarray | None = None   # (T,) how much the toe is planted (None: not)
    foot_length: float = 0.0         # the rig's (ankle to toe head)


def leg_goals(joints: np.ndarray, heads: np.ndarray, rest: RigRest,
              joint_bones: dict[int, int], deltas: dict[int, np.ndarray],
              weights: np.ndarray | None = None,
              placed_by: np.ndarray | None = None, foot_pitch=None) -> list[LegGoal]:
    """Per leg with thigh, shin and foot bones, where ``solve_legs`` sends it: the ankle
    and toe joints of ``joints (T, 22, 3)`` (armature space, scaled to the rig), all moved
    by one offset, and a planted toe's ankle at the rig's foot length from it.

    One offset for the whole clip and both legs moves the targets to where the rig's feet
    are on average (the rig's hips may sit higher or lower on its legs than the motion's):
    constant, so a planted foot stays planted, and 0 for the motion's own proportions.
    ``weights (T, 4)``: how much each foot joint (l_ankle, l_toe, r_ankle, r_toe) is
    planted; a leg takes the larger of its two (None: 1 everywhere, no toe planted).
    ``placed_by (T, 4)``: the weights the offset is averaged with, where they are not
    ``weights`` (the feet planted on the ground, not those solved off the floor: on those
    the rig's foot misses by the very dip the solve is there to undo). ``foot_pitch``
    (2,): the radians each foot stands pitched more than the motion's
    (``foot_pitch_offsets``): a planted toe's ankle then sits at that pitch."""
    pitch = _foot_pitches(foot_pitch)
    up = rest.up
    legs = [(hip, knee, ankle, toe) for hip, knee, ankle, toe in (LEFT_LEG + (10,), RIGHT_LEG + (11,))
            if all(j in joint_bones for j in (hip, knee, ankle))]
    offset = np.zeros(3)
    if legs:
        misses = np.stack([_heads(rest, joint_bones, deltas, heads, leg[:3])[2] - joints[:, leg[2]]
                           for leg in legs], 1)                                # (T, L, 3)
        placing = weights if placed_by is None else placed_by
        w = np.ones(misses.shape[:2]) if placing is None else np.stack(
            [np.maximum(placing[:, 2 * s], placing[:, 2 * s + 1])
             for s in (0 if leg[0] == LEFT_LEG[0] else 1 for leg in legs)], 1)
        if w.sum() > 0:
            offset = (misses * w[..., None]).sum((0, 1)) / w.sum()
    joints = joints + offset
    ref = rest.reference_heads
    goals = []
    for hip, knee, ankle, toe in legs:
        side = 0 if hip == LEFT_LEG[0] else 1
        weight = np.ones(len(joints)) if weights is None else np.maximum(
            weights[:, 2 * side], weights[:, 2 * side + 1])
        toe_weight = np.zeros(len(joints)) if weights is None or toe not in joint_bones \
            else weights[:, 2 * side + 1]
        thigh = np.linalg.norm(ref[joint_bones[knee]] - ref[joint_bones[hip]])
        shin = np.linalg.norm(ref[joint_bones[ankle]] - ref[joint_bones[knee]])
        if thigh < 1e-9 or shin < 1e-9:
            continue
        target = joints[:, ankle]
        length = 0.0
        if toe_weight.any():
            # A planted toe holds its place: the ankle goes onto the sphere of the rig's
            # foot length round it (the rig's foot may be longer or shorter than the motion's).
            length = float(np.linalg.norm(ref[joint_bones[toe]] - ref[joint_bones[ankle]]))
            foot = stance_pitched(joints[:, toe] - target, up, pitch.get(ankle, 0.0))  # ankle to toe
            on_toe = joints[:, toe] - length * _unit(foot)
            target = target + toe_weight[:, None] * (on_toe - target)
        chain = (hip, knee, ankle) + ((toe,) if toe in joint_bones else ())
        goals.append(LegGoal(chain, float(thigh), float(shin), weight, target, joints[:, toe],
                             toe_weight if toe_weight.any() else None, length))
    return goals


def _reach_leg(rest: RigRest, joint_bones: dict[int, int], deltas: dict[int, np.ndarray],
               heads: np.ndarray, goal: LegGoal, ankle: np.ndarray, toe: np.ndarray,
               weight: np.ndarray | None, soft: bool = False, front=None) -> None:
    """Turn ``goal``'s leg in ``deltas`` (in place) so that its ankle reaches ``ankle``
    (T, 3) from the hip's head in ``heads`` and its foot points at ``toe``: two-bone IK
    with the rig's lengths, the knee in the plane of the hip, the target and the knee as
    the deltas have it (the generated bend plane); the thigh turns onto the new knee, the
    shin onto the target, then the foot onto the toe, each by the shortest arc applied to
    the bone and everything below it, ``weight (T,)`` of each turn's angle (None: whole).
    Out of reach the leg points straight at the target; with ``soft`` it stretches
    softly near its full length (``leg_ik.soft_extension``). The knee's bend is read as
    ``leg_ik.bend_direction`` reads it: from the leg's own line, pushed towards the toes
    where the leg is straight (there the bend was rounding noise, and a Rigify shin
    swung 51-60° about the leg in one frame at heel strikes)."""
    chain, thigh, shin = goal.chain, goal.thigh, goal.shin

    def turned(turn):
        return turn if weight is None else _partial(turn, weight)
    h, k, a = _heads(rest, joint_bones, deltas, heads, chain)[:3]
    d = ankle - h
    dist = np.linalg.norm(d, axis=-1)
    if soft:
        dist = soft_extension(dist, thigh + shin, soft_start(h, a, thigh + shin))
    dist = np.clip(dist, abs(thigh - shin) + 1e-9, thigh + shin)
    u = _unit(d)
    v = bend_direction(h, k, a, u, toe - ankle, np.full(len(h), thigh), keep_bent=True,
                       front=front)
    cos = np.clip((thigh ** 2 + dist ** 2 - shin ** 2) / (2 * thigh * dist), -1.0, 1.0)
    new_knee = h + thigh * (cos[:, None] * u + np.sqrt(1 - cos ** 2)[:, None] * v)
    turn = turned(_shortest_arc(k - h, new_knee - h))
    for j in chain:
        deltas[j] = turn @ deltas[j]
    h, k, a = _heads(rest, joint_bones, deltas, heads, chain)[:3]
    turn = turned(_shortest_arc(a - k, h + dist[:, None] * u - k))
    for j in chain[1:]:
        deltas[j] = turn @ deltas[j]
    if len(chain) == 4:
        h, k, a, t = _heads(rest, joint_bones, deltas, heads, chain)
        turn = turned(_shortest_arc(t - a, toe - a))
        for j in chain[2:]:
            deltas[j] = turn @ deltas[j]


def solve_legs(joints: np.ndarray, heads: np.ndarray, rest: RigRest,
               joint_bones: dict[int, int], deltas: dict[int, np.ndarray],
               weights: np.ndarray | None = None, *,
               lowered: np.ndarray | None = None,
               placed_by: np.ndarray | None = None, foot_pitch=None) -> dict[int, np.ndarray]:
    """Deltas whose legs reach the ankle joints of ``joints (T, 22, 3)`` (armature space,
    scaled to the rig) from the thigh heads in ``heads (T, B, 3)``, and whose feet point
    at the toe joints, all moved by one offset (``leg_goals``).

    Positions alone give each bone its direction, so a rig whose thigh, shin and foot have
    other proportions than the motion's puts its feet elsewhere (Rigify's: 3.5 cm on
    average). Per leg, ``_reach_leg``: a rig with the motion's proportions is left as it
    was (to rounding). ``weights (T, 4)``: how much each foot joint (l_ankle, l_toe,
    r_ankle, r_toe) is planted: a leg takes that much of each turn (the larger of its
    two), a planted toe puts the ankle at the rig's foot length from it (None: every turn
    whole, the ankle on its joint); ``placed_by`` and ``foot_pitch``: as ``leg_goals``
    takes them.

    ``lowered (T, 3)``: how far the hips come down on each frame (``hips_drop``, armature
    space). There each leg first reaches back to where its ankle and toe were above the
    hips' old place (so a free foot keeps its path, the knee bending, and never goes
    through the floor), then takes its share of the turns from there; frames with no
    drop come out exactly as without it. A leg still short of a planted toe's ankle turns
    the foot about the toe (``leg_ik.heel_lifted``), so the toe holds its place."""
    deltas = dict(deltas)
    goals = leg_goals(joints, heads, rest, joint_bones, deltas, weights, placed_by,
                      foot_pitch)
    front = _front(rest, joint_bones, heads)
    if lowered is not None and np.any(lowered != 0):
        down = np.any(lowered != 0, axis=-1).astype(np.float64)              # (T,)
        own = [_heads(rest, joint_bones, deltas, heads, goal.chain) for goal in goals]
        heads = heads + lowered[:, None]
        for goal, (_, _, ankle, *toe) in zip(goals, own):
            _reach_leg(rest, joint_bones, deltas, heads, goal, ankle,
                       toe[0] if toe else goal.toe, down, soft=True, front=front)
    for goal in goals:
        ankle = goal.ankle
        if goal.toe_weight is not None:
            # Past what the hips came down, a leg short of its planted toe's ankle turns
            # the foot about the toe (the heel lifts), as the clean-up's legs do.
            hip = heads[:, joint_bones[goal.chain[0]]]
            ankle = heel_lifted(ankle, goal.toe, goal.foot_length, hip,
                                REACH * (goal.thigh + goal.shin), goal.toe_weight)
        _reach_leg(rest, joint_bones, deltas, heads, goal, ankle, goal.toe,
                   None if weights is None else goal.weight, front=front)
    return deltas


def _front(rest: RigRest, joint_bones: dict[int, int], heads: np.ndarray):
    """(T, 3) the way the rig's body faces on each frame, armature space (``leg_ik.facing``
    from its hips' heads ``heads`` (T, B, 3), turned back where the object is mirrored);
    None where a hip has no bone."""
    left, right = LEFT_LEG[0], RIGHT_LEG[0]
    if left not in joint_bones or right not in joint_bones:
        return None
    front = facing(heads[:, joint_bones[left]], heads[:, joint_bones[right]], rest.up)
    return -front if np.linalg.det(rest.matrix_world[:3, :3]) < 0 else front


def hips_drop(goals: list[LegGoal], hips: np.ndarray, down: np.ndarray, cap: float,
              ease: int) -> np.ndarray:
    """How far (T,) the hips come down along ``down`` (3,) (armature space, per unit of
    drop) for each solved leg to reach its ankle goal from the hip's head, ``hips``
    giving each leg's hip head (T, L, 3): at most ``cap``, weighted by how much the leg is
    solved, eased in and out over ``ease`` frames on either side (``covering_ease``), so
    the body never pops. 0 where every leg reaches (within ``REACH`` of thigh + shin)."""
    from ..motion.foot_cleanup import covering_ease
    need = np.zeros(len(hips))
    vv = float(down @ down)
    for leg, goal in enumerate(goals):
        # The smaller s >= 0 with |ankle - (hip + s down)| = REACH (thigh + shin).
        delta = goal.ankle - hips[:, leg]                                    # (T, 3)
        reach = REACH * (goal.thigh + goal.shin)
        along = delta @ down
        gap = (delta * delta).sum(-1) - reach ** 2
        root = along ** 2 - vv * gap
        s = np.where(root >= 0, (along - np.sqrt(np.maximum(root, 0.0))) / vv, cap)
        s = np.where(gap > 0, np.clip(s, 0.0, cap), 0.0)
        need = np.maximum(need, goal.weight * s)
    return covering_ease(np.minimum(need, cap), ease)


def planted_legs(planted: np.ndarray, blend: int = 4) -> np.ndarray:
    """Weights (T, 4) for ``retarget(planted=...)`` from planted foot joints (T, 4) in the
    clean-up's order (l_ankle, l_toe, r_ankle, r_toe; ``FootCleanup.planted``): 1 where
    the joint holds its place, easing to 0 over ``blend`` frames on either side, so the
    leg solve never pops."""
    planted = np.asarray(planted, bool)
    out = planted.astype(np.float64)
    if blend <= 0:
        return out
    t = np.arange(len(planted))
    for c in range(planted.shape[1]):
        on = np.flatnonzero(planted[:, c])
        if len(on):
            x = np.clip(1.0 - np.abs(t[:, None] - on[None]).min(axis=1) / (blend + 1.0), 0, 1)
            out[:, c] = x * x * (3 - 2 * x)
    return out


def below_generated_floor(rest: RigRest, joint_bones: dict[int, int], heads: np.ndarray,
                          world_joints: np.ndarray, tolerance: float) -> np.ndarray:
    """(T, 4) bool in ``planted``'s column order (``CONTACT_JOINTS``): where the rig's
    foot joint, its heads ``heads`` (T, B, 3, armature space, before any leg is solved),
    is more than ``tolerance`` (world units) below the lowest foot joint of the generated
    ``world_joints`` (T, 22, 3, world space, scaled to the rig) over the whole clip."""
    floor = world_joints[:, list(FOOT_JOINTS), 2].min()
    below = np.zeros((len(heads), len(CONTACT_JOINTS)), bool)
    for column, joint in enumerate(CONTACT_JOINTS):
        if joint in joint_bones:
            below[:, column] = rest.to_world(heads[:, joint_bones[joint]])[:, 2] < floor - tolerance
    return below


def planted_at(planted: np.ndarray, times: np.ndarray, blend: int = 4) -> np.ndarray:
    """``retarget(planted=...)`` weights (M, 4) for frames at fractional source frames
    ``times (M,)`` (the frames ``resample`` / the edits interpolate the joints at), from
    ``planted (T, 4)`` of the source (``FootCleanup.planted``): each frame takes its
    nearest source frame's flags (a planted joint holds one place, so there is nothing to
    interpolate), then ``planted_legs`` eases them over ``blend`` source frames, counted
    at the new rate."""
    planted = np.asarray(planted, bool)
    times = np.asarray(times, np.float64)
    nearest = np.clip(np.rint(times), 0, len(planted) - 1).astype(int)
    step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    return planted_legs(planted[nearest], max(int(round(blend / max(step, 1e-9))), 1))


def solved_leg_joints(legs_solved: np.ndarray | None, frames: int) -> np.ndarray:
    """(T, 22) bool: the joints whose bone (joint to its directing child: thigh, shin,
    foot) ``solve_legs`` turned on each frame (``Retargeted.legs_solved``, left and right).
    There the bone leaves the generated direction on purpose, to reach the planted joint
    with the rig's own leg lengths."""
    out = np.zeros((frames, 22), bool)
    if legs_solved is not None:
        for side, leg in enumerate((LEFT_LEG, RIGHT_LEG)):
            out[:, list(leg)] = np.asarray(legs_solved, bool)[:frames, side, None]
    return out


def _pose(rest: RigRest, world: np.ndarray, targets: dict[int, np.ndarray]):
    """Heads (T, B, 3) and basis locations (T, B, 3) for posed orientations ``world`` and
    head targets of the moved bones; every other head keeps its reference offset from its
    parent."""
    frames, bones = world.shape[:2]
    heads = np.zeros((frames, bones, 3))
    locations = np.zeros((frames, bones, 3))
    ref_h, ref_o = rest.reference_heads, rest.reference_orientations
    for b in range(bones):
        p = rest.parents[b]
        rb = rest.orientations[b]
        if p < 0:
            predicted = np.broadcast_to(ref_h[b], (frames, 3))
        else:
            frame_ref = world[:, p] @ ref_o[p].T                                 # (T, 3, 3)
            predicted = heads[:, p] + frame_ref @ (ref_h[b] - ref_h[p])
        heads[:, b] = targets[b] if b in targets and rest.movable[b] else predicted
        if rest.connected[b]:
            continue                          # Blender ignores a connected bone's location
        # Blender: head = h_p + W_p R_p^T ((rest_b - rest_p) + R_b loc), solved for loc
        if p < 0:
            offset = heads[:, b] - rest.heads[b]
        else:
            frame_rot = world[:, p] @ rest.orientations[p].T
            offset = (np.einsum("tji,tj->ti", frame_rot, heads[:, b] - heads[:, p])
                      - (rest.heads[b] - rest.heads[p]))
        locations[:, b] = offset @ rb
    return heads, locations


def propagate_unmapped(rest: RigRest, world: np.ndarray, mapped,
                       held: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """Orientations (T, B, 3, 3) of bones not in ``mapped`` from their parents' (in place):
    they keep their reference relation to their parent, or the one ``held`` gives them
    (bone -> (T, 3, 3): the parent's orientation transposed times the bone's, armature
    space; a root bone's own orientation), as an edit's take has them."""
    mapped, held = set(mapped), held or {}
    ref = rest.reference_orientations
    for b, p in enumerate(rest.parents):
        if b in mapped:
            continue
        relation = held[b] if b in held else (ref[p].T @ ref[b] if p >= 0 else ref[b])
        world[:, b] = world[:, p] @ relation if p >= 0 else relation
    return world


def held_relations(rest: RigRest, joint_bones: dict[int, int], names: list[str],
                   orientations: np.ndarray) -> dict[int, np.ndarray]:
    """What ``propagate_unmapped`` holds for an edit: each unmapped bone above a mapped one
    keeps the relation to its parent that the take gives it. ``orientations`` (F, K, 3, 3):
    the armature-space orientations of bones ``names`` on each frame: the ``held_bones``
    and the mapped ones.

    A take's unmapped root can stand turned from its rest (Character Creator's RL_BoneRoot
    carries a quarter turn that the hips undo): at the reference relation the new keys put
    the quarter turn on the hips instead, and the joins, fading each channel on its own,
    swung the hips through 20 cm between the two ways of holding the same pose."""
    index = {n: k for k, n in enumerate(names)}
    held = {}
    for b in held_bones(rest, joint_bones):
        p = rest.parents[b]
        mine = orientations[:, index[rest.names[b]]]
        if p < 0:
            held[b] = mine
        else:
            held[b] = np.swapaxes(orientations[:, index[rest.names[p]]], -1, -2) @ mine
    return held


def held_bones(rest: RigRest, joint_bones: dict[int, int]) -> list[int]:
    """The unmapped bones an edit holds as its take has them: every unmapped ancestor of a
    mapped bone (their parents are mapped or among them, so the relations can be read)."""
    mapped = set(joint_bones.values())
    above = set()
    for b in mapped:
        p = rest.parents[b]
        while p >= 0:
            if p not in mapped:
                above.add(p)
            p = rest.parents[p]
    return sorted(above)


def basis_rotations(rest: RigRest, world: np.ndarray) -> np.ndarray:
    """Basis quaternions (T, B, 4) that give posed orientations ``world`` (T, B, 3, 3)."""
    import torch

    from ..motion.quaternion import matrix_to_quaternion, qfix
    local = np.empty_like(world)
    for b, p in enumerate(rest.parents):
        rb = rest.orientations[b]
        if p < 0:
            local[:, b] = rb.T @ world[:, b]
        else:
            local[:, b] = rb.T @ rest.orientations[p] @ np.swapaxes(world[:, p], -1, -2) @ world[:, b]
    # Neighbouring keys on the same hemisphere, so interpolation takes the short way.
    return qfix(matrix_to_quaternion(torch.from_numpy(local))).numpy()           # (T, B, 4)


def root_carrier(rest: RigRest, bone: int) -> int:
    """``bone`` or its nearest ancestor whose location can move it; OBJECT when none can."""
    b = bone
    while b >= 0 and not rest.movable[b]:
        b = rest.parents[b]
    return b if b >= 0 else OBJECT


def _carriers(rest: RigRest, hips: int, root_motion: str, root_bone: int | None):
    """(ground bone or None, upper carrier: a bone, OBJECT or None, a sentence saying so).

    The ground bone (root motion on the root) travels along the floor; the upper carrier
    puts the hips at their height on top, or takes the whole path when there is no ground
    bone. A connected or locked hips bone hands its part to its nearest movable ancestor;
    when that is the ground bone itself, the ground bone takes the whole path."""
    names = rest.names
    upper = root_carrier(rest, hips)
    ground = root_bone if root_motion == "ROOT" and rest.movable[root_bone] else None
    if ground is not None and upper == ground:
        upper = None
    if upper is None:
        note = f"root motion on {names[ground]!r}"
    elif upper == OBJECT:
        note = "root motion on the armature object"
    else:
        note = f"root motion on {names[upper]!r}"
    if upper != hips:
        note += f" (the hips bone {names[hips]!r} is connected or locked and cannot move)"
    if ground is not None and upper is not None:
        note += f", travel along the floor on {names[ground]!r}"
    if root_motion == "ROOT" and ground is None:
        note += f" (the root bone {names[root_bone]!r} cannot move)"
    return ground, upper, note


# What comes down with the hips: every joint but the knees, ankles and toes.
_ABOVE_LEGS = [j for j in range(22) if j not in LEFT_LEG[1:] + RIGHT_LEG[1:] + FOOT_JOINTS]


def _is_below(rest: RigRest, bone: int, ancestor: int) -> bool:
    while bone >= 0 and bone != ancestor:
        bone = rest.parents[bone]
    return bone == ancestor


def retarget(joints: np.ndarray, rest: RigRest, joint_bones: dict[int, int], *,
             root_motion: str = "HIPS", root_bone: int | None = None,
             in_rig_space: bool = False, floor: float = 0.0,
             guides: dict[int, np.ndarray] | None = None,
             planted: np.ndarray | None = None, reach: np.ndarray | None = None,
             held: dict[int, np.ndarray] | None = None, foot_pitch=None,
             fps: float = FPS, kept_floor: float | None = None) -> Retargeted:
    """Pose ``rest`` to follow HumanML3D joints (T, 22, 3) in metres.

    ``joint_bones`` maps joint index -> bone index. ``root_motion`` "HIPS" moves the
    pelvis bone (or the nearest ancestor that can move: a connected hips bone cannot);
    "ROOT" moves ``root_bone`` (an unmapped ancestor of the pelvis bone) along the ground
    and the pelvis bone above it. The motion's first pelvis position lands above the rig's
    reference hips, and the lowest foot of the clip on world height ``floor``.
    ``in_rig_space``: the joints are already where the rig's bones should be (HumanML3D
    axes, world units), as when editing the rig's own animation: no scale, shift or floor.
    ``guides``: the orientations (T, 3, 3) bones have now, whose twist they keep
    (``joint_deltas``). ``planted (T, 4)``: how much each foot joint (l_ankle, l_toe, r_ankle, r_toe) holds
    its place on each frame, in [0, 1] (``planted_legs`` of ``FootCleanup.planted``); there
    the leg reaches the planted joint and the foot points at the generated toe (``solve_legs``), whatever
    the rig's leg proportions, so a planted foot stays where the clean-up put it; where
    the rig's leg is too short to reach, the hips and everything above the legs come
    down (``hips_drop``: at most ``MAX_HIPS_DROP`` motion metres, eased over
    ``HIPS_DROP_EASE`` seconds at the joints' frame rate ``fps``; ``Retargeted.hips_drop``
    says how much), and past that a planted toe's heel lifts (``solve_legs``). None:
    positions give directions only, as everywhere else.
    ``reach`` (T, 22, 3, like ``joints``): where the planted legs' ankles and toes go,
    where not ``joints`` (an edit's ``TakePlacement.reach``). ``held``: unmapped bones'
    relations to their parents (T, 3, 3) as the take has them (``held_relations``), which
    they keep instead of the reference pose's. ``foot_pitch`` (2,): radians each foot
    stands pitched more than the motion's (an edit's ``foot_pitch_offsets``), added to the
    generated feet's pitch. ``kept_floor`` (with ``in_rig_space`` and ``planted``): the
    world height of the kept animation's lowest foot joint (``RigWindow.kept_floor``), an
    edit's floor: no foot's place goes below it, and a foot the rig would put more than
    ``BELOW_FLOOR_TOLERANCE`` under it is solved up onto it like a planted one (None or
    NaN: the generated clip's own lowest foot, as without an edit).
    """
    missing = missing_joints(joint_bones)
    if missing:
        raise ValueError("these joints have no bone in the bone map: " + ", ".join(missing))
    if root_motion not in ROOT_MOTION_CHOICES:
        raise ValueError(f"root motion goes to one of {ROOT_MOTION_CHOICES}, got {root_motion!r}")
    joints = np.asarray(joints, np.float64)
    if not np.isfinite(joints).all():
        raise ValueError("the motion has non-finite joint positions")
    # The rig's bones keep their lengths and take the motion's directions, and a bone the
    # network shrank to a few centimetres points nowhere in particular on those frames.
    joints = mended_directions(joints)
    hips = joint_bones[PELVIS]
    if root_motion == "ROOT":
        if root_bone is None:
            raise ValueError("root motion on the root bone needs a root bone")
        # Usually the root is the hips' top ancestor; in constraint rigs (Rigify) it carries
        # the hips through a constraint instead. Either way it must not ride on the hips.
        if _is_below(rest, root_bone, hips):
            raise ValueError(f"bone {rest.names[root_bone]!r} is the hips bone "
                             f"{rest.names[hips]!r} or below it, not a root")
    world_joints = to_blender(joints)                                            # (T, 22, 3)
    frames = len(joints)
    reference_world = rest.to_world(rest.reference_heads)
    rest_joints = np.zeros((22, 3))
    for j, b in joint_bones.items():
        rest_joints[j] = reference_world[b]
    scale, shift = 1.0, np.zeros(3)      # motion points onto the rig: points * scale + shift
    if not in_rig_space:
        rig_legs, motion_legs = _leg_length(rest_joints), _leg_length(world_joints)
        if rig_legs < 1e-9 or motion_legs < 1e-9:
            raise ValueError("the rig's or the motion's legs have no length")
        scale = rig_legs / motion_legs
        # The motion's first pelvis lands above the rig's reference hips.
        shift[:2] = reference_world[hips, :2] - world_joints[0, 0, :2] * scale
    world_joints = world_joints * scale + shift
    local = rest.to_armature(world_joints)                                       # (T, 22, 3)
    if reach is not None and np.shape(reach) != joints.shape:
        raise ValueError(f"reach must be {joints.shape}, got {np.shape(reach)}")
    reach_world = world_joints.copy() if reach is None else \
        to_blender(np.asarray(reach, np.float64)) * scale + shift
    on_kept_floor = in_rig_space and kept_floor is not None and bool(np.isfinite(kept_floor))
    if on_kept_floor:
        # An edit continues its take on the take's ground: the model's new feet may land
        # lower (an Extend's jump, 2.1 cm into a built-in walk's floor, session 24).
        feet = list(FOOT_JOINTS)
        reach_world[:, feet, 2] = np.maximum(reach_world[:, feet, 2], kept_floor)
    reach_local = rest.to_armature(reach_world)                                  # (T, 22, 3)

    deltas = joint_deltas(local, rest, joint_bones, guides, foot_pitch, held)
    bone_joint = {b: j for j, b in joint_bones.items()}

    def orient(deltas):
        world = np.empty((frames, len(rest.names), 3, 3))
        for b, j in bone_joint.items():
            world[:, b] = deltas[j] @ rest.reference_orientations[b]
        return propagate_unmapped(rest, world, bone_joint, held)

    world = orient(deltas)
    names = rest.names
    ground, upper, note = _carriers(rest, hips, root_motion, root_bone)
    predicted, _ = _pose(rest, world, {})
    solved = None
    if planted is not None:
        planted = np.clip(np.asarray(planted, np.float64), 0.0, 1.0)
        if planted.shape != (frames, 4):
            raise ValueError(f"planted must be ({frames}, 4), got {planted.shape}")
        # The hips sit on the generated pelvis (below), so the thighs' heads are where
        # the rig's proportions put them; the legs then reach the generated ankles and
        # aim the feet at the generated toes.
        pelvis = rest.to_armature(world_joints[:, 0])
        heads = predicted + (pelvis - predicted[:, hips])[:, None]
        # The legs' one target offset (``leg_goals``) is averaged over the feet really on
        # the ground; in the rig's own space there is none: the generated feet are where
        # the rig's go, and no floor offset follows to undo a shift (the built-in
        # character's in-between feet went 3-5 cm below the generated ones).
        on_ground = np.zeros_like(planted) if in_rig_space else planted
        # (Against the places as moved onto a kept floor: no lower than it.)
        planted = np.maximum(planted, planted_legs(below_generated_floor(
            rest, joint_bones, heads, reach_world, BELOW_FLOOR_TOLERANCE * scale)))
        down = rest.armature_direction([0.0, 0.0, -1.0])                     # per world unit
        goals = leg_goals(reach_local, heads, rest, joint_bones, deltas, planted, on_ground,
                          foot_pitch)
        drop = hips_drop(goals, np.stack([heads[:, joint_bones[g.chain[0]]] for g in goals], 1)
                         if goals else np.zeros((frames, 0, 3)), down, MAX_HIPS_DROP * scale,
                         int(round(HIPS_DROP_EASE * fps)))
        deltas = solve_legs(reach_local, heads, rest, joint_bones, deltas, planted,
                            lowered=drop[:, None] * down, placed_by=on_ground,
                            foot_pitch=foot_pitch)
        solved = (np.maximum(planted[:, [0, 2]], planted[:, [1, 3]]) > 0) | (drop > 0)[:, None]
        world = orient(deltas)
        predicted, _ = _pose(rest, world, {})
        # The generated body above the legs comes down with the hips (the path and trunk
        # checks compare with it); the legs' joints stay where the feet go.
        world_joints[:, _ABOVE_LEGS, 2] -= drop[:, None]
    linear = rest.matrix_world[:3, :3]

    def place(pelvis_world):
        """Heads and locations (armature) putting the hips on ``pelvis_world`` (T, 3): the
        ground bone takes the horizontal travel, the upper carrier (a bone or the object)
        what is left; heads also in world space."""
        pelvis = rest.to_armature(pelvis_world)
        targets, offsets = {}, None
        if ground is not None:
            shift = pelvis - predicted[:, hips]
            if upper is not None:           # horizontal in the world
                flat = shift @ linear.T
                flat[:, 2] = 0.0
                shift = flat @ np.linalg.inv(linear).T
            targets[ground] = predicted[:, ground] + shift
        heads, locations = _pose(rest, world, targets)
        if upper == OBJECT:
            offsets = pelvis_world - rest.to_world(heads[:, hips])
        elif upper is not None:
            targets[upper] = heads[:, upper] + (pelvis - heads[:, hips])
            heads, locations = _pose(rest, world, targets)
        shown = rest.to_world(heads)
        if offsets is not None:
            shown = shown + offsets[:, None]
        return targets, offsets, heads, locations, shown

    pelvis_world = world_joints[:, PELVIS].copy()
    targets, offsets, heads, locations, shown = place(pelvis_world)
    if not in_rig_space:
        feet = [joint_bones[j] for j in FOOT_JOINTS if j in joint_bones]
        lift = floor - shown[:, feet, 2].min()
        pelvis_world[:, 2] += lift
        world_joints[..., 2] += lift
        targets, offsets, heads, locations, shown = place(pelvis_world)
    moved = tuple(sorted(b for b in targets if rest.movable[b])) + ((OBJECT,) if offsets is not None else ())
    rotations = basis_rotations(rest, world)
    if not (np.isfinite(rotations).all() and np.isfinite(locations).all()):
        bad = sorted({names[b] for b in np.nonzero(~np.isfinite(rotations).all(axis=(0, 2))
                                                  | ~np.isfinite(locations).all(axis=(0, 2)))[0]})
        raise ValueError("retargeting gave non-finite values for " + ", ".join(bad))
    return Retargeted(rotations, locations, world, heads, moved, scale / rest.object_scale, note,
                      offsets, world_joints, floor, solved, None if solved is None else drop,
                      None if foot_pitch is None else np.asarray(foot_pitch, np.float64))


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between vectors a and b (..., 3)."""
    cos = (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _trunk_drawn_by_rig(landed: np.ndarray, target: np.ndarray, joint_bones: dict[int, int],
                       written: list[int] | None = None) -> np.ndarray:
    """The generated pelvis-to-head line (T, 3) as the rig's own spine would draw it: each
    mapped spine segment along its generated direction with the length it has on the rig.
    A rig whose lower spine is short and upper spine long (CMU's BVH against HumanML3D's)
    draws a bent-forward crouch more upright with every bone exactly on its direction; the
    raw pelvis-to-head lines differ by 20° there and mean nothing about the pose.

    A segment whose parent joint's bone was not ``written`` (joints, when given) keeps its
    landed direction: Edit Upper Body keeps the pelvis bone, which sets the pelvis-to-spine
    segment, while the model is free to tilt that segment (HumanML3D's kept hip joints fix
    the pelvis's yaw and roll, not its pitch); the check is of the bones the edit wrote."""
    chain = [j for j in _path_to(HEAD) if j in joint_bones]
    trunk = np.zeros((len(landed), 3))
    for a, b in zip(chain, chain[1:]):
        landed_segment = landed[:, b] - landed[:, a]
        drawn = target[:, b] - target[:, a] if written is None or a in written else landed_segment
        trunk += np.linalg.norm(landed_segment, axis=-1, keepdims=True) * _unit(drawn)
    return trunk


def _path_to(joint: int) -> list[int]:
    """HumanML3D joints from the pelvis down the tree to ``joint``, both included."""
    path = [joint]
    while HUMANML3D.parents[path[-1]] >= 0:
        path.append(HUMANML3D.parents[path[-1]])
    return path[::-1]


def landing_problems(landed: np.ndarray, target: np.ndarray, rest: RigRest,
                     joint_bones: dict[int, int], *, floor: float | None = 0.0,
                     path: bool = True, joints=None,
                     legs_solved: np.ndarray | None = None,
                     frames=None, foot_pitch=None, pops: bool = True,
                     metre: float = 1.0) -> list[str]:
    """What did not come out right, in words (empty: all checks pass).

    ``landed`` (T, 22, 3): world heads of the mapped joints' bones as Blender evaluated
    them after writing (unmapped joints are ignored); ``target`` (T, 22, 3): the generated
    joints in world space (``Retargeted.target``). Checks: every head finite; the lowest
    foot on ``floor`` (None: no floor check); the hips on the generated path (``path``);
    the trunk (pelvis to head) along the generated one as the rig's spine draws it
    (``_trunk_drawn_by_rig``); and every bone whose joint has one directing child pointing
    along the generated bone (of ``joints`` only, when given: the ones that were written).
    ``legs_solved (T, 2)`` (``Retargeted.legs_solved``): on those frames the solved leg's
    thigh, shin and foot are not checked for direction: ``solve_legs`` turned them off it
    to put the planted foot on its place. Last, every written bone whose direction from its
    parent's head turns more than ``POP_TOLERANCE`` between two frames (a pop,
    ``pop_problems``; solved legs too), named by ``frames`` (the scene frame of each row of
    ``landed``) where given (not with ``pops`` False). ``foot_pitch``
    (``Retargeted.foot_pitch``): the feet are checked against the generated ones pitched
    so. ``metre``: world units per motion metre (``world_units_per_metre``), in which the
    distances are measured and said."""
    mapped = sorted(joint_bones)
    landed = np.asarray(landed, np.float64)
    if not np.isfinite(landed[:, mapped]).all():
        return ["some bones did not land anywhere (non-finite positions)"]
    problems = []
    if floor is not None:
        feet = [j for j in FOOT_JOINTS if j in joint_bones]
        error = (landed[:, feet, 2].min() - floor) / metre
        if abs(error) > FLOOR_TOLERANCE:
            problems.append(f"the lowest foot is {abs(error) * 100:.1f} cm "
                            f"{'above' if error > 0 else 'below'} the floor (z = {floor:g})")
    if path:
        off = np.linalg.norm(landed[:, PELVIS] - target[:, PELVIS], axis=-1).max() / metre
        if off > FLOOR_TOLERANCE:
            problems.append(f"the hips are up to {off * 100:.1f} cm off the generated path")
    drawn = _trunk_drawn_by_rig(landed, target, joint_bones, joints)
    lean = _angles(landed[:, HEAD] - landed[:, PELVIS], drawn).max()
    if lean > UPRIGHT_TOLERANCE:
        problems.append(f"the body is up to {lean:.0f}° off the generated trunk direction "
                        "(not upright)")
    worst = {}
    pitch = _foot_pitches(foot_pitch)
    checked = set(joint_bones if joints is None else joints)
    exempt = solved_leg_joints(legs_solved, len(landed))
    for j, kids in directing_children(rest, joint_bones).items():
        if len(kids) == 1 and j in checked and not exempt[:, j].all():
            k = kids[0]
            wanted = target[:, k] - target[:, j]
            if j in pitch:                           # world space: z up
                wanted = stance_pitched(wanted, np.array([0.0, 0.0, 1.0]), pitch[j])
            error = _angles(landed[:, k] - landed[:, j], wanted)
            error = error[~exempt[:, j]].max()
            if error > DIRECTION_TOLERANCE:
                worst[HUMANML3D.names[j]] = error
    if worst:
        problems.append("bones off the generated direction: " + ", ".join(
            f"{name} {error:.0f}°" for name, error in sorted(worst.items(), key=lambda x: -x[1])))
    if not pops:
        return problems
    return problems + pop_problems(landed, rest, joint_bones, joints=joints, frames=frames)


def sunk_feet_problems(landed: np.ndarray, floor: float, joint_bones: dict[int, int],
                       frames, *, joints=None, metre: float = 1.0) -> list[str]:
    """In words, where the written feet of ``landed`` (T, 22, 3; world heads as Blender
    plays them on scene ``frames``) go more than ``FLOOR_TOLERANCE`` below ``floor``, the
    world height of the kept animation's lowest foot around them (``RigWindow.kept_floor``;
    NaN: no check): an edit's floor is its take's, and its joins blend bone rotations,
    which can swing a foot through it. Written: moved by ``joints`` only, when given (a
    foot or a joint above it on its chain from the pelvis: Edit Upper Body keeps the feet,
    and a take's own foot dipping inside the range is not the edit's); ``metre``: world
    units per motion metre (``world_units_per_metre``)."""
    written = set(joint_bones if joints is None else joints)
    feet = [j for j in FOOT_JOINTS if j in joint_bones and written & set(_path_to(j))]
    if not feet or not np.isfinite(floor):
        return []
    lowest = np.asarray(landed, np.float64)[:, feet, 2].min(axis=1)            # (T,)
    depth = (floor - lowest.min()) / metre
    if depth <= FLOOR_TOLERANCE:
        return []
    frame = frames[int(lowest.argmin())]
    return [f"a foot goes {depth * 100:.1f} cm below the kept animation's lowest foot "
            f"(frame {int(frame)})"]


def pop_problems(landed: np.ndarray, rest: RigRest, joint_bones: dict[int, int], *,
                 joints=None, frames=None) -> list[str]:
    """``landing_problems``' last check alone, in words: the bones (of ``joints`` only,
    when given) that turn more than ``POP_TOLERANCE`` between two frames of ``landed``
    (T, 22, 3), named by ``frames`` (the scene frame of each row) where given. A solved
    leg is checked too: turned onto a planted foot it may leave the generated direction,
    but not in one jump (a foot on a kneeling CMU take flipped 100° about its toe in one
    frame of an in-between and nothing said so)."""
    pops = _pops(np.asarray(landed, np.float64), rest, joint_bones,
                 set(joint_bones if joints is None else joints))
    if not pops:
        return []
    return ["bones that turn more than "
            f"{POP_TOLERANCE:.0f}° between two frames (the animation pops there, "
            "another seed may not): " + ", ".join(
                f"{name} {turn:.0f}° at frame "
                f"{at + 1 if frames is None else int(frames[at + 1])}"
                for name, (turn, at) in pops)]


def _pops(landed: np.ndarray, rest: RigRest, joint_bones: dict[int, int], checked) -> list:
    """[(line, (degrees, frame index))], worst first: the lines between heads that turn more
    than ``POP_TOLERANCE`` between neighbouring frames — from each checked joint to each of
    its mapped children ("spine3→neck"), and between the children of a joint with several
    ("l_collar↔r_collar": a chest that spins about itself moves no child off its line from
    the chest's head by much, but swaps the collars). Children whose reference heads are
    co-located mark no line, nor do siblings closer than ``SIBLING_LINE`` of the leg
    length."""
    names, rest_joints = HUMANML3D.names, _rest_joints(rest, joint_bones)
    short = SIBLING_LINE * _leg_length(rest_joints)
    lines = []
    for joint, kids in directing_children(rest, joint_bones).items():
        if joint not in checked:
            continue
        lines += [(joint, joint, kid, f"{names[joint]}→{names[kid]}") for kid in kids]
        lines += [(joint, a, b, f"{names[a]}↔{names[b]}") for a, b in zip(kids, kids[1:])
                  if np.linalg.norm(rest_joints[a] - rest_joints[b]) >= short]
    found = []
    for owner, start, end, name in lines:
        line = landed[:, end] - landed[:, start]                                 # (T, 3)
        if len(landed) < 2 or (np.linalg.norm(line, axis=-1) < 1e-6).any():
            continue                       # co-located heads: no direction to turn
        turns = _angles(line[1:], line[:-1])                                     # (T-1,)
        if turns.max() > POP_TOLERANCE:
            found.append((name, (float(turns.max()), int(turns.argmax()))))
    return sorted(found, key=lambda item: -item[1][0])


def resample(values: np.ndarray, source_fps: float, target_fps: float,
             frames: int | None = None) -> np.ndarray:
    """Linear resampling of (T, ...) along time from one frame rate to another.

    Positions interpolate linearly without artefacts, so motion is resampled as joints,
    before any rotation is fitted. ``frames`` defaults to covering the same duration."""
    values = np.asarray(values, np.float64)
    if frames is None:
        frames = max(int(round((len(values) - 1) * target_fps / source_fps)) + 1, 1)
    return interpolate_at(values, resample_times(frames, source_fps, target_fps))


def resample_times(frames: int, source_fps: float, target_fps: float) -> np.ndarray:
    """(frames,) fractional source frames that ``resample`` reads for each target frame:
    target frame i is source time i * source_fps / target_fps (not clamped)."""
    return np.arange(frames) * source_fps / target_fps


def interpolate_at(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, ...) at fractional frames ``times`` (M,), clamped to the
    first and last frame."""
    times = np.clip(np.asarray(times, np.float64), 0, len(values) - 1)
    low = np.floor(times).astype(int)
    high = np.minimum(low + 1, len(values) - 1)
    w = (times - low).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[low] * (1 - w) + values[high] * w


def fit_ground_similarity(source: np.ndarray, target: np.ndarray):
    """Yaw about the up axis, uniform scale and translation best taking source points
    (..., 3) onto target points (..., 3), HumanML3D axes (y up). Returns a function."""
    src = np.asarray(source, np.float64).reshape(-1, 3)
    dst = np.asarray(target, np.float64).reshape(-1, 3)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    # 2-D Procrustes in the ground plane (x, z); height only scales and shifts.
    sxz, dxz = a[:, [0, 2]], b[:, [0, 2]]
    cross = (sxz[:, 0] * dxz[:, 1] - sxz[:, 1] * dxz[:, 0]).sum()
    dot = (sxz * dxz).sum()
    angle = np.arctan2(cross, dot)
    c, s = np.cos(angle), np.sin(angle)
    # rotation about y taking (x, z) by angle in the x-z plane
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    rotated = a @ rot.T
    scale = (rotated * b).sum() / max((rotated * rotated).sum(), 1e-12)

    def apply(points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, np.float64) - mu_s) @ rot.T * scale + mu_d
    return apply


@dataclass(frozen=True)
class TakePlacement:
    """Where an edit's motion joints go on the rig's take (``fit_take_placement``)."""
    similarity: object               # joints (..., 3) -> the similarity's placement
    ratio: float                     # the take's leg length over the placed one
    offset: float                    # the pelvis height map's constant (take units)
    feet: np.ndarray                 # (4,) CONTACT_JOINTS: the take's foot heights minus the map's
    floor: float = 0.0               # the take's ground: its lowest foot joint's 5th percentile

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Joints (T, 22, 3), each frame lifted as a whole (directions unchanged) so that
        the pelvis stands at the height the rig's legs give the pose."""
        return self._lifted(self.similarity(points))

    def reach(self, points: np.ndarray) -> np.ndarray:
        """``self(points)`` with the foot joints where the rig's feet go when they reach
        them (``retarget(reach=...)``): the pelvis map applied to each foot joint's own
        height, plus that joint's difference on the take (the rig's foot is built unlike
        the template's: Bandai's toe joint walks 3 cm higher)."""
        placed = self.similarity(points)                                       # (T, 22, 3)
        out = self._lifted(placed.copy())
        feet = list(CONTACT_JOINTS)
        out[:, feet, 1] = self.ratio * placed[:, feet, 1] + self.offset + self.feet
        return out

    def on_the_floor(self, reach: np.ndarray, planted: np.ndarray,
                     joints=CONTACT_JOINTS) -> tuple[np.ndarray, float]:
        """``reach`` (T, 22, 3, from ``self.reach``) with its foot joints moved up or down
        together so that the planted feet stand on the take's ground, and the shift. The
        ground is where the lowest foot joint is: the take's on its frames (``floor``)
        against the planted ones' on frames where ``planted`` (T, 4, CONTACT_JOINTS) holds
        a foot of ``joints`` (the edited ones), 5th percentile each. No foot planted: no
        shift.

        The pelvis map is exact to a millimetre, but the per-joint differences are fitted
        over the window, and where the take crouches the map does not hold for the feet:
        a walk edited into a CMU crouch, with the differences fitted there, planted its
        toes 5 cm below the take's."""
        order = list(CONTACT_JOINTS)
        columns = [order.index(j) for j in joints if j in order]
        held = np.asarray(planted)[:, columns] > 0.5                            # (T, K)
        if not held.any():
            return reach, 0.0
        heights = reach[:, [order[k] for k in columns], 1]                      # (T, K)
        lowest = np.where(held, heights, np.inf).min(-1)[held.any(-1)]        # (planted frames,)
        shift = self.floor - float(np.percentile(lowest, 5))
        out = reach.copy()
        out[:, order, 1] += shift
        return out, shift

    def _lifted(self, placed: np.ndarray) -> np.ndarray:
        placed[..., 1] += ((self.ratio - 1.0) * placed[:, PELVIS, 1] + self.offset)[:, None]
        return placed


def fit_take_placement(source: np.ndarray, take: np.ndarray,
                       contacts: np.ndarray | None = None) -> TakePlacement:
    """``fit_ground_similarity`` from motion joints ``source`` (T, 22, 3) onto the rig's own
    joints ``take`` (T, 22, 3) on the same frames (HumanML3D axes), then each frame's
    body lifted so that its pelvis stands at the height the rig's legs give that pose.

    The similarity's one scale is the whole body's, but the canonical motion has the
    template's proportions and the rig its own: with the hips on the placed pelvis, CMU's
    longer legs put an in-between's feet 12-15 cm into the floor, and Bandai's 2-4 cm.
    The take's pelvis height is, to a tenth of a millimetre over a walk, the placed one
    times the ratio of the two leg lengths plus a constant; that map is applied to the
    generated pelvis, and the whole frame moves with it (directions unchanged). The feet
    the legs reach follow the same map (``TakePlacement.reach``), plus each foot joint's
    own difference on the take: measured where the take holds that joint on the ground
    (``contacts`` (T, 4) bool, CONTACT_JOINTS, at least ``MIN_CONTACT_FRAMES`` of them),
    since the legs reach a joint only where it is planted and the difference changes with
    the foot's pitch (a swinging foot's joints are not where a planted one's are).
    Elsewhere, over every frame."""
    similarity = fit_ground_similarity(source, take)
    placed = similarity(source)
    take = np.asarray(take, np.float64)
    ratio = _leg_length(take) / max(_leg_length(placed), 1e-12)
    offset = float(np.mean(take[:, PELVIS, 1] - ratio * placed[:, PELVIS, 1]))
    feet = list(CONTACT_JOINTS)
    apart = take[:, feet, 1] - ratio * placed[:, feet, 1] - offset                # (T, 4)
    differences = apart.mean(0)                                                   # (4,)
    if contacts is not None:
        held = np.asarray(contacts, bool)
        for k in range(len(feet)):
            if held[:, k].sum() >= MIN_CONTACT_FRAMES:
                differences[k] = float(np.median(apart[held[:, k], k]))
    floor = float(np.percentile(take[:, feet, 1].min(-1), 5))
    return TakePlacement(similarity, float(ratio), offset, differences, floor)


def complete_joints(partial: np.ndarray) -> np.ndarray:
    """All 22 joints (T, 22, 3) from positions with NaN rows for joints the rig lacks
    (spine segments, collars, neck, toes): interior joints on the line between their
    nearest known parent and child at template-length proportions, end joints continuing
    their parent bone by the template length."""
    from ..motion.pose import children_of
    joints = np.array(partial, np.float64)
    known = ~np.isnan(joints).any(axis=(0, 2))
    lengths = np.asarray(HUMANML3D.bone_lengths)
    children = children_of(HUMANML3D)
    for j in range(22):
        if known[j]:
            continue
        parent = HUMANML3D.parents[j]
        down, length_down = j, 0.0
        while not known[down] and children[down]:
            down = children[down][0]
            length_down += lengths[down]
        if known[down] and parent >= 0:
            w = lengths[j] / max(lengths[j] + length_down, 1e-9)
            joints[:, j] = joints[:, parent] + w * (joints[:, down] - joints[:, parent])
        elif parent >= 0:
            grand = HUMANML3D.parents[parent]
            direction = _unit(joints[:, parent] - joints[:, grand]) if grand >= 0 else 0.0
            joints[:, j] = joints[:, parent] + direction * lengths[j]
        known[j] = True
    return joints

