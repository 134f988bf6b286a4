"""An MDM-style transformer encoder that predicts the clean motion x0 (Tevet et al. 2023; paper Sec. 3.1).

    x_t (B, N, 263) --Linear--> (B, N, d)
    t --sinusoid--> MLP --+--> one condition token (B, 1, d)      text (B, d_text) --Linear--> +
    [cond token; frames] + positional encoding --> L encoder layers (padding masked) --> Linear --> x0_hat

Condition dropout: a random ``cond_drop_prob`` of the samples train with the null condition (zeros), so the
same network is the unconditional model that classifier-free guidance needs (Eq. 2).
``MDMConfig()`` (d = 128, 4 layers, 0.94 M parameters) is small on purpose: refinement differentiates the sampler.
Options where it departs from MDM, off in ``MDMConfig()`` and on in the shipped ``mdm_t2m``:
``frame_condition`` (the condition token also added to every frame, as U-Nets add their timestep),
``text_norm`` (a LayerNorm on the projected text, the weakest part of the token otherwise) and
``output_filter`` (:class:`OutputFilter`: a timestep-gated temporal filter on x0_hat, so that noise copied
into the estimate at high noise does not become shaking joints). Why each, and why x0 rather than v:
docs/experiments.md, "The text-to-motion model".
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from ..representation import FEATURE_DIM


class no_fastpath:
    """Runs the block with PyTorch's fused inference path of nn.TransformerEncoderLayer and
    nn.MultiheadAttention switched off (restored afterwards). Under ``torch.no_grad`` with a padding mask
    that path runs a masked softmax slower than the regular layers, which call scaled_dot_product_attention
    (same numbers; the timings are in docs/experiments.md, "Speed on this machine")."""

    def __enter__(self):
        self.before = torch.backends.mha.get_fastpath_enabled()
        torch.backends.mha.set_fastpath_enabled(False)

    def __exit__(self, *exc):
        torch.backends.mha.set_fastpath_enabled(self.before)


@dataclass
class MDMConfig:
    d_model: int = 128
    num_layers: int = 4
    num_heads: int = 4
    ff_size: int = 512
    dropout: float = 0.1
    text_dim: int = 384
    cond_drop_prob: float = 0.1
    max_frames: int = 196
    feature_dim: int = FEATURE_DIM
    frame_condition: bool = False    # also add the condition token to every frame token (see the module docstring)
    text_norm: bool = False          # LayerNorm after the text projection (see the module docstring)
    output_filter: int = 0           # taps of the noise-gated temporal filter on x0_hat (0: none; see OutputFilter)

    def to_dict(self):
        return asdict(self)


def sinusoidal_table(length: int, dim: int) -> torch.Tensor:
    """Transformer positional encodings ``(length, dim)`` (Vaswani et al. 2017)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class OutputFilter(nn.Module):
    """x0_hat + g(t) * (k * x0_hat): a per-channel temporal filter whose strength depends on the noise level
    (docs/experiments.md, "The text-to-motion model", says why the shipped model needs it).

    ``k`` is a depthwise convolution over frames, initialised to a binomial low-pass minus the identity
    (so g = 1 is a plain smoothing, g = 0 the unfiltered estimate), and ``g(t) (B, 263)`` comes from an MLP
    of the timestep's sinusoid whose last layer starts at zero: a model with the filter starts as the
    model without it. Both are trained. Frames past a motion's length are replaced by its last real frame
    before the convolution, so padding never leaks into the motion.
    """

    def __init__(self, channels: int, d_model: int, taps: int):
        super().__init__()
        if taps < 3 or taps % 2 == 0:
            raise ValueError(f"output_filter: expected an odd number of taps >= 3 (or 0 for none), got {taps}")
        binomial = torch.tensor([math.comb(taps - 1, i) for i in range(taps)], dtype=torch.float32)
        kernel = binomial / binomial.sum()
        kernel[taps // 2] -= 1.0
        self.kernel = nn.Parameter(kernel.repeat(channels, 1))          # (C, taps)
        self.gate = nn.Sequential(nn.Linear(d_model, d_model), nn.SiLU(), nn.Linear(d_model, channels))
        nn.init.zeros_(self.gate[-1].weight)
        nn.init.zeros_(self.gate[-1].bias)

    def forward(self, x: torch.Tensor, t_sinusoid: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        b, n, c = x.shape
        if mask is not None:
            last = (mask.long().sum(1) - 1).clamp_min(0)                  # (B,)
            index = torch.minimum(torch.arange(n, device=x.device)[None], last[:, None])
            x_in = x.gather(1, index[..., None].expand(-1, -1, c))
        else:
            x_in = x
        r = self.kernel.shape[1] // 2
        y = nn.functional.pad(x_in.transpose(1, 2), (r, r), mode="replicate")
        y = nn.functional.conv1d(y, self.kernel[:, None], groups=c).transpose(1, 2)
        return x + self.gate(t_sinusoid)[:, None] * y


class MDM(nn.Module):
    def __init__(self, config: MDMConfig = MDMConfig(), num_train_timesteps: int = 1000):
        super().__init__()
        c = self.config = config
        self.input_proj = nn.Linear(c.feature_dim, c.d_model)
        self.register_buffer("pos_table", sinusoidal_table(c.max_frames + 1, c.d_model), persistent=False)
        self.register_buffer("time_table", sinusoidal_table(num_train_timesteps, c.d_model), persistent=False)
        self.time_mlp = nn.Sequential(nn.Linear(c.d_model, c.d_model), nn.SiLU(), nn.Linear(c.d_model, c.d_model))
        self.text_proj = nn.Linear(c.text_dim, c.d_model)
        if c.text_norm:  # an nn.Sequential only when asked, so older checkpoints keep their key names
            self.text_proj = nn.Sequential(self.text_proj, nn.LayerNorm(c.d_model))
        self.dropout = nn.Dropout(c.dropout)
        # a list (not nn.TransformerEncoder) so that the spatial branch can act between layers
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(c.d_model, c.num_heads, c.ff_size, c.dropout, activation="gelu", batch_first=True)
            for _ in range(c.num_layers))
        self.output_proj = nn.Linear(c.d_model, c.feature_dim)
        if c.output_filter:
            self.output_filter = OutputFilter(c.feature_dim, c.d_model, c.output_filter)

    def text_keep(self, text: torch.Tensor, uncond=False, generator: torch.Generator | None = None,
                  training: bool | None = None) -> torch.Tensor:
        """``(B,)`` bool: True where the text condition is used, False for the null condition.

        ``uncond`` (bool or ``(B,)``) asks for the null condition; while training, a further random
        ``cond_drop_prob`` of the samples is dropped (``training`` overrides ``self.training``).
        """
        b = text.shape[0]
        keep = torch.ones(b, dtype=torch.bool, device=text.device)
        if isinstance(uncond, torch.Tensor):
            keep = ~uncond.bool()
        elif uncond:
            keep = torch.zeros_like(keep)
        if (self.training if training is None else training) and self.config.cond_drop_prob > 0:
            keep = keep & ~(torch.rand(b, generator=generator, device=text.device) < self.config.cond_drop_prob)
        return keep

    def embed_condition(self, t: torch.Tensor, text: torch.Tensor, uncond=False,
                        generator: torch.Generator | None = None) -> torch.Tensor:
        """The condition token ``(B, 1, d)``: timestep embedding + projected text (zeros where dropped)."""
        b = t.shape[0]
        if text.shape != (b, self.config.text_dim):
            raise ValueError(f"text: expected shape ({b}, {self.config.text_dim}) (batch, text_dim), got {tuple(text.shape)}")
        keep = self.text_keep(text, uncond, generator)[:, None].to(text.dtype)
        emb = self.time_mlp(self.time_table[t]) + self.text_proj(text * keep)
        return emb[:, None]

    def embed_motion(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        frames = self.input_proj(x)
        if self.config.frame_condition:
            frames = frames + cond
        h = torch.cat([cond, frames], dim=1)
        return self.dropout(h + self.pos_table[: h.shape[1]])

    @staticmethod
    def key_padding(mask: torch.Tensor | None, b: int, n: int, device) -> torch.Tensor | None:
        if mask is None:
            return None
        pad = torch.zeros(b, n + 1, dtype=torch.bool, device=device)
        pad[:, 1:] = ~mask.bool()
        return pad

    def forward(self, x: torch.Tensor, t: torch.Tensor, text: torch.Tensor, mask: torch.Tensor | None = None,
                uncond=False, generator: torch.Generator | None = None) -> torch.Tensor:
        """x0_hat ``(B, N, 263)`` from x_t ``(B, N, 263)``, timesteps ``(B,)``, text ``(B, text_dim)`` and
        ``mask (B, N)`` (True on real frames). ``uncond`` (bool or ``(B,)``) selects the null condition."""
        b, n, d = x.shape
        if d != self.config.feature_dim or n > self.config.max_frames:
            raise ValueError(f"x: expected shape (B, N <= {self.config.max_frames}, {self.config.feature_dim}), got {tuple(x.shape)}")
        h = self.embed_motion(x, self.embed_condition(t, text, uncond, generator))
        pad = self.key_padding(mask, b, n, x.device)
        with no_fastpath():
            for layer in self.layers:
                h = layer(h, src_key_padding_mask=pad)
        return self.decode(h, t, mask)

    def decode(self, h: torch.Tensor, t: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """The last layer's tokens ``(B, N + 1, d)`` -> x0_hat ``(B, N, 263)`` (the spatial model shares it)."""
        x0 = self.output_proj(h[:, 1:])
        if self.config.output_filter:
            x0 = self.output_filter(x0, self.time_table[t], mask)
        return x0

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def flops_per_forward(self, n_frames: int | None = None) -> int:
        """Approximate FLOPs of one forward pass of one clip (multiply-adds count 2)."""
        c = self.config
        n = (n_frames or c.max_frames) + 1
        per_layer = 2 * n * (4 * c.d_model ** 2 + 2 * c.d_model * c.ff_size) + 4 * n * n * c.d_model
        io = 2 * (n - 1) * 2 * c.feature_dim * c.d_model
        filt = 2 * (n - 1) * c.feature_dim * (c.output_filter + 1) if c.output_filter else 0
        return int(c.num_layers * per_layer + io + filt)
