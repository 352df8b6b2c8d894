"""`generate --timing` end to end: the timed scripts are the scripts, the references sit on
their spans, the motion lasts as long as the timing, and generation.json records the spans."""
import json

import pytest

from runtime.__main__ import main

SMALL = ["--steps", "3", "--no-preview", "--no-foot-cleanup"]


def test_timing_sets_the_scripts_the_length_and_is_recorded(tmp_path, capsys):
    out = tmp_path / "timed"
    assert main(["generate", "a person walks forward, then waves", "--timing",
                 "walk forward:3,wave with the right hand:2", "--out", str(out), *SMALL]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "generation.json").read_text())
    assert summary["prompt"] == "a person walks forward, then waves"
    assert summary["scripts"] == ["walk forward", "wave with the right hand"]
    assert summary["frames"] == 100                      # 5 s, the end of the timing
    assert summary["timing"] == [
        {"script": "walk forward", "start_s": 0.0, "duration_s": 3.0, "frames": [0, 60]},
        {"script": "wave with the right hand", "start_s": 3.0, "duration_s": 2.0,
         "frames": [60, 100]}]
    assert "1. walk forward (0–3 s, frames 0–60)" in printed
    assert "2. wave with the right hand (3–5 s, frames 60–100)" in printed


def test_without_timing_the_record_says_equal_shares(tmp_path):
    out = tmp_path / "plain"
    assert main(["generate", "walk forward", "--seconds", "1", "--out", str(out),
                 *SMALL]) == 0
    summary = json.loads((out / "generation.json").read_text())
    assert summary["timing"] is None and summary["compose_scripts"] is True


def test_whole_prompt_turns_the_composition_off_and_is_recorded(tmp_path, monkeypatch):
    from runtime.pipeline import AMDPipeline
    seen, generate = [], AMDPipeline.generate

    def spy(self, request, on_step=None):
        seen.append(request)
        return generate(self, request, on_step)
    monkeypatch.setattr(AMDPipeline, "generate", spy)
    for flag, expected in (([], True), (["--whole-prompt"], False)):
        out = tmp_path / str(expected)
        assert main(["generate", "a person walks forward, then waves", "--seconds", "1",
                     "--out", str(out), *SMALL, *flag]) == 0
        assert seen[-1].compose_scripts is expected
        assert json.loads((out / "generation.json").read_text())["compose_scripts"] is expected


@pytest.mark.parametrize("extra, message", [
    (["--timing", "walk forward:3,wave:2", "--seconds", "4"],
     "script 'wave' ends at 5 s, after the motion's 4 s"),
    (["--timing", "walk forward:3,wave@2:2"], "overlaps 'walk forward'"),
    (["--timing", "walk forward"], "has no duration"),
    (["--timing", "walk:1", "--no-prompt"], "no-prompt generation takes no timing"),
])
def test_bad_timings_are_one_line(tmp_path, capsys, extra, message):
    prompt = [] if "--no-prompt" in extra else ["walk forward, then wave"]
    assert main(["generate", *prompt, "--out", str(tmp_path / "x"), *SMALL, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
