"""The AMD denoiser: canonical branch A and reference branch B, predicting x0.

Shapes follow the project's convention: motion ``x_t (B, N, F)`` normalised features,
``t (B,)``, ``text_emb (B, 384)``, ``script_emb (B, S, 384)`` with ``script_mask (B, S)``,
reference motion ``ref (B, R, F)`` with ``ref_mask (B, R)``, ``mask (B, N)``; masks are True
where valid.

Paper, Fig. 2 and Sec. 3.2, in the network's terms:
* ``F_t`` projects (text, timestep) to tokens: ``z_tk^l`` from c_l and t, ``z_tk^s`` from
  each script of c_s and t.
* Branch A (canonical, p_theta1): ``F_l^1(x_t)`` motion tokens after ``z_tk^l``, positional
  encoding, into the Fusion Block.
* Branch B (reference, p_theta2): ``E_s`` encodes [z_tk^s ; F_s(m)] into decomposed-text
  and reference-action features; ``E_l`` encodes [z_tk^l ; F_l^2(x_t)] into canonical-text
  and diffused-motion features; cross-attention from the diffused-motion features (query)
  to the reference-action features (key/value) is added to the motion features; all of it,
  with positional and token-type embeddings, goes into the Fusion Block.
* The Fusion Block is shared by both branches (the figure draws one block fed by both); a
  branch embedding tells it which branch it serves.
* Unconditional text (classifier-free guidance) is a learned null embedding.

What changed from the session-1 network (now ``benchmarks/baseline_network_v1.py``), and
why: that network learned too little per CPU-hour to leave the "predict the mean" regime
(x0 error flat in t):
* **Several frames per token** (``frames_per_token``, 4; references 8): 50 motion tokens
  and 25 reference tokens for a 200-frame window instead of 196 + 196, so a training step
  costs about a fifth. A token reads its frames through one linear map.
* **Frames are decoded from overlapping tokens** (``upsample``): every frame's latent is a
  per-channel blend of its two nearest tokens, initialised as linear interpolation between
  token centres (a partition of unity), then one linear map per frame. Decoding each token's
  frames on their own (the first try) left steps of ~5 cm/frame² at every token boundary
  with 0.2 inside the tokens: neighbouring tokens never agree exactly.
* **AdaLN-Zero conditioning** (Peebles & Xie 2023, DiT, Sec. 3.2): the timestep, caption
  and branch modulate every block (shift, scale, gate from one vector), instead of the
  network having to route them from one token by attention. DiT measured adaLN-Zero the
  best of its conditioning variants per unit of compute; blocks start as the identity.
* The ``z_tk`` tokens stay in the sequences, so the paper's token structure is unchanged.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .config import FORMAT_VERSION, AMDConfig, read_config  # noqa: F401 (re-exported)

def sinusoidal(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer sinusoids for integer or real positions (...,) -> (..., dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device) / half)
    angles = positions.float()[..., None] * freqs                             # (..., half)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """x (B, L, D) shifted and scaled per sample by (B, D) vectors."""
    return x * (1 + scale[:, None]) + shift[:, None]


def patchify(x: torch.Tensor, mask: torch.Tensor, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (B, N, F) -> tokens (B, M, frames * (F + 1)), M = ceil(N / frames).

    Each frame carries its validity as one more channel, so a token half past the end of
    a motion knows which of its frames are real; invalid frames are zeroed. A token is
    valid when any of its frames is."""
    b, n, _ = x.shape
    m = -(-n // frames)
    valid = mask[..., None].to(x.dtype)                                        # (B, N, 1)
    x = torch.cat([x * valid, valid], dim=-1)                                  # (B, N, F+1)
    x = F.pad(x, (0, 0, 0, m * frames - n))                                    # (B, M*p, F+1)
    token_valid = F.pad(mask, (0, m * frames - n)).reshape(b, m, frames).any(-1)  # (B, M)
    return x.reshape(b, m, -1), token_valid                                    # (B, M, p*(F+1))


class Block(nn.Module):
    """Pre-norm transformer block with adaLN-Zero modulation (DiT); self-attention, or
    cross-attention to ``context`` when given."""

    def __init__(self, config: AMDConfig, cross: bool = False):
        super().__init__()
        d = config.latent_dim
        self.heads, self.dropout, self.cross = config.num_heads, config.dropout, cross
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.query = nn.Linear(d, d)
        self.key_value = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(d, config.ff_dim), nn.GELU(),
                                 nn.Dropout(config.dropout), nn.Linear(config.ff_dim, d))
        self.modulation = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.modulation.weight)  # adaLN-Zero: the block starts as identity
        nn.init.zeros_(self.modulation.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor, keys_valid: torch.Tensor,
                context: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, L, D), c (B, D), keys_valid (B, K) over x (or over ``context`` (B, K, D))."""
        b, length, d = x.shape
        h = self.heads
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(F.silu(c)).chunk(6, -1)
        normed = modulate(self.norm1(x), shift1, scale1)                       # (B, L, D)
        source = normed if context is None else context
        q = self.query(normed).view(b, length, h, d // h).transpose(1, 2)      # (B, H, L, d)
        k, v = self.key_value(source).view(b, source.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        attended = F.scaled_dot_product_attention(
            q, k, v, attn_mask=keys_valid[:, None, None, :],
            dropout_p=self.dropout if self.training else 0.0)                 # (B, H, L, d)
        attended = attended.transpose(1, 2).reshape(b, length, d)              # (B, L, D)
        x = x + gate1[:, None] * self.out(attended)
        return x + gate2[:, None] * self.mlp(modulate(self.norm2(x), shift2, scale2))


class Stack(nn.Module):
    def __init__(self, config: AMDConfig, layers: int):
        super().__init__()
        self.blocks = nn.ModuleList(Block(config) for _ in range(layers))

    def forward(self, x: torch.Tensor, c: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        for block in self.blocks:
            x = block(x, c, valid)
        return x


class TokenUpsampling(nn.Module):
    """Tokens (B, M, D) -> frame latents (B, M * p, D): a depthwise transposed convolution
    (kernel 2p, stride p) whose kernels start as the hat function of linear interpolation
    between token centres. The edge tokens are repeated once so the first and last frames
    are not faded out."""

    def __init__(self, channels: int, frames: int):
        super().__init__()
        if frames % 2:
            raise ValueError(f"frames_per_token must be even, got {frames}")
        self.frames = frames
        self.conv = nn.ConvTranspose1d(channels, channels, 2 * frames, stride=frames,
                                       padding=frames // 2, groups=channels, bias=False)
        offsets = torch.arange(2 * frames, dtype=torch.float32) - (frames - 0.5)
        hat = 1 - offsets.abs() / frames                                       # (2p,)
        with torch.no_grad():
            self.conv.weight.copy_(hat.expand(channels, 1, 2 * frames))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        padded = torch.cat([tokens[:, :1], tokens, tokens[:, -1:]], dim=1)     # (B, M+2, D)
        frames = self.conv(padded.transpose(1, 2)).transpose(1, 2)             # (B, (M+2)p, D)
        return frames[:, self.frames:-self.frames]                             # (B, M*p, D)


class TokenProjection(nn.Module):
    """F_t: (text embedding, timestep) -> token; also the per-sample conditioning vector."""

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
        d, p, pr = config.latent_dim, config.frames_per_token, config.reference_frames_per_token
        width = config.feature_dim + 1                                 # features + validity
        self.tokens = TokenProjection(config)                          # F_t
        self.null_text = nn.Parameter(torch.zeros(config.text_dim))     # c_l = ∅
        self.motion_in_a = nn.Linear(p * width, d)                      # F_l^1
        self.motion_in_b = nn.Linear(p * width, d)                      # F_l^2
        self.reference_in = nn.Linear(pr * width, d)                    # F_s
        self.encode_scripts = Stack(config, config.encoder_layers)      # E_s
        self.encode_canonical = Stack(config, config.encoder_layers)    # E_l
        self.cross = Block(config, cross=True)
        self.token_type = nn.Embedding(4, d)
        self.branch = nn.Embedding(2, d)
        self.script_index = nn.Embedding(config.max_scripts, d)
        self.fusion = Stack(config, config.fusion_layers)               # the Fusion Block
        self.out_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.upsample = TokenUpsampling(d, p)
        self.out_modulation = nn.Linear(d, 2 * d)
        self.motion_out = nn.Linear(d, config.feature_dim)
        for layer in (self.out_modulation, self.motion_out):            # DiT's zero final layer
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    # ------------------------------------------------------------------ helpers
    def text_or_null(self, text_emb: torch.Tensor, drop: torch.Tensor | None) -> torch.Tensor:
        """Replace the caption embedding by ∅ where ``drop`` (B,) is True."""
        if drop is None:
            return text_emb
        return torch.where(drop[:, None], self.null_text.expand_as(text_emb), text_emb)

    def _positions(self, tokens: int, frames_per_token: int, device) -> torch.Tensor:
        """Sinusoids at each token's centre on the motion tokens' time axis, so reference
        tokens (more frames each) line up with the motion frames they were laid out for."""
        centre = (torch.arange(tokens, device=device) + 0.5) * frames_per_token
        return sinusoidal(centre / self.config.frames_per_token, self.config.latent_dim)  # (M, D)

    def _motion_tokens(self, stem: nn.Linear, x_t: torch.Tensor, mask: torch.Tensor):
        p = self.config.frames_per_token
        tokens, valid = patchify(x_t, mask, p)                                 # (B, M, p*(F+1))
        tokens = stem(tokens) + self._positions(tokens.shape[1], p, x_t.device)  # (B, M, D)
        return tokens + self.token_type.weight[self.TYPE_MOTION], valid

    def _caption(self, t_token: torch.Tensor, text_emb: torch.Tensor, branch: int):
        """z_tk^l (B, D), and the adaLN conditioning vector c (B, D): z_tk^l + branch."""
        caption = self.tokens(text_emb, t_token)                               # (B, D)
        return caption, caption + self.branch.weight[branch]

    def _decode(self, motion: torch.Tensor, c: torch.Tensor, frames: int,
                valid: torch.Tensor) -> torch.Tensor:
        """Motion tokens (B, M, D), valid (B, M) a prefix -> x0 (B, frames, F).

        Tokens past a motion's end are replaced by its last valid token before the
        overlapping decode, so a motion's last frames do not blend with padding: it decodes
        the same alone or padded in a batch."""
        shift, scale = self.out_modulation(F.silu(c)).chunk(2, -1)
        last = (valid.sum(1, keepdim=True) - 1).clamp(min=0)                   # (B, 1)
        index = torch.minimum(torch.arange(motion.shape[1], device=motion.device)[None], last)
        motion = motion.gather(1, index[..., None].expand_as(motion))          # (B, M, D)
        latents = self.upsample(self.out_norm(motion))[:, :frames]             # (B, N, D)
        return self.motion_out(modulate(latents, shift, scale))                # (B, N, F)

    # ------------------------------------------------------------------ branches
    def forward_canonical(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                          mask: torch.Tensor) -> torch.Tensor:
        """G_A(x_t, c_l, t) -> x0 (B, N, F)."""
        b, n, _ = x_t.shape
        t_token = self.tokens.timestep(t)                                      # (B, D)
        caption, c = self._caption(t_token, text_emb, 0)                       # (B, D) each
        text = (caption + self.token_type.weight[self.TYPE_TEXT])[:, None]     # (B, 1, D)
        motion, motion_valid = self._motion_tokens(self.motion_in_a, x_t, mask)  # (B, M, D)
        sequence = torch.cat([text, motion], dim=1)                            # (B, 1+M, D)
        valid = torch.cat([motion_valid.new_ones(b, 1), motion_valid], dim=1)  # (B, 1+M)
        out = self.fusion(sequence, c, valid)
        return self._decode(out[:, 1:], c, n, motion_valid)

    def forward_reference(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                          mask: torch.Tensor, script_emb: torch.Tensor,
                          script_mask: torch.Tensor, ref: torch.Tensor,
                          ref_mask: torch.Tensor) -> torch.Tensor:
        """G_B(x_t, c_l, c_s, m, t) -> x0 (B, N, F)."""
        b, n, _ = x_t.shape
        s = script_emb.shape[1]
        if s > self.config.max_scripts:
            raise ValueError(f"{s} scripts exceed the model's {self.config.max_scripts}")
        t_token = self.tokens.timestep(t)                                      # (B, D)
        caption, c = self._caption(t_token, text_emb, 1)                       # (B, D) each
        # E_s over [z_tk^s ; F_s(m)]: decomposed-text and reference-action features.
        scripts = (self.tokens(script_emb, t_token) + self.script_index.weight[:s]
                   + self.token_type.weight[self.TYPE_SCRIPT])                 # (B, S, D)
        pr = self.config.reference_frames_per_token
        reference, ref_valid = patchify(ref, ref_mask, pr)                     # (B, R', pr*(F+1))
        positions = self._positions(reference.shape[1], pr, ref.device)        # (R', D)
        reference = (self.reference_in(reference) + positions
                     + self.token_type.weight[self.TYPE_REFERENCE])            # (B, R', D)
        # A sample whose references (or scripts) were dropped keeps one (zero) valid token,
        # so no attention row is all masked.
        ref_valid = ref_valid.clone()
        ref_valid[:, 0] |= ~ref_valid.any(dim=1)
        script_valid = script_mask.clone()
        script_valid[:, 0] |= ~script_mask.any(dim=1)
        encoded = self.encode_scripts(torch.cat([scripts, reference], dim=1), c,
                                      torch.cat([script_valid, ref_valid], dim=1))
        scripts, reference = encoded[:, :s], encoded[:, s:]                    # (B,S,D) (B,R',D)
        # E_l over [z_tk^l ; F_l^2(x_t)]: canonical-text and diffused-motion features.
        text = (caption + self.token_type.weight[self.TYPE_TEXT])[:, None]     # (B, 1, D)
        motion, motion_valid = self._motion_tokens(self.motion_in_b, x_t, mask)  # (B, M, D)
        text_valid = motion_valid.new_ones(b, 1)
        encoded = self.encode_canonical(torch.cat([text, motion], dim=1), c,
                                        torch.cat([text_valid, motion_valid], dim=1))
        text, motion = encoded[:, :1], encoded[:, 1:]                          # (B,1,D) (B,M,D)
        # Cross-attention: diffused motion (query) to reference action (key/value), added.
        motion = self.cross(motion, c, ref_valid, context=reference)           # (B, M, D)
        m = motion.shape[1]
        sequence = torch.cat([scripts, reference + positions, text,
                              motion + self._positions(m, self.config.frames_per_token,
                                                       x_t.device)], dim=1)
        valid = torch.cat([script_valid, ref_valid, text_valid, motion_valid], dim=1)
        out = self.fusion(sequence, c, valid)                                  # (B, S+R'+1+M, D)
        return self._decode(out[:, -m:], c, n, motion_valid)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, text_emb: torch.Tensor,
                mask: torch.Tensor, use_reference: torch.Tensor, script_emb: torch.Tensor,
                script_mask: torch.Tensor, ref: torch.Tensor, ref_mask: torch.Tensor) -> torch.Tensor:
        """The training mixture: sample i goes through B where ``use_reference[i]``, else A."""
        a, b = (~use_reference).nonzero()[:, 0], use_reference.nonzero()[:, 0]
        parts = []
        if len(a):
            parts.append((a, self.forward_canonical(x_t[a], t[a], text_emb[a], mask[a])))
        if len(b):
            parts.append((b, self.forward_reference(
                x_t[b], t[b], text_emb[b], mask[b], script_emb[b], script_mask[b], ref[b],
                ref_mask[b])))
        # Under autocast the branches answer in bfloat16: the output takes their dtype.
        out = x_t.new_zeros(x_t.shape, dtype=parts[0][1].dtype)                # (B, N, F)
        for index, values in parts:
            out = out.index_put((index,), values)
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
        """Strict load of ``config.json`` + ``model.safetensors``; clear errors otherwise.
        Weights stored in float16 (the shipped model) are upcast to float32."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file
        folder = Path(folder)
        weights = folder / "model.safetensors"
        config = read_config(folder)
        if not weights.is_file():
            raise FileNotFoundError(f"checkpoint file missing: {weights}")
        model = cls(AMDConfig.from_dict(config["model"]))
        try:
            state = load_file(str(weights), device=device)
        except (SafetensorError, OSError) as error:
            raise ValueError(f"{weights} is corrupt ({error})") from None
        state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as error:
            raise ValueError(f"{weights} does not match its config: {error}") from None
        return model.to(device).eval(), config
