"""The offline clause splitter and the cached ``decompose`` interface."""
from __future__ import annotations

import pytest

from runtime.text.decompose import (OFFLINE, SIMULTANEOUS, base_form, clean_script, clear_cache,
                                    decompose, decompose_many, script_caption, split_actions)


@pytest.fixture(autouse=True)
def empty_cache():
    clear_cache()
    yield
    clear_cache()


@pytest.mark.parametrize("text, scripts", [
    # "after" and "before" reorder: the scripts follow time, not word order
    ("a person sits down after walking forward", ["walk forward", "sit down"]),
    ("before sitting down, the man turns around", ["turn around", "sit down"]),
    ("a person turns around before walking back", ["turn around", "walk back"]),
    ("after waving, someone walks away to the left", ["wave", "walk away to the left"]),
    # simultaneity: one script, " + " inside
    ("someone jogs in a circle while waving", ["jog in a circle + wave"]),
    ("while walking forward, a person waves with the left hand",
     ["wave with the left hand + walk forward"]),
    ("a person walks and waves at the same time", ["walk + wave"]),
    ("a person walks forward, waving with the right hand, and then sits down",
     ["walk forward + wave with the right hand", "sit down"]),
    # lists with commas and "and", side and part kept, possessives as "the"
    ("a person walks forward, turns left, jumps and sits down",
     ["walk forward", "turn left", "jump", "sit down"]),
    ("a man kicks with his left leg and punches with his right fist",
     ["kick with the left leg", "punch with the right fist"]),
    ("the person claps their hands above their head", ["clap the hands above the head"]),
    # irregular past tenses
    ("the man ran forward, threw a ball and swung his right arm",
     ["run forward", "throw a ball", "swing the right arm"]),
    ("she knelt down, then stood up and spun around",
     ["kneel down", "stand up", "spin around"]),
    ("a person turns around and walks back", ["turn around", "walk back"]),
    # subject dropping: pronouns, adjectives, modifiers, relative clauses
    ("he jumps", ["jump"]),
    ("a tired old woman with a cane walks slowly", ["walk slowly"]),
    ("a person who looks tired walks forward", ["walk forward"]),
    ("A person walks forward. Then she turns left.", ["walk forward", "turn left"]),
    # a pronoun or "both" names the body part again; a gap reuses the verb
    ("a person raises the right hand and then lowers it",
     ["raise the right hand", "lower the right hand"]),
    ("the person lifts the left knee up high, then the right knee, then lowers both",
     ["lift the left knee up high", "lift the right knee up high", "lower both knees"]),
    ("the person raises the left hand, then the other", ["raise the left hand",
                                                          "raise the right hand"]),
    # progressive captions: the participles are the actions, in order
    ("a person is walking forward, turning left and sitting down",
     ["walk forward", "turn left", "sit down"]),
    # style adverbs go, motion adverbs stay; "as if" is a comparison, not an action
    ("an old man waves politely and walks away slowly", ["wave", "walk away slowly"]),
    ("a person holds the right hand up to the ear as if making a phone call",
     ["hold the right hand up to the ear"]),
    # noun coordination is not a list of actions; light verbs give their noun's verb
    ("someone throws kicks and punches", ["throw kicks and punches"]),
    ("a person takes a step forward and makes a left turn", ["step forward", "turn left"]),
    ("a person runs and keeps running", ["run", "run"]),
    ("a person flexes and grasps the foot", ["flex and grasp the foot"]),
])
def test_splits_tricky_sentences(text, scripts):
    assert split_actions(text) == scripts


def test_sentence_without_a_verb_is_its_own_script():
    assert split_actions("A happy dance.") == ["a happy dance"]
    assert decompose("  the hands above the head ") == ["the hands above the head"]


@pytest.mark.parametrize("text", ["", "   ", "\n\t "])
def test_empty_input_is_refused_clearly(text):
    with pytest.raises(ValueError, match="empty caption"):
        decompose(text)


def test_punctuation_only_and_non_text_are_refused():
    with pytest.raises(ValueError, match="without words"):
        split_actions(" ... , ")
    # letters of another script: say what the model reads (QA: Chinese and Russian
    # prompts were told they had no words)
    for prompt in ("一个人向前走", "человек идёт вперёд"):
        with pytest.raises(ValueError, match="no English words.*describe the motion in English"):
            split_actions(prompt)
    with pytest.raises(TypeError, match="must be a str"):
        decompose(None)


@pytest.mark.parametrize("word, base", [
    ("walks", "walk"), ("waving", "wave"), ("punches", "punch"), ("stepped", "step"),
    ("carried", "carry"), ("sitting", "sit"), ("lying", "lie"), ("ran", "run"),
    ("threw", "throw"), ("swung", "swing"), ("knelt", "kneel"), ("swing", "swing"),
    ("left", None), ("hands", None), ("table", None),
])
def test_base_form(word, base):
    assert base_form(word) == base


def test_unknown_verbs_are_inflected_by_rule_in_a_verb_slot():
    assert split_actions("a person stops and twirls around") == ["stop", "twirl around"]
    assert split_actions("a person is smiling") == ["smile"]


def test_a_script_as_a_caption_names_the_performer_once():
    assert script_caption("walk forward") == "a person walk forward"
    assert script_caption("jog + wave") == "a person jog + wave"
    for named in ("a person walks forward", "someone jumps", "the old man sits down"):
        assert script_caption(named) == named


def test_clean_script_normalises_foreign_scripts():
    assert clean_script("A person Walks forward.") == "walk forward"
    assert clean_script("he is waving his left hand+jogs") == \
        f"wave the left hand{SIMULTANEOUS}jog"


class _Counting:
    """A backend that counts its calls."""

    def __init__(self, key):
        self.cache_key, self.calls = key, 0

    def __call__(self, text):
        self.calls += 1
        return [f"script {self.calls}"]


def test_decompose_caches_per_backend_and_text():
    first, second = _Counting("a"), _Counting("b")
    assert decompose("walk", first) == ["script 1"]
    assert decompose("walk", first) == ["script 1"] and first.calls == 1
    assert decompose("walk", second) == ["script 1"] and second.calls == 1
    assert decompose("run", first) == ["script 2"] and first.calls == 2
    clear_cache()
    assert decompose("walk", first) == ["script 3"]


def test_cached_result_cannot_be_changed_by_the_caller():
    scripts = decompose("a person walks forward and turns left")
    scripts.append("dance")
    assert decompose("a person walks forward and turns left") == ["walk forward", "turn left"]


def test_decompose_many_keeps_order_and_uses_the_cache():
    backend = _Counting("many")
    assert decompose_many(["a", "b", "a"], backend) == [["script 1"], ["script 2"],
                                                       ["script 1"]]
    assert backend.calls == 2
    assert decompose_many(["he waves"]) == [["wave"]]
    assert OFFLINE("he waves") == ["wave"]
