"""The session-1 AMD denoiser, kept only as the baseline of ``training_speed.py``.

The runtime no longer reads its checkpoints (format 1); ``runtime/model/network.py`` replaced it.
One frame per token, the timestep as one token, per-frame output.

Shapes follow the project's convention: motion ``x_t (B, N, F)`` normalised features,
``t (B,)``, ``text_emb (B, 384)``, ``script_emb (B, S, 384)`` with ``script_mask (B, S)``,
reference motion ``ref (B, R, F)`` with ``ref_mask (B, R)``, ``mask (B, N)``; masks are True
where valid.

Paper, Fig. 2 and Sec. 3.2:
* ``F_t`` projects (text, timestep) to tokens: ``z_tk^l`` from c_l and t, ``z_tk^s`` from
  each script of c_s and t.
* Branch A (canonical, p_theta1): ``F_l^1(x_t)`` frame tokens after ``z_tk^l``, positional
  encoding, into the Fusion Block.
* Branch B (reference, p_theta2): ``E_s`` encodes [z_tk^s ; F_s(m)] into decomposed-text
  and reference-action features; ``E_l`` encodes [z_tk^l ; F_l^2(x_t)] into canonical-text
  and diffused-motion features; cross-attention from the diffused-motion features (query)
  to the reference-action features (key/value) is added to the motion features; all of it,
  with positional and token-type embeddings, goes into the Fusion Block.
* The Fusion Block is Transformer encoder layers (residual connections inside each layer).
  The figure draws one Fusion Block fed by both branches, so it is shared: theta1 and
  theta2 differ in their input encoders, and the canonical data also trains the block the
  reference branch uses. A branch embedding tells the block which branch it serves.
* Unconditional text (classifier-free guidance) is a learned null embedding, so ``∅`` is a
  real input the model was trained on rather than zeros it never saw.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
from torch import nn

FORMAT_VERSION = 1


@dataclass(frozen=True)
class AMDConfig:
    feature_dim: int = 263          # HumanML3D features per frame (251 for KIT-ML)
    text_dim: int = 384             # MiniLM sentence embedding
    latent_dim: int = 256           # token width everywhere
    num_heads: int = 4
    ff_dim: int = 1024
    fusion_layers: int = 4          # the shared Fusion Block
    encoder_layers: int = 2         # E_s and E_l each
    dropout: float = 0.1
    max_frames: int = 196           # longest window (motion and reference)
    max_scripts: int = 16

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "AMDConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}")
        return cls(**data)


def _encoder(config: AMDConfig, layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(config.latent_dim, config.num_heads, config.ff_dim,
                                       config.dropout, activation="gelu", batch_first=True,
                                       norm_first=True)
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


def sinusoidal(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer sinusoids for integer or real positions (...,) -> (..., dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device) / half)
    angles = positions.float()[..., None] * freqs                             # (..., half)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class TokenProjection(nn.Module):
    """F_t: (text embedding, timestep) -> token."""

    def __init__(self, config: AMDConfig):
        super().__init__()
        d = config.latent_dim
        self.text = nn.Sequential(nn.Linear(config.text_dim, d), nn.SiLU(), nn.Linear(d, d))
        self.time = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.dim = d

    def timestep(self, t: torch.Tensor) -> torch.Tensor:
        return self.time(sinusoidal(t, self.dim))                              # (B, D)

    def forward(self, text_emb: torch.Tensor, t_token: torch.Tensor) -> torch.Tensor:
        # text_emb (B, [S,] 384), t_token (B, D) -> (B, [S,] D)
        while t_token.dim() < text_emb.dim():
            t_token = t_token.unsqueeze(1)
        return self.text(text_emb) + t_token


class AMDNetwork(nn.Module):
    TYPE_TEXT, TYPE_MOTION, TYPE_SCRIPT, TYPE_REFERENCE = range(4)

    def __init__(self, config: AMDConfig = AMDConfig()):
        super().__init__()
        self.config = config
        d = config.latent_dim
        self.tokens = TokenProjection(config)                       # F_t
        self.null_text = nn.Parameter(torch.zeros(config.text_dim))  # c_l = ∅
        self.motion_in_a = nn.Linear(config.feature_dim, d)          # F_l^1
        self.motion_in_b = nn.Linear(config.feature_dim, d)          # F_l^2
        self.reference_in = nn.Linear(config.feature_dim, d)         # F_s
        self.encode_scripts = _encoder(config, config.encoder_layers)  # E_s
        self.encode_canonical = _encoder(config, config.encoder_layers)  # E_l
        self.cross = nn.MultiheadAttention(d, config.num_heads, dropout=config.dropout,
                                           batch_first=True)
        self.cross_norm = nn.LayerNorm(d)
        self.token_type = nn.Embedding(4, d)
        self.branch = nn.Embedding(2, d)
        self.script_index = nn.Embedding(config.max_scripts, d)
        self.fusion = _encoder(config, config.fusion_layers)         # the Fusion Block
        self.out_norm = nn.LayerNorm(d)
        self.motion_out = nn.Linear(d, config.feature_dim)

    # ------------------------------------------------------------------ helpers
    def text_or_null(self, text_emb: torch.Tensor, drop: torch.Tensor | None) -> torch.Tensor:
        """Replace the caption embedding by ∅ where ``drop`` (B,) is True."""
        if drop is None:
            return text_emb
        return torch.where(drop[:, None], self.null_text.expand_as(text_emb), text_emb)

    def _frames(self, n: int, device) -> torch.Tensor:
        return sinusoidal(torch.arange(n, device=device), self.config.latent_dim)  # (N, D)

    def _typed(self, tokens: torch.Tensor, kind: int) -> torch.Tensor:
        return tokens + self.token_type.weight[kind]

    def _fuse(self, sequence: torch.Tensor, valid: torch.Tensor, branch: int,
              motion_slice: slice) -> torch.Tensor:
        sequence = sequence + self.branch.weight[branch]
        out = self.fusion(sequence, src_key_padding_mask=~valid)                # (B, L, D)
        return self.motion_out(self.out_norm(out[:, motion_slice]))            # (B, N, F)

    # ------------------------------------------------------------------ branches
    def forward_canonical(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                          mask: torch.Tensor) -> torch.Tensor:
        """G_A(x_t, c_l, t) -> x0 (B, N, F)."""
        b, n, _ = x_t.shape
        t_token = self.tokens.timestep(t)                                      # (B, D)
        text = self._typed(self.tokens(text_emb, t_token), self.TYPE_TEXT)[:, None]  # (B, 1, D)
        motion = self.motion_in_a(x_t) + self._frames(n, x_t.device)            # (B, N, D)
        motion = self._typed(motion, self.TYPE_MOTION)
        sequence = torch.cat([text, motion], dim=1)                            # (B, 1+N, D)
        valid = torch.cat([mask.new_ones(b, 1), mask], dim=1)                  # (B, 1+N)
        return self._fuse(sequence, valid, 0, slice(1, None))

    def forward_reference(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                          mask: torch.Tensor, script_emb: torch.Tensor,
                          script_mask: torch.Tensor, ref: torch.Tensor,
                          ref_mask: torch.Tensor) -> torch.Tensor:
        """G_B(x_t, c_l, c_s, m, t) -> x0 (B, N, F)."""
        b, n, _ = x_t.shape
        s, r = script_emb.shape[1], ref.shape[1]
        if s > self.config.max_scripts:
            raise ValueError(f"{s} scripts exceed the model's {self.config.max_scripts}")
        t_token = self.tokens.timestep(t)                                      # (B, D)
        # E_s over [z_tk^s ; F_s(m)]: decomposed-text and reference-action features.
        scripts = self.tokens(script_emb, t_token) + self.script_index.weight[:s]  # (B, S, D)
        scripts = self._typed(scripts, self.TYPE_SCRIPT)
        reference = self._typed(self.reference_in(ref) + self._frames(r, ref.device),
                                self.TYPE_REFERENCE)                           # (B, R, D)
        # A sample whose references were dropped keeps one (zero) valid token, so the
        # attention below never sees an all-masked row.
        ref_valid = ref_mask.clone()
        ref_valid[:, 0] |= ~ref_mask.any(dim=1)
        script_valid = script_mask.clone()
        script_valid[:, 0] |= ~script_mask.any(dim=1)
        encoded = self.encode_scripts(torch.cat([scripts, reference], dim=1),
                                      src_key_padding_mask=~torch.cat([script_valid, ref_valid], 1))
        scripts, reference = encoded[:, :s], encoded[:, s:]                    # (B,S,D) (B,R,D)
        # E_l over [z_tk^l ; F_l^2(x_t)]: canonical-text and diffused-motion features.
        text = self._typed(self.tokens(text_emb, t_token), self.TYPE_TEXT)[:, None]  # (B, 1, D)
        motion = self._typed(self.motion_in_b(x_t) + self._frames(n, x_t.device),
                             self.TYPE_MOTION)                                 # (B, N, D)
        text_valid = mask.new_ones(b, 1)
        encoded = self.encode_canonical(torch.cat([text, motion], dim=1),
                                        src_key_padding_mask=~torch.cat([text_valid, mask], 1))
        text, motion = encoded[:, :1], encoded[:, 1:]                          # (B,1,D) (B,N,D)
        # Cross-attention: diffused motion (query) to reference action (key/value).
        attended, _ = self.cross(self.cross_norm(motion), reference, reference,
                                 key_padding_mask=~ref_valid, need_weights=False)
        motion = motion + attended                                             # (B, N, D)
        frames = self._frames(max(n, r), x_t.device)
        sequence = torch.cat([scripts, reference + frames[:r], text, motion + frames[:n]], 1)
        valid = torch.cat([script_valid, ref_valid, text_valid, mask], dim=1)  # (B, S+R+1+N)
        start = s + r + 1
        return self._fuse(sequence, valid, 1, slice(start, start + n))

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                mask: torch.Tensor, use_reference: torch.Tensor, script_emb: torch.Tensor,
                script_mask: torch.Tensor, ref: torch.Tensor, ref_mask: torch.Tensor) -> torch.Tensor:
        """The training mixture: sample i goes through B where ``use_reference[i]``, else A."""
        out = torch.zeros_like(x_t)
        a, b = (~use_reference).nonzero()[:, 0], use_reference.nonzero()[:, 0]
        if len(a):
            out = out.index_put((a,), self.forward_canonical(x_t[a], t[a], text_emb[a], mask[a]))
        if len(b):
            out = out.index_put((b,), self.forward_reference(
                x_t[b], t[b], text_emb[b], mask[b], script_emb[b], script_mask[b], ref[b],
                ref_mask[b]))
        return out

    # ------------------------------------------------------------------ checkpoints
    def save(self, folder: str | Path, extra: dict | None = None) -> None:
        from safetensors.torch import save_file
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(state, str(folder / "model.safetensors"), metadata={"format": "amd"})
        config = {"format_version": FORMAT_VERSION, "model": self.config.to_dict()}
        config.update(extra or {})
        (folder / "config.json").write_text(json.dumps(config, indent=2))

    @classmethod
    def load(cls, folder: str | Path, device: str = "cpu") -> tuple["AMDNetwork", dict]:
        """Strict load of ``config.json`` + ``model.safetensors``; clear errors otherwise."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file
        folder = Path(folder)
        config_path, weights = folder / "config.json", folder / "model.safetensors"
        for path in (config_path, weights):
            if not path.is_file():
                raise FileNotFoundError(f"checkpoint file missing: {path}")
        try:
            config = json.loads(config_path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{config_path} is not valid JSON ({error.msg})") from None
        if config.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{config_path}: checkpoint format {config.get('format_version')!r}, "
                             f"this code reads format {FORMAT_VERSION}")
        model = cls(AMDConfig.from_dict(config["model"]))
        try:
            state = load_file(str(weights), device=device)
        except (SafetensorError, OSError) as error:
            raise ValueError(f"{weights} is corrupt ({error})") from None
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as error:
            raise ValueError(f"{weights} does not match its config: {error}") from None
        return model.to(device).eval(), config
