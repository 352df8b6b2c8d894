import random
import re

import pytest

from runtime.data.captions import (BANDAI_CONTENTS, BANDAI_STYLES, SCRIPT_SEPARATOR, Caption,
                                    bandai_captions, bandai_scripts, cmu_captions, cmu_scripts,
                                    composite_caption, mirror_caption, parse_bandai_name)
from runtime.data.lexicon import lexicon_gaps, tokenize

DATASET_1_CONTENTS = ("walk", "walk-back", "walk-left", "walk-right", "run", "dash", "bow", "bye",
                      "byebye", "guide", "call", "respond", "punch", "kick", "slash",
                      "dance-short", "dance-long")
DATASET_1_STYLES = ("normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity",
                    "feminine", "childish", "old", "tired", "active", "musical", "giant",
                    "chimpira")
DATASET_2_CONTENTS = ("walk", "walk-turn-left", "walk-turn-right", "run", "wave-both-hands",
                      "wave-left-hand", "wave-right-hand", "raise-up-both-hands",
                      "raise-up-left-hand", "raise-up-right-hand")
DATASET_2_STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal",
                    "youthful")
ALL_PAIRS = [(c, s) for c in DATASET_1_CONTENTS for s in DATASET_1_STYLES] + \
            [(c, s) for c in DATASET_2_CONTENTS for s in DATASET_2_STYLES]

# every caption of a styled clip must say the style with one of these words
STYLE_WORDS = {
    "active": r"active|energetic|lively", "elderly": r"elderly|old", "old": r"elderly|old",
    "exhausted": r"exhausted|tired|wearily", "tired": r"tired|weary|wearily",
    "feminine": r"feminine", "masculine": r"masculine|manly", "masculinity": r"masculine|manly",
    "youthful": r"youthful|young", "happy": r"happ|cheerful", "sad": r"sad|gloom",
    "angry": r"angr|furious", "proud": r"proud|pride",
    "not-confident": r"timid|insecure|unconfident|hesitant|without confidence",
    "childish": r"child", "musical": r"rhythm|music", "giant": r"giant|hulking",
    "chimpira": r"thug",
}

# the CMU trials we ship, with every description they carry
CMU_DESCRIPTIONS = (
    "playground - forward jumps, turn around",
    "playground - climb, sit, dangle legs, rock back, lower self to ground",
    "playground - climb, jump down, dangle, legs push off against",
    "walk", "run/jog", "jump, balance", "punch/strike", "bend over, scoop up, rise, lift arm",
    "swordplay", "wash self", "walk on uneven terrain",
    "dance - expressive arms, pirouette",
    "dance - sideways arabesque, turn step, folding arms",
    "dance - sideways arabesque, folding arms, bending back",
    "dance - quasi-cou-de-pied, raised leg above hip-height, jete en tourant",
    "dance - cartwheel-like start, pirouettes, jete",
    "dance - small jetes, attitude/arabesque, shifted-axis pirouette, turn",
    "dance - rond de jambe in the air, jete, turn",
    "dance - glissade devant, glissade derriere, attitude/arabesque",
    "dance - sideways steps, pirouette",
    "dance - arms held high, pointe tendue a terre, upper body rotation",
    "dance - small jetes, pirouette", "dance - retire derriere, attitude/arabesque",
    "dance - coupe dessous, jete en tourant", "dance - coupe dessous, grand jete en tourant",
    "dance - attitude/arabesque, jete en tourant, bending back",
    "basketball - forward dribble", "basketball - backward dribble",
    "basketball - sideways dribble", "basketball - forward dribble, 90-degree left turns",
    "basketball - forward dribble, 90-degree right turns",
    "basketball - forward dribble, 90-degree right turns, crossover dribble",
    "basketball - crossover dribble, shoot", "basketball - dribble, shoot",
    "slow walk", "brisk walk", "start walk stop", "start hop stop",
)
TOKEN = re.compile(r"^[a-z0-9'-]+/[A-Z]+$")
DATASET_OF_STYLE = {**{s: 1 for s in DATASET_1_STYLES}, **{s: 2 for s in DATASET_2_STYLES}}
NORMAL_WORDS = r"normal|ordinary"


def style_mentions(style: str, text: str) -> int:
    """How often any surface form of ``style`` occurs in ``text`` (whole-word starts)."""
    pattern = NORMAL_WORDS if style == "normal" else STYLE_WORDS[style]
    return len(re.findall(rf"\b(?:{pattern})", text))


def same_style_composite(style: str, contents: list[str], rng: random.Random) -> Caption:
    parts = [rng.choice(bandai_captions(content, style, rng)) for content in contents]
    return composite_caption(parts, rng)


def all_generated_captions() -> list[Caption]:
    captions = []
    for seed in range(3):
        rng = random.Random(seed)
        for content, style in ALL_PAIRS:
            captions += bandai_captions(content, style, rng, count=4)
        for description in CMU_DESCRIPTIONS:
            captions += cmu_captions(description, rng)
    for seed in range(40):
        rng = random.Random(seed)
        parts = [rng.choice(captions) for _ in range(rng.randint(2, 4))]
        captions.append(composite_caption(parts, rng))
    for seed in range(4):  # same-style composites, as the dataset builder makes them
        rng = random.Random(seed)
        for style, dataset in DATASET_OF_STYLE.items():
            contents = DATASET_1_CONTENTS if dataset == 1 else DATASET_2_CONTENTS
            chosen = [rng.choice(contents) for _ in range(rng.randint(2, 4))]
            captions.append(same_style_composite(style, chosen, rng))
    return captions + [mirror_caption(c) for c in captions]


@pytest.fixture(scope="module")
def generated() -> list[Caption]:
    return all_generated_captions()


def test_module_lists_both_datasets_labels():
    assert BANDAI_CONTENTS == {1: DATASET_1_CONTENTS, 2: DATASET_2_CONTENTS}
    assert BANDAI_STYLES == {1: DATASET_1_STYLES, 2: DATASET_2_STYLES}


@pytest.mark.parametrize("content,style", ALL_PAIRS)
def test_every_bandai_pair_gives_three_distinct_styled_captions(content, style):
    captions = bandai_captions(content, style, random.Random(7))
    assert len(captions) == 3
    assert len({c.text for c in captions}) == 3
    assert len({c.subject for c in captions}) + len({c.predicate for c in captions}) >= 4
    for caption in captions:
        assert caption.scripts == bandai_scripts(content)
        assert caption.text.endswith(".") and caption.text == caption.text.lower()
        if style != "normal":
            assert re.search(STYLE_WORDS[style], caption.text), caption.text
        for side in ("left", "right", "both"):
            if side in content:
                assert side in caption.text and side in caption.script_line()


def test_bandai_sentence_shapes_vary():
    captions = bandai_captions("walk-turn-left", "exhausted", random.Random(0), count=6)
    openings = {c.text.split(" walk")[0] for c in captions}
    assert len(openings) >= 4
    assert any(" is walking " in c.text for c in captions)
    assert any(c.text.startswith(("wearily,", "in an exhausted way,")) for c in captions)


@pytest.mark.parametrize("content,scripts", [
    ("walk", ("walk forward",)), ("walk-turn-left", ("walk forward", "turn left")),
    ("walk-turn-right", ("walk forward", "turn right")), ("walk-back", ("walk backward",)),
    ("walk-left", ("step sideways to the left",)),
    ("wave-right-hand", ("wave with the right hand",)),
    ("wave-both-hands", ("wave with both hands",)),
    ("raise-up-left-hand", ("raise the left hand",)),
    ("raise-up-both-hands", ("raise both hands",)), ("bow", ("bow",)),
    ("bye", ("wave goodbye with one hand",)), ("byebye", ("wave goodbye with both hands",)),
    ("punch", ("punch",)), ("kick", ("kick",)), ("dance-long", ("dance",)),
])
def test_bandai_scripts(content, scripts):
    assert bandai_scripts(content) == scripts


@pytest.mark.parametrize("content", ["punch", "kick"])
def test_unknown_side_is_not_invented(content):
    for caption in bandai_captions(content, "angry", random.Random(3), count=6):
        assert not re.search(r"\b(left|right)\b", caption.text + " ".join(caption.scripts))


def test_scripts_are_lowercase_base_form_without_subject_or_period(generated):
    for caption in generated:
        for script in caption.scripts:
            assert script == script.lower() and not script.endswith(".")
            assert not re.match(r"(a person|someone|the person|a man|the figure)\b", script)
            assert not re.match(r"\w+(s|ing|ed)\b", script), script


def test_text_line_parses_back(generated):
    for caption in generated:
        fields = caption.text_line().split("#")
        assert len(fields) == 4
        assert fields[0] == caption.text and fields[2:] == ["0.0", "0.0"]
        assert tuple(fields[1].split(" ")) == caption.tokens == tokenize(caption.text)
        assert all(TOKEN.match(token) for token in caption.tokens), caption.tokens


def test_script_line_joins_scripts():
    caption = bandai_captions("walk-turn-left", "normal", random.Random(0))[0]
    assert caption.script_line() == "walk forward | turn left"
    assert caption.script_line().split(SCRIPT_SEPARATOR) == list(caption.scripts)


def test_tokens_are_lemmatized():
    assert tokenize("a man kicks something with his left leg.") == (
        "a/DET", "man/NOUN", "kick/VERB", "something/PRON", "with/ADP", "his/DET", "left/ADJ",
        "leg/NOUN")
    assert tokenize("someone is running, then stops and waves.") == (
        "someone/PRON", "be/AUX", "run/VERB", "then/ADV", "stop/VERB", "and/CCONJ", "wave/VERB")
    assert tokenize("the figure takes a bow and dances.") == (
        "the/DET", "figure/NOUN", "take/VERB", "a/DET", "bow/NOUN", "and/CCONJ", "dance/VERB")
    assert tokenize("a person turns left and steps to the left, then punches.")[2:] == (
        "turn/VERB", "left/ADV", "and/CCONJ", "step/VERB", "to/ADP", "the/DET", "left/NOUN",
        "then/ADV", "punch/VERB")
    assert "hop/VERB" in tokenize("a figure starts hopping.")


def test_inflected_verbs_never_reach_the_tokens(generated):
    for caption in generated:
        for token in caption.tokens:
            lemma, tag = token.split("/")
            if tag == "VERB":
                assert lemma in ("swing", "bring", "press", "cross") or not re.search(
                    r"(?<!s)s$|ing$|ed$", lemma), token


def test_articles_agree_with_the_next_word(generated):
    texts = [c.text for c in generated]
    for text in texts:
        assert not re.search(r"\ba [aeiou]", text), text
        assert not re.search(r"\ban [^aeiou\W]", text), text
    assert any("an elderly person" in t for t in texts)
    assert any(re.search(r"\ban (active|energetic)\b", t) for t in texts)
    assert any(re.search(r"\ba (youthful|young)\b", t) for t in texts)


def test_captions_use_third_person_singular_verbs():
    captions = bandai_captions("wave-left-hand", "normal", random.Random(1), count=7)
    assert any(re.search(r"\bwaves with the left hand\b", c.text) for c in captions)
    assert not any(re.search(r"\b(person|someone|figure|man) (wave|stand|raise)\b", c.text)
                   for c in captions)


def test_mirror_swaps_sides_everywhere_and_is_an_involution():
    for caption in bandai_captions("wave-left-hand", "happy", random.Random(2), count=5):
        mirrored = mirror_caption(caption)
        assert "left" not in mirrored.text and "right" in mirrored.text
        assert mirrored.scripts == bandai_scripts("wave-right-hand")
        assert "right/ADJ" in mirrored.tokens and "left/ADJ" not in mirrored.tokens
        assert mirrored.tokens == tokenize(mirrored.text)
        assert "right" in mirrored.predicate
        assert mirror_caption(mirrored) == caption


def test_mirror_keeps_case_and_whole_words():
    caption = Caption("Left, then LEFT, leftward; Rightwards bright.", ("left/ADV",),
                      ("turn left",))
    mirrored = mirror_caption(caption)
    assert mirrored.text == "Right, then RIGHT, rightward; Leftwards bright."
    assert mirrored.tokens == ("right/ADV",) and mirrored.scripts == ("turn right",)


def test_mirror_of_a_turn_is_the_other_turn():
    left = bandai_captions("walk-turn-left", "youthful", random.Random(5))
    assert {mirror_caption(c).scripts for c in left} == {bandai_scripts("walk-turn-right")}
    left_turns = cmu_captions("basketball - forward dribble, 90-degree left turns",
                              random.Random(5))
    assert {mirror_caption(c).scripts for c in left_turns} == {
        cmu_scripts("basketball - forward dribble, 90-degree right turns")}


def test_composite_keeps_parts_in_order():
    for seed in range(30):
        rng = random.Random(seed)
        parts = [rng.choice(bandai_captions("walk", "tired", rng)),
                 rng.choice(bandai_captions("wave-right-hand", "normal", rng)),
                 rng.choice(bandai_captions("bow", "proud", rng))]
        composite = composite_caption(parts, rng)
        assert composite.text.startswith(parts[0].subject + " ")
        assert composite.text.endswith(".") and composite.text.count(".") == 1
        positions = [composite.text.index(p.action) for p in parts]
        assert positions == sorted(positions)
        assert composite.scripts == parts[0].scripts + parts[1].scripts + parts[2].scripts
        assert composite.tokens == tokenize(composite.text)
        assert sum(s in composite.text for s in ("a person ", "someone ", "a man ",
                                                 "the figure ", "a figure ",
                                                 "the person ")) <= 1


def test_atomic_captions_carry_style_key_and_style_free_action():
    for caption in bandai_captions("walk-turn-left", "exhausted", random.Random(0), count=6):
        assert caption.style == "exhausted"
        assert caption.action in ("walks forward and turns left",
                                  "walks forward and then turns to the left",
                                  "walks ahead and makes a left turn")
        assert caption.action in caption.predicate and style_mentions("exhausted",
                                                                      caption.action) == 0
    for caption in cmu_captions("jump, balance", random.Random(0)):
        assert caption.style == "" and caption.action == caption.predicate


def test_same_style_composite_names_the_style_once():
    contents = ["walk", "wave-right-hand", "raise-up-both-hands"]
    composites = [same_style_composite("exhausted", contents, random.Random(seed))
                  for seed in range(200)]
    for composite in composites:
        assert style_mentions("exhausted", composite.text) == 1, composite.text
        assert composite.scripts == ("walk forward", "wave with the right hand",
                                     "raise both hands")
        assert composite.tokens == tokenize(composite.text)
        assert composite.style == "exhausted"
        assert composite.text.endswith(".") and composite.text.count(".") == 1
        assert not lexicon_gaps(composite.text), composite.text
        mirrored = mirror_caption(composite)
        assert "wave with the left hand" in mirrored.scripts and "right" not in mirrored.text
        assert mirrored.tokens == tokenize(mirrored.text)
        assert mirror_caption(mirrored) == composite
    texts = [c.text for c in composites]
    assert len(set(texts)) >= 150
    assert any(re.match(r"(an|the) (exhausted|tired) (person|man|figure) ", t) for t in texts)
    assert any(" who " in t for t in texts) and any(", looking " in t for t in texts)
    assert any(t.startswith(("wearily, ", "in an exhausted way, ")) for t in texts)
    assert any("finally" in t for t in texts) and any(" next " in t for t in texts)


@pytest.mark.parametrize("style", sorted(DATASET_OF_STYLE))
def test_every_style_is_named_at_most_once_in_its_composites(style):
    contents = DATASET_1_CONTENTS if DATASET_OF_STYLE[style] == 1 else DATASET_2_CONTENTS
    for seed in range(60):
        rng = random.Random(seed)
        composite = same_style_composite(
            style, [rng.choice(contents) for _ in range(rng.randint(2, 4))], rng)
        mentions = style_mentions(style, composite.text)
        assert mentions <= 1 if style == "normal" else mentions == 1, composite.text
        assert composite.tokens == tokenize(composite.text)


def test_style_synonyms_count_as_one_style():
    rng = random.Random(2)
    parts = [bandai_captions("walk", "elderly", rng)[0], bandai_captions("bow", "old", rng)[0]]
    for seed in range(20):
        composite = composite_caption(parts, random.Random(seed))
        assert style_mentions("elderly", composite.text) == 1, composite.text


def test_mixed_style_composite_keeps_each_style():
    for seed in range(100):
        rng = random.Random(seed)
        parts = [rng.choice(bandai_captions("walk", "exhausted", rng)),
                 rng.choice(bandai_captions("wave-right-hand", "youthful", rng)),
                 rng.choice(cmu_captions("jump, balance", rng))]
        composite = composite_caption(parts, rng)
        assert style_mentions("exhausted", composite.text) == 1, composite.text
        assert style_mentions("youthful", composite.text) == 1, composite.text
        youthful = re.search(rf"\b(?:{STYLE_WORDS['youthful']})", composite.text).start()
        assert composite.text.index(parts[1].action) < youthful < composite.text.index(
            parts[2].action), composite.text  # the style stays on its own part
        assert composite.scripts == sum((p.scripts for p in parts), ())
        assert composite.tokens == tokenize(composite.text)
        assert not lexicon_gaps(composite.text), composite.text
        assert mirror_caption(mirror_caption(composite)) == composite


def test_composite_connectives_vary_and_read_as_one_sentence():
    rng = random.Random(0)
    parts = [cmu_captions("walk", rng)[0], cmu_captions("jump, balance", rng)[0],
             bandai_captions("bow", "normal", rng)[0], cmu_captions("turn", rng)[0]]
    texts = {composite_caption(parts[:n], random.Random(seed)).text
             for n in (2, 3, 4) for seed in range(10)}
    assert len(texts) >= 8
    assert any(", then " in t for t in texts) and any("finally" in t for t in texts)


@pytest.mark.parametrize("count", [0, 1, 5])
def test_composite_needs_two_to_four_parts(count):
    parts = [cmu_captions("walk", random.Random(0))[0]] * count
    with pytest.raises(ValueError):
        composite_caption(parts, random.Random(0))


def test_composite_needs_parts_with_a_predicate():
    bare = Caption("a person walks.", tokenize("a person walks."), ("walk",))
    with pytest.raises(ValueError, match="predicate"):
        composite_caption([bare, bare], random.Random(0))


@pytest.mark.parametrize("description,scripts", [
    ("walk", ("walk",)),
    ("run/jog", ("run",)),
    ("jump, balance", ("jump", "balance")),
    ("punch/strike", ("punch",)),
    ("bend over, scoop up, rise, lift arm", ("bend over", "scoop something up", "rise",
                                             "lift an arm")),
    ("swordplay", ("fight with a sword",)),
    ("wash self", ("wash oneself",)),
    ("walk on uneven terrain", ("walk on uneven terrain",)),
    ("slow walk", ("walk slowly",)),
    ("playground - forward jumps, turn around", ("jump forward", "turn around")),
    ("playground - climb, sit, dangle legs, descend", ("climb", "sit down", "dangle the legs",
                                                       "descend")),
    ("dance - expressive arms, pirouette", ("dance with expressive arms", "do a pirouette")),
    ("basketball - forward dribble, 90-degree left turns", ("dribble a basketball forward",
                                                           "make 90-degree left turns")),
    ("start walk stop", ("start walking", "stop")),
    ("start hop stop", ("start hopping", "stop")),
    ("WalkForward", ("walk forward",)),
])
def test_cmu_scripts(description, scripts):
    assert cmu_scripts(description) == scripts


@pytest.mark.parametrize("description", CMU_DESCRIPTIONS)
def test_cmu_captions_carry_the_scripts(description):
    captions = cmu_captions(description, random.Random(4))
    assert len({c.text for c in captions}) == 3
    for caption in captions:
        assert caption.scripts == cmu_scripts(description)
        assert caption.text.endswith(".")
        assert " - " not in caption.text and "/" not in caption.text


def test_cmu_captions_inflect_every_action():
    texts = [c.text for c in cmu_captions("jump, balance", random.Random(0), count=6)]
    assert all(re.search(r"\bjump(s|ing)\b.*\bbalanc(es|ing)\b", t) for t in texts), texts
    walk = [c.text for c in cmu_captions("start walk stop", random.Random(0), count=4)]
    assert all("stop" in t and "walk" in t for t in walk)


@pytest.mark.parametrize("call", [
    lambda: bandai_captions("fly", "normal", random.Random(0)),
    lambda: bandai_captions("walk", "sleepy", random.Random(0)),
    lambda: bandai_scripts("walk-turn-around"),
    lambda: cmu_scripts(""),
    lambda: cmu_scripts("  , / ,"),
    lambda: cmu_captions("(2 subjects)", random.Random(0)),
    lambda: parse_bandai_name("dataset-2_bow_normal_001.bvh"),
    lambda: parse_bandai_name("walk_normal.bvh"),
])
def test_unknown_inputs_raise(call):
    with pytest.raises(ValueError):
        call()


def test_parse_bandai_name():
    assert parse_bandai_name("dataset-2_walk-turn-left_exhausted_001.bvh") == (
        2, "walk-turn-left", "exhausted")
    assert parse_bandai_name("dataset-1_dance-long_not-confident_012.bvh") == (
        1, "dance-long", "not-confident")


def test_lexicon_covers_every_word_we_emit(generated):
    gaps = {word for caption in generated for word in lexicon_gaps(caption.text)}
    assert not gaps, sorted(gaps)


def test_lexicon_gaps_reports_unknown_words():
    assert lexicon_gaps("a person zorbles quietly past the gazebo.") == (
        "zorbles", "quietly", "past", "gazebo")
    assert tokenize("a person zorbles quietly.")[2:] == ("zorbles/NOUN", "quietly/ADV")


def test_seeded_rng_is_deterministic():
    def run(seed):
        rng = random.Random(seed)
        captions = bandai_captions("bye", "sad", rng) + cmu_captions("jump, balance", rng)
        return captions + [composite_caption(captions[:3], rng)]
    assert run(3) == run(3)
    assert any(run(seed) != run(3) for seed in range(4, 8))
