"""The model's config and ``config.json``, readable without torch (the add-on reads the
model's window on Blender's main thread before any model is loaded)."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

FORMAT_VERSION = 2


@dataclass(frozen=True)
class AMDConfig:
    feature_dim: int = 263          # HumanML3D features per frame (251 for KIT-ML)
    text_dim: int = 384             # MiniLM sentence embedding
    latent_dim: int = 256           # token width everywhere
    num_heads: int = 4
    ff_dim: int = 1024
    fusion_layers: int = 4          # the shared Fusion Block
    encoder_layers: int = 1         # E_s and E_l each
    dropout: float = 0.0            # under-trained, not over-fitted: no dropout by default
    max_frames: int = 200           # the window: 10 s at 20 fps, 50 motion tokens
    max_scripts: int = 16
    frames_per_token: int = 4       # motion frames read and written by one token
    reference_frames_per_token: int = 8

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "AMDConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}")
        return cls(**data)


def read_config(folder: str | Path) -> dict:
    """A checkpoint's ``config.json`` (format version, model config, schedule, info);
    one-line errors for a missing, broken or other-format file."""
    config_path = Path(folder) / "config.json"
    if not config_path.is_file():
        raise FileNotFoundError(f"checkpoint file missing: {config_path}")
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{config_path} is not valid JSON ({error.msg})") from None
    version = config.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{config_path}: checkpoint format {version!r}, "
                         f"this code reads format {FORMAT_VERSION}")
    return config


def model_config(folder: str | Path) -> AMDConfig:
    """The model config a checkpoint folder was saved with."""
    return AMDConfig.from_dict(read_config(folder)["model"])
