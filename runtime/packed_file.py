"""Named numpy arrays and a JSON header in one LZMA-compressed ``.npz``: the file format of
the take pack (``runtime.data.take_pack``) and the text embedding table
(``runtime.text.embedding_table``), the small files a machine without the raw data gets.
The header holds a ``format`` number that the reader checks."""
from __future__ import annotations

import hashlib
import io
import json
import lzma
from pathlib import Path

import numpy as np


def write_packed(path: Path, header_key: str, header: dict, arrays: dict[str, np.ndarray]) -> int:
    """Write ``arrays`` and ``header`` (JSON, under ``header_key``); returns the file's bytes."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays, **{header_key: np.array(json.dumps(header))})
    data = lzma.compress(buffer.getvalue(), preset=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return len(data)


def read_packed(path: Path, header_key: str, kind: str,
                version: int) -> tuple[dict, dict[str, np.ndarray], str]:
    """(header, {name: array}, the file's digest) of a file ``write_packed`` wrote; ``kind``
    names it in the errors (not found, not such a file, another ``format`` than
    ``version``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{kind} not found: {path}")
    raw = path.read_bytes()
    try:
        with np.load(io.BytesIO(lzma.decompress(raw))) as packed:
            header = json.loads(str(packed[header_key]))
            arrays = {name: packed[name] for name in packed.files if name != header_key}
    except (lzma.LZMAError, ValueError, KeyError) as error:
        raise ValueError(f"{path} is not a {kind} ({error})") from error
    if header.get("format") != version:
        raise ValueError(f"{path}: {kind} format {header.get('format')}, this code reads "
                         f"{version}")
    return header, arrays, hashlib.sha256(raw).hexdigest()[:16]
