"""The words our captions are made of: a hand-written lexicon with each word's lemma and
universal POS tag, HumanML3D tokens (``lemma/UPOS``) from it, and verb inflection.

Every caption in our dataset comes from our own templates (``runtime.data.captions``), so the
tag and lemma of every word is known exactly rather than guessed by a tagger; the templates
only emit words this module knows, and ``lexicon_gaps`` lets the tests prove that.
"""
from __future__ import annotations

import re
from collections.abc import Callable


# --- lexicon ---------------------------------------------------------------------------------

_VERBS = set("""answer appear balance beckon bend bow call catch circle climb crouch dance dangle
dash descend do dribble drink extend fall fight fold gesture get glide go hang have hold hop jog
jump kick lean leap lift look lower make march move perform pick point punch push put raise reach
respond rise rock roll rotate run say scoop seem shoot show sidestep sit skip slash spin sprint
squat stand start step stop strike stretch swing switch take throw touch turn twist walk wash wave
yawn""".split())
_NOUNS = set("""air ankle arm basketball blade body bow child confidence court dance figure fist
floor foot front gesture giant goodbye ground hand height hip human kick knee leap leg man manner
motion move music person pirouette place playground pride punch reply side step swagger sword
terrain thug time turn way""".split())
_ADJECTIVES = """active angry big cartwheel-like cheerful childish childlike elderly energetic
exhausted expressive feminine furious giant-like gloomy happy heavy hulking imaginary insecure
lively long manly masculine musical normal off-axis old ordinary other proud quick sad short small
thuggish timid tired uneven unconfident upper weary young youthful 90-degree""".split()
_ADVERBS = """actively again ahead angrily around away back backward backwards behind briskly
cheerfully childishly energetically finally first forward furiously gloomily happily hesitantly
high lastly leftward leftwards next normally proudly rhythmically rightward rightwards sadly
sideways slowly still straight then timidly upward wearily youthfully""".split()
_CLOSED = {
    "DET": "a an the both another his their",
    "PRON": "someone something who that oneself",
    "ADP": "with without in on of from above like for by after under up down over off out at",
    "CCONJ": "and", "SCONJ": "while as if", "AUX": "can", "NUM": "one two three",
}
_WORDS: dict[str, tuple[str, str]] = {
    **{w: (w, "ADJ") for w in _ADJECTIVES}, **{w: (w, "ADV") for w in _ADVERBS},
    **{w: (w, tag) for tag, words in _CLOSED.items() for w in words.split()},
    "is": ("be", "AUX"), "does": ("do", "VERB"), "goes": ("go", "VERB"), "feet": ("foot", "NOUN"),
}
_AFTER_DETERMINER = {"back": "NOUN", "left": "NOUN", "right": "NOUN"}  # "to the left"
_SIDE_NOUNS = {"hand", "hands", "arm", "arms", "leg", "legs", "fist", "foot", "side", "turn",
               "turns"}
_IRREGULAR_3RD = {"be": "is", "have": "has", "do": "does", "go": "goes"}
_DOUBLED_ING = {"run", "hop", "sit", "jog", "stop", "step", "sidestep", "skip", "spin", "get",
                "put"}
_WORD = re.compile(r"[a-z0-9]+(?:['-][a-z0-9]+)*")


def verb_lemma(word: str) -> str | None:
    """The verb lemma of an inflected form ("punches" -> "punch", "hopping" -> "hop")."""
    candidates = [word]
    if word.endswith("ies"):
        candidates.append(word[:-3] + "y")
    if word.endswith("s"):
        candidates += [word[:-1], word[:-2]]
    if word.endswith("ing"):
        candidates += [word[:-3], word[:-3] + "e", word[:-4]]
    if word.endswith("ed"):
        candidates += [word[:-2], word[:-1], word[:-3]]
    return next((c for c in candidates if c in _VERBS), None)


def _noun_lemma(word: str) -> str | None:
    plurals = (word[:-1], word[:-2]) if word.endswith("s") else ()
    return next((c for c in (word, *plurals) if c in _NOUNS), None)


def _analyse(word: str, previous: str | None, following: str | None) -> tuple[str, str, bool]:
    """(lemma, UPOS, known) for one lower-case word given its neighbours' tags and words."""
    if word in ("left", "right") and following in _SIDE_NOUNS:
        return word, "ADJ", True
    if previous == "DET" and word in _AFTER_DETERMINER:
        return word, _AFTER_DETERMINER[word], True
    if word in ("left", "right"):
        return word, "ADV", True
    if word == "to":
        return word, "PART" if following in _VERBS else "ADP", True
    if word in _WORDS:
        return (*_WORDS[word], True)
    if word.isdigit():
        return word, "NUM", True
    verb, noun = verb_lemma(word), _noun_lemma(word)
    if verb and noun:  # "takes a bow" / "bows": a determiner or adjective makes it a noun
        return (noun, "NOUN", True) if previous in ("DET", "ADJ", "NUM") else (verb, "VERB", True)
    if verb or noun:
        return (verb, "VERB", True) if verb else (noun, "NOUN", True)
    return word, "ADV" if word.endswith("ly") else "NOUN", False


def _analyse_text(text: str) -> list[tuple[str, str, str, bool]]:
    words = _WORD.findall(text.lower())
    out: list[tuple[str, str, str, bool]] = []
    for i, word in enumerate(words):
        previous = out[-1][2] if out else None
        following = words[i + 1] if i + 1 < len(words) else None
        out.append((word, *_analyse(word, previous, following)))
    return out


def tokenize(text: str) -> tuple[str, ...]:
    """HumanML3D tokens ``lemma/UPOS`` for a caption, punctuation dropped."""
    return tuple(f"{lemma}/{tag}" for _, lemma, tag, _ in _analyse_text(text))


def lexicon_gaps(text: str) -> tuple[str, ...]:
    """Words of ``text`` that only the unknown-word fallback could tag."""
    return tuple(word for word, _, _, known in _analyse_text(text) if not known)


# --- inflection ------------------------------------------------------------------------------

def third_person(verb: str) -> str:
    if verb in _IRREGULAR_3RD:
        return _IRREGULAR_3RD[verb]
    if verb.endswith(("s", "sh", "ch", "x", "z")):
        return verb + "es"
    if verb.endswith("y") and verb[-2:-1] not in "aeiou":
        return verb[:-1] + "ies"
    return verb + "s"


def gerund(verb: str) -> str:
    if verb == "be":
        return "being"
    if verb in _DOUBLED_ING:
        return verb + verb[-1] + "ing"
    if verb.endswith("ie"):
        return verb[:-2] + "ying"
    if verb.endswith("e") and not verb.endswith(("ee", "oe", "ye")):
        return verb[:-1] + "ing"
    return verb + "ing"


def inflect(phrase: str, form: Callable[[str], str]) -> str:
    """Apply ``form`` to the phrase's head verb and to each verb coordinated after and/then."""
    words = phrase.split(" ")
    for i, word in enumerate(words):
        if i == 0 or (word in _VERBS and words[i - 1] in ("and", "then")):
            words[i] = form(word)
    return " ".join(words)


def article(word: str) -> str:
    """a/an by sound for the words we emit (consonant "u"/"eu"/"one", silent "h", digits)."""
    w = word.lower()
    if w.startswith(("hour", "honest", "heir", "8", "11-", "18-")):
        return "an"
    if w.startswith(("uni", "use", "eu", "one")):
        return "a"
    return "an" if w[:1] in "aeiou" else "a"
