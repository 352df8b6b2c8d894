"""Where to draw the line between "the database knows this action" and "it does not".

Scripts as the decomposer writes them, in two lists: actions the shipped database holds,
phrased as a user would (not its own wording), and actions it has no motion for. Prints the
top-1 cosine of each against the database and the gap between the lists; the threshold in
``runtime.retrieval.database.CLOSE_MATCH`` sits in that gap.

    python benchmarks/vocabulary.py [--db assets/default_database]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# Held by the database under other words ("wave with the right hand", "sit down", ...).
IN_VOCABULARY = (
    "wave", "wave the right hand", "wave both arms", "walk", "walk forward slowly",
    "walk back", "jog forward", "run", "sprint forward", "jump", "jump twice", "hop",
    "kick", "kick with the right leg", "punch", "punch with the left fist", "bow",
    "bow politely", "sit down", "sit on the floor", "turn around", "turn to the left",
    "step to the side", "sidestep to the left", "raise both arms", "lift the right arm",
    "raise the left arm", "dance", "climb", "climb a ladder", "fold the arms",
    "cross the arms", "stand on one leg", "bend over", "lean back", "dribble a ball",
    "swing a sword", "fence with a sword", "point the way", "beckon", "stop walking",
    "do a spin", "spin on one foot", "leap", "crouch down", "pick something up",
)
# No motion of this kind in the shipped database (Bandai-Namco and CMU subsets).
OUT_OF_VOCABULARY = (
    "cartwheel", "do a cartwheel", "play the guitar", "play the violin", "play the piano",
    "swim", "ride a bicycle", "juggle", "juggle three balls", "type on a keyboard",
    "drink from a cup", "eat with a spoon", "do push-ups", "do sit-ups", "brush the teeth",
    "talk on the phone", "drive a car", "row a boat", "paint a wall", "comb the hair",
    "do a handstand", "skip rope", "play golf", "throw a frisbee", "knit", "read a book",
    "crawl on hands and knees", "somersault",
)


def top_cosines(db, scripts) -> list[tuple[float, str, str]]:
    hits = db.query(list(scripts))
    return [(top[0].similarity, script, top[0].script) for script, top in zip(scripts, hits)]


def main(argv=None) -> int:
    from runtime.retrieval.database import CLOSE_MATCH, MotionDatabase
    from runtime.defaults import DEFAULT_DATABASE
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default=str(DEFAULT_DATABASE))
    args = parser.parse_args(argv)
    db = MotionDatabase.load(args.db)
    inside, outside = top_cosines(db, IN_VOCABULARY), top_cosines(db, OUT_OF_VOCABULARY)
    for title, rows in (("in vocabulary", inside), ("out of vocabulary", outside)):
        print(f"{title} ({len(rows)}):")
        for cosine, script, found in sorted(rows):
            print(f"  {cosine:.3f}  {script!r} -> {found!r}")
    low_in, high_out = min(c for c, *_ in inside), max(c for c, *_ in outside)
    wrong_in = sum(c < CLOSE_MATCH for c, *_ in inside)
    wrong_out = sum(c >= CLOSE_MATCH for c, *_ in outside)
    print(f"lowest in-vocabulary {low_in:.3f}, highest out-of-vocabulary {high_out:.3f}; "
          f"threshold {CLOSE_MATCH}: {wrong_in} in-vocabulary flagged, "
          f"{wrong_out} out-of-vocabulary passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
