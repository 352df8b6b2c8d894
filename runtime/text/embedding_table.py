"""MiniLM embeddings of a fixed set of texts in a small file, for a machine without MiniLM.

Training encodes only the dataset's captions and scripts (the batches' conditioning and
the retrieval database's queries), so a GPU machine, which gets the repository and little
beside it, needs their vectors rather than the 87 MB model. Each vector is stored as int8
with its own scale (cosine to the float32 vector above 0.9999), LZMA-compressed: about
6 MB for the ~16,000 texts of a train and val split. ``AMD_TEXT_TABLE=path`` makes
``shared_encoder`` answer from such a table; a text it lacks still needs the model.
"""
from __future__ import annotations

import io
import json
import lzma
from pathlib import Path

import numpy as np

from .text_encoder import EMBEDDING_DIM

_FORMAT = 1


def write_embedding_table(texts: list[str], vectors: np.ndarray, path: Path) -> int:
    """Write ``texts`` and their (N, 384) vectors; returns the file's size in bytes."""
    vectors = np.asarray(vectors, np.float32)
    if vectors.shape != (len(texts), EMBEDDING_DIM):
        raise ValueError(f"{vectors.shape} vectors for {len(texts)} texts")
    scale = np.abs(vectors).max(axis=1, keepdims=True).clip(min=1e-12) / 127.0   # (N, 1)
    codes = np.round(vectors / scale).astype(np.int8)                            # (N, 384)
    buffer = io.BytesIO()
    np.savez(buffer, codes=codes, scale=scale.astype(np.float32),
             texts=np.array(json.dumps({"format": _FORMAT, "texts": list(texts)})))
    data = lzma.compress(buffer.getvalue(), preset=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return len(data)


def read_embedding_table(path: Path) -> dict[str, np.ndarray]:
    """{text: (384,) float32, L2-normalised} from a table ``write_embedding_table`` wrote."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"text embedding table not found: {path}")
    try:
        with np.load(io.BytesIO(lzma.decompress(path.read_bytes()))) as table:
            header = json.loads(str(table["texts"]))
            vectors = table["codes"].astype(np.float32) * table["scale"]         # (N, 384)
    except (lzma.LZMAError, ValueError, KeyError) as error:
        raise ValueError(f"{path} is not a text embedding table ({error})") from error
    if header.get("format") != _FORMAT:
        raise ValueError(f"{path}: table format {header.get('format')}, this code reads "
                         f"{_FORMAT}")
    vectors /= np.linalg.norm(vectors, axis=1, keepdims=True).clip(min=1e-12)
    return dict(zip(header["texts"], vectors))
