"""Text-to-motion evaluation metrics, computed as the field computes them, plus physical
plausibility of generated joints.

The embedding metrics (R-precision, MM-Dist, FID, Diversity, MultiModality) follow Guo et al.
2022, "Generating Diverse and Natural 3D Human Motions from Text" (Sec. 5, "Evaluation
metrics"), and the T2M evaluation code that MDM, T2M-GPT and MoMask reuse
(``utils/metrics.py`` and ``eval_*.py``), so that numbers computed here compare with the
published tables. Inputs are evaluator embeddings, ``text_emb (N, D)`` and
``motion_emb (N, D)``, with row i of one matched to row i of the other. Randomness enters only
through an explicit ``np.random.Generator``.

The physical metrics take joint positions ``joints (T, 22, 3)`` in metres, Y-up, 20 fps, in
HumanML3D joint order, with the floor at height 0 unless told otherwise.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg
from scipy.stats import t as student_t

from ..motion.leg_ik import heel_height
from ..motion.skeleton import FOOT_JOINTS, FPS, HUMANML3D, PELVIS, UP_AXIS

# HumanML3D's l_ankle, r_ankle, l_foot, r_foot.
CONTACT_HEIGHT = 0.05  # m: a foot joint below this is on the ground (GMD's thresh_height)
# m/s: GMD's foot skating ratio (Karunratanakul et al. 2023, "Guided Motion Diffusion for
# Controllable Human Motion Synthesis"; its calculate_skating_ratio, copied by later
# controllable-motion code) calls a contact foot skating above thresh_vel = 0.50 m/s, i.e.
# 2.5 cm per frame at HumanML3D's 20 fps. Kept as a speed so that the threshold means the same
# at other frame rates.
SKATING_SPEED = 0.5

# Bones whose direction an animator reads frame by frame: upper arms, forearms, thighs, shins.
LIMBS = tuple((HUMANML3D.index(a), HUMANML3D.index(b)) for a, b in (
    ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"),
    ("r_elbow", "r_wrist"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"), ("r_hip", "r_knee"),
    ("r_knee", "r_ankle")))
# degrees/s: a limb turning faster than this (45° between two frames at 20 fps) pops; the
# mean acceleration, an average over joints and frames, does not see one limb doing it once
# (the shipped model's and the real takes' rates: its model card).
POP_SPEED = 900.0

_UP_AXIS = UP_AXIS
_GROUND_AXES = (0, 2)     # the horizontal (xz) plane


# --- input checks ------------------------------------------------------------------------

def _finite_array(name: str, value, ndim: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} is empty (shape {array.shape})")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return array


def _matched_embeddings(text_emb, motion_emb) -> tuple[np.ndarray, np.ndarray]:
    text = _finite_array("text_emb", text_emb, 2)       # (N, D)
    motion = _finite_array("motion_emb", motion_emb, 2)  # (N, D)
    if text.shape != motion.shape:
        raise ValueError(f"text_emb {text.shape} and motion_emb {motion.shape} must be matched "
                         "pairs of the same shape (N, D)")
    return text, motion


def _joint_positions(joints) -> np.ndarray:
    array = _finite_array("joints", joints, 3)  # (T, J, 3)
    if array.shape[1:] != (HUMANML3D.num_joints, 3):
        raise ValueError(f"joints must be (T, {HUMANML3D.num_joints}, 3) HumanML3D positions, "
                         f"got {array.shape}")
    return array


# --- embedding metrics -------------------------------------------------------------------

def euclidean_distance_matrix(a, b) -> np.ndarray:
    """Pairwise Euclidean distances (N, M) between the rows of ``a (N, D)`` and ``b (M, D)``.

    Uses T2M's expansion ``|a|^2 - 2 a.b + |b|^2`` so the numbers match the reference; the
    squared distance is clipped at 0 first, because rounding can make it slightly negative for
    (near-)identical rows, where the reference would return NaN.
    """
    a = _finite_array("a", a, 2)
    b = _finite_array("b", b, 2)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a {a.shape} and b {b.shape} must have the same feature size")
    squared = (np.sum(a ** 2, axis=1, keepdims=True)   # (N, 1)
               - 2.0 * a @ b.T                           # (N, M)
               + np.sum(b ** 2, axis=1))                 # (M,)
    return np.sqrt(np.maximum(squared, 0.0))             # (N, M)


# Guo et al.'s R-Precision ranks each text among batches of this many.
R_PRECISION_BATCH = 32


def r_precision(text_emb, motion_emb, *, batch_size: int = R_PRECISION_BATCH, top_k: int = 3,
                rng: np.random.Generator | None = None) -> np.ndarray:
    """Top-1..top-k retrieval accuracy of each text's matched motion, shape (top_k,).

    As in T2M's ``evaluate_matching_score``: the pairs are shuffled (with ``rng``; kept in
    order when it is None), cut into consecutive batches of ``batch_size`` with the last
    incomplete batch dropped (the evaluation loader's ``drop_last=True``), and within each
    batch every text ranks the batch's motions by distance; a hit at k means the matched motion
    is among the k nearest, so the accuracies are cumulative. The result is the mean over all
    texts of the full batches. Ties are ordered by ``np.argsort``, as in the reference.
    """
    text, motion = _matched_embeddings(text_emb, motion_emb)
    count = text.shape[0]
    if not 1 <= top_k <= batch_size:
        raise ValueError(f"top_k must be in [1, batch_size={batch_size}], got {top_k}")
    if count < batch_size:
        raise ValueError(f"R-precision needs at least one full batch: {count} pairs < "
                         f"batch_size {batch_size}")
    order = np.arange(count) if rng is None else rng.permutation(count)
    full_batches = count // batch_size
    hits = np.zeros(top_k)
    for batch in order[:full_batches * batch_size].reshape(full_batches, batch_size):
        distances = euclidean_distance_matrix(text[batch], motion[batch])   # (B, B)
        ranking = np.argsort(distances, axis=1)[:, :top_k]                   # (B, top_k)
        found = ranking == np.arange(batch_size)[:, None]                    # (B, top_k)
        hits += np.cumsum(found, axis=1).astype(bool).sum(axis=0)
    return hits / (full_batches * batch_size)


def matching_score(text_emb, motion_emb) -> float:
    """MM-Dist: mean Euclidean distance between matched text and motion embeddings.

    The T2M evaluation sums the trace of each full batch's distance matrix, so it leaves out
    the pairs of the dropped incomplete batch; here the mean is over all matched pairs, which is
    the same number whenever N is a multiple of the batch size (and does not depend on the
    shuffle otherwise).
    """
    text, motion = _matched_embeddings(text_emb, motion_emb)
    return float(np.linalg.norm(text - motion, axis=1).mean())


def activation_statistics(emb) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and covariance (D, D) of embeddings (N, D), as the FID reference computes them
    (``np.cov`` with ``rowvar=False``, i.e. the unbiased N - 1 estimate)."""
    emb = _finite_array("emb", emb, 2)
    if emb.shape[0] < 2:
        raise ValueError(f"a covariance needs at least 2 embeddings, got {emb.shape[0]}")
    return emb.mean(axis=0), np.atleast_2d(np.cov(emb, rowvar=False))


def frechet_distance(mu1, sigma1, mu2, sigma2, *, eps: float = 1e-6) -> float:
    """Fréchet distance between N(mu1, sigma1) and N(mu2, sigma2):
    ``|mu1 - mu2|^2 + Tr(sigma1 + sigma2 - 2 (sigma1 sigma2)^(1/2))`` (Heusel et al. 2017,
    Eq. 6; Dowson & Landau 1982).

    Follows pytorch-fid / T2M ``calculate_frechet_distance`` step by step: when the matrix
    square root of a near-singular product is not finite, ``eps`` is added to both diagonals
    and the root taken again (a warning says so, where the reference prints); an imaginary part
    from rounding is dropped unless the diagonal's exceeds 1e-3, which raises ValueError.
    """
    mu1 = _finite_array("mu1", np.atleast_1d(mu1), 1)
    mu2 = _finite_array("mu2", np.atleast_1d(mu2), 1)
    sigma1 = _finite_array("sigma1", np.atleast_2d(sigma1), 2)
    sigma2 = _finite_array("sigma2", np.atleast_2d(sigma2), 2)
    dim = mu1.shape[0]
    if mu2.shape != (dim,) or sigma1.shape != (dim, dim) or sigma2.shape != (dim, dim):
        raise ValueError(f"shapes disagree: mu1 {mu1.shape}, mu2 {mu2.shape}, "
                         f"sigma1 {sigma1.shape}, sigma2 {sigma2.shape}")
    diff = mu1 - mu2
    with warnings.catch_warnings():
        # The reference asks sqrtm for no message (disp=False) and checks finiteness itself.
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(sigma1 @ sigma2)
    if not np.isfinite(covmean).all():
        warnings.warn(f"fid calculation produces singular product; adding {eps} to diagonal "
                      "of cov estimates", RuntimeWarning, stacklevel=2)
        offset = np.eye(dim) * eps
        covmean = linalg.sqrtm((sigma1 + offset) @ (sigma2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            raise ValueError(f"imaginary component {np.max(np.abs(covmean.imag))} in the "
                             "covariance square root: the covariances are not valid")
        covmean = covmean.real
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * np.trace(covmean))


def fid(real_emb, generated_emb) -> float:
    """FID between real and generated motion embeddings (N, D) and (M, D) (Guo et al. 2022,
    Sec. 5): the Fréchet distance between Gaussians fitted to each set."""
    real_mu, real_sigma = activation_statistics(real_emb)
    generated_mu, generated_sigma = activation_statistics(generated_emb)
    return frechet_distance(real_mu, real_sigma, generated_mu, generated_sigma)


def diversity(emb, *, pairs: int = 300, rng: np.random.Generator) -> float:
    """Mean distance between ``pairs`` random pairs of embeddings (N, D).

    T2M's ``calculate_diversity``: two index sets of size ``pairs`` are drawn independently,
    each without replacement, and row i of one is paired with row i of the other (so a row can
    be paired with itself). Like the reference, N must exceed ``pairs``.
    """
    emb = _finite_array("emb", emb, 2)
    count = emb.shape[0]
    if count <= pairs:
        raise ValueError(f"diversity needs more embeddings than pairs: {count} <= {pairs}")
    first = rng.choice(count, pairs, replace=False)
    second = rng.choice(count, pairs, replace=False)
    return float(np.linalg.norm(emb[first] - emb[second], axis=1).mean())


def multimodality(emb, *, pairs: int = 10, rng: np.random.Generator) -> float:
    """Mean distance between pairs of generations for the same text, emb (T, R, D).

    T2M's ``calculate_multimodality``: two index sets of size ``pairs`` are drawn from range(R),
    each without replacement, once, and the same pairs are used for every text; the result is
    the mean over texts and pairs. Like the reference (which asserts R > pairs), R must exceed
    ``pairs``.
    """
    emb = _finite_array("emb", emb, 3)
    repeats = emb.shape[1]
    if repeats <= pairs:
        raise ValueError(f"multimodality needs more generations per text than pairs: "
                         f"{repeats} <= {pairs}")
    first = rng.choice(repeats, pairs, replace=False)
    second = rng.choice(repeats, pairs, replace=False)
    return float(np.linalg.norm(emb[:, first] - emb[:, second], axis=2).mean())   # (T, pairs)


def confidence_interval(values, confidence: float = 0.95) -> tuple[float, float]:
    """(mean, half-width) of a metric over ``n`` repeated evaluation runs: Student's t
    interval, ``t(n-1) * s / sqrt(n)`` with the sample standard deviation (ddof=1).

    The field's convention (T2M's ``get_metric_statistics``, reported as "mean ± x" in MDM,
    T2M-GPT and MoMask) is ``1.96 * std / sqrt(n)`` with the population std (ddof=0). At the
    field's 20 repeats that is about 9 % narrower, but quick mode and the benchmarks run 2-5
    repeats, where the normal quantile and ddof=0 claim far more certainty than the runs hold:
    the t-interval is 9.2x wider at n = 2, 2.7x at 3, 1.9x at 4, 1.6x at 5
    (``field_to_t_factor`` converts a half-width reported the field's way). Figures up to
    session 25 were reported the field's way. One run gives a half-width of 0: no interval.
    """
    values = _finite_array("values", np.ravel(values), 1)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n = values.size
    if n == 1:
        return float(values[0]), 0.0
    quantile = float(student_t.ppf(0.5 + confidence / 2.0, df=n - 1))
    return float(values.mean()), float(quantile * values.std(ddof=1) / np.sqrt(n))


def field_to_t_factor(n: int) -> float:
    """How much wider the 95 % t-interval of ``n`` runs is than the field's 1.96·σ/√n
    (population σ) on the same runs: multiply a half-width reported the field's way by it."""
    if n < 2:
        raise ValueError(f"an interval needs at least 2 runs, got {n}")
    return float(student_t.ppf(0.975, df=n - 1) * np.sqrt(n / (n - 1)) / 1.96)


# --- physical plausibility ---------------------------------------------------------------

def foot_skating_ratio(joints, *, fps: float = FPS, height: float = CONTACT_HEIGHT,
                       speed: float = SKATING_SPEED) -> float:
    """Share of foot contacts that slide.

    A (frame pair, foot joint) is a contact when the joint is below ``height`` in both frames;
    it skates when its horizontal (xz) speed between the two frames exceeds ``speed`` (m/s,
    default GMD's 0.5). The denominator is the number of contacts, not of all frame pairs, so
    a figure that seldom touches the ground is not rewarded for it; 0.0 when there is no
    contact. GMD's ratio is a different number with the same thresholds: it divides frames
    where either foot skates by all frame pairs, looks at joints 10 and 11 only, and also
    requires a 5-frame mean speed above the threshold.
    """
    joints = _joint_positions(joints)
    if joints.shape[0] < 2:
        raise ValueError("foot skating needs at least 2 frames")
    feet = joints[:, FOOT_JOINTS]                                            # (T, 4, 3)
    low = feet[..., _UP_AXIS] < height                                       # (T, 4)
    contact = low[1:] & low[:-1]                                             # (T-1, 4)
    step = np.diff(feet[..., _GROUND_AXES], axis=0)                          # (T-1, 4, 2)
    sliding = np.linalg.norm(step, axis=-1) * fps > speed                    # (T-1, 4)
    contacts = contact.sum()
    return float((contact & sliding).sum() / contacts) if contacts else 0.0


def floor_penetration(joints, *, floor: float = 0.0) -> float:
    """Mean over frames of how far the lowest joint is below ``floor``, in metres
    (``max(0, floor - min_j y)``), so 0 means never below the floor."""
    joints = _joint_positions(joints)
    lowest = joints[..., _UP_AXIS].min(axis=1)                               # (T,)
    return float(np.maximum(floor - lowest, 0.0).mean())


def heel_depth(joints, *, floor: float = 0.0) -> float:
    """Metres the deepest heel goes below ``floor`` on any frame (0: never), the heels
    those of rigid feet on the ankle and toe joints (``leg_ik.heel_height``): a foot lying
    flatter about a grounded toe than a standing one puts its heel, and a character's
    mesh, through the floor, which no joint shows."""
    joints = _joint_positions(joints)
    heels = [heel_height(joints[:, ankle] - joints[:, toe], joints[:, toe, _UP_AXIS])
             for ankle, toe in (HUMANML3D.feet_left, HUMANML3D.feet_right)]
    return float(np.maximum(floor - np.minimum(*heels), 0.0).max(initial=0.0))


def floating(joints, *, height: float = CONTACT_HEIGHT) -> float:
    """Share of frames in which even the lowest foot joint is at or above ``height`` over the
    floor at 0: a figure hanging in the air (a foot below the floor is not floating)."""
    joints = _joint_positions(joints)
    lowest_foot = joints[:, FOOT_JOINTS, _UP_AXIS].min(axis=1)               # (T,)
    return float((lowest_foot >= height).mean())


def acceleration(joints) -> float:
    """Mean joint acceleration in cm/frame²: ``‖x[t+1] - 2 x[t] + x[t-1]‖`` averaged over
    frames and joints (second differences, per frame, so the figure is what a frame-by-frame
    look at the curves shows: real takes are below 1, a flickering model several times that).
    """
    joints = _joint_positions(joints)
    if joints.shape[0] < 3:
        raise ValueError("acceleration needs at least 3 frames")
    second = np.diff(joints, n=2, axis=0)                                     # (T-2, J, 3)
    return float(np.linalg.norm(second, axis=-1).mean() * 100.0)


def travel_speed(joints, *, fps: float = FPS, net: bool = False) -> float:
    """Horizontal (xz) speed of the pelvis, m/s: the mean frame-to-frame speed along its
    path, or with ``net`` the straight-line distance from the first to the last frame over
    the duration (which frame-to-frame jitter does not inflate)."""
    joints = _joint_positions(joints)
    if joints.shape[0] < 2:
        raise ValueError("travel speed needs at least 2 frames")
    pelvis = joints[:, PELVIS, _GROUND_AXES]              # (T, 2)
    if net:
        return float(np.linalg.norm(pelvis[-1] - pelvis[0]) * fps / (len(pelvis) - 1))
    return float(np.linalg.norm(np.diff(pelvis, axis=0), axis=-1).mean() * fps)


def _body_offset(joints, joint: str, forward: bool) -> np.ndarray:
    joints = _joint_positions(joints)
    across = joints[:, HUMANML3D.index("r_hip")] - joints[:, HUMANML3D.index("l_hip")]  # (T, 3)
    across[:, _UP_AXIS] = 0.0
    length = np.linalg.norm(across, axis=-1, keepdims=True)                  # (T, 1)
    if (length < 1e-6).any():
        raise ValueError("the hips coincide in the floor plane: no left-right axis")
    axis = across / length                                                   # (T, 3)
    if forward:                                  # up x left-to-right: the way the body faces
        axis = np.cross(np.eye(3)[_UP_AXIS], axis)
    offset = joints[:, HUMANML3D.index(joint)] - joints[:, PELVIS]          # (T, 3)
    return (offset * axis).sum(-1)                                           # (T,)


def sideways_offset(joints, joint: str = "r_wrist") -> np.ndarray:
    """A joint's sideways position (m) from the pelvis along the body's own left-to-right
    axis (left hip to right hip, in the floor plane), per frame: (T,).

    A wave swings the hand from side to side, which a height-over-time plot cannot show
    (a real wave holds the wrist at one height); this follows the body's heading, so
    walking or turning while waving does not read as a swing."""
    return _body_offset(joints, joint, forward=False)


def forward_offset(joints, joint: str = "r_wrist") -> np.ndarray:
    """A joint's position (m) ahead of the pelvis along the way the body faces (square to
    the hips' left-to-right axis, in the floor plane), per frame: (T,). A walk swings its
    arms fore and aft, which the sideways offset hardly sees (real test walks: 16.7 cm of
    ``sway`` fore and aft, 5.4 cm sideways)."""
    return _body_offset(joints, joint, forward=True)


def sway(offsets, *, fps: float = FPS, window_s: float = 1.0) -> float:
    """How much a sideways position swings back and forth, m: the standard deviation of
    ``offsets`` (T,) around its own moving average over ``window_s`` (edge-padded), so a
    hand held still to one side scores 0 and a swing of amplitude A about A / √2."""
    offsets = np.asarray(offsets, np.float64)
    width = max(1, int(round(window_s * fps)) | 1)                          # odd, centred
    if offsets.ndim != 1 or len(offsets) < width:
        raise ValueError(f"sway needs at least {width} frames of one offset each")
    padded = np.pad(offsets, width // 2, mode="edge")
    trend = np.convolve(padded, np.ones(width) / width, mode="valid")       # (T,)
    return float(np.std(offsets - trend))


def jerk(joints, *, fps: float = FPS) -> float:
    """Mean magnitude of the third time derivative of joint positions, m/s^3, by third forward
    differences (``Δ³x · fps³``, exact for cubic trajectories), over frames and joints."""
    joints = _joint_positions(joints)
    if joints.shape[0] < 4:
        raise ValueError("jerk needs at least 4 frames")
    third = np.diff(joints, n=3, axis=0) * fps ** 3                          # (T-3, J, 3)
    return float(np.linalg.norm(third, axis=-1).mean())


def limb_turns(joints) -> np.ndarray:
    """(T - 1,) degrees: the largest change of direction of any of ``LIMBS`` from each
    frame to the next."""
    joints = _joint_positions(joints)
    if joints.shape[0] < 2:
        raise ValueError("limb turns need at least 2 frames")
    bones = np.stack([joints[:, b] - joints[:, a] for a, b in LIMBS], axis=1)    # (T, L, 3)
    bones = bones / np.maximum(np.linalg.norm(bones, axis=-1, keepdims=True), 1e-9)
    cos = np.clip((bones[1:] * bones[:-1]).sum(-1), -1.0, 1.0)                  # (T-1, L)
    return np.degrees(np.arccos(cos)).max(axis=1)


def limb_pops(joints, *, fps: float = FPS, speed: float = POP_SPEED) -> float:
    """Pops per second: frame steps in which some limb turns faster than ``speed``
    degrees a second (``POP_SPEED``)."""
    turns = limb_turns(joints)
    return float((turns * fps > speed).sum() * fps / len(turns))


def bone_stretch(joints) -> float:
    """How far the skeleton is from rigid: the largest relative change of any bone's length
    from that bone's median length over the motion (0.5: some bone is half or one and a half
    its usual length on some frame). Captured and retargeted motion is rigid (0); generated
    joint positions are not constrained to be, and where a short bone shrinks its direction,
    which the retarget follows, is ill-defined (session 15: a jump in-between's collars came
    within 4.6 cm of each other and the chest spun)."""
    joints = _joint_positions(joints)
    parents = list(HUMANML3D.parents[1:])
    lengths = np.linalg.norm(joints[:, 1:] - joints[:, parents], axis=-1)     # (T, 21)
    usual = np.median(lengths, axis=0)                                        # (21,)
    return float(np.abs(lengths / np.maximum(usual, 1e-9) - 1).max())


def physical_metrics(joints, *, fps: float = FPS) -> dict[str, float]:
    """The physical metrics with their default thresholds (acceleration in cm/frame²,
    limb pops per second)."""
    return {"foot_skating": foot_skating_ratio(joints, fps=fps),
            "floor_penetration": floor_penetration(joints),
            "floating": floating(joints),
            "acceleration": acceleration(joints),
            "jerk": jerk(joints, fps=fps),
            "limb_pops": limb_pops(joints, fps=fps),
            "bone_stretch": bone_stretch(joints)}


def smoothness_ratios(generated: list[dict[str, float]], real: list[dict[str, float]]
                      ) -> dict[str, float]:
    """Mean acceleration and jerk of generated motions over those of real motions (the same
    texts of the same split), from ``physical_metrics`` rows: 1.0 is as smooth as real."""
    out = {}
    for key in ("acceleration", "jerk"):
        reference = float(np.mean([r[key] for r in real]))
        if reference <= 0:
            raise ValueError(f"the real motions have no {key}: nothing to compare with")
        out[f"{key}_ratio"] = float(np.mean([g[key] for g in generated])) / reference
    return out
