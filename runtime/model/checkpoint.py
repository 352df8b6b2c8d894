"""A model checkpoint: ``config.json`` + ``model.safetensors`` + ``normalizer.safetensors``.

config.json carries what rebuilds the model (format version, model config, schedule
config) and how it was trained; the normaliser is the dataset Mean/Std the model's
features are scaled by. Loading is strict and every failure is a one-line ValueError or
FileNotFoundError naming the file.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..motion.features import Normalizer
from .network import AMDNetwork
from .schedule import DiffusionSchedule, ScheduleConfig


@dataclass
class Checkpoint:
    model: AMDNetwork
    schedule: DiffusionSchedule
    normalizer: Normalizer
    info: dict


def save_checkpoint(folder: str | Path, model: AMDNetwork, normalizer: Normalizer,
                    schedule_config: ScheduleConfig, info: dict | None = None) -> None:
    from safetensors.numpy import save_file
    folder = Path(folder)
    model.save(folder, {"schedule": schedule_config.to_dict(), "info": info or {}})
    save_file({"mean": np.ascontiguousarray(normalizer.mean, np.float32),
               "std": np.ascontiguousarray(normalizer.std, np.float32)},
              str(folder / "normalizer.safetensors"))


def load_checkpoint(folder: str | Path, device: str = "cpu") -> Checkpoint:
    from safetensors import SafetensorError
    from safetensors.numpy import load_file
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"checkpoint folder not found: {folder}")
    model, config = AMDNetwork.load(folder, device)
    path = folder / "normalizer.safetensors"
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file missing: {path}")
    try:
        stats = load_file(str(path))
    except (SafetensorError, OSError) as error:
        raise ValueError(f"{path} is corrupt ({error})") from None
    if set(stats) != {"mean", "std"} or stats["mean"].shape != (model.config.feature_dim,):
        raise ValueError(f"{path} does not hold Mean/Std of {model.config.feature_dim} features")
    try:
        schedule = DiffusionSchedule(ScheduleConfig(**config.get("schedule", {})))
    except TypeError as error:
        raise ValueError(f"{folder / 'config.json'}: bad schedule config ({error})") from None
    return Checkpoint(model, schedule, Normalizer(stats["mean"], stats["std"]),
                      config.get("info", {}))


TRAINING_LOGS = ("loss.csv", "x0_check.csv")


def export_checkpoint(source: str | Path, target: str | Path) -> None:
    """Copy a checkpoint with its weights in float16: what the repository ships and what
    ``train --init`` resumes from (half the size; loading upcasts to float32). The run's
    logs beside the checkpoint (``TRAINING_LOGS``) travel along, so the learning curve of a
    run resumed in another session starts where this one ended."""
    import shutil
    from safetensors.torch import load_file, save_file
    source, target = Path(source), Path(target)
    load_checkpoint(source)  # refuse to ship what does not load
    target.mkdir(parents=True, exist_ok=True)
    state = load_file(str(source / "model.safetensors"))
    save_file({k: v.half() if v.is_floating_point() else v for k, v in state.items()},
              str(target / "model.safetensors"), metadata={"format": "amd"})
    for name in ("config.json", "normalizer.safetensors"):
        shutil.copyfile(source / name, target / name)
    for name in TRAINING_LOGS:
        if (source.parent / name).is_file():
            shutil.copyfile(source.parent / name, target / name)
