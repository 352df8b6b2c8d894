"""Timing per script: parsing and checks, the reference layout on each script's span, the
composition of each script's part (one window, variations, batches, the windows of a long
motion), and that generation without a timing is what it was."""
import numpy as np
import pytest
import torch

from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.retrieval.database import build_database
from runtime.motion.features import Normalizer
from runtime.model.network import AMDConfig
from runtime.motion.skeleton import FPS
from runtime.pipeline import AMDPipeline, GenerationRequest
from runtime.model.sampling import SamplingConfig
from runtime.model.schedule import ScheduleConfig
from runtime.model.guidance import Conditioning
from runtime.model.span_composition import (CONTEXT_FRAMES, SpanComposition, part_crops,
                                            span_weights)
from runtime.text.text_encoder import shared_encoder
from runtime.text.timing import (ScriptSpan, check_spans, equal_spans, parse_timing, span_frames,
                            spans_summary)
from support import spy_on_sampler, untrained_network
from test_database import TEST, TRAIN, features_of, half, write_dataset

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=48, max_scripts=4)


# ---------------------------------------------------------------- the text form

def test_consecutive_durations_and_explicit_starts():
    assert parse_timing("walk forward:3,wave:2") == (ScriptSpan("walk forward", 0.0, 3.0),
                                                     ScriptSpan("wave", 3.0, 2.0))
    spans = parse_timing(" walk  forward :3 , wave@4:1.5, kick:0.5")
    assert spans == (ScriptSpan("walk forward", 0.0, 3.0), ScriptSpan("wave", 4.0, 1.5),
                     ScriptSpan("kick", 5.5, 0.5))
    assert parse_timing("walk forward + wave@1:2")[0] == ScriptSpan("walk forward + wave", 1, 2)
    assert spans_summary(spans, 20) == [
        {"script": "walk forward", "start_s": 0.0, "duration_s": 3.0, "frames": [0, 60]},
        {"script": "wave", "start_s": 4.0, "duration_s": 1.5, "frames": [80, 110]},
        {"script": "kick", "start_s": 5.5, "duration_s": 0.5, "frames": [110, 120]}]


@pytest.mark.parametrize("text, message", [
    ("", "empty"), ("walk:3,,wave:2", "empty entry"), ("walk:3,", "empty entry"),
    ("walk forward", "no duration"), (":3", "names no script"), ("walk:three", "not a number"),
    ("walk@x:3", "the start 'x' is not a number"), ("walk:nan", "finite"),
    ("walk:0", "must be positive"), ("walk:-1", "must be positive"),
    ("walk@-1:2", "before the motion"),
    ("walk:3,wave@2:2", "'wave' \\(from 2 s\\) overlaps 'walk' \\(until 3 s\\)"),
    ("walk@4:1,wave@0:1", "overlaps"),
])
def test_bad_timings_say_what_is_wrong(text, message):
    with pytest.raises(ValueError, match=message):
        parse_timing(text)


def test_spans_must_fit_the_motion():
    spans = parse_timing("walk forward:3,wave:2")
    check_spans(spans, 5.0)
    with pytest.raises(ValueError, match="'wave' ends at 5 s, after the motion's 4 s"):
        check_spans(spans, 4.0)
    with pytest.raises(ValueError, match="covers no frame"):
        span_frames(parse_timing("walk:1,wave:0.01"), 40, 20)


def test_equal_spans_are_the_old_equal_shares_in_frames():
    for scripts, seconds in [(["a", "b"], 6.0), (["a", "b", "c"], 7.3), (["a"] * 4, 2.45)]:
        total = int(round(seconds * FPS))
        edges = np.linspace(0, total, len(scripts) + 1).round().astype(int)
        assert span_frames(equal_spans(scripts, seconds), total, FPS) == \
            list(zip(edges[:-1], edges[1:]))


# ---------------------------------------------------------------- the reference layout

@pytest.fixture(scope="module")
def database(tmp_path_factory):
    root = write_dataset(tmp_path_factory.mktemp("dataset"), TRAIN, TEST)
    return build_database(root, tmp_path_factory.mktemp("db") / "db", progress=False)


def test_reference_layout_fills_each_span_and_masks_the_gaps(database):
    motion, mask, hits = database.reference_layout(["raise left hand", "walk forward"], 60,
                                                   [(5, 15), (30, 60)])
    assert motion.shape == (60, 263) and [h.script for h in hits] == ["raise left hand",
                                                                      "walk forward"]
    np.testing.assert_array_equal(mask, np.r_[[False] * 5, [True] * 10, [False] * 15,
                                              [True] * 30])
    raise_window = half(features_of("raise_kick", 60)[0:25])
    np.testing.assert_array_equal(motion[5:15], raise_window[7:17])   # centred crop of 25
    np.testing.assert_array_equal(motion[30:], half(features_of("walk_d", 30)))
    assert not motion[~mask].any()
    # Consecutive spans over every frame: exactly the equal-share layout.
    old, old_hits = database.reference_motion(["raise left hand", "walk forward"], 60)
    new, new_mask, new_hits = database.reference_layout(["raise left hand", "walk forward"],
                                                        60, [(0, 30), (30, 60)])
    np.testing.assert_array_equal(old, new)
    assert new_mask.all() and old_hits == new_hits


# ---------------------------------------------------------------- through the pipeline

@pytest.fixture(scope="module")
def pipeline(database, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(folder, untrained_network(TINY),
                    Normalizer(database.mean, database.std), ScheduleConfig(), {"note": "random"})
    return AMDPipeline(load_checkpoint(folder), database=database)


def _request(**kw):
    # DDIM, the sampler the golden features below were recorded with (the default has been
    # DPM-Solver++(2M) since session 15): the goldens are about the conditioning.
    kw.setdefault("sampling", SamplingConfig(steps=3, seed=2, mode="ddim"))
    kw.setdefault("foot_cleanup", None)
    return GenerationRequest(**kw)


def test_conditioning_puts_each_reference_on_its_span(pipeline, database):
    request = _request(prompt="raise the left hand, then walk forward", seconds=2.4,
                       timing=parse_timing("raise left hand@0.5:0.5,walk forward@1.2:1.2"))
    assert pipeline.scripts_for(request) == ["raise left hand", "walk forward"]
    frames = pipeline._timing_frames(request, 48)
    assert frames == [(10, 20), (24, 48)]
    cond, hits = pipeline._conditioning(request.prompt, pipeline.scripts_for(request), 48,
                                        True, frames)
    expected = np.zeros(48, bool)
    expected[10:20] = expected[24:48] = True
    np.testing.assert_array_equal(cond.reference_mask[0].numpy(), expected)
    reference = cond.reference[0].numpy()
    assert not reference[~expected].any() and np.abs(reference[expected]).sum(1).min() > 0
    walk = database.window(hits[1].row)
    np.testing.assert_allclose(
        reference[24:48], Normalizer(database.mean, database.std).normalize(
            walk[np.arange(24) % len(walk)] if len(walk) < 24 else
            walk[(len(walk) - 24) // 2:][:24]), rtol=1e-5, atol=1e-5)


# Features of the untimed generation below, recorded before the per-span composition existed.
UNTIMED_GOLDEN = [
    [-1.2474228143692017, -1.221798300743103, -0.12906505167484283, 1.0102177858352661],
    [-1.1224377155303955, -1.2610642910003662, -0.10914068669080734, 0.7013558149337769],
    [-1.1560466289520264, -1.365704894065857, -0.14581842720508575, 0.9188281297683716]]


def test_the_papers_whole_prompt_conditioning_is_what_it_was(pipeline, monkeypatch):
    """``compose_scripts=False``: every frame on the whole prompt and all its scripts."""
    seen = spy_on_sampler(monkeypatch)
    plain = pipeline.generate(_request(prompt="raise left hand then walk forward", seconds=2.4,
                                       scripts=("raise left hand", "walk forward"),
                                       compose_scripts=False))
    assert isinstance(seen[0], Conditioning)
    np.testing.assert_allclose(plain.features[[0, 23, 47]][:, [0, 3, 100, 262]],
                               UNTIMED_GOLDEN, rtol=1e-5, atol=1e-6)


def test_a_timing_composes_each_script_on_its_span(pipeline, monkeypatch):
    """Equal shares as a timing are not the paper's conditioning: each script's part is
    captioned and scripted by that script alone, with its reference on its own span."""
    seen = spy_on_sampler(monkeypatch)
    scripts = ["raise left hand", "walk forward"]
    plain = pipeline.generate(_request(prompt="raise left hand then walk forward", seconds=2.4,
                                       scripts=tuple(scripts), compose_scripts=False))
    timed = pipeline.generate(_request(prompt="raise left hand then walk forward", seconds=2.4,
                                       timing=equal_spans(scripts, 2.4)))
    assert plain.scripts == timed.scripts and not np.array_equal(plain.features, timed.features)
    composition = seen[1]
    assert isinstance(composition, SpanComposition) and composition.count == 2
    np.testing.assert_allclose(composition.weights[0].numpy(),
                               span_weights([(0, 24), (24, 48)], 48)[:2], atol=1e-7)
    encoder = shared_encoder()
    np.testing.assert_allclose(composition.parts.text_emb.numpy(), encoder.encode(
        ["a person raise left hand", "a person walk forward"]), atol=1e-6)
    np.testing.assert_allclose(composition.parts.script_emb[:, 0].numpy(),
                               encoder.encode(scripts), atol=1e-6)
    assert composition.parts.script_mask.tolist() == [[True], [True]]
    expected = np.zeros((2, 48), bool)
    expected[0, :24] = expected[1, 24:] = True
    np.testing.assert_array_equal(composition.parts.reference_mask.numpy(), expected)
    # Each part's reference is the untimed layout's on its span, and nothing elsewhere.
    layout, _ = pipeline._conditioning("x", scripts, 48, True, [(0, 24), (24, 48)])
    reference = composition.parts.reference.numpy()
    np.testing.assert_array_equal(reference[0, :24], layout.reference[0, :24].numpy())
    np.testing.assert_array_equal(reference[1, 24:], layout.reference[0, 24:].numpy())
    assert not reference[0, 24:].any() and not reference[1, :24].any()
    assert [r.script for r in timed.references] == scripts



def test_without_a_timing_scripts_in_sequence_take_equal_shares(pipeline, monkeypatch):
    """The default: a prompt with several scripts and no timing is generated exactly as
    with an equal-share timing (each script on its share); one script stays one plain
    conditioning on the whole prompt."""
    seen = spy_on_sampler(monkeypatch)
    scripts = ("raise left hand", "walk forward")
    untimed = pipeline.generate(_request(prompt="raise left hand then walk forward",
                                         seconds=2.4, scripts=scripts))
    timed = pipeline.generate(_request(prompt="raise left hand then walk forward", seconds=2.4,
                                       timing=equal_spans(scripts, 2.4)))
    np.testing.assert_array_equal(untimed.features, timed.features)
    assert isinstance(seen[0], SpanComposition) and seen[0].count == 2
    pipeline.generate(_request(prompt="walk forward", seconds=2.4, scripts=("walk forward",)))
    assert isinstance(seen[2], Conditioning)

def test_more_scripts_than_frames_say_so_before_sampling(pipeline, monkeypatch):
    """A long prompt decomposes into more actions than a short motion has frames: the
    message names the count and what to do (it said "script 'wave with' (0.0297 s from
    0.0297 s) covers no frame at 20 fps" for a 2,000-character prompt)."""
    seen = spy_on_sampler(monkeypatch)
    scripts = tuple(f"wave {i} times" for i in range(25))
    with pytest.raises(ValueError, match="names 25 actions, more than the 1-s motion's 20 "
                                         "frames"):
        pipeline.generate(_request(prompt="wave and wave", seconds=1.0, scripts=scripts))
    assert not seen
    assert pipeline.generate(_request(prompt="wave and wave", seconds=1.0,
                                      scripts=scripts[:20])).features.shape[0] == 20


def test_composed_parts_are_cropped_by_default_and_whole_on_request(pipeline, monkeypatch):
    """By default each part is denoised on its span and CONTEXT_FRAMES either side
    (``span_composition.part_crops``); ``part_context = None`` denoises every part over
    the whole window, which gives other motion."""
    seen = spy_on_sampler(monkeypatch)
    request = _request(prompt="raise left hand then walk forward", seconds=2.4,
                       timing=parse_timing("raise left hand:1.2,walk forward:1.2"))
    cropped = pipeline.generate(request)
    assert seen[0].context == CONTEXT_FRAMES
    first, end = part_crops(seen[0].weights, seen[0].mask, CONTEXT_FRAMES, 8)
    assert end[0, 0] == 39 and first[0, 1] == 8       # neither part sees the whole window
    monkeypatch.setattr(pipeline, "part_context", None)
    whole = pipeline.generate(request)
    assert seen[1].context is None
    assert not np.array_equal(cropped.features, whole.features)


def test_the_frames_no_span_covers_get_the_whole_prompt_without_references(pipeline):
    request = _request(prompt="raise the left hand, then walk forward", seconds=2.4,
                       timing=parse_timing("raise left hand@0.5:0.5,walk forward@1.2:1.2"))
    scripts = pipeline.scripts_for(request)
    spans = pipeline._timing_frames(request, 48)
    composition, hits = pipeline._request_conditioning(request, scripts, 48)
    assert composition.count == 3 and [h.script for h in hits] == scripts
    gap = composition.parts.select(torch.tensor([2]))
    np.testing.assert_allclose(gap.text_emb.numpy(),
                               shared_encoder().encode([request.prompt]), atol=1e-6)
    assert gap.script_mask.sum() == 2 and not gap.reference_mask.any()
    weights = composition.weights[0].numpy()
    np.testing.assert_allclose(weights, span_weights(spans, 48), atol=1e-7)
    assert (weights[2, :5] == 1).all() and (weights[2, 34:] == 0).all()


def test_variations_and_batches_of_a_timed_request_use_its_composition(pipeline):
    request = _request(prompt="raise left hand then walk forward", seconds=2.4,
                       timing=parse_timing("raise left hand:1,walk forward:1.4"))
    alone = pipeline.generate(request)
    np.testing.assert_array_equal(pipeline.generate_variations(request, 1)[0].features,
                                  alone.features)
    np.testing.assert_array_equal(pipeline.generate_batch([request])[0].features,
                                  alone.features)
    batch = pipeline.generate_batch([request, _request(prompt="jump", seconds=1.0)])
    assert [r.features.shape for r in batch] == [(48, 263), (20, 263)]
    assert all(np.isfinite(r.joints).all() for r in batch)


def test_long_motion_windows_compose_the_parts_that_reach_into_them(pipeline, monkeypatch):
    seen = []
    original = pipeline._composed_conditioning

    def spy(prompt, scripts, frames, use_references, spans, weights):
        composition, hits = original(prompt, scripts, frames, use_references, spans, weights)
        seen.append((list(scripts), spans, weights, composition))
        return composition, hits

    monkeypatch.setattr(pipeline, "_composed_conditioning", spy)
    # 6 s = 120 frames in windows of 48 starting 0, 8, ..., 72 (overlap 40).
    timing = parse_timing("walk forward:1,raise left hand@3:1,kick:2")
    result = pipeline.generate(_request(prompt="walk, raise, kick", seconds=6.0, timing=timing))
    assert result.features.shape[0] == 120 and np.isfinite(result.joints).all()
    starts = list(range(0, 120 - 48, 8)) + [72]
    assert len(seen) == len(starts)
    frames = [(0, 20), (60, 80), (80, 120)]
    whole = span_weights(frames, 120)        # the blend is the whole motion's, cut per window
    for (scripts, spans, weights, composition), start in zip(seen, starts):
        assert scripts == ["walk forward", "raise left hand", "kick"]
        assert spans == [(a - start, b - start) for a, b in frames]
        np.testing.assert_array_equal(weights, whole[:, start:start + 48])
        present = [k for k in range(4) if whole[k, start:start + 48].any()]
        assert composition.count == len(present)
        np.testing.assert_allclose(composition.weights[0].numpy(),
                                   whole[present, start:start + 48], atol=1e-7)
    # Window 40-88 lies past the walk and its ease: the gap 20-60, the raise and the kick.
    assert [k for k in range(4) if whole[k, 40:88].any()] == [1, 2, 3]
    # The last window (72-120) has no uncovered frame near it: the raise and the kick only.
    assert seen[-1][3].count == 2


@pytest.mark.parametrize("kw, message", [
    (dict(timing=parse_timing("walk:3,wave:4")), "'wave' ends at 7 s, after the motion's 6 s"),
    (dict(timing=parse_timing("walk:3"), scripts=("walk", "wave")), "1 spans"),
    (dict(timing=parse_timing("run:3"), scripts=("walk",)), "names 'run', which is not"),
    (dict(timing=parse_timing("walk:3"), unconditional=True, prompt=""), "no timing"),
])
def test_requests_with_bad_timings_fail_before_sampling(kw, message):
    kw.setdefault("prompt", "walk then wave")
    with pytest.raises(ValueError, match=message):
        _request(seconds=6.0, **kw).validate()


def test_a_batch_samples_each_part_count_on_its_own(pipeline, monkeypatch):
    """generate_batch (the evaluation's path) pads a batch to its largest composition, so
    requests with different part counts go in separate batches, and come back in order:
    each equals its group sampled alone."""
    seen = spy_on_sampler(monkeypatch)
    two = _request(prompt="raise left hand then walk forward", seconds=2.4,
                   scripts=("raise left hand", "walk forward"))
    one = _request(prompt="walk forward", seconds=2.0, scripts=("walk forward",))
    mixed = pipeline.generate_batch([two, one, two])
    assert [type(c).__name__ for c in seen] == ["Conditioning", "SpanComposition"]
    assert seen[0].text_emb.shape[0] == 1 and seen[1].count == 2
    alone = pipeline.generate_batch([one])[0]
    pair = pipeline.generate_batch([two, two])
    np.testing.assert_array_equal(mixed[1].features, alone.features)
    np.testing.assert_array_equal(mixed[0].features, pair[0].features)
    np.testing.assert_array_equal(mixed[2].features, pair[1].features)


def test_scripts_crowded_into_short_equal_shares_get_a_notice():
    """``timing.crowded_notice``: several scripts whose equal shares are under
    ``MIN_SHARE_SECONDS`` each (a 2,000-character prompt gave 69 scripts in 6 s) get one
    line saying so; one script, or shares long enough, none."""
    from runtime.text.timing import MIN_SHARE_SECONDS, crowded_notice
    assert crowded_notice(["walk"], 0.2) is None
    assert crowded_notice(["walk", "wave"], 2 * MIN_SHARE_SECONDS) is None
    line = crowded_notice(["walk"] * 69, 6.0)
    assert line.startswith("69 actions share 6 s, 0.09 s each") and "shorten the prompt" in line
