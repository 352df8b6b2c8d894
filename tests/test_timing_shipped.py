"""Timing per script on the shipped model: a script's motion happens in its span.

"walk forward" then "wave" (and the reverse order), 5 s: the right wrist is higher inside
the wave span than outside it, and the pelvis travels inside the walk span and hardly at all
inside the wave span. Conditioning every frame on the whole prompt (before the per-span
composition) gave the wrist -0.05 to +0.08 m on these four cases and walked through the wave
at 0.5 to 2.6 m/s; the composition gives 0.83 to 1.0 m, and 0.01 to 0.05 m/s in the wave.
"""
import numpy as np
import pytest

from runtime.defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE
from runtime.model.sampling import SamplingConfig
from runtime.model.span_composition import EASE_FRAMES
from runtime.motion.skeleton import FPS, HUMANML3D
from runtime.pipeline import AMDPipeline, GenerationRequest
from runtime.text.timing import parse_timing, span_frames

SEEDS = (0, 1)
STEPS = 10  # the effect holds at 10 DDIM steps as at 50 (benchmarks/timing.py)
WRIST_MARGIN = 0.3  # metres; whole-prompt conditioning never exceeded 0.22 on 6 seeds at 50 steps


@pytest.fixture(scope="module")
def shipped():
    if not ((DEFAULT_CHECKPOINT / "model.safetensors").is_file()
            and (DEFAULT_DATABASE / "database.safetensors").is_file()):
        pytest.skip(f"needs the shipped model and database in {DEFAULT_CHECKPOINT.parent}")
    return AMDPipeline.from_paths(DEFAULT_CHECKPOINT, DEFAULT_DATABASE)


@pytest.mark.parametrize("timing, prompt", [
    ("walk forward:3,wave:2", "a person walks forward, then waves"),
    ("wave:2,walk forward:3", "a person waves, then walks forward")])
@pytest.mark.parametrize("seed", SEEDS)
def test_the_wrist_rises_only_inside_the_wave_and_the_walk_travels(shipped, timing, prompt,
                                                                   seed):
    spans = parse_timing(timing)
    result = shipped.generate(GenerationRequest(
        prompt, seconds=5.0, timing=spans, foot_cleanup=None,
        sampling=SamplingConfig(steps=STEPS, seed=seed)))
    joints = result.joints                                                   # (T, 22, 3)
    frames = dict(zip([s.script for s in spans], span_frames(spans, len(joints), FPS)))
    wave = np.zeros(len(joints), bool)
    wave[slice(*frames["wave"])] = True
    wrist = joints[:, HUMANML3D.index("r_wrist"), 1]                         # (T,) height
    assert wrist[wave].mean() - wrist[~wave].mean() > WRIST_MARGIN

    pelvis = joints[:, HUMANML3D.index("pelvis")][:, [0, 2]]                 # (T, 2) ground

    def speed(first, end):  # m/s over the span, away from the ease at its borders
        first, end = first + EASE_FRAMES // 2, end - EASE_FRAMES // 2
        return np.linalg.norm(pelvis[end] - pelvis[first]) / (end - first) * FPS

    walk_speed, wave_speed = speed(*frames["walk forward"]), speed(*frames["wave"])
    assert walk_speed > 0.6 and wave_speed < 0.3, (walk_speed, wave_speed)
