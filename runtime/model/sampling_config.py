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
    # DDIM steps (ignored by mode="ddpm", which takes all). 40 since session 8: against 50,
    # on the same texts and seeds (benchmarks/compare_checkpoints.py, fixed evaluator),
    # test R@3 0.410 ± 0.042 vs 0.430 ± 0.054 and FID 2.07 ± 1.02 vs 1.94 ± 0.92 (4 × 64),
    # complex R@3 0.289 vs 0.266 and FID 2.34 vs 2.34 (2 × 64); FID over 4 draws 2.52 vs
    # 2.49 (benchmarks/step_count.py): no measurable loss, for a fifth less time, which
    # brings a 10-s motion under a second and the ratio to full DDPM (at most 1000 / steps)
    # over 20x.
    steps: int = 40
    mode: str = "ddim"
    eta: float = 0.0
    seed: int = 0
    # Frames beside known ones (an edited range's borders, a long motion's window joins)
    # whose free features the sampler pulls towards the kept frame (runtime.model.inpainting).
    # 12 (0.6 s), measured by benchmarks/inbetween_seams.py (30 in-betweens of real test
    # motions, 17,500-step network, joints pulled bone by bone): the worst joint's
    # acceleration at the borders 0.49 and 0.46 m/frame² without, 0.092 / 0.088 at 8,
    # 0.071 / 0.071 at 12 against 0.064 away from the borders (the seam no longer stands
    # out), 0.070 / 0.067 at 16 (0.059 away); 24 damps the edit itself (0.052 away).
    border_blend: int = 12

    def validate(self) -> None:
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"λ must be within [0, 1], got {self.lam}")
        if self.guidance < 0:
            raise ValueError(f"the guidance scale s must be >= 0, got {self.guidance}")
        if self.border_blend < 0:
            raise ValueError(f"the border blend must be >= 0 frames, got {self.border_blend}")
        if self.mode not in ("ddim", "ddpm"):
            raise ValueError(f"sampling mode must be ddim or ddpm, got {self.mode!r}")
