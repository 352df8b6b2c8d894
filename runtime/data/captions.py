"""Captions, HumanML3D token lines and anatomical scripts for our mocap labels.

Bandai Namco file names and CMU trial descriptions are weak labels ("walk-turn-left",
"exhausted"; "bend over, scoop up"). This module turns them into what the dataset needs:
varied natural captions, HumanML3D ``texts/ID.txt`` lines (``caption#lemma/UPOS ...#0.0#0.0``)
and anatomical scripts (short base-form actions in time order, AMD's ``c_s``).

Every verb phrase is written once in base form ("walk forward and turn left") and inflected
on demand ("walks ...", "is walking ..."), so captions, progressive captions, composites and
scripts cannot drift apart. Tokens come from the hand-written lexicon in
``runtime.data.lexicon`` rather than a tagger: the templates only emit words it knows
(``lexicon_gaps`` lets the tests prove that).
"""
from __future__ import annotations

import random
import re
from collections.abc import Callable
from dataclasses import dataclass

from .lexicon import article, gerund, inflect, third_person, tokenize, verb_lemma

SCRIPT_SEPARATOR = " | "
SIMULTANEOUS = " + "


@dataclass(frozen=True)
class Caption:
    text: str                 # "an exhausted person walks forward and turns left."
    tokens: tuple[str, ...]   # lemma/UPOS, punctuation dropped
    scripts: tuple[str, ...]  # base form, time order: ("walk forward", "turn left")
    subject: str = ""         # "an exhausted person": lets composites keep one subject
    predicate: str = ""       # simple-present verb phrase without subject, for composites
    style: str = ""           # performer style key ("exhausted"); "" for unstyled (CMU) clips
    action: str = ""          # the predicate without any style words ("walks forward")

    def text_line(self) -> str:
        return f"{self.text}#{' '.join(self.tokens)}#0.0#0.0"

    def script_line(self) -> str:
        return SCRIPT_SEPARATOR.join(self.scripts)


def _join(phrases: list[str], last: str) -> str:
    return phrases[0] if len(phrases) == 1 else ", ".join(phrases[:-1]) + last + phrases[-1]


def _caption(text: str, scripts: list[str] | tuple[str, ...], subject: str, predicate: str,
             style: str = "", action: str = "") -> Caption:
    return Caption(text, tokenize(text), tuple(scripts), subject, predicate, style,
                   action or predicate)


# --- mirroring -------------------------------------------------------------------------------

_SIDE = re.compile(r"\b(left|right)(wards?)?\b", re.IGNORECASE)


def _swap_sides(text: str) -> str:
    def swap(match: re.Match) -> str:
        side = "right" if match.group(1).lower() == "left" else "left"
        if match.group(1).isupper():
            side = side.upper()
        elif match.group(1)[0].isupper():
            side = side.capitalize()
        return side + (match.group(2) or "")
    return _SIDE.sub(swap, text)


def mirror_caption(caption: Caption) -> Caption:
    """The caption of the left-right mirrored motion."""
    return Caption(_swap_sides(caption.text), tuple(_swap_sides(t) for t in caption.tokens),
                   tuple(_swap_sides(s) for s in caption.scripts), _swap_sides(caption.subject),
                   _swap_sides(caption.predicate), caption.style, _swap_sides(caption.action))


def _with_mirrored(table: dict) -> dict:
    """Add the right-hand twin of every left-hand entry, so each side is written only once."""
    def swap(value):
        return _swap_sides(value) if isinstance(value, str) else tuple(swap(v) for v in value)
    return {**table, **{_swap_sides(k): swap(v) for k, v in table.items() if "left" in k}}


# --- subjects and styles ---------------------------------------------------------------------

_SUBJECTS = ("a person", "someone", "the person", "a man", "a figure", "the figure")
_SUBJECT_NOUNS = ("person", "man", "figure")


@dataclass(frozen=True)
class _Style:
    adjectives: tuple[str, ...]   # "an {adj} person", "who looks {adj}", "looking {adj}"
    adverbs: tuple[str, ...]      # after the verb phrase or fronted
    plain: bool = False           # the style may also go unmentioned (only "normal")


_ELDERLY = _Style(("elderly", "old"), ("like an elderly person", "in an elderly way"))
_MASCULINE = _Style(("masculine", "manly"), ("in a masculine way", "in a manly way"))
_TIRED = _Style(("tired", "weary"), ("wearily", "in a tired way"))
_ACTIVE = _Style(("active", "energetic", "lively"),
                 ("energetically", "actively", "in a lively way"))
_STYLES = {
    "normal": _Style((), ("normally", "in a normal way", "in an ordinary manner"), plain=True),
    "active": _ACTIVE, "elderly": _ELDERLY, "old": _ELDERLY, "tired": _TIRED,
    "exhausted": _Style(("exhausted", "tired"), ("wearily", "in an exhausted way")),
    "feminine": _Style(("feminine",), ("in a feminine way", "in a feminine manner")),
    "masculine": _MASCULINE, "masculinity": _MASCULINE,
    "youthful": _Style(("youthful", "young"), ("youthfully", "in a youthful way")),
    "happy": _Style(("happy", "cheerful"), ("happily", "cheerfully")),
    "sad": _Style(("sad", "gloomy"), ("sadly", "gloomily")),
    "angry": _Style(("angry", "furious"), ("angrily", "furiously")),
    "proud": _Style(("proud",), ("proudly", "with pride")),
    "not-confident": _Style(("timid", "insecure", "unconfident"),
                            ("timidly", "hesitantly", "without confidence")),
    "childish": _Style(("childish", "childlike"), ("childishly", "like a child")),
    "musical": _Style((), ("rhythmically", "in a musical way", "as if moving to music")),
    "giant": _Style(("giant-like", "hulking"), ("like a giant", "with heavy steps like a giant")),
    "chimpira": _Style(("thuggish",), ("like a thug", "in a thuggish way",
                                       "with a thuggish swagger")),
}

# --- Bandai Namco ----------------------------------------------------------------------------

BANDAI_CONTENTS = {
    1: ("walk", "walk-back", "walk-left", "walk-right", "run", "dash", "bow", "bye", "byebye",
        "guide", "call", "respond", "punch", "kick", "slash", "dance-short", "dance-long"),
    2: ("walk", "walk-turn-left", "walk-turn-right", "run", "wave-both-hands", "wave-left-hand",
        "wave-right-hand", "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand"),
}
BANDAI_STYLES = {
    1: ("normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity", "feminine",
        "childish", "old", "tired", "active", "musical", "giant", "chimpira"),
    2: ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful"),
}

# content -> (scripts, caption verb phrases in base form)
_BANDAI = _with_mirrored({
    "walk": (("walk forward",), ("walk forward", "walk straight ahead", "walk ahead")),
    "walk-turn-left": (("walk forward", "turn left"), (
        "walk forward and turn left", "walk forward and then turn to the left",
        "walk ahead and make a left turn")),
    "run": (("run forward",), ("run forward", "run straight ahead", "run ahead")),
    "wave-both-hands": (("wave with both hands",), (
        "wave with both hands", "stand in place and wave both hands",
        "stand still and wave with both hands")),
    "wave-left-hand": (("wave with the left hand",), (
        "wave with the left hand", "stand in place and wave the left hand",
        "stand still and wave with the left hand")),
    "raise-up-both-hands": (("raise both hands",), (
        "raise both hands", "stand in place and raise both hands up",
        "stand still and lift both hands up")),
    "raise-up-left-hand": (("raise the left hand",), (
        "raise the left hand", "stand in place and raise the left hand up",
        "stand still and lift the left hand up")),
    "walk-back": (("walk backward",), ("walk backward", "walk backwards", "step backward")),
    "walk-left": (("step sideways to the left",), (
        "step sideways to the left", "walk sideways to the left", "sidestep to the left")),
    "dash": (("dash forward",), ("dash forward", "sprint forward", "dash ahead")),
    "bow": (("bow",), ("bow", "bow down", "take a bow")),
    "bye": (("wave goodbye with one hand",), (
        "wave goodbye with one hand", "wave one hand to say goodbye",
        "say goodbye by waving one hand")),
    "byebye": (("wave goodbye with both hands",), (
        "wave goodbye with both hands", "wave both hands to say goodbye",
        "say goodbye by waving both hands")),
    "guide": (("show the way with an arm",), (
        "show the way with an arm", "gesture with an arm to show the way",
        "point out the way with an arm")),
    "call": (("beckon with a hand",), (
        "beckon with a hand", "beckon another person over with a hand",
        "wave a hand to call another person over")),
    "respond": (("raise a hand in reply",), (
        "raise a hand in reply", "answer by raising a hand", "respond by raising a hand")),
    "punch": (("punch",), ("punch", "throw a punch", "punch forward")),
    "kick": (("kick",), ("kick", "throw a kick", "kick with one leg")),
    "slash": (("slash with a sword",), (
        "slash with an imaginary sword", "swing an imaginary blade",
        "slash the air as if holding a sword")),
    "dance-short": (("dance",), ("dance", "do a short dance", "perform a short dance")),
    "dance-long": (("dance",), (
        "dance for a long time", "do a long dance", "perform a long dance")),
})


def _bandai_entry(content: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if content not in _BANDAI:
        raise ValueError(f"unknown Bandai Namco content {content!r}; known: {sorted(_BANDAI)}")
    return _BANDAI[content]


def bandai_scripts(content: str) -> tuple[str, ...]:
    return _bandai_entry(content)[0]


def parse_bandai_name(file_name: str) -> tuple[int, str, str]:
    """``dataset-2_walk-turn-left_exhausted_001.bvh`` -> (2, "walk-turn-left", "exhausted")."""
    match = re.fullmatch(r"dataset-([12])_([a-z-]+)_([a-z-]+)_\d+(?:\.\w+)?", file_name)
    if not match:
        raise ValueError(f"not a Bandai Namco clip name: {file_name!r}")
    dataset, content, style = int(match.group(1)), match.group(2), match.group(3)
    if content not in BANDAI_CONTENTS[dataset] or style not in BANDAI_STYLES[dataset]:
        raise ValueError(f"{file_name!r}: dataset-{dataset} has no content {content!r} "
                         f"or no style {style!r}")
    return dataset, content, style


def _bandai_sentence(shape: str, base: str, style: _Style,
                     rng: random.Random) -> tuple[str, str, str]:
    """(text, subject, predicate) in one sentence shape; the predicate is simple present."""
    subject, present = rng.choice(_SUBJECTS), inflect(base, third_person)
    adverb = rng.choice(style.adverbs)
    adjective = rng.choice(style.adjectives) if style.adjectives else ""
    if shape == "adjective":
        determiner = rng.choice((article(adjective), "the"))
        subject = f"{determiner} {adjective} {rng.choice(_SUBJECT_NOUNS)}"
    elif shape == "relative":
        subject = f"{subject} who {rng.choice(('looks', 'seems', 'appears'))} {adjective}"
    elif shape == "looking":  # a trailing participle would dangle in a composite: use the adverb
        return f"{subject} {present}, looking {adjective}.", subject, f"{present} {adverb}"
    elif shape == "progressive":
        return f"{subject} is {inflect(base, gerund)} {adverb}.", subject, f"{present} {adverb}"
    elif shape == "fronted":
        return f"{adverb}, {subject} {present}.", subject, f"{present} {adverb}"
    elif shape == "adverb":
        present = f"{present} {adverb}"
    return f"{subject} {present}.", subject, present


def _distinct(make: Callable[[int], Caption], count: int, what: str) -> list[Caption]:
    """Call ``make(i)`` until ``count`` captions with different texts have come out."""
    captions: dict[str, Caption] = {}
    for attempt in range(50 * count):
        caption = make(attempt)
        captions.setdefault(caption.text, caption)
        if len(captions) == count:
            return list(captions.values())
    raise ValueError(f"could only make {len(captions)} distinct captions for {what}")


def bandai_captions(content: str, style: str, rng: random.Random, count: int = 3) -> list[Caption]:
    """``count`` distinct captions of one clip, each in a different sentence shape first."""
    scripts, bases = _bandai_entry(content)
    if style not in _STYLES:
        raise ValueError(f"unknown Bandai Namco style {style!r}; known: {sorted(_STYLES)}")
    words = _STYLES[style]
    shapes = ["adverb", "progressive", "fronted"]
    shapes += ["adjective", "relative", "looking"] * bool(words.adjectives)
    shapes += ["plain"] * words.plain
    rng.shuffle(shapes)

    def make(i: int) -> Caption:
        shape = shapes[i % len(shapes)]
        base = rng.choice(bases)
        text, subject, predicate = _bandai_sentence(shape, base, words, rng)
        return _caption(text, scripts, subject, predicate, style, inflect(base, third_person))
    return _distinct(make, count, f"{content}/{style}")


# --- CMU -------------------------------------------------------------------------------------

# action (or "topic: action") -> script, or (script, caption phrase) where they differ
_CMU_ACTIONS = _with_mirrored({
    "sit": "sit down", "dangle legs": "dangle the legs", "rock back": "rock backward",
    "lower self to ground": "get down to the ground",
    "legs push off against": "push off with the legs",
    "scoop up": "scoop something up", "lift arm": "lift an arm", "swordplay": "fight with a sword",
    "wash self": ("wash oneself", "wash their body"),
    "dance: expressive arms": "dance with expressive arms", "pirouette": "do a pirouette",
    "pirouettes": "do pirouettes", "sideways arabesque": "extend a leg to the side",
    "turn step": "turn with a step", "folding arms": "fold the arms",
    "bending back": "bend backward",
    "quasi-cou-de-pied": "lift a foot to the other ankle",
    "raised leg above hip-height": "raise a leg above hip height",
    "jete en tourant": "leap with a turn", "grand jete en tourant": "do a big leap with a turn",
    "cartwheel-like start": "start with a cartwheel-like move", "jete": "leap",
    "small jetes": "do small leaps", "shifted-axis pirouette": "do an off-axis pirouette",
    "attitude": "balance on one leg with the other leg raised behind",
    "rond de jambe in the air": "circle a leg in the air",
    "glissade devant": "glide to the front", "glissade derriere": "glide to the back",
    "arms held high": "hold the arms high", "upper body rotation": "rotate the upper body",
    "pointe tendue a terre": "stretch a foot out to touch the floor",
    "retire derriere": "lift a foot to the back of the knee",
    "coupe dessous": "switch feet with a quick step",
    "basketball: forward dribble": "dribble a basketball forward",
    "basketball: backward dribble": "dribble a basketball backward",
    "basketball: sideways dribble": "dribble a basketball sideways",
    "basketball: dribble": "dribble a basketball",
    "basketball: crossover dribble": "dribble the basketball from hand to hand",
    "basketball: shoot": "shoot the basketball",
    "90-degree left turns": "make 90-degree left turns",
})
_MODIFIERS = {"forward": "forward", "backward": "backward", "sideways": "sideways",
              "slow": "slowly", "brisk": "briskly", "quick": "quickly", "fast": "fast"}
_SETTINGS = {"playground": "on a playground", "basketball": "on a basketball court"}


def _cmu_parse(description: str) -> tuple[str, list[str]]:
    """(topic, actions): "topic - a, b/c" -> ("topic", ["a", "b"])."""
    text = re.sub(r"\([^)]*\)", " ", description)
    text = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", text).lower()  # "WalkForward"
    topic, _, rest = text.partition(" - ") if " - " in text else ("", "", text)
    actions = []
    for action in rest.split(","):
        action = re.sub(r"[^a-z0-9' -]", " ", action.split("/")[0])
        action = re.sub(r"^\s*and\s+", "", " ".join(action.split()))
        if action:
            actions.append(action)
    if not actions:
        raise ValueError(f"CMU description without an action: {description!r}")
    return topic.strip(), actions


def _cmu_action(action: str, topic: str) -> list[tuple[str, str]]:
    """(script, caption phrase) pairs for one comma-separated action."""
    entry = _CMU_ACTIONS.get(f"{topic}: {action}", _CMU_ACTIONS.get(action))
    if entry is not None:
        return [(entry, entry) if isinstance(entry, str) else entry]
    words = action.split()
    start_stop = re.fullmatch(r"start (\w+) stop", action)
    if start_stop and verb_lemma(start_stop.group(1)):
        verb = verb_lemma(start_stop.group(1))
        return [(f"start {gerund(verb)}", f"start to {verb}"), ("stop", "stop")]
    if len(words) == 2 and words[0] in _MODIFIERS and verb_lemma(words[1]):  # "slow walk"
        script = f"{verb_lemma(words[1])} {_MODIFIERS[words[0]]}"
    elif verb_lemma(words[0]):                                             # "walking fast"
        script = " ".join([verb_lemma(words[0]), *words[1:]])
    else:                                   # a bare noun the tables do not know ("tiger")
        script = f"do {article(action)} {action} motion"
    return [(script, script)]


def _cmu_phrases(description: str) -> tuple[str, list[tuple[str, str]]]:
    topic, actions = _cmu_parse(description)
    return topic, [pair for action in actions for pair in _cmu_action(action, topic)]


def cmu_scripts(description: str) -> tuple[str, ...]:
    return tuple(script for script, _ in _cmu_phrases(description)[1])


def cmu_captions(description: str, rng: random.Random, count: int = 3) -> list[Caption]:
    """``count`` distinct captions for a CMU trial description."""
    topic, pairs = _cmu_phrases(description)
    scripts = [script for script, _ in pairs]
    present = [inflect(phrase, third_person) for _, phrase in pairs]
    gerunds = [inflect(phrase, gerund) for _, phrase in pairs]
    shapes = ["plain", "progressive"]
    shapes += ["first"] * (len(pairs) > 1) + ["setting"] * (topic in _SETTINGS)
    rng.shuffle(shapes)

    def make(i: int) -> Caption:
        shape, subject = shapes[i % len(shapes)], rng.choice(_SUBJECTS)
        last = rng.choice((" and ", " and then ", ", then "))
        predicate = _join(present, last)
        if shape == "progressive":
            text = f"{subject} is {_join(gerunds, last)}."
        elif shape == "first":
            text = f"{subject} first {present[0]}, then {_join(present[1:], ' and ')}."
        elif shape == "setting":
            text = f"{_SETTINGS[topic]}, {subject} {predicate}."
        else:
            text = f"{subject} {predicate}."
        return _caption(text, scripts, subject, predicate)
    return _distinct(make, count, repr(description))


# --- composites ------------------------------------------------------------------------------

# (before the first part, between middle parts, before the last part); plain " and " joins
# are left to the parts themselves ("walks forward and turns left") so the seams stay clear
_CONNECTIVES_2 = (("", "", ", then "), ("first ", "", ", then "), ("", "", " and then "),
                  ("", "", ", and after that "))
_CONNECTIVES = (("", ", then ", " and finally "), ("first ", ", then ", ", and finally "),
                ("", ", after that ", ", and then "), ("", ", next ", ", and lastly "),
                ("", ", then ", ", then "))


def _style_of(part: Caption) -> _Style | None:
    """The part's style words; None for unstyled parts and for "normal", which composites omit."""
    style = _STYLES.get(part.style)
    return None if style is None or style.plain else style


def _styled_once(style: _Style, body: str, rng: random.Random) -> tuple[str, str]:
    """(text, subject) naming one shared style once, on the subject or fronted before it."""
    shapes = ["fronted"] + ["adjective", "relative", "looking"] * bool(style.adjectives)
    shape, subject = rng.choice(shapes), rng.choice(_SUBJECTS)
    adjective = rng.choice(style.adjectives) if style.adjectives else ""
    if shape == "fronted":
        return f"{rng.choice(style.adverbs)}, {subject} {body}.", subject
    if shape == "adjective":
        determiner = rng.choice((article(adjective), "the"))
        subject = f"{determiner} {adjective} {rng.choice(_SUBJECT_NOUNS)}"
    elif shape == "relative":
        subject = f"{subject} who {rng.choice(('looks', 'seems', 'appears'))} {adjective}"
    else:  # a parenthetical participle right after the subject covers the whole sentence
        return f"{subject}, looking {adjective}, {body}.", subject
    return f"{subject} {body}.", subject


def composite_caption(parts: list[Caption], rng: random.Random) -> Caption:
    """One caption for 2-4 atomic captions in time order.

    Parts that share one performer style name it once for the whole sentence (on the subject
    or as a fronted manner phrase); "normal" goes unmentioned. Parts of different styles keep
    each its own style phrase, under the first part's subject.
    """
    if not 2 <= len(parts) <= 4:
        raise ValueError(f"a composite joins 2 to 4 captions, got {len(parts)}")
    if not all(part.subject and part.predicate for part in parts):
        raise ValueError("every part needs a subject and a predicate (make it with this module)")
    first, middle, last = rng.choice(_CONNECTIVES_2 if len(parts) == 2 else _CONNECTIVES)

    def join(clauses: list[str]) -> str:
        return first + middle.join(clauses[:-1]) + last + clauses[-1]

    actions = [part.action or part.predicate for part in parts]
    scripts = [script for part in parts for script in part.scripts]
    styles = [_style_of(part) for part in parts]
    if all(style is styles[0] for style in styles):  # one style ("old" = "elderly"), or none
        body = join(actions)
        key = parts[0].style if len({part.style for part in parts}) == 1 or styles[0] else ""
        if styles[0] is None:
            return _caption(f"{parts[0].subject} {body}.", scripts, parts[0].subject, body,
                            key, body)
        text, subject = _styled_once(styles[0], body, rng)
        return _caption(text, scripts, subject, body, key, body)
    clauses = []
    for i, (part, action, style) in enumerate(zip(parts, actions, styles)):
        if style is None:
            clauses.append(action)           # unstyled, or "normal": no style words
        elif part.predicate != action or i == 0 and part.subject not in _SUBJECTS:
            clauses.append(part.predicate)   # the style is already in its predicate/subject
        else:
            clauses.append(f"{action} {rng.choice(style.adverbs)}")
    body = join(clauses)
    return _caption(f"{parts[0].subject} {body}.", scripts, parts[0].subject, body, "",
                    join(actions))
