"""Script matching and metrics on hand-made cases, and the offline splitter's accuracy on the
shared examples."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runtime.evaluation.decompose_benchmark import (format_benchmark, load_examples,
                                                     match_scripts, normalise_script,
                                                     run_benchmark, score)
from runtime.__main__ import main
from support import SHARED

EXAMPLES = SHARED / "data" / "decomposition-examples.tsv"
# Sentences written the way animators phrase requests, without looking at the splitter's
# lexicon (the shared examples above were in view while it was written, which flatters it).
HELD_OUT = Path(__file__).parent / "data" / "decomposition-held-out.tsv"


def _unit(*xs):
    v = np.array(xs, np.float32)
    return v / np.linalg.norm(v)


# hand-made embeddings: cos(walk forward, walk ahead) = 0.96, cos(walk, stroll) = 0.6
_VECTORS = {
    "walk forward": _unit(1, 0, 0, 0), "walk ahead": _unit(1, 0.3, 0, 0),
    "stroll": _unit(0.6, 0.8, 0, 0), "turn left": _unit(0, 0, 1, 0),
    "jog + wave": _unit(0, 0, 0, 1),
}


def encode(texts):
    return np.stack([_VECTORS[t] for t in texts])


def test_perfect_prediction_scores_one():
    result = score([["walk forward", "turn left"]], [["walk forward", "turn left"]], encode)
    assert (result["precision"], result["recall"], result["f1"], result["exact_count"]) == \
        (1.0, 1.0, 1.0, 1.0)


def test_one_missing_script():
    result = score([["walk forward"]], [["walk forward", "turn left"]], encode)
    assert result["precision"] == 1.0 and result["recall"] == 0.5
    assert result["f1"] == pytest.approx(2 / 3) and result["exact_count"] == 0.0
    assert result["details"][0]["missed"] == ["turn left"]


def test_extra_script_and_micro_average():
    result = score([["walk forward", "turn left"], ["walk forward"]],
                   [["walk forward"], ["turn left"]], encode)
    assert result["precision"] == pytest.approx(1 / 3) and result["recall"] == 0.5
    assert result["exact_count"] == 0.5   # the second caption has the right count
    assert result["details"][0]["extra"] == ["turn left"]


def test_paraphrase_matches_above_the_threshold_only():
    assert score([["walk ahead"]], [["walk forward"]], encode)["f1"] == 1.0
    assert score([["stroll"]], [["walk forward"]], encode)["f1"] == 0.0
    assert score([["stroll"]], [["walk forward"]], encode, threshold=0.5)["f1"] == 1.0


def test_matching_is_one_to_one_best_first():
    matches = match_scripts(["walk ahead", "walk forward"], ["walk forward"], encode)
    assert [(p, r) for p, r, _ in matches] == [(1, 0)]
    result = score([["walk forward", "walk forward"]], [["walk forward"]], encode)
    assert result["precision"] == 0.5 and result["recall"] == 1.0


def test_simultaneous_groups_compare_as_one_unordered_script():
    assert normalise_script("Wave+jog") == normalise_script(" jog  +  wave ") == "jog + wave"
    assert score([["wave + jog"]], [["jog+wave"]], encode)["f1"] == 1.0


def test_load_examples_skips_the_header_and_normalises(tmp_path):
    tsv = tmp_path / "examples.tsv"
    tsv.write_text("sentence\tscripts\n"
                   "a person jogs while waving\tjog+wave\n\n"
                   "someone walks, then turns\tWalk forward | turn left\n", encoding="utf-8")
    examples = load_examples(tsv)
    assert [e.scripts for e in examples] == [("jog + wave",), ("walk forward", "turn left")]
    tsv.write_text("sentence\tscripts\nno tab here\n", encoding="utf-8")
    with pytest.raises(ValueError, match="examples.tsv:2"):
        load_examples(tsv)


def test_missing_tsv_is_one_error_line_and_exit_2(tmp_path, capsys):
    assert main(["benchmark-decompose", "--tsv", str(tmp_path / "absent.tsv")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip().count("\n") == 0 and "absent.tsv" in captured.err


def test_format_lists_the_misses():
    result = score([["walk forward"]], [["walk forward", "turn left"]], encode)
    result["backend"] = "test"
    result["details"][0]["sentence"] = "a person walks forward and turns left"
    text = format_benchmark(result)
    assert "recall 0.500" in text and "missed:   turn left" in text
    assert "a person walks forward and turns left" in text


@pytest.mark.skipif(not EXAMPLES.is_file(), reason=f"needs {EXAMPLES} (set AMD_SHARED to "
                                                    "the shared folder)")
def test_offline_splitter_reaches_the_target_on_the_shared_examples():
    result = run_benchmark(EXAMPLES)
    assert result["sentences"] >= 40
    assert result["f1"] >= 0.85, format_benchmark(result)


def test_offline_splitter_on_sentences_written_without_its_lexicon():
    """Measured: F1 0.855, exact count 0.944 on 36 sentences (63 scripts); the misses are
    kept or dropped manner words ("behind cover", "nervously"), "keeps running", and two
    unknown verbs after "and" ("almost falls", "and bows"). The floor sits below that and
    fails without the clause connectives (F1 0.678, exact 0.694) or without verb
    recognition (lexicon and suffix guessing off: F1 0.121). The motion-verb list alone is
    not what carries it: emptied, the suffix guesser scores 0.896 here."""
    result = run_benchmark(HELD_OUT)
    assert result["sentences"] == 36
    assert result["f1"] >= 0.80 and result["exact_count"] >= 0.85, format_benchmark(result)
