"""Variations longer than the model's window: the long-motion path with a batch of N, each
candidate in-betweened from its own previous window; one candidate is the plain generation."""
import numpy as np

from runtime.model.span_composition import SpanComposition
from runtime.text.timing import parse_timing
from test_timing import _request, database, pipeline  # noqa: F401
from support import spy_on_sampler

# 4 s = 80 frames on the tiny model's 48-frame window: windows at 0, 8, ..., 32 (overlap 40).
SECONDS, FRAMES, STARTS = 4.0, 80, (0, 8, 16, 24, 32)


def test_each_candidate_is_stitched_from_its_own_windows(pipeline, monkeypatch):
    calls = []
    original = pipeline._sample_windows

    def spy(*args, **kw):
        raw, retrieved, rates = original(*args, **kw)
        calls.append((kw.get("known_raw"), kw.get("known"), raw, kw.get("count")))
        return raw, retrieved, rates

    monkeypatch.setattr(pipeline, "_sample_windows", spy)
    request = _request(prompt="walk forward then kick", seconds=SECONDS)
    results = pipeline.generate_variations(request, 3)
    assert [r.features.shape for r in results] == [(FRAMES, 263)] * 3
    assert len({r.features.tobytes() for r in results}) == 3
    assert [c[3] for c in calls] == [3] * len(STARTS)      # every window samples all three
    assert calls[0][1] is None
    for (given, known, raw, _), start, previous_end in zip(calls, STARTS,
                                                           [0] + [s + 48 for s in STARTS]):
        for i, result in enumerate(results):
            # Each candidate's window is its own output where it lies, and is given exactly
            # the candidate's own frames from the windows before it.
            np.testing.assert_array_equal(result.features[start:start + 48], raw[i])
            if start == 0:
                continue
            shared = previous_end - start
            assert known[i, :shared].all() and not known[i, shared:].any()
            np.testing.assert_array_equal(given[i, :shared],
                                          result.features[start:start + shared])
    assert all(0.0 <= r.branch_rate <= 1.0 for r in results)


def test_one_candidate_is_the_generation_and_the_seed_repeats(pipeline):
    request = _request(prompt="walk forward then kick", seconds=SECONDS)
    alone = pipeline.generate(request)
    np.testing.assert_array_equal(pipeline.generate_variations(request, 1)[0].features,
                                  alone.features)
    first = pipeline.generate_variations(request, 2)
    again = pipeline.generate_variations(request, 2)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.features, b.features)


def test_a_timed_long_variation_composes_in_every_window(pipeline, monkeypatch):
    seen = spy_on_sampler(monkeypatch)
    request = _request(prompt="walk then kick", seconds=SECONDS,
                       timing=parse_timing("walk forward:2,kick:2"))
    results = pipeline.generate_variations(request, 2)
    assert len(results) == 2 and len(seen) == len(STARTS)
    assert all(isinstance(c, SpanComposition) and c.weights.shape[0] == 2 for c in seen)
