"""The sampler's settings (λ, guidance s, step count, seed): their one home.

Plain Python, no torch: the add-on's panel takes its defaults from here in a Blender that
has no torch yet, and the command line and the evaluation take theirs too, so every
front end starts from the same default settings.
"""
from __future__ import annotations

from dataclasses import dataclass

# The schedule's samplers (runtime.model.schedule): DDIM, DPM-Solver++(2M) over the same
# respaced steps, and full DDPM over every training step.
SAMPLING_MODES = ("ddim", "dpm++", "ddpm")
SAMPLER_NAMES = {"ddim": "DDIM", "dpm++": "DPM-Solver++(2M)", "ddpm": "DDPM"}


@dataclass(frozen=True)
class SamplingConfig:
    lam: float = 0.5            # probability of the reference branch at each step
    guidance: float = 2.5       # classifier-free guidance scale s
    # Steps of the respaced samplers (ignored by mode="ddpm", which takes all). 20
    # DPM-Solver++(2M) steps since session 15, 40 DDIM steps before (session 8 had measured
    # 40 DDIM as good as 50). Against 40 DDIM, on the same texts and seeds
    # (benchmarks/samplers.py, fixed evaluator, 4 × 64 texts): test R@3 0.516 ± 0.029 vs
    # 0.516 ± 0.019, FID 1.43 vs 1.53, MM-Dist 3.21 vs 3.10 (within), skating 0.207 vs
    # 0.213; complex R@3 0.246 ± 0.038 vs 0.277 ± 0.023 (within), FID 1.98 vs 1.94, skating
    # 0.175 vs 0.187. 20 DDIM steps lose R@1 (test 0.227 vs 0.262) and raise skating (0.225):
    # the second-order solver is what keeps the figures at half the steps, and half the
    # time brings a 10-s motion well under a second on the slower machines too.
    steps: int = 20
    mode: str = "dpm++"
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

    @property
    def sampler_name(self) -> str:
        return SAMPLER_NAMES[self.mode]

    def validate(self) -> None:
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"λ must be within [0, 1], got {self.lam}")
        if self.guidance < 0:
            raise ValueError(f"the guidance scale s must be >= 0, got {self.guidance}")
        if self.border_blend < 0:
            raise ValueError(f"the border blend must be >= 0 frames, got {self.border_blend}")
        if self.mode not in SAMPLING_MODES:
            raise ValueError(f"sampling mode must be one of {', '.join(SAMPLING_MODES)}, "
                             f"got {self.mode!r}")
        if not 0.0 <= self.eta <= 1.0:
            raise ValueError(f"DDIM's eta must be within [0, 1], got {self.eta}")
