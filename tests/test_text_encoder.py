import numpy as np

from runtime.text_encoder import EMBEDDING_DIM, TextEncoder


def test_minilm_embeds_offline_and_caches():
    encoder = TextEncoder()
    vectors = encoder.encode(["walk forward", "walk forward", "wave with the right hand"])
    assert vectors.shape == (3, EMBEDDING_DIM) and vectors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(vectors[0], vectors[1])
    assert len(encoder._cache) == 2
    # Meaning, not spelling: a paraphrase is closer than a different action.
    walk, stroll, punch = encoder.encode(["walk forward", "stroll ahead", "punch with the fist"])
    assert walk @ stroll > walk @ punch
    assert encoder.encode([]).shape == (0, EMBEDDING_DIM)
