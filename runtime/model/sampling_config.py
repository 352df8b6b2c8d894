"""The sampler's settings (λ, guidance s, step count, seed): their one home.

Plain Python, no torch: the add-on's panel takes its defaults from here in a Blender that
has no torch yet, and the command line and the evaluation take theirs too, so every
front end starts from the same default settings.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SamplingConfig:
    lam: float = 0.5            # probability of the reference branch at each step
    guidance: float = 2.5       # classifier-free guidance scale s
    steps: int = 50             # DDIM steps (ignored by mode="ddpm", which takes all)
    mode: str = "ddim"
    eta: float = 0.0
    seed: int = 0

    def validate(self) -> None:
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"λ must be within [0, 1], got {self.lam}")
        if self.guidance < 0:
            raise ValueError(f"the guidance scale s must be >= 0, got {self.guidance}")
        if self.mode not in ("ddim", "ddpm"):
            raise ValueError(f"sampling mode must be ddim or ddpm, got {self.mode!r}")
