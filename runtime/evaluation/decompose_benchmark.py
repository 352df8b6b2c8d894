"""How well a decomposition backend reproduces hand-written scripts.

The examples file is tab-separated: a caption, then its scripts separated by " | " in time
order, "+" joining actions that happen at the same time (the first line is a header).
Predicted and reference scripts are matched one-to-one, greedily in order of MiniLM cosine,
and count as the same script at cosine >= ``THRESHOLD``: scripts are free text, and "wave the
right hand" and "wave with the right hand" are the same action. A simultaneous group is one
script; its parts are sorted before embedding because "+" has no order.

Figures are micro-averaged over all scripts: precision (predicted scripts that match),
recall (reference scripts that are matched), F1, and the exact-count rate (captions split
into exactly as many scripts as the reference).

``python -m runtime benchmark-decompose [--tsv PATH]`` prints them with the misses.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.captions import SCRIPT_SEPARATOR, SIMULTANEOUS
from ..text.decompose import Decomposer, decompose

ROOT = Path(__file__).resolve().parents[2]
THRESHOLD = 0.8
Encode = Callable[[list[str]], np.ndarray]   # texts -> (N, D) L2-normalised


def default_tsv() -> Path:
    shared = Path(os.environ.get("AMD_SHARED", ROOT.parent / "shared"))
    return shared / "data" / "decomposition-examples.tsv"


@dataclass(frozen=True)
class Example:
    sentence: str
    scripts: tuple[str, ...]


def normalise_script(script: str) -> str:
    """Lowercase, single spaces, simultaneous parts as "a + b" in sorted order."""
    parts = [" ".join(p.split()).lower().strip(" .,;") for p in script.split(SIMULTANEOUS.strip())]
    return SIMULTANEOUS.join(sorted(p for p in parts if p))


def load_examples(path: Path) -> list[Example]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"decomposition examples not found: {path}")
    examples = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if number == 1 or not line.strip():
            continue  # header
        fields = line.split("\t")
        if len(fields) != 2 or not fields[0].strip() or not fields[1].strip():
            raise ValueError(f"{path}:{number}: expected 'sentence<TAB>scripts'")
        scripts = tuple(normalise_script(s) for s in fields[1].split(SCRIPT_SEPARATOR.strip()))
        examples.append(Example(fields[0].strip(), tuple(s for s in scripts if s)))
    if not examples:
        raise ValueError(f"{path}: no examples")
    return examples


def match_scripts(predicted: Sequence[str], reference: Sequence[str], encode: Encode,
                  threshold: float = THRESHOLD) -> list[tuple[int, int, float]]:
    """Greedy one-to-one matches (predicted index, reference index, cosine), best first."""
    if not predicted or not reference:
        return []
    vectors = encode([*predicted, *reference])                   # (P + R, D)
    similarity = vectors[:len(predicted)] @ vectors[len(predicted):].T   # (P, R)
    order = sorted(((float(similarity[p, r]), p, r) for p in range(len(predicted))
                    for r in range(len(reference))), key=lambda t: (-t[0], t[1], t[2]))
    used_p, used_r, matches = set(), set(), []
    for sim, p, r in order:
        if sim >= threshold and p not in used_p and r not in used_r:
            used_p.add(p)
            used_r.add(r)
            matches.append((p, r, sim))
    return matches


def score(predictions: Sequence[Sequence[str]], references: Sequence[Sequence[str]],
          encode: Encode, threshold: float = THRESHOLD) -> dict:
    """Micro precision, recall, F1 and exact-count rate over paired script lists."""
    if len(predictions) != len(references):
        raise ValueError(f"{len(predictions)} predictions for {len(references)} references")
    details, hits, n_pred, n_ref, exact = [], 0, 0, 0, 0
    for predicted, reference in zip(predictions, references):
        predicted = [normalise_script(s) for s in predicted]
        reference = [normalise_script(s) for s in reference]
        matches = match_scripts(predicted, reference, encode, threshold)
        matched_p = {p for p, _, _ in matches}
        matched_r = {r for _, r, _ in matches}
        details.append({
            "predicted": predicted, "reference": reference,
            "matches": [(predicted[p], reference[r], sim) for p, r, sim in matches],
            "missed": [s for r, s in enumerate(reference) if r not in matched_r],
            "extra": [s for p, s in enumerate(predicted) if p not in matched_p]})
        hits += len(matches)
        n_pred += len(predicted)
        n_ref += len(reference)
        exact += len(predicted) == len(reference)
    precision = hits / n_pred if n_pred else 0.0
    recall = hits / n_ref if n_ref else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1,
            "exact_count": exact / len(references) if references else 0.0,
            "sentences": len(references), "scripts": n_ref, "threshold": threshold,
            "details": details}


def run_benchmark(tsv_path: Path | str | None = None, backend: Decomposer | None = None,
                  encode: Encode | None = None) -> dict:
    """Decompose every example caption with ``backend`` (default: offline) and score it."""
    examples = load_examples(Path(tsv_path) if tsv_path is not None else default_tsv())
    if encode is None:
        from ..text.text_encoder import shared_encoder
        encode = shared_encoder().encode
    predictions = [decompose(example.sentence, backend) for example in examples]
    result = score(predictions, [example.scripts for example in examples], encode)
    for example, detail in zip(examples, result["details"]):
        detail["sentence"] = example.sentence
    result["backend"] = repr(getattr(backend, "cache_key", "offline"))
    return result


def format_benchmark(result: dict) -> str:
    lines = [f"decomposition benchmark ({result['backend']}): {result['sentences']} captions, "
             f"{result['scripts']} scripts, match at cosine >= {result['threshold']}",
             f"precision {result['precision']:.3f}  recall {result['recall']:.3f}  "
             f"F1 {result['f1']:.3f}  exact count {result['exact_count']:.3f}"]
    misses = [d for d in result["details"] if d["missed"] or d["extra"]]
    lines.append(f"misses ({len(misses)} captions):" if misses else "no misses")
    for detail in misses:
        lines.append(f"  {detail.get('sentence', '?')}")
        lines.append(f"    got:      {SCRIPT_SEPARATOR.join(detail['predicted'])}")
        lines.append(f"    expected: {SCRIPT_SEPARATOR.join(detail['reference'])}")
        lines += [f"    missed:   {s}" for s in detail["missed"]]
        lines += [f"    extra:    {s}" for s in detail["extra"]]
    return "\n".join(lines)
