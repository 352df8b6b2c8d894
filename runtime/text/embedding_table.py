"""MiniLM embeddings of a fixed set of texts in a small file, for a machine without MiniLM.

Training encodes only the dataset's captions and scripts (the batches' conditioning and
the retrieval database's queries), so a GPU machine, which gets the repository and little
beside it, needs their vectors rather than the 87 MB model. Each vector is stored as int8
with its own scale (cosine to the float32 vector above 0.9999), LZMA-compressed: about
6 MB for the ~16,000 texts of a train and val split. ``AMD_TEXT_TABLE=path`` makes
``shared_encoder`` answer from such a table; a text it lacks still needs the model.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..packed_file import read_packed, write_packed
from .text_encoder import EMBEDDING_DIM

_FORMAT = 1


def write_embedding_table(texts: list[str], vectors: np.ndarray, path: Path) -> int:
    """Write ``texts`` and their (N, 384) vectors; returns the file's size in bytes."""
    vectors = np.asarray(vectors, np.float32)
    if vectors.shape != (len(texts), EMBEDDING_DIM):
        raise ValueError(f"{vectors.shape} vectors for {len(texts)} texts")
    scale = np.abs(vectors).max(axis=1, keepdims=True).clip(min=1e-12) / 127.0   # (N, 1)
    codes = np.round(vectors / scale).astype(np.int8)                            # (N, 384)
    return write_packed(path, "texts", {"format": _FORMAT, "texts": list(texts)},
                        {"codes": codes, "scale": scale.astype(np.float32)})


def read_embedding_table(path: Path) -> dict[str, np.ndarray]:
    """{text: (384,) float32, L2-normalised} from a table ``write_embedding_table`` wrote."""
    header, table, _ = read_packed(path, "texts", "text embedding table", _FORMAT)
    vectors = table["codes"].astype(np.float32) * table["scale"]                 # (N, 384)
    vectors /= np.linalg.norm(vectors, axis=1, keepdims=True).clip(min=1e-12)
    return dict(zip(header["texts"], vectors))
