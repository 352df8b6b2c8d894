"""The out-of-vocabulary threshold against the shipped database: the figures recorded beside
``runtime.retrieval.database.CLOSE_MATCH`` (benchmarks/vocabulary.py) still hold."""
from runtime.retrieval.database import CLOSE_MATCH, MotionDatabase, Retrieved, vocabulary_notice
from runtime.defaults import DEFAULT_DATABASE
from support import load_benchmark


def _benchmark():
    return load_benchmark("vocabulary")


def test_threshold_separates_known_from_unknown_actions():
    bench = _benchmark()
    db = MotionDatabase.load(DEFAULT_DATABASE)
    inside = bench.top_cosines(db, bench.IN_VOCABULARY)
    outside = bench.top_cosines(db, bench.OUT_OF_VOCABULARY)
    assert max(c for c, *_ in outside) < CLOSE_MATCH          # no unknown action passes
    flagged = sorted(script for c, script, _ in inside if c < CLOSE_MATCH)
    assert len(flagged) == 7, flagged                          # the 7 of 46 in the comment
    cosine = {script: c for c, script, _ in inside + outside}
    assert cosine["cartwheel"] < 0.5 and cosine["play the guitar"] < 0.4


def test_notice_names_only_the_far_scripts():
    def hit(query, similarity):
        return Retrieved(0, "m", "caption", "walk", similarity, 20, query)
    assert vocabulary_notice([hit("walk", 1.0)]) is None
    notice = vocabulary_notice([hit("walk", 1.0), hit("cartwheel", 0.48)])
    assert notice == ("nothing in the database is close to 'cartwheel' (nearest 'walk', "
                      "cos 0.48): the model may not know this action")
    assert "these actions" in vocabulary_notice([hit("a", 0.1), hit("b", 0.2)])


def test_known_actions_are_the_database_scripts_most_examples_first():
    db = MotionDatabase.load(DEFAULT_DATABASE)
    actions = db.known_actions()
    assert len(actions) == db.unique_scripts() == 76
    counts = [sum(r.script == a for r in db.rows) for a in actions]
    assert counts == sorted(counts, reverse=True)
