"""The command line's newer editing commands: ``edit --joints``, ``extend``,
``generate --variations`` and ``--no-prompt`` (``runtime.__main__`` wires them in)."""
from __future__ import annotations

import argparse
from pathlib import Path


def add_no_prompt(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-prompt", action="store_true",
                        help="no text at all: the model's unconditional branch (give no prompt)")


def prompt_of(args) -> str:
    """The prompt words; empty only with --no-prompt (and then it must be empty)."""
    prompt = " ".join(args.prompt).strip()
    if getattr(args, "no_prompt", False):
        if prompt:
            raise ValueError("--no-prompt and a prompt contradict each other")
        return ""
    if not prompt:
        raise ValueError("the prompt is empty (--no-prompt generates without one)")
    return prompt


def load_features(path: str):
    import numpy as np
    source = Path(path)
    if not source.is_file():
        raise FileNotFoundError(f"motion features not found: {source}")
    try:
        return np.load(source)
    except ValueError as error:
        raise ValueError(f"{source} is not a .npy feature file ({error})") from None


def extend_command(args, pipeline_of, request_of, progress, write_outputs) -> int:
    from .extend import extension_window
    from .pipeline import FPS
    prompt = prompt_of(args)
    features = load_features(args.motion)
    request = request_of(args, prompt)
    request.validate()
    pipeline = pipeline_of(args)
    extension_window(features, int(round(request.seconds * FPS)), pipeline.window, args.before)
    bar, on_step = progress()
    result = pipeline.extend(features, request, before=args.before, on_step=on_step)
    bar.close()
    write_outputs(result, Path(args.out), prompt, args)
    return 0


def variations_command(args, request, pipeline, progress, write_outputs, prompt) -> int:
    from .variations import check_variations
    check_variations(request, args.variations, pipeline.window)
    bar, on_step = progress()
    results = pipeline.generate_variations(request, args.variations, on_step=on_step)
    bar.close()
    for i, result in enumerate(results, 1):
        print(f"variation {i} of {len(results)}:")
        write_outputs(result, Path(args.out) / f"variation_{i}", prompt,
                      replace_seed(args, i))
    return 0


def replace_seed(args, index: int):
    """The arguments a variation's generation.json records (its place in the batch)."""
    copy = argparse.Namespace(**vars(args))
    copy.variation = index
    return copy
