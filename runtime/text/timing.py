"""Timing per script: when each anatomical script of a prompt happens, in seconds.

Without a timing the scripts share the motion equally, in order, and each share is
conditioned on its own script as with an equal-share timing (the pipeline's
``compose_scripts``; off, every frame is conditioned on the whole prompt, as the paper
does). A timing gives each script its own span, and each part of the motion is conditioned
on the script active there:
at every denoising step the model predicts the motion once per script (captioned by the
script, its reference motion on its span only) and once for the frames no span covers (the
whole prompt, no reference), and the predictions are blended per frame, easing across the
borders (``runtime.model.span_composition``). A long motion's windows cut that one blend.

Text form (``generate --timing``), comma-separated entries, each ``script:duration`` or
``script@start:duration`` in seconds::

    walk forward:3,wave:2            walk forward 0–3 s, wave 3–5 s (consecutive)
    walk forward:3,wave@4:1.5        walk forward 0–3 s, nothing 3–4 s, wave 4–5.5 s

An entry without ``@start`` starts where the one before it ends (the first at 0). Spans
are in time order and may leave gaps (there the model gets the whole prompt and no
reference motion) but may not overlap: actions of two body parts at once are one script,
``"walk forward + wave"``.

Stdlib only: the Blender panel draws spans before the dependencies are installed.
"""
from __future__ import annotations

from dataclasses import dataclass

EPSILON = 1e-6  # seconds: typed decimals (0.1 + 0.2) never count as an overlap


@dataclass(frozen=True)
class ScriptSpan:
    script: str
    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def frames(self, fps: float) -> tuple[int, int]:
        """[first, end) frames of the motion at ``fps``."""
        return int(round(self.start_s * fps)), int(round(self.end_s * fps))


# Seconds: an action given less than this in equal shares has no time to play out (a
# 2,000-character prompt became 69 scripts in 6 s, 2 frames each, and the walk in it
# hardly moved: 2.87 m of travel with 2 scripts, 0.47 m with 17, 0.21 m with 29).
MIN_SHARE_SECONDS = 0.5


def crowded_notice(scripts, seconds: float) -> str | None:
    """One line when several ``scripts`` in equal shares of ``seconds`` leave each less
    than ``MIN_SHARE_SECONDS``, or None."""
    n = len(scripts)
    if n < 2 or seconds / n >= MIN_SHARE_SECONDS:
        return None
    return (f"{n} actions share {seconds:g} s, {seconds / n:.2f} s each: too short for any of "
            f"them to play out (at least {MIN_SHARE_SECONDS:g} s each reads): shorten the "
            "prompt, lengthen the motion, or time the scripts")


def equal_spans(scripts, seconds: float) -> tuple[ScriptSpan, ...]:
    """The default: ``seconds`` in equal consecutive shares, in the scripts' order."""
    n = len(scripts)
    return tuple(ScriptSpan(s, seconds * i / n, seconds * (i + 1) / n - seconds * i / n)
                 for i, s in enumerate(scripts))


def _number(text: str, what: str, entry: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"timing entry {entry!r}: {what} {text.strip()!r} is not a number "
                         "of seconds") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"timing entry {entry!r}: {what} must be a finite number of seconds")
    return value


def parse_timing(text: str) -> tuple[ScriptSpan, ...]:
    """``"walk forward:3,wave:2"`` -> spans (see the module's docstring for the form)."""
    if not text or not text.strip():
        raise ValueError("the timing is empty (write script:seconds, e.g. 'walk forward:3,wave:2')")
    spans, end = [], 0.0
    for entry in (e.strip() for e in text.split(",")):
        if not entry:
            raise ValueError(f"the timing {text!r} has an empty entry (a doubled or trailing comma)")
        if ":" not in entry:
            raise ValueError(f"timing entry {entry!r} has no duration (write script:seconds, "
                             "e.g. 'wave:2', or script@start:seconds)")
        head, duration = entry.rsplit(":", 1)
        start = end
        if "@" in head:
            head, at = head.rsplit("@", 1)
            start = _number(at, "the start", entry)
        script = " ".join(head.split())
        if not script:
            raise ValueError(f"timing entry {entry!r} names no script")
        span = ScriptSpan(script, start, _number(duration, "the duration", entry))
        spans.append(span)
        end = span.end_s
    spans = tuple(spans)
    check_spans(spans)
    return spans


def check_spans(spans, seconds: float | None = None) -> None:
    """Each span positive and inside [0, ``seconds``]; in time order, none overlapping."""
    if not spans:
        raise ValueError("the timing has no scripts")
    previous = None
    for span in spans:
        if not span.script.strip():
            raise ValueError("a timed script is empty")
        if span.duration_s <= 0:
            raise ValueError(f"script {span.script!r} lasts {span.duration_s:g} s; a duration "
                             "must be positive")
        if span.start_s < -EPSILON:
            raise ValueError(f"script {span.script!r} starts at {span.start_s:g} s, before the "
                             "motion")
        if seconds is not None and span.end_s > seconds + EPSILON:
            raise ValueError(f"script {span.script!r} ends at {span.end_s:g} s, after the "
                             f"motion's {seconds:g} s (the timing lasts "
                             f"{max(s.end_s for s in spans):g} s)")
        if previous is not None and span.start_s < previous.end_s - EPSILON:
            raise ValueError(f"script {span.script!r} (from {span.start_s:g} s) overlaps "
                             f"{previous.script!r} (until {previous.end_s:g} s); list the "
                             "spans in time order, or join simultaneous actions with ' + '")
        previous = span


def span_frames(spans, total: int, fps: float) -> list[tuple[int, int]]:
    """[first, end) frames per span in a motion of ``total`` frames; each at least a frame."""
    frames = []
    for span in spans:
        first, end = span.frames(fps)
        first, end = max(0, min(first, total)), max(0, min(end, total))
        if end <= first:
            raise ValueError(f"script {span.script!r} ({span.duration_s:g} s from "
                             f"{span.start_s:g} s) covers no frame at {fps:g} fps")
        frames.append((first, end))
    return frames


def spans_summary(spans, fps: float) -> list[dict]:
    """For generation.json: each span in seconds and in the motion's frames."""
    return [{"script": s.script, "start_s": s.start_s, "duration_s": s.duration_s,
             "frames": list(s.frames(fps))} for s in spans]
