"""The retrieval database: script rows of the train split, top-k by cosine (the
reference motions of AMD's branch B).
"""
