"""Planted feet: contact-aware clean-up of generated joint positions (numpy only).

Runs after sampling on the 22 joint positions, before retargeting, so every rig gets it.

1. **Contacts** per foot joint (ankle, toe) are the model's own predicted contact channels
   (``FeatureLayout.foot_contact``: l_ankle, l_toe, r_ankle, r_toe) agreed with height: the
   joint is below a height over the floor (MoMask's ``remove_fs`` uses about 6 cm / 3 cm
   for its ankle / toe; HumanML3D's ankle joint sits higher, see ``FootCleanupConfig``).
   Without channels the speed decides too: the step to the next frame below HumanML3D's
   ``foot_detect`` threshold (``feet_thre`` = 0.002 m² per frame, about 4.5 cm; read on a
   path smoothed over about a frame); with them it does not, because the shipped model's
   contact feet glide faster than that; only a run's ends that still move faster than it
   and twice the run's own median go to the swing (``trim_moving_ends``: the model calls a
   foot in contact a frame or two early and late). One-frame gaps are closed and runs shorter than
   ``min_run`` frames ignored (``touch_height`` can grow each run by the frames next to
   it on which the joint still touches the floor; off by default, see there).
2. **Locking**: each run is cut into pieces that one place suits (within ``max_drift`` of
   it, and within the leg's reach from every frame's hip); the joint holds the piece's
   place (its mean position, never below the floor). Between two pieces, or two runs at
   most ``swing_bridge`` frames apart, the correction eases (smoothstep) from the one the
   first needs to the one the next needs (for the toe plus a cubic Hermite part whose end
   slopes cancel its own velocity, so it leaves one place and lands on the next at rest);
   a swing that would move low over the floor is lifted ``step_clearance`` clear of it on
   a half sine: the foot steps from one place to the next instead of sliding. Before the
   first lock and after the last it fades out over at least ``blend`` frames (longer for
   a large correction, ``fade_step``; the toe leaving and reaching the lock at rest), so
   there is no pop. The ankle goes to its target (with the toe's correction where it has none of
   its own, so the foot keeps its orientation); a planted toe holds its place and puts
   the ankle at the foot's length from it; the leg reaches the ankle by
   two-bone IK (hip, knee, ankle) in the knee's generated bend plane with the generated
   thigh and shin lengths (near full stretch a free or swinging leg stretches softly, so
   its knee never snaps straight; a planted one reaches exactly; ``leg_ik``). Where a
   leg cannot reach, the whole body above the legs is lowered by at most
   ``max_pelvis_drop`` (2 cm; smoothed over time, so it never pops either), and past that
   the foot turns about its planted toe towards the hip, the heel lifting (places are
   chosen within ``lock_reach`` of the legs' reach); a free foot keeps its own path
   meanwhile (its knee bends), so it never goes through the floor.
3. Every bone keeps its generated length on every frame (translations and IK only), and
   frames with no lock and no drop come back bit for bit. ``editable`` limits the
   clean-up to generated frames of an edit and blends it toward the kept ones.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from .bone_directions import slerp_directions, smoothstep as _smoothstep, unit as _unit
from .leg_ik import (SOFT_REACH, bend_direction, facing, heel_height, heel_kept,
                     heel_lifted, soft_extension, soft_start)
from .skeleton import CONTACT_JOINTS, FPS, HUMANML3D, LEFT_LEG, PELVIS, RIGHT_LEG, UP_AXIS

# The maths needs numpy and scipy only; the feature glue at the end (``replace_positions``,
# ``clean_motion``) imports ``runtime.motion.features`` (torch) when it is called.

_UP = UP_AXIS
# (hip, knee, ankle, toe) per leg; contact channels 0, 1 are the left ankle and toe,
# 2, 3 the right ones (the order ``extract_features`` writes them in).
LEGS = (LEFT_LEG[:2] + HUMANML3D.feet_left, RIGHT_LEG[:2] + HUMANML3D.feet_right)
FOOT_JOINTS = CONTACT_JOINTS                                       # (7, 10, 8, 11)
_LEG_JOINTS = frozenset(j for leg in LEGS for j in leg[1:])       # what IK moves


@dataclass(frozen=True)
class FootCleanupConfig:
    # A contact channel above this is the model saying "contact".
    contact_probability: float = 0.5
    # Metres over the floor. MoMask's 6 cm / 3 cm, raised for HumanML3D's ankle joint: on
    # the reference clip 012314 the ankle is at 6.5 cm (median) and the toe at 1.5 cm during
    # its contacts, so 6 cm would drop half the real heel contacts. The toe's is the
    # skating measure's CONTACT_HEIGHT (GMD's 5 cm): a toe the model calls in contact below
    # it is on the floor for the measure too.
    ankle_height: float = 0.08
    toe_height: float = 0.05
    # Metres per frame: HumanML3D's foot_detect velocity threshold, the square root of its
    # feet_thre (runtime.motion.features.FOOT_CONTACT_THRESHOLD = 0.002 m², checked by a test).
    max_step: float = float(np.sqrt(0.002))
    speed_smoothing: float = 1.0     # frames: gaussian sigma on the path the speed is read from
    min_run: int = 3                 # frames; shorter contact runs are ignored
    # Metres: a contact whose joint wanders further than this from one place (a shuffle, a
    # pivot, a glide) is locked piece by piece, the foot stepping between the pieces. 30 cm
    # measured best of 10 / 20 / 30 cm on 64 held-out captions from the shipped model.
    max_drift: float = 0.3
    bridge_gap: int = 1              # frames; gaps this short inside a contact are closed
    # Metres (0: off): a contact takes in the frames next to it on which the joint is still
    # this close to the floor (a heel strike or a toe-off is on the ground). Off, because
    # those are the frames on which the foot still moves, and locking them stops it dead:
    # at 5 cm the feet's acceleration was 6-8 % above the sampled motion's (real motions'
    # 10-13 % above their own) and FID 7 % above it, against 2 % below (2-4 % above) and
    # 2 % with it off (shipped model, 640 held-out texts in 3 draws); the toe's 5 cm and
    # a toe that leaves and lands at rest take off most of the skating it took off.
    touch_height: float = 0.0
    # The speed test vetoes a contact the model's channels report too: off, because the
    # shipped model's contact feet glide (6 cm/frame at the median where the skating
    # measure sees them slide, against the test's 4.5), so it kept 4 in 5 of them unlocked.
    speed_with_channels: bool = False
    # Where the channels drive the contacts, a run's first and last frames on which the
    # joint still moves faster than ``max_step`` and twice the run's median speed
    # (centred, on the smoothed path) are left to the swing, down to the run's slowest
    # ``min_run`` frames: the model calls a
    # toe in contact up to two frames before it stops and after it starts, and held
    # there the foot had the rest of the stride to cover in the one or two frames left
    # between the locks (a walk's toe stepped 32 cm in a frame and its knee snapped
    # straight and back at the landing, session 23). False: the runs as the channels give
    # them.
    trim_moving_ends: bool = True
    # Frames: two locks of a foot at most this far apart are joined by one swing whose
    # correction eases from the first lock's to the next one's (no fade to 0 between).
    swing_bridge: int = 30
    step_frames: int = 4             # frames a foot steps between two pieces of one contact
    step_clearance: float = 0.06     # metres: a swing that moves is lifted this clear of the floor
    fade_step: float = 0.02          # metres/frame a fade may add to the foot's own motion
    blend: int = 4                   # frames of ease in and out around each lock
    floor: float = 0.0               # height of the floor (HumanML3D: 0)
    # Metres the body may come down for a leg to reach its planted foot. 5 cm until session
    # 21: the model's contact feet glide, so a foot held at its contact's mean place makes
    # a stride the generated legs cannot span, and the body came down on every step (the
    # pelvis 1.5 cm lower on average over the benchmark's 20 prompts, dipping up to 5 cm a
    # step), and an add-on walk in-between sank below anything in the take (Bandai: 81.6 cm
    # against the take's lowest 88.2; 87.4 with Plant Feet off). At 2 cm, with the places
    # chosen as before (``lock_reach``) and the heel lifted where the leg falls short
    # (``leg_ik.heel_lifted``): the pelvis 0.78 cm lower on average, skating and floating
    # level, foot acceleration +1 % (``benchmarks/foot_cleanup.py --max-pelvis-drop
    # 0.05,0.02``; the README has the rows).
    max_pelvis_drop: float = 0.02
    # Metres the body would have to come down for a leg to reach a place: a contact's place
    # that needs more is not used (the contact is cut into pieces, the foot stepping
    # between them). Of this, the body comes down by ``max_pelvis_drop`` at most; for the
    # rest the foot turns about its planted toe towards the hip (the heel lifts, as at a
    # toe-off). Cutting pieces by the 2-cm drop instead (the benchmark before this field
    # existed) added steps inside contacts (runs 300 -> 312 over the 20 prompts) and
    # floating (0.092 -> 0.114) for no less skating (0.119 -> 0.122).
    lock_reach: float = 0.05
    # A planted toe's foot turns up about the toe where its heel (``leg_ik.heel_height``)
    # would go further below the floor than the generated heel: the toe and the ankle take
    # their places apart, so where the ankle's lay further from the toe's than the foot is
    # long the foot lay flat about the toe, and a landing toe pulled down onto its place
    # took the heel down with it (False: the foot keeps the pitch it is given).
    keep_heels: bool = True
    reach: float = 0.999             # share of thigh + shin a leg may stretch to
    # Share of thigh + shin past which the IK stretches a leg softly (``soft_extension``):
    # near full extension the knee angle a reach needs changes without bound per
    # millimetre, so a target moving past the leg's length snapped the knee straight in
    # one frame (shin turns of 46-47° where the generated leg turned 25-27°, in 2 of 128
    # held-out captions of the 26,250-step model). Only a free or swinging foot stretches
    # softly; a planted one is reached exactly. 1 turns it off.
    soft_reach: float = SOFT_REACH
    # Share of thigh + shin a cleaned leg may stretch past both neighbouring frames: where
    # it stretches further for one frame the ankle comes back towards the hip to that (the
    # knee flicking straight and back, ``leg_snaps``). Held toes put it there: a toe held
    # while the generated foot slides on 10-20 cm stretches the leg up to its release, a
    # foot eased onto its place straightens the leg in the landing frame only. 0.64 flicks
    # a second over 20 prompts' cleaned motions against 0.11 raw and 0.10 for real takes
    # (sessions 23-25; limited since session 26); None: not limited. Never off a planted
    # ankle.
    stretch_peak: float | None = 0.005

    def validate(self) -> None:
        if not 0.0 < self.contact_probability < 1.0:
            raise ValueError(f"contact_probability must be in (0, 1), got {self.contact_probability}")
        for name in ("ankle_height", "toe_height", "max_step", "max_drift"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.speed_smoothing < 0:
            raise ValueError(f"speed_smoothing must be >= 0, got {self.speed_smoothing}")
        if self.min_run < 1 or self.bridge_gap < 0 or self.blend < 0:
            raise ValueError("min_run must be >= 1, bridge_gap and blend >= 0")
        if not 0.0 <= self.max_pelvis_drop <= 0.5:
            raise ValueError(f"max_pelvis_drop must be in [0, 0.5] m, got {self.max_pelvis_drop}")
        if not self.max_pelvis_drop <= self.lock_reach <= 0.5:
            raise ValueError(f"lock_reach must be in [max_pelvis_drop = {self.max_pelvis_drop}, "
                             f"0.5] m, got {self.lock_reach}")
        if not 0.5 < self.reach <= 1.0:
            raise ValueError(f"reach must be in (0.5, 1], got {self.reach}")
        if not 0.5 < self.soft_reach <= 1.0:
            raise ValueError(f"soft_reach must be in (0.5, 1], got {self.soft_reach}")
        if self.stretch_peak is not None and not 0.0 <= self.stretch_peak <= 0.1:
            raise ValueError(f"stretch_peak must be in [0, 0.1] or None, got {self.stretch_peak}")


@dataclass
class FootCleanup:
    joints: np.ndarray               # (T, 22, 3) cleaned
    contacts: np.ndarray             # (T, 4) bool, the contacts found (channel order)
    planted: np.ndarray              # (T, 4) bool, frames on which the joint holds a place
    pelvis_drop: np.ndarray          # (T,) metres the body came down
    runs: int                        # contact runs locked
    unreached: float                 # metres: largest miss of a planted toe (else ankle)


def _hermite_slopes(t: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(n, 3): the part of a cubic Hermite curve at ``t (n,)`` in (0, 1) that gives it
    slope ``start`` (3,) at 0 and ``end`` at 1 (per unit of ``t``), 0 at both ends."""
    t = t[:, None]
    return (t ** 3 - 2 * t ** 2 + t) * start + (t ** 3 - t ** 2) * end


def covering_ease(need: np.ndarray, radius: int) -> np.ndarray:
    """(T,) at least ``need (T,)`` on every frame and eased in and out over ``radius``
    frames on either side (a max filter as wide as the kernel, then a smoothstep kernel):
    a body lowered by it reaches wherever it must and never pops. 0 wherever ``need`` is 0
    within ``radius`` frames; ``radius`` 0 gives ``need`` itself."""
    need = np.asarray(need, np.float64)
    if not need.any() or radius <= 0:
        return need
    kernel = _smoothstep(1.0 - np.abs(np.arange(-radius, radius + 1)) / (radius + 1.0))
    widened = maximum_filter1d(need, 2 * radius + 1, mode="nearest")
    return np.convolve(np.pad(widened, radius, mode="edge"), kernel / kernel.sum(), "valid")


def _check_joints(joints) -> np.ndarray:
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (HUMANML3D.num_joints, 3) or len(joints) < 2:
        raise ValueError(f"foot clean-up takes joints (T >= 2, 22, 3), got {joints.shape}")
    if not np.isfinite(joints).all():
        raise ValueError("foot clean-up: the joints contain NaN or infinite values")
    return joints


def contact_runs(mask: np.ndarray, min_run: int = 1, bridge_gap: int = 0) -> list[tuple[int, int]]:
    """[start, end) runs of True in ``mask (T,)``: gaps of at most ``bridge_gap`` frames
    between two runs are closed first, then runs shorter than ``min_run`` dropped."""
    mask = np.asarray(mask, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    runs = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]
    merged: list[tuple[int, int]] = []
    for start, end in runs:
        if merged and start - merged[-1][1] <= bridge_gap:
            merged[-1] = (merged[-1][0], end)
        else:
            merged.append((start, end))
    return [(a, b) for a, b in merged if b - a >= min_run]


def detect_contacts(joints, channels=None, config: FootCleanupConfig = FootCleanupConfig()
                    ) -> np.ndarray:
    """Foot contacts (T, 4) in channel order (l_ankle, l_toe, r_ankle, r_toe).

    ``channels (T, 4)``: the model's predicted contact channels (raw features); None uses
    height and speed alone (motions without them).
    """
    joints = _check_joints(joints)
    feet = joints[:, list(FOOT_JOINTS)]                                      # (T, 4, 3)
    # Speed on a lightly smoothed path, so that a one-frame jitter does not end a contact.
    path = gaussian_filter1d(feet, config.speed_smoothing, axis=0, mode="nearest") \
        if config.speed_smoothing > 0 else feet
    step = np.linalg.norm(np.diff(path, axis=0), axis=-1)                   # (T-1, 4)
    step = np.concatenate([step, step[-1:]], axis=0)                        # (T, 4)
    limit = np.array([config.ankle_height, config.toe_height] * 2)
    height = feet[..., _UP] - config.floor
    contact = height < limit
    if channels is None or config.speed_with_channels:
        contact &= step < config.max_step
    if channels is not None:
        channels = np.asarray(channels, np.float64)
        if channels.shape != (len(joints), 4):
            raise ValueError(f"contact channels must be ({len(joints)}, 4), got {channels.shape}")
        contact &= channels > config.contact_probability
        if config.trim_moving_ends and not config.speed_with_channels:
            contact = _moving_ends_trimmed(contact, path, config)
    if config.touch_height > 0:
        # A contact takes in every frame next to it on which the joint still touches the
        # floor (the skating measure's height): a heel strike or toe-off is on the ground.
        low = height < np.maximum(limit, config.touch_height)
        for c in range(4):
            seeds = np.zeros(len(joints), bool)
            for a, b in contact_runs(contact[:, c], config.min_run, config.bridge_gap):
                seeds[a:b] = True
            contact[:, c] = False
            for a, b in contact_runs(low[:, c]):
                if seeds[a:b].any():
                    contact[a:b, c] = True
    return contact


def _moving_ends_trimmed(contact: np.ndarray, path: np.ndarray,
                         config: FootCleanupConfig) -> np.ndarray:
    """``contact (T, 4)`` with each run's leading and trailing frames on which the joint's
    centred speed on ``path (T, 4, 3)`` is at least ``max_step`` and twice the run's
    median left out (the speed test alone would unlock most of the shipped model's
    gliding contacts). A run left shorter than ``min_run`` keeps its slowest ``min_run``
    frames in a row instead."""
    padded = np.concatenate([path[:1], path, path[-1:]])
    speed = np.linalg.norm(padded[2:] - padded[:-2], axis=-1) / 2             # (T, 4)
    out = contact.copy()
    for c in range(contact.shape[1]):
        for start, end in contact_runs(contact[:, c], config.min_run, config.bridge_gap):
            run = speed[start:end, c]
            # (a contact that glides all along keeps its glide: only ends faster than
            # twice its median are the swing's)
            slow = np.flatnonzero(run < max(config.max_step, 2.0 * float(np.median(run))))
            first, last = (int(slow[0]), int(slow[-1]) + 1) if len(slow) else (0, 0)
            if last - first < config.min_run:
                window = np.convolve(run, np.ones(config.min_run), "valid")  # (n - min_run + 1,)
                first = int(window.argmin())
                last = first + config.min_run
            out[start:start + first, c] = False
            out[start + last:end, c] = False
    return out


def _split_drifting(points: np.ndarray, run: tuple[int, int], config: FootCleanupConfig,
                    hip=None, reach=None):
    """Pieces of a run that one place each suits: a piece grows while no frame of it is
    further than ``max_drift`` over the ground from the piece's place (its mean) and the
    leg reaches that place from every frame's hip (``hip (T, 3)``, ``reach (T,)``); a piece
    is at least ``min_run`` frames (where none fits, the frame is left free). ``step_frames``
    frames after each piece that the run goes on from are left out: the foot steps there
    from one place to the next."""
    start, end = run
    ground = points[:, [0, 2]]

    def fits(a, b):
        piece = ground[a:b]
        if np.linalg.norm(piece - piece.mean(axis=0), axis=-1).max() > config.max_drift:
            return False
        if hip is None:
            return True
        spot = points[a:b].mean(axis=0)
        spot[_UP] = max(spot[_UP], config.floor)
        return bool((np.linalg.norm(hip[a:b] - spot, axis=-1) <= reach[a:b]).all())

    pieces, anchor = [], start
    while end - anchor >= config.min_run:
        stop = anchor + config.min_run
        if not fits(anchor, stop):
            anchor += 1
            continue
        while stop < end and fits(anchor, stop + 1):
            stop += 1
        pieces.append((anchor, stop))
        anchor = stop + config.step_frames
    return pieces


def _fade(frames: int, correction: np.ndarray, config: FootCleanupConfig) -> int:
    """Frames a correction fades over: ``blend``, longer for a large one, so that the fade
    moves the foot at most ``fade_step`` per frame on top of its own path."""
    if config.blend == 0:
        return 0
    need = 1.5 * float(np.linalg.norm(correction)) / config.fade_step   # smoothstep's peak slope
    return int(min(max(config.blend, np.ceil(need)), frames))


def _lock_targets(points: np.ndarray, mask: np.ndarray, config: FootCleanupConfig,
                  editable: np.ndarray, hip=None, reach=None, at_rest: bool = False):
    """Where one joint should be (T, 3), how much its place matters (T,) and how many
    locks.

    Inside a lock the joint is at the lock's place (its mean position, never below the
    floor). Between two locks at most ``swing_bridge`` frames apart (a swing) the
    correction goes from the one the first lock needs at its last frame to the one the
    next needs at its first, on an ease curve, and the foot is lifted where it would pass
    lower than ``step_clearance`` over the floor: it steps rather than slides. Before the
    first lock and after the last (or around a longer gap) the correction fades out over
    at least ``blend`` frames, as MoMask's ``remove_fs`` interpolates. ``at_rest``: the
    joint also leaves and reaches each lock with no speed (``_hermite_slopes``).
    """
    frames = len(points)
    pieces = [piece for run in contact_runs(mask, config.min_run, config.bridge_gap)
              for piece in _split_drifting(points, run, config, hip, reach)
              if piece[1] - piece[0] >= config.min_run]
    correction = np.zeros((frames, 3))
    weight = np.zeros(frames)
    spots = []
    for start, end in pieces:
        spot = points[start:end].mean(axis=0)
        spot[_UP] = max(spot[_UP], config.floor)
        spots.append(spot)
        correction[start:end] = spot - points[start:end]
        weight[start:end] = 1.0
    for k in range(len(pieces) + 1):
        left = pieces[k - 1] if k > 0 else None
        right = pieces[k] if k < len(pieces) else None
        lo, hi = (left[1] if left else 0), (right[0] if right else frames)
        if hi <= lo:
            continue
        c_out = (spots[k - 1] - points[lo - 1],) if left else None
        c_in = (spots[k] - points[hi],) if right else None
        if left and right and hi - lo <= config.swing_bridge:
            x = (np.arange(lo, hi) - (lo - 1)) / (hi - lo + 1.0)
            w = _smoothstep(x)[:, None]
            swing = (1 - w) * c_out[0] + w * c_in[0]
            if at_rest:
                # The correction's slope at each end cancels the joint's own velocity there:
                # it leaves one place and lands on the next at rest, speeding up while it is
                # lifted, instead of keeping the speed it glided with up to the lock and
                # stopping dead (which slid along the floor on the frames next to a lock).
                n = hi - lo + 1.0
                swing += _hermite_slopes(x, -n * (points[lo] - points[lo - 1]),
                                         -n * (points[hi] - points[hi - 1]))
            # Lift where the step moves fast and low, so the foot steps rather than slides.
            moved = points[lo - 1:hi + 1] + np.concatenate([[c_out[0]], swing, [c_in[0]]])
            speed = np.linalg.norm(moved[2:, [0, 2]] - moved[:-2, [0, 2]], axis=-1) / 2
            height = moved[1:-1, _UP] - config.floor
            bump = np.sin(np.pi * x)
            need = np.where((speed > config.fade_step) & (bump >= 0.5),
                            np.maximum(config.step_clearance - height, 0.0), 0.0)
            swing[:, _UP] += float(np.max(need / bump)) * bump        # at most 2x clearance
            correction[lo:hi] = swing
            weight[lo:hi] = 1.0
            continue
        half = hi - lo if left is None or right is None else (hi - lo) // 2
        n_out = min(_fade(frames, c_out[0], config), half) if left else 0
        if left and n_out:
            x = np.arange(1, n_out + 1) / (n_out + 1.0)
            correction[lo:lo + n_out] += _smoothstep(1.0 - x)[:, None] * c_out[0]
            if at_rest:                  # leaving the lock at rest, as a swing does (above)
                correction[lo:lo + n_out] += _hermite_slopes(
                    x, -(n_out + 1.0) * (points[lo] - points[lo - 1]), np.zeros(3))
            weight[lo:lo + n_out] = np.maximum(weight[lo:lo + n_out], _smoothstep(1.0 - x))
        n_in = min(_fade(frames, c_in[0], config), hi - lo - n_out) if right else 0
        if right and n_in:
            x = np.arange(1, n_in + 1) / (n_in + 1.0)
            correction[hi - n_in:hi] += _smoothstep(x)[:, None] * c_in[0]
            if at_rest:
                correction[hi - n_in:hi] += _hermite_slopes(
                    x, np.zeros(3), -(n_in + 1.0) * (points[hi] - points[hi - 1]))
            weight[hi - n_in:hi] = np.maximum(weight[hi - n_in:hi], _smoothstep(x))
    held = np.zeros(frames, bool)
    for start, end in pieces:
        held[start:end] = True
    held &= editable >= 1.0
    return (points + editable[:, None] * correction, weight * editable, correction, len(pieces),
            held)


def _two_bone_ik(hip, knee, ankle, ankle_target, pole_hint, thigh, shin,
                 soft_reach: float = 1.0, hold=None, front=None):
    """Knee and ankle (T, 3) for a leg from ``hip`` reaching ``ankle_target``, bone lengths
    ``thigh``, ``shin`` (T,). The knee bends the way the generated leg (``knee``,
    ``ankle``) bends (``leg_ik.bend_direction``: read from the new line instead, a target
    moved behind the generated knee bent the leg backwards, a 48° thigh pop where a
    backward walk's gliding foot stepped between two locks). Out of reach, the leg points
    straight at the target. Below 1, ``soft_reach`` stretches the leg softly past that
    share of its length (``leg_ik.soft_extension``), except where ``hold (T,)`` is True:
    a planted foot is reached exactly wherever the leg can reach it. ``front`` (T, 3): the
    way the body faces, where the knee bends when the foot lies along the leg."""
    d = ankle_target - hip
    dist = np.linalg.norm(d, axis=-1)
    u = _unit(d)
    length = thigh + shin
    if soft_reach < 1.0:
        dist = soft_extension(dist, length, soft_start(hip, ankle, length, soft_reach, hold))
    dist = np.clip(dist, np.abs(thigh - shin) + 1e-9, length)
    v = bend_direction(hip, knee, ankle, u, pole_hint, thigh, front=front)
    cos = np.clip((thigh ** 2 + dist ** 2 - shin ** 2) / (2 * thigh * dist), -1.0, 1.0)
    new_knee = hip + thigh[:, None] * (cos[:, None] * u + np.sqrt(1 - cos ** 2)[:, None] * v)
    new_ankle = hip + dist[:, None] * u
    return new_knee, new_ankle


# Degrees: a foot direction from the places further than this from the generated one
# counts for less, and not at all at twice this (``_agreeing``).
TURN_BACK = 45.0


def _agreeing(placed: np.ndarray, generated: np.ndarray) -> np.ndarray:
    """(T,) how much the unit directions ``placed`` may count against the ``generated``
    ones (T, 3): 1 within ``TURN_BACK`` of them, easing (smoothstep) to 0 at twice that.
    Two places taken apart (a pivot, a glide cut into pieces) can put the ankle's ahead of
    the toe's: held by both, the foot faced backwards on 37 frames of 84 motions."""
    angle = np.degrees(np.arccos(np.clip((placed * generated).sum(-1), -1.0, 1.0)))
    return 1.0 - _smoothstep((angle - TURN_BACK) / TURN_BACK)


def clean_feet(joints, channels=None, config: FootCleanupConfig = FootCleanupConfig(), *,
               editable=None) -> FootCleanup:
    """Lock the feet of ``joints (T, 22, 3)`` (metres, Y-up) during their contacts.

    ``channels (T, 4)``: the model's contact channels (None: height and speed alone).
    ``editable (T,)``: how much each frame may change, in [0, 1] (None: every frame fully);
    frames at 0 come back bit for bit.
    """
    config.validate()
    joints = _check_joints(joints)
    frames = len(joints)
    editable = np.ones(frames) if editable is None else np.clip(np.asarray(editable, np.float64), 0, 1)
    if editable.shape != (frames,):
        raise ValueError(f"editable must be ({frames},), got {editable.shape}")
    contacts = detect_contacts(joints, channels, config) & (editable > 0)[:, None]
    up = np.zeros(3)
    up[_UP] = 1.0
    legs, runs, need = [], 0, np.zeros(frames)
    own_floor = joints[:, list(FOOT_JOINTS), _UP].min()
    planted = np.zeros((frames, 4), bool)
    for side, (hip, knee, ankle, toe) in enumerate(LEGS):
        thigh = np.linalg.norm(joints[:, knee] - joints[:, hip], axis=-1)
        shin = np.linalg.norm(joints[:, ankle] - joints[:, knee], axis=-1)
        foot = np.linalg.norm(joints[:, toe] - joints[:, ankle], axis=-1)           # (T,)
        # How far from the hip a place may be for the leg to reach it with the body down
        # by lock_reach: a lock never asks for more (the body comes down by
        # max_pelvis_drop of it at most; for the rest the heel lifts about a planted toe).
        # The ankle's places are chosen the same way: cut by the 2-cm reach instead, its
        # pieces parted from the toe's and a 1.8-m glide skated on 10 % of its frames
        # (test_a_long_glide_becomes_steps_that_clear_the_floor). An ankle planted without
        # its toe can then fall short (``FootCleanup.unreached``, the benchmark's "miss").
        lowered = joints[:, hip] - config.lock_reach * up
        leg = config.reach * (thigh + shin)
        ankle_goal, wa, ca, count_a, held_a = _lock_targets(joints[:, ankle], contacts[:, 2 * side],
                                                     config, editable, lowered, leg)
        # A placed toe carries the ankle along (below): the ankle must be reachable there.
        # The toe leaves and lands at rest (``at_rest``); the ankle does not, because at a
        # toe-off its swing starts while the toe still holds, and an ankle left behind at
        # rest there put it out of the leg's reach (2.9 cm on the reference clip).
        toe_goal, wt, ct, count_t, held_t = _lock_targets(
            joints[:, toe], contacts[:, 2 * side + 1], config, editable,
            lowered - (joints[:, ankle] - joints[:, toe]), leg, at_rest=True)
        runs += count_a + count_t
        # a placed toe wins (below): the ankle holds its own place only where it does not
        planted[:, 2 * side], planted[:, 2 * side + 1] = held_a & (wt == 0), held_t
        foot = np.linalg.norm(joints[:, toe] - joints[:, ankle], axis=-1)           # (T,)
        # Where the ankle has no place of its own it moves with the toe (the foot keeps
        # its generated orientation); a placed toe puts the ankle on the sphere of the
        # foot's length round it. With both placed the toe wins: the generated foot
        # length changes from frame to frame (by 2.7 cm at the 90th percentile in the
        # shipped model), so one of the two must move by it, and the toe is on the floor.
        target = ankle_goal + ((1 - wa) * editable)[:, None] * ct
        # Where the toe holds a place, the ankle's target (its own place, if it has one)
        # gives the foot's direction from the toe; elsewhere (a swing between two locks,
        # a fade) the generated foot's, eased over the blend frames. The toe and the ankle
        # ease towards their own places on their own schedules, so before a landing the
        # ankle had gone to its next place while the toe, still on its swing, lagged
        # behind: the foot pointed backwards (the ankle 17 cm ahead of the toe on a CMU
        # in-between, turning back 129° in one frame as the toe landed), and 0.9 % of the
        # feet's frames over 84 generated motions faced against the generated ones.
        generated = joints[:, ankle] - joints[:, toe]                              # toe to ankle
        toward, own = _unit(target - toe_goal), _unit(generated)
        placed = 1.0 - covering_ease((~held_t).astype(np.float64), config.blend)
        from_toe = foot[:, None] * slerp_directions(own, toward, placed * _agreeing(toward, own))
        if config.keep_heels:
            # No deeper than the generated heel under the generated motion's own floor (a
            # motion may stand a little low; the toes' places are never below the floor).
            heel = heel_height(generated, joints[:, toe, _UP])
            lowest = config.floor + np.minimum(heel - own_floor, 0.0)
            from_toe = heel_kept(from_toe, toe_goal[:, _UP], lowest)
        from_toe = toe_goal + from_toe
        target = target + wt[:, None] * (from_toe - target)
        moving = np.maximum(wa, wt) > 0
        thigh = np.linalg.norm(joints[:, knee] - joints[:, hip], axis=-1)
        shin = np.linalg.norm(joints[:, ankle] - joints[:, knee], axis=-1)
        # How far the hip must come down to reach (|A - (H - d up)| <= reach (l1 + l2)).
        delta = target - joints[:, hip]
        flat = np.linalg.norm(delta[:, [0, 2]], axis=-1)
        reach = config.reach * (thigh + shin)
        vertical = np.sqrt(np.maximum(reach ** 2 - flat ** 2, 0.0))
        leg_need = np.where(moving, np.maximum(-delta[:, _UP] - vertical, 0.0), 0.0)
        need = np.maximum(need, leg_need)
        legs.append((hip, knee, ankle, toe, target, wa, wt, toe_goal, foot, thigh, shin, moving))

    # The drop covers every frame's need, capped; kept frames of an edit never move.
    drop = covering_ease(np.minimum(need, config.max_pelvis_drop), config.blend)
    drop = np.where(editable > 0, drop * editable, 0.0)

    out = joints.copy()
    body = [j for j in range(HUMANML3D.num_joints) if j not in _LEG_JOINTS]
    out[:, body, _UP] -= drop[:, None]
    front = facing(out[:, LEFT_LEG[0]], out[:, RIGHT_LEG[0]], up)
    unreached = 0.0
    for side, (hip, knee, ankle, toe, target, wa, wt, toe_goal, foot, thigh, shin,
               moving) in enumerate(legs):
        # A leg moves where its foot is locked or the body came down; a free foot keeps its
        # own path when the hip lowers (the knee bends), so it never goes through the floor.
        m = moving | (drop > 0)
        if not m.any():
            continue
        lowered = drop[m, None] * up
        hint = joints[m, toe] - joints[m, ankle]
        # Where the lowered body leaves a planted toe's ankle out of reach, the foot turns
        # about the toe towards the hip (the heel lifts) so that the leg reaches it. The
        # toe's weight is 1 on a swing between two locks too (its path is corrected
        # there), so a swing leaving a place faster than the leg follows points the foot
        # down as at a toe-off instead of stopping short of its path.
        # It lifts where the leg would stand straighter than its generated pose (or
        # soft_reach of its length), as a swing's leg stretches softly from there: lifting
        # only at full reach straightened planted legs for a frame between softly
        # stretched ones (``leg_snaps``: 0.87 a second on 20 prompts' cleaned motions,
        # 0.11 raw; 0.64 with this, peak leg acceleration 73 -> 65 m/s², session 23).
        length = thigh + shin
        lift_from = np.minimum(soft_start(joints[:, hip], joints[:, ankle], length,
                                          config.soft_reach), config.reach * length)
        target = heel_lifted(target, toe_goal, foot, out[:, hip], lift_from, wt)
        # A planted foot is reached exactly; a swing or a free foot stretches softly up
        # to its landing frame (eased over the frames before it, the leg still went
        # straight there: 171 straight-knee frames over 128 captions against 55).
        hold = planted[:, 2 * side] | planted[:, 2 * side + 1]
        new_knee, new_ankle = _two_bone_ik(out[m, hip], joints[m, knee] - lowered,
                                           joints[m, ankle] - lowered, target[m], hint,
                                           thigh[m], shin[m], config.soft_reach,
                                           hold[m], front[m])
        # The toe: rigidly with the ankle's move, pulled to its place when it is planted,
        # at the generated foot length from the new ankle.
        follow = joints[m, toe] + (new_ankle - joints[m, ankle])
        aim = follow + wt[m, None] * (toe_goal[m] - follow)
        new_toe = new_ankle + foot[m, None] * _unit(aim - new_ankle)
        # A planted joint off its place: the toe where the toe is planted, else the ankle.
        # (A swing may ask for more than the leg has, when it leaves a place at rest while
        # the body travels on: the leg points straight at it, a miss nobody sees.)
        miss = np.where(planted[m, 2 * side + 1],
                        np.linalg.norm(new_toe - toe_goal[m], axis=-1),
                        np.linalg.norm(new_ankle - target[m], axis=-1))
        held = planted[m, 2 * side] | planted[m, 2 * side + 1]
        unreached = max(unreached, float(miss[held].max(initial=0.0)))
        out[m, knee], out[m, ankle], out[m, toe] = new_knee, new_ankle, new_toe
        if config.stretch_peak is not None:
            # Only where the clean-up moved the leg (the model's own flicks are its own),
            # and never off a planted ankle (a heel strike holds its place).
            lowered = _stretch_peaks_lowered(
                out[:, [hip, knee, ankle, toe]], planted[:, 2 * side + 1], config.stretch_peak,
                np.where(m & ~planted[:, 2 * side], editable, 0.0), front)
            if lowered is not None:
                at, new = lowered
                out[at, knee], out[at, ankle], out[at, toe] = new[:, 0], new[:, 1], new[:, 2]
    return FootCleanup(out, contacts, planted, drop, runs, unreached)


def _stretch_peaks_lowered(leg: np.ndarray, toe_held: np.ndarray, margin: float,
                           editable: np.ndarray, front: np.ndarray | None = None):
    """Frames where the leg ``leg (T, 4, 3)`` (hip, knee, ankle, toe) stretches more than
    ``margin`` of its length past both neighbouring frames, and their new (knee, ankle,
    toe) (K, 3, 3): the ankle comes back along the hip's line to that stretch (times
    ``editable``), the knee bending in its own plane (``front`` (T, 3): the body's, for a
    foot along the leg, as in ``clean_feet``); a held toe keeps its place (the heel lifts
    about it, ``leg_ik.heel_lifted``), a free one moves with the ankle. Where a held toe
    lies along the leg (a pointed foot) the heel cannot lift far enough and the leg comes
    back only as far as the foot's length allows. None where there is none.
    Lowering a frame leaves it at or above both neighbours, so none becomes a new peak."""
    hip, knee, ankle, toe = (leg[:, i] for i in range(4))
    dist, thigh, shin = leg_lengths(hip, knee, ankle)                          # (T,) each
    length = thigh + shin
    over = _over_both_neighbours(dist / length) - margin                       # (T-2,)
    at = np.flatnonzero((over > 0) & (editable[1:-1] > 0)) + 1
    if not len(at):
        return None
    shorter = dist[at] - editable[at] * over[at - 1] * length[at]
    target = hip[at] + shorter[:, None] * _unit(ankle[at] - hip[at])
    # A held toe stays: the ankle goes to the nearest place at the foot's length from it
    # that is that far from the hip (the heel lifts a little, as at a toe-off).
    held = toe_held[at]
    foot = np.linalg.norm(toe[at] - ankle[at], axis=-1)                          # (K,)
    lifted = heel_lifted(ankle[at], toe[at], foot, hip[at], shorter, held.astype(np.float64))
    target = np.where(held[:, None], lifted, target)
    new_knee, new_ankle = _two_bone_ik(hip[at], knee[at], ankle[at], target,
                                       toe[at] - ankle[at], thigh[at], shin[at],
                                       front=None if front is None else front[at])
    new_toe = np.where(held[:, None], toe[at], toe[at] + (new_ankle - ankle[at]))
    return at, np.stack([new_knee, new_ankle, new_toe], axis=1)


def replace_positions(features: np.ndarray, joints: np.ndarray, changed: np.ndarray,
                      layout=None) -> np.ndarray:
    """Raw features (T, D) whose position channels (root height, ric, local velocities)
    follow ``joints (T, J, 3)`` on the ``changed (T,)`` frames; everything else (the root
    rotation and ground velocity, which the clean-up never moves, the rot6d channels, which
    rig rotations are not solved from, the contacts) is kept bit for bit."""
    import torch
    from .features import FeatureLayout, recover_root
    from .quaternion import qrot
    features = np.asarray(features)
    layout = layout or FeatureLayout.for_dim(features.shape[-1])
    out = features.copy()
    rows = np.flatnonzero(np.asarray(changed, bool))
    if not len(rows):
        return out
    r_rot, _ = recover_root(torch.from_numpy(features.astype(np.float64)))            # (T, 4)
    joints = np.asarray(joints, np.float64)
    ric = joints[:, 1:] - joints[:, :1] * np.array([1.0, 0.0, 1.0])                   # (T, J-1, 3)
    ric = qrot(r_rot[:, None].expand(-1, ric.shape[1], -1), torch.from_numpy(ric)).numpy()
    out[rows, layout.root_y.start] = joints[rows, PELVIS, _UP]
    out[rows, layout.ric] = ric[rows].reshape(len(rows), -1)
    # local_vel row t is frame t to t + 1 in frame t's facing; the last row has no next frame.
    step_rows = rows[rows < len(features) - 1]
    if len(step_rows):
        step = joints[step_rows + 1] - joints[step_rows]                              # (K, J, 3)
        local = qrot(r_rot[step_rows, None].expand(-1, step.shape[1], -1),
                     torch.from_numpy(step)).numpy()
        out[step_rows, layout.local_vel] = local.reshape(len(step_rows), -1)
    return out.astype(features.dtype)


def _joints_and_channels(features: np.ndarray, layout=None):
    """Raw generated features (T, D) -> (features, layout, joints (T, 22, 3), the model's
    contact channels (T, 4))."""
    from .features import FeatureLayout, recover_joints
    features = np.asarray(features)
    layout = layout or FeatureLayout.for_dim(features.shape[-1])
    if layout.num_joints != HUMANML3D.num_joints:
        raise ValueError("the foot clean-up works on the 22-joint HumanML3D skeleton")
    joints = recover_joints(features.astype(np.float64), layout)
    return features, layout, joints, features[:, layout.foot_contact]


def motion_contacts(features: np.ndarray, config: FootCleanupConfig = FootCleanupConfig(), *,
                    layout=None) -> np.ndarray:
    """Foot contacts (T, 4, bool; l_ankle, l_toe, r_ankle, r_toe) of raw generated
    features (T, D) as the clean-up finds them (the model's contact channels, heights and
    speeds), with nothing locked: with the clean-up off, the retarget still puts the rig's
    feet where the model put them down, sliding as the model made them."""
    _, _, joints, channels = _joints_and_channels(features, layout)
    return detect_contacts(joints, channels, config)


def clean_motion(features: np.ndarray, config: FootCleanupConfig = FootCleanupConfig(), *,
                 editable=None, layout=None):
    """Raw generated features (T, D) -> (features, joints (T, J, 3), FootCleanup): the
    model's contact channels drive the clean-up, and the features are brought in line with
    the cleaned joints (``replace_positions``)."""
    features, layout, joints, channels = _joints_and_channels(features, layout)
    cleaned = clean_feet(joints, channels, config, editable=editable)
    changed = (cleaned.joints != joints).any(axis=(1, 2))
    return (replace_positions(features, cleaned.joints, changed, layout), cleaned.joints,
            cleaned)


def editable_frames(frames: int, start: int, end: int, blend: int) -> np.ndarray:
    """Weights (frames,) for an edit of [start, end): 0 on kept frames, easing up to 1 over
    ``blend`` frames inside the range, so the clean-up blends toward the kept frames."""
    t = np.arange(frames)
    inside = (t >= start) & (t < end)
    depth = np.minimum(t - start + 1, end - t)
    return np.where(inside, _smoothstep(depth / (blend + 1.0)), 0.0)


# --------------------------------------------------------------------------- diagnostics
def bone_length_change(before, after) -> float:
    """Largest change of any bone's length on any frame, metres."""
    before, after = _check_joints(before), _check_joints(after)
    parents = list(HUMANML3D.parents[1:])
    a = np.linalg.norm(before[:, 1:] - before[:, parents], axis=-1)
    b = np.linalg.norm(after[:, 1:] - after[:, parents], axis=-1)
    return float(np.abs(a - b).max())


def feet_turned_back(before, after, *, across: float = 0.05) -> float:
    """Share of the feet's frames on which the foot (ankle to toe, seen from above) of
    ``after`` faces more than 90° away from ``before``'s, of the frames where both reach
    at least ``across`` metres sideways (a foot pointing straight down has no facing)."""
    before, after = _check_joints(before), _check_joints(after)
    turned = seen = 0
    for ankle, toe in (HUMANML3D.feet_left, HUMANML3D.feet_right):
        a = (before[:, toe] - before[:, ankle])[:, [0, 2]]
        b = (after[:, toe] - after[:, ankle])[:, [0, 2]]
        ok = np.minimum(np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)) >= across
        seen += int(ok.sum())
        turned += int((ok & ((a * b).sum(-1) < 0)).sum())
    return turned / seen if seen else 0.0


def _accelerations(joints, which, fps: float) -> np.ndarray:
    """(T-2, K) magnitudes (m/s²) of the second differences of joints ``which`` (K)."""
    joints = _check_joints(joints)
    if len(joints) < 3:
        raise ValueError("accelerations need at least 3 frames")
    return np.linalg.norm(np.diff(joints[:, list(which)], n=2, axis=0), axis=-1) * fps ** 2


def foot_acceleration(joints, *, fps: float = FPS) -> float:
    """Mean magnitude of the feet's second differences (ankles, toes), m/s²: jitter shows."""
    return float(_accelerations(joints, FOOT_JOINTS, fps).mean())


def fastest_foot(joints, *, fps: float = FPS) -> float:
    """The largest speed (m/s) of an ankle or toe over the motion: a swing squeezed
    between two locks shows as a foot far faster than the generated one."""
    joints = _check_joints(joints)
    step = np.diff(joints[:, list(FOOT_JOINTS)], axis=0) * fps                 # (T-1, 4, 3)
    return float(np.linalg.norm(step, axis=-1).max())


def peak_leg_acceleration(joints, *, fps: float = FPS) -> float:
    """The largest acceleration (m/s²) of a knee, ankle or toe over the motion: a foot
    slammed onto its place or a knee snapped straight for one frame reads here."""
    return float(_accelerations(joints, (LEFT_LEG[1], RIGHT_LEG[1], *FOOT_JOINTS), fps).max())


def leg_snaps(joints, *, fps: float = FPS, threshold: float = 0.01) -> float:
    """Legs per second that straighten for one frame: the hip-to-ankle distance, as a
    share of thigh + shin, more than ``threshold`` above both neighbouring frames' (a knee
    snapping straight and back; a planted leg reached exactly between two soft ones)."""
    joints = _check_joints(joints)
    if len(joints) < 3:
        raise ValueError("leg snaps need at least 3 frames")
    count = 0
    for hip, knee, ankle, _ in LEGS:
        dist, thigh, shin = leg_lengths(joints[:, hip], joints[:, knee], joints[:, ankle])
        count += int((_over_both_neighbours(dist / (thigh + shin)) > threshold).sum())
    return count * fps / len(joints)


def leg_lengths(hip, knee, ankle) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hip-to-ankle distance, thigh, shin), each (T,): a leg's stretch is the first over
    the sum of the others (``leg_snaps`` counts its flicks, ``_stretch_peaks_lowered``
    takes them out; an in-between's held foot stays within the thigh and shin,
    ``range_edit._pulled_into_reach``)."""
    return (np.linalg.norm(ankle - hip, axis=-1), np.linalg.norm(knee - hip, axis=-1),
            np.linalg.norm(ankle - knee, axis=-1))


def _over_both_neighbours(x: np.ndarray) -> np.ndarray:
    """(T-2,): how far each inner frame of ``x`` (T,) stands above both its neighbours."""
    return x[1:-1] - np.maximum(x[:-2], x[2:])
