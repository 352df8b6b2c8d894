"""Evaluation metrics on tiny arrays whose answers are known by hand or by a brute-force
re-implementation that makes the same random draws."""
import math

import numpy as np
import pytest

from runtime.evaluation import metrics

from runtime.evaluation.metrics import (FOOT_JOINTS, SKATING_SPEED, acceleration,
                                         activation_statistics, confidence_interval, diversity,
                                         field_to_t_factor,
                                         euclidean_distance_matrix, fid, floating,
                                         floor_penetration, foot_skating_ratio, frechet_distance,
                                         jerk, matching_score, multimodality, physical_metrics,
                                         r_precision, smoothness_ratios, travel_speed)
from runtime.motion.skeleton import FPS, HUMANML3D

FOOT_HEIGHT = 0.02  # m: the standing figure's feet, well inside the 5 cm contact band


def _standing(frames: int = 10) -> np.ndarray:
    """HumanML3D's rest pose with the feet 2 cm above the floor, held still: (T, 22, 3)."""
    offsets = HUMANML3D.template_offsets()
    pose = np.zeros((HUMANML3D.num_joints, 3))
    for joint, parent in enumerate(HUMANML3D.parents):
        if parent >= 0:
            pose[joint] = pose[parent] + offsets[joint]
    pose[:, 1] += FOOT_HEIGHT - pose[list(FOOT_JOINTS), 1].min()
    return np.repeat(pose[None], frames, axis=0)


def _walking_in_place_along_x(speed: float, frames: int = 10) -> np.ndarray:
    """The standing figure translated along x at ``speed`` m/s, feet on the ground."""
    joints = _standing(frames)
    joints[..., 0] += speed * np.arange(frames)[:, None] / FPS
    return joints


# --- FID ---------------------------------------------------------------------------------

def test_fid_of_a_set_with_itself_is_zero():
    emb = np.random.default_rng(0).normal(size=(200, 4))
    assert fid(emb, emb) == pytest.approx(0.0, abs=1e-6)


def test_frechet_distance_of_diagonal_gaussians_is_the_closed_form():
    # |mu1 - mu2|^2 = 1 + 4; Tr(S1 + S2 - 2 (S1 S2)^(1/2)) = 1 + 4 + 4 + 9 - 2 (2 + 6) = 2.
    value = frechet_distance(np.zeros(2), np.diag([1.0, 4.0]), np.array([1.0, 2.0]),
                             np.diag([4.0, 9.0]))
    assert value == pytest.approx(7.0, abs=1e-9)


def test_fid_of_a_gaussian_shifted_by_three_is_about_nine():
    rng = np.random.default_rng(1)
    real = rng.normal(size=(20000, 4))
    generated = rng.normal(size=(20000, 4)) + np.array([3.0, 0.0, 0.0, 0.0])
    assert fid(real, generated) == pytest.approx(9.0, abs=0.2)


def test_activation_statistics_are_the_mean_and_unbiased_covariance():
    mu, sigma = activation_statistics(np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 4.0]]))
    np.testing.assert_allclose(mu, [2.0, 2.0])
    np.testing.assert_allclose(sigma, [[4.0, 3.0], [3.0, 3.0]])   # divided by N - 1 = 2


def test_singular_product_gets_the_reference_epsilon_offset():
    # sqrtm of the nilpotent product [[0, 1], [0, 0]] is not finite, so the reference adds
    # eps to both diagonals: Tr sqrt((1 + eps) [[eps, 1], [0, eps]]) = 2 sqrt(eps (1 + eps)).
    eps = 1e-6
    nilpotent = np.array([[0.0, 1.0], [0.0, 0.0]])
    with pytest.warns(RuntimeWarning, match="singular product"):
        value = frechet_distance(np.zeros(2), nilpotent, np.zeros(2), np.eye(2), eps=eps)
    assert value == pytest.approx(0.0 + 2.0 - 4.0 * math.sqrt(eps * (1 + eps)), rel=1e-9)


def test_small_imaginary_parts_are_dropped_and_large_ones_raise():
    # sqrt(diag(-1e-8, 1)) = diag(1e-4 i, 1): the 1e-4 imaginary part is rounding-sized.
    value = frechet_distance(np.zeros(2), np.diag([-1e-8, 1.0]), np.zeros(2), np.eye(2))
    assert value == pytest.approx((1.0 - 1e-8) + 2.0 - 2.0 * 1.0, abs=1e-12)
    with pytest.raises(ValueError, match="imaginary"):
        frechet_distance(np.zeros(2), np.diag([-1.0, 1.0]), np.zeros(2), np.eye(2))


def test_frechet_distance_rejects_disagreeing_shapes_and_nan():
    with pytest.raises(ValueError, match="shapes"):
        frechet_distance(np.zeros(2), np.eye(2), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        fid(np.full((4, 2), np.nan), np.ones((4, 2)))


# --- R-precision and matching score ------------------------------------------------------

def test_distance_matrix_by_hand_and_zero_not_nan_on_identical_rows():
    np.testing.assert_allclose(euclidean_distance_matrix([[0.0, 0.0]], [[3.0, 4.0], [0.0, 0.0]]),
                               [[5.0, 0.0]])
    rows = np.random.default_rng(2).normal(size=(200, 64)) * 100.0
    assert np.all(np.isfinite(np.diag(euclidean_distance_matrix(rows, rows))))
    np.testing.assert_allclose(np.diag(euclidean_distance_matrix(rows, rows)), 0.0, atol=1e-4)


def test_r_precision_of_a_perfect_embedding_is_one():
    text = np.random.default_rng(3).normal(size=(64, 8)) * 10.0
    np.testing.assert_array_equal(
        r_precision(text, text.copy(), rng=np.random.default_rng(4)), [1.0, 1.0, 1.0])


def test_r_precision_when_the_matched_motion_is_always_second():
    # One-hot texts paired (0, 1), (2, 3), ...; each motion sits 40 % of the way from its own
    # text to the partner's, so a text's nearest motion is its partner's (0.4 |e_i - e_p|),
    # its own is second (0.6 |e_i - e_p|), and every other one is farther (sqrt(1.52)).
    text = np.eye(32) * 10.0
    partner = np.arange(32) ^ 1
    motion = 0.4 * text + 0.6 * text[partner]
    np.testing.assert_allclose(r_precision(text, motion), [0.0, 1.0, 1.0])


def test_r_precision_of_random_embeddings_is_chance():
    rng = np.random.default_rng(5)
    text, motion = rng.normal(size=(2, 32 * 400, 16))
    np.testing.assert_allclose(r_precision(text, motion, rng=rng), [1 / 32, 2 / 32, 3 / 32],
                               atol=0.006)


def test_r_precision_drops_the_incomplete_last_batch():
    text = np.random.default_rng(6).normal(size=(40, 8)) * 10.0
    motion = text.copy()
    motion[32:] = motion[32:][::-1]  # the 8 leftover pairs are all mismatched
    np.testing.assert_array_equal(r_precision(text, motion), [1.0, 1.0, 1.0])


def test_r_precision_matches_a_brute_force_with_the_same_shuffle():
    rng = np.random.default_rng(7)
    text, motion = rng.normal(size=(2, 100, 4))
    order = np.random.default_rng(8).permutation(100)[:96].reshape(3, 32)
    hits = np.zeros(3)
    for batch in order:
        for i in batch:
            distances = [np.linalg.norm(text[i] - motion[j]) for j in batch]
            rank = sum(d < np.linalg.norm(text[i] - motion[i]) for d in distances)
            hits += np.arange(3) >= rank
    np.testing.assert_allclose(r_precision(text, motion, rng=np.random.default_rng(8)),
                               hits / 96)


def test_r_precision_needs_a_full_batch_and_a_sensible_top_k():
    emb = np.zeros((31, 4))
    with pytest.raises(ValueError, match="full batch"):
        r_precision(emb, emb)
    with pytest.raises(ValueError, match="top_k"):
        r_precision(np.zeros((8, 4)), np.zeros((8, 4)), batch_size=4, top_k=5)
    with pytest.raises(ValueError, match="same shape"):
        r_precision(np.zeros((32, 4)), np.zeros((32, 5)))


def test_matching_score_by_hand():
    text = np.array([[0.0, 0.0], [1.0, 1.0]])
    motion = np.array([[3.0, 4.0], [1.0, 2.0]])
    assert matching_score(text, motion) == pytest.approx((5.0 + 1.0) / 2)


# --- diversity and multimodality ---------------------------------------------------------

def test_diversity_of_a_constant_set_is_zero():
    assert diversity(np.ones((20, 3)), pairs=10, rng=np.random.default_rng(0)) == 0.0


def test_diversity_of_points_on_a_line_is_the_mean_index_gap():
    # Row i is the point (i, 0): the distance of a drawn pair is |first - second|.
    points = np.stack([np.arange(50.0), np.zeros(50)], axis=1)
    draws = np.random.default_rng(9)
    first, second = draws.choice(50, 20, replace=False), draws.choice(50, 20, replace=False)
    expected = np.abs(first - second).mean()
    assert expected > 0
    assert diversity(points, pairs=20, rng=np.random.default_rng(9)) == pytest.approx(expected)


def test_diversity_needs_more_rows_than_pairs():
    with pytest.raises(ValueError, match="more embeddings than pairs"):
        diversity(np.zeros((300, 2)), pairs=300, rng=np.random.default_rng(0))


def test_multimodality_of_identical_generations_is_zero():
    emb = np.repeat(np.random.default_rng(0).normal(size=(4, 1, 3)), 12, axis=1)
    assert multimodality(emb, pairs=10, rng=np.random.default_rng(1)) == 0.0


def test_multimodality_uses_the_same_pairs_for_every_text():
    # Generation r of text t is the point (t + 1) r on a line: a pair's distance is
    # (t + 1) |first - second|, so the mean over texts 0, 1, 2 is 2 mean|first - second|.
    emb = (np.arange(1.0, 4.0)[:, None] * np.arange(12.0)[None, :])[..., None]   # (3, 12, 1)
    draws = np.random.default_rng(10)
    first, second = draws.choice(12, 10, replace=False), draws.choice(12, 10, replace=False)
    expected = 2.0 * np.abs(first - second).mean()
    assert multimodality(emb, pairs=10, rng=np.random.default_rng(10)) == pytest.approx(expected)


def test_multimodality_needs_more_generations_than_pairs_and_three_dimensions():
    with pytest.raises(ValueError, match="more generations per text than pairs"):
        multimodality(np.zeros((2, 10, 3)), pairs=10, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="3 dimensions"):
        multimodality(np.zeros((20, 3)), pairs=10, rng=np.random.default_rng(0))


# --- confidence interval -----------------------------------------------------------------

def test_confidence_interval_is_students_t_with_the_sample_std():
    # three runs: t(2) at 97.5 % is 4.302652729749462, s (ddof=1) of 1, 2, 3 is 1
    mean, half_width = confidence_interval([1.0, 2.0, 3.0])
    assert mean == 2.0
    assert half_width == pytest.approx(4.302652729749462 / math.sqrt(3), rel=1e-9)


def test_two_runs_give_a_far_wider_interval_than_the_fields_convention():
    values = [1.0, 3.0]
    _, half_width = confidence_interval(values)
    field = 1.96 * np.std(values) / math.sqrt(2)          # T2M's get_metric_statistics
    # t(1) at 97.5 % is 12.706; s of 1, 3 is √2, over √2 runs: 1
    assert half_width == pytest.approx(12.706204736174698, rel=1e-9)
    assert half_width / field == pytest.approx(field_to_t_factor(2), rel=1e-9)
    assert field_to_t_factor(2) > 9.0
    assert field_to_t_factor(20) == pytest.approx(1.10, abs=0.01)
    with pytest.raises(ValueError, match="at least 2"):
        field_to_t_factor(1)


def test_confidence_interval_of_one_run_and_other_levels():
    assert confidence_interval([5.0]) == (5.0, 0.0)
    _, half_width = confidence_interval([1.0, 2.0, 3.0], confidence=0.99)
    assert half_width == pytest.approx(9.924843200918272 / math.sqrt(3), rel=1e-9)
    with pytest.raises(ValueError, match="confidence"):
        confidence_interval([1.0, 2.0], confidence=95)


# --- physical plausibility ---------------------------------------------------------------

def test_thresholds_are_the_documented_ones():
    assert FOOT_JOINTS == (7, 8, 10, 11)
    assert SKATING_SPEED == 0.5


def test_a_standing_figure_is_physically_perfect():
    assert physical_metrics(_standing(), fps=FPS) == {
        "foot_skating": 0.0, "floor_penetration": 0.0, "floating": 0.0, "acceleration": 0.0,
        "jerk": 0.0, "limb_pops": 0.0, "bone_stretch": 0.0}


def test_feet_dragging_at_one_metre_per_second_skate_all_the_time():
    joints = _walking_in_place_along_x(1.0)
    assert foot_skating_ratio(joints, fps=FPS) == 1.0
    assert floating(joints) == 0.0
    assert jerk(joints, fps=FPS) == pytest.approx(0.0, abs=1e-6)


def test_skating_threshold_separates_slow_from_fast_sliding():
    assert foot_skating_ratio(_walking_in_place_along_x(0.4), fps=FPS) == 0.0
    assert foot_skating_ratio(_walking_in_place_along_x(0.6), fps=FPS) == 1.0
    assert foot_skating_ratio(_walking_in_place_along_x(0.6), fps=10.0) == 0.0  # 0.3 m/s


def test_skating_is_counted_over_contacts_only():
    dragging = _walking_in_place_along_x(1.0)
    lifted = dragging.copy()
    lifted[:, [8, 11], 1] += 0.3   # the right foot slides in the air: not a contact
    assert foot_skating_ratio(lifted, fps=FPS) == 1.0
    planted = dragging.copy()
    planted[:, [8, 11]] = _standing()[:, [8, 11]]   # the right foot stays put on the ground
    assert foot_skating_ratio(planted, fps=FPS) == 0.5


def test_contact_needs_both_frames_of_a_pair():
    hopping = _walking_in_place_along_x(1.0)
    hopping[1::2, :, 1] += 0.18    # every other frame the whole figure is 20 cm up
    assert foot_skating_ratio(hopping, fps=FPS) == 0.0
    assert floating(hopping) == 0.5


def test_floor_penetration_is_the_mean_depth_of_the_lowest_joint():
    sunk = _standing()
    sunk[..., 1] -= FOOT_HEIGHT + 0.1   # the feet 10 cm below the floor
    assert floor_penetration(sunk) == pytest.approx(0.1)
    assert floating(sunk) == 0.0
    half_sunk = _standing()
    half_sunk[::2, :, 1] -= FOOT_HEIGHT + 0.1
    assert floor_penetration(half_sunk) == pytest.approx(0.05)
    assert floor_penetration(sunk, floor=-0.2) == 0.0


def test_a_figure_thirty_centimetres_up_is_floating():
    raised = _standing()
    raised[..., 1] += 0.3 - FOOT_HEIGHT
    metrics = physical_metrics(raised, fps=FPS)
    assert metrics["floating"] == 1.0
    assert metrics["floor_penetration"] == 0.0 and metrics["foot_skating"] == 0.0


def test_floating_looks_at_the_feet_only():
    reaching_down = _standing()
    reaching_down[..., 1] += 0.3 - FOOT_HEIGHT
    reaching_down[:, [20, 21], 1] = 0.0   # wrists on the floor, feet 30 cm up
    assert floating(reaching_down) == 1.0


def test_jerk_of_a_cubic_trajectory_is_six():
    joints = _standing(12)
    time = np.arange(12) / FPS
    joints[..., 0] += (time ** 3)[:, None]   # x = t^3 (m): d^3x/dt^3 = 6 m/s^3
    assert jerk(joints, fps=FPS) == pytest.approx(6.0, rel=1e-6)


def test_acceleration_of_a_parabola_is_its_constant_second_difference():
    joints = _standing(15)
    frame = np.arange(15)
    joints[..., 0] += 0.01 * frame[:, None] ** 2   # x = 0.01 f^2 m: Δ²x = 0.02 m = 2 cm/frame²
    assert acceleration(joints) == pytest.approx(2.0, rel=1e-9)
    joints[..., 2] += 0.015 * frame[:, None] ** 2  # Δ²z = 3 cm: |(2, 0, 3)| = √13 per joint
    assert acceleration(joints) == pytest.approx(math.sqrt(13.0), rel=1e-9)


def test_acceleration_ignores_constant_velocity_and_averages_over_joints():
    assert acceleration(_walking_in_place_along_x(1.5)) == pytest.approx(0.0, abs=1e-12)
    joints = _standing(8)
    joints[::2, 21, 1] += 0.01   # the right wrist alone flickers by 1 cm every other frame
    # |Δ²| = 2 cm at every inner frame for one joint of 22
    assert acceleration(joints) == pytest.approx(2.0 / 22, rel=1e-9)


def test_jerk_of_a_parabola_is_zero_and_of_a_flicker_is_not():
    joints = _standing(12)
    joints[..., 0] += 0.01 * np.arange(12)[:, None] ** 2
    assert jerk(joints, fps=FPS) == pytest.approx(0.0, abs=1e-9)
    joints[::2, :, 1] += 0.01    # ±1 cm alternating: Δ³ = 4 cm per frame³ on every joint
    assert jerk(joints, fps=FPS) == pytest.approx(0.04 * FPS ** 3, rel=1e-9)


def test_travel_speed_along_the_path_and_net():
    walking = _walking_in_place_along_x(1.2, frames=21)
    assert travel_speed(walking, fps=FPS) == pytest.approx(1.2, rel=1e-9)
    assert travel_speed(walking, fps=FPS, net=True) == pytest.approx(1.2, rel=1e-9)
    pacing = _standing(21)
    pacing[1::2, :, 2] += 0.05   # 5 cm sideways and back every frame: 1 m/s, going nowhere
    assert travel_speed(pacing, fps=FPS) == pytest.approx(1.0, rel=1e-9)
    assert travel_speed(pacing, fps=FPS, net=True) == pytest.approx(0.0, abs=1e-12)
    lifted = _standing(21)
    lifted[..., 1] += np.linspace(0, 1, 21)[:, None]  # vertical motion is not travel
    assert travel_speed(lifted, fps=FPS) == pytest.approx(0.0, abs=1e-12)


def test_smoothness_ratios_divide_by_the_real_mean():
    rows = [{"acceleration": 1.0, "jerk": 2.0}, {"acceleration": 3.0, "jerk": 6.0}]
    real = [{"acceleration": 0.5, "jerk": 1.0}, {"acceleration": 1.5, "jerk": 1.0}]
    assert smoothness_ratios(rows, real) == pytest.approx({"acceleration_ratio": 2.0,
                                                           "jerk_ratio": 4.0})
    with pytest.raises(ValueError, match="no acceleration"):
        smoothness_ratios(rows, [{"acceleration": 0.0, "jerk": 1.0}])


def test_joints_are_validated():
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        jerk(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="NaN"):
        floating(np.full((10, 22, 3), np.nan))
    with pytest.raises(ValueError, match="4 frames"):
        jerk(_standing(3))
    with pytest.raises(ValueError, match="2 frames"):
        foot_skating_ratio(_standing(1))
    with pytest.raises(ValueError, match="3 frames"):
        acceleration(_standing(2))
    with pytest.raises(ValueError, match="2 frames"):
        travel_speed(_standing(1))


# --- the wave's sideways swing ------------------------------------------------------------

def _standing_with_wrist(wrist_sideways, heading_deg=0.0):
    """A still body facing +z (HumanML3D: left hip at +x) turned by ``heading_deg`` about
    the up axis, its right wrist ``wrist_sideways`` (T,) m to its right at head height."""
    t = len(wrist_sideways)
    joints = np.zeros((t, 22, 3))
    joints[:, HUMANML3D.index("pelvis")] = [0.0, 0.9, 0.0]
    joints[:, HUMANML3D.index("l_hip")] = [0.1, 0.85, 0.0]
    joints[:, HUMANML3D.index("r_hip")] = [-0.1, 0.85, 0.0]
    joints[:, HUMANML3D.index("r_wrist"), 0] = -np.asarray(wrist_sideways)
    joints[:, HUMANML3D.index("r_wrist"), 1] = 1.7
    a = np.radians(heading_deg)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return joints @ turn.T + np.array([3.0, 0.0, -2.0])


def test_sideways_offset_follows_the_bodys_heading():
    offsets = np.linspace(0.1, 0.4, 30)
    for heading in (0.0, 90.0, 210.0):
        np.testing.assert_allclose(metrics.sideways_offset(_standing_with_wrist(offsets,
                                                                                heading)),
                                   offsets, atol=1e-12)
    with pytest.raises(ValueError, match="hips coincide"):
        metrics.sideways_offset(np.zeros((30, 22, 3)))


def test_forward_offset_is_ahead_of_the_pelvis_along_the_bodys_facing():
    """A body facing +z (HumanML3D) whose wrist is 0.2 m in front of it and then behind
    it, turned to several headings: ahead reads positive, whatever the heading, and a
    sideways offset reads nothing forward."""
    wrist = np.r_[np.full(10, 0.2), np.full(10, -0.2)]
    for heading in (0.0, 90.0, 210.0):
        joints = _standing_with_wrist(np.zeros(20), heading)
        a = np.radians(heading)
        facing = np.array([np.sin(a), 0.0, np.cos(a)])           # +z turned by the heading
        joints[:, HUMANML3D.index("r_wrist")] += wrist[:, None] * facing
        np.testing.assert_allclose(metrics.forward_offset(joints), wrist, atol=1e-12)
        np.testing.assert_allclose(metrics.sideways_offset(joints), 0.0, atol=1e-12)
        aside = _standing_with_wrist(np.full(20, 0.3), heading)
        np.testing.assert_allclose(metrics.forward_offset(aside), 0.0, atol=1e-12)


def test_sway_sees_a_swing_not_a_held_or_slowly_moving_hand():
    fps = 20
    time = np.arange(120) / fps
    swing = 0.3 + 0.15 * np.sin(2 * np.pi * 2.0 * time)          # a 2-Hz wave, 15 cm
    assert metrics.sway(swing, fps=fps) == pytest.approx(0.15 / np.sqrt(2), rel=0.1)
    assert metrics.sway(np.full(120, 0.3), fps=fps) == 0.0          # held to one side
    slow = 0.3 * time / time[-1]                                  # raised slowly sideways
    assert metrics.sway(slow, fps=fps) < 0.002
    assert metrics.sway(metrics.sideways_offset(_standing_with_wrist(swing, 45.0)),
                        fps=fps) == pytest.approx(metrics.sway(swing, fps=fps))
    with pytest.raises(ValueError, match="at least 21 frames"):
        metrics.sway(swing[:10], fps=fps)


def test_a_forearm_that_flips_in_one_frame_is_a_pop_and_a_swinging_one_is_not():
    """A forearm swinging through 90° over 10 frames turns 9° a frame: no pop; the same
    forearm jumping 60° between two frames is one pop in the clip."""
    from runtime.evaluation.metrics import limb_pops, limb_turns
    joints = _standing(30)
    elbow, wrist = HUMANML3D.index("r_elbow"), HUMANML3D.index("r_wrist")
    length = np.linalg.norm(joints[0, wrist] - joints[0, elbow])
    angles = np.radians(np.concatenate([np.zeros(5), np.linspace(0, 90, 11),
                                        np.full(len(joints) - 16, 90.0)]))
    swung = joints.copy()
    swung[:, wrist] = swung[:, elbow] + length * np.stack(
        [np.sin(angles), -np.cos(angles), np.zeros_like(angles)], -1)
    assert limb_turns(swung).max() == pytest.approx(9.0, abs=1e-6)
    assert limb_pops(swung, fps=FPS) == 0.0
    popped = swung.copy()
    popped[20:, wrist] = popped[20:, elbow] + length * np.array(
        [np.sin(np.radians(30)), -np.cos(np.radians(30)), 0.0])
    assert limb_turns(popped)[19] == pytest.approx(60.0, abs=1e-6)
    assert limb_pops(popped, fps=FPS) == pytest.approx(FPS / (len(joints) - 1))


def test_bone_stretch_is_the_largest_change_of_a_bones_length_from_its_usual():
    from runtime.evaluation.metrics import bone_stretch
    from runtime.motion.skeleton import HUMANML3D
    joints = _standing()
    assert bone_stretch(joints) == 0.0                          # a rigid skeleton
    wrist, elbow = HUMANML3D.index("l_wrist"), HUMANML3D.index("l_elbow")
    shrunk = joints.copy()
    shrunk[5, wrist] = shrunk[5, elbow] + 0.5 * (shrunk[5, wrist] - shrunk[5, elbow])
    assert bone_stretch(shrunk) == pytest.approx(0.5)          # the forearm at half, once
    moved = joints + np.array([0.3, 0.0, 0.1])                  # moving the body is rigid
    assert bone_stretch(moved) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="22"):
        bone_stretch(joints[:, :10])
