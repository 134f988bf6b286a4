"""An MDM-style transformer encoder that predicts the clean motion x0 (Tevet et al. 2023; paper Sec. 3.1).

    x_t (B, N, 263) --Linear--> (B, N, d)
    t --sinusoid--> MLP --+--> one condition token (B, 1, d)      text (B, d_text) --Linear--> +
    [cond token; frames] + positional encoding --> L encoder layers (padding masked) --> Linear --> x0_hat

Condition dropout: during training the text embedding of a random ``cond_drop_prob`` of the samples is
replaced by the null condition (zeros), so the same network is also the unconditional model that
classifier-free guidance needs.

Sizing (the default ``MDMConfig``, measured on a 2-core CPU in ``benchmarks/bench_mdm.py``): d = 128,
4 layers, 4 heads, feed-forward 512: 0.94 M parameters, about 0.42 GFLOP per forward pass of a 196-frame
clip (2 x parameters x tokens for the linear layers plus 4 N^2 d per layer for attention), so about 1.3
GFLOP per training sample. MDM itself uses d = 512 and 8 layers (17.9 M parameters, about 20x the cost);
every later stage multiplies this cost (the spatial branch doubles it, refinement back-propagates through
10 DDIM steps 400 times), so the small size is deliberate. Training crops each batch to its longest clip
(see ``train``), which removes most of the padding cost.

``frame_condition``: MDM's encoder reads the condition only through its one extra token, so every frame
has to fetch the text through attention. In this small model that is learnt slowly (the first shipped
``mdm_t2m``, 4,000 steps, turned most jumps and kicks into standing). With ``frame_condition`` the same
token is also added to every frame's input, as diffusion U-Nets add their timestep embedding to every
feature map; the cost is one addition. Measured (``benchmarks/bench_t2m_quality.py``, 160 held-out
captions, DDIM-50, CFG 2.5): 0.525 of the probes passed after 1,000 steps and 0.656 after 2,000, against
0.506 for the first shipped (token-only) model after 4,000; jumps still fail and locomotion skates more
(0.33 against 0.15).

``text_norm``: the sentence embeddings have norm 1, so the projected text is the weakest part of the
condition token. In the first shipped ``mdm_t2m`` (4,000 steps) it has norm 2.2-3.0, against 6-10 for
the timestep embedding and 8 for a positional encoding, and captions of different actions are only 1.1-3.5
apart ("jumps" - "kicks": 1.1). A LayerNorm after the projection gives it norm sqrt(d) from the first step.
Measured as above: frame_condition + text_norm 0.606 of the probes after 1,000 steps and 0.675 after 2,000
(frame_condition alone 0.525 and 0.656); token only + text_norm 0.487 after 1,000. Jumps still fail, and the
samples jitter (3.96 cm per frame^2 after 2,000 steps against 0.55 in the data).

Both options are off in ``MDMConfig()`` (older checkpoints record their own config) and on in the shipped
``mdm_t2m_base`` (stage 1 of the shipped ``mdm_t2m``, see the output filter below), whose recipe (``zoo.RECIPES``) also raises the learning rate from 3e-4 to 1e-3: after 1,000
steps lr 1e-3 passed 0.706 of the probes, lr 3e-4 0.606 (0.675 after 2,000). After 4,000 steps: 0.850
(136 of 160; the real motions 1.00), jumps 10 of 11, kicks 6/8, spins 5/6, turns 5/5, walks 60/77, runs
12/15; 0.831 with the samples low-pass filtered, so the passes are not shaking. What it still does badly:
it jitters (3.85 cm per frame^2, the data 0.55) and its feet slide (locomotion foot skating 0.449, 0.331
after the low-pass filter; the real motions 0.0; the first shipped model 0.150 at 0.506 of the probes). MDM's
geometric losses (``TrainConfig.pos_weight`` etc., 0.1 each, same recipe otherwise) trade the one for the
other: jitter 1.62, skating 0.234, but 0.662 of the probes (jumps 2/11, kicks 0/8).

Where the jitter and most of the sliding start (``benchmarks/bench_noise_leak.py``): at high noise the
x0 estimate copies some of the noise. From noised test motions, the second differences of its leg
channels follow the noise's with a coefficient of 0.076 at t = 900 (the best linear estimator: 0.002,
because the data hardly changes from frame to frame), and along a DDIM-50 chain the leg flicker of the
estimate rises from 0.30 at t = 999 to 0.75 by t = 600 and ends at 0.67 (the data 0.072): the later steps
take the copied noise for motion and keep it. On 32 walks the toes then jump (root-relative second
difference 16 cm against 1.5 in the data; at "standing" frames toe speed median 0.4 m/s, 90th percentile
9 m/s) while the model's own toe-velocity channels say 0.05 m/s. The leak hardly falls with training
(0.080 after 1,000 steps, 0.072-0.076 after 4,000; the first, token-only model 0.108). Two tries that
did not help (the code was removed): the network reading sqrt(alpha_bar_t) x_t instead of x_t (nothing to
copy at t = 999, but 0.095 at t = 900 after 1,000 steps: the network scales it back up), and L_foot only
where t <= 200 (0.1, gated like Eq. 6; 4,000 steps): the late steps flicker less (0.40 at the end of the
chain), but locomotion skating stays at 0.382 (0.319 filtered) and the probes fall to 0.781 (walks 51/77).
L_vel alone (``vel_weight`` 0.1, 4,000 steps) cuts the leak to a third (0.027 at t = 900; chain end 0.36),
the jitter to 1.83 and the skating to 0.272 (0.234 filtered), but passes 0.731 of the probes (kicks 2/8,
turns 2/5): the same trade as the three geometric losses together.

The output filter (``output_filter``, on in the shipped ``mdm_t2m``): ``OutputFilter`` gives the network
what the leak above says it lacks, a cheap way to drop frame-to-frame change from its estimate at the noise
levels where that change is noise. A per-channel 5-tap temporal filter on x0_hat, whose strength g(t) is an
MLP of the timestep (zero at the start, so the filtered model starts as the unfiltered one). The shipped
model is stage 1 (``mdm_t2m_base``: the recipe above, 4,000 steps) with the filter added and everything
fine-tuned together for 1,000 steps at lr 3e-4 (``zoo.RECIPES["mdm_t2m"]``, 13 min on two threads).
Measured with ``benchmarks/bench_noise_leak.py`` and ``bench_t2m_quality.py`` (three sampling seeds: 0,
1000, 2000; the data: chain flicker 0.072, jitter 0.55, skating 0.0):

==========================================  =========  =============  ===================  ===================  ================
model                                       leak 900   chain flicker  probes passed        locomotion skating   jitter (cm/f^2)
==========================================  =========  =============  ===================  ===================  ================
stage 1 (``mdm_t2m_base``)                  0.076      0.67           0.850 0.863 0.894    0.449 0.442 0.458    3.85 3.95 3.85
filter alone on frozen stage 1, 1,500 steps -0.003     0.20           0.775 0.800 0.831    0.329 0.321 0.371    1.16 1.17 1.16
fine-tuned together (shipped ``mdm_t2m``)   -0.001     0.060          0.831 0.806 0.831    0.352 0.355 0.374    0.43 0.43 0.43
==========================================  =========  =============  ===================  ===================  ================

The leak is gone at every level (0.0009-0.006 from t = 999 to 50, under the linear estimator's bound), the
chain no longer builds flicker (0.061 at t = 999, 0.10 at t = 600, 0.060 at the end) and the jitter falls
ninefold, to below the data's. The cost is 3-6 points of the probes (kicks 5/8, 5/8, 6/8 against 6/8 each
time; spins 4, 3, 2 of 6 against 5, 3, 5), and the feet still slide (0.35-0.37): what is left of the skating
is sliding, not shaking (the low-pass filtered samples skate almost as much, 0.34-0.36). The filter learnt
alone on the frozen stage 1 (``TrainConfig.train_only = "output_filter"``) removes the leak too but keeps
more of the late-step flicker and loses more probes; its gate, opened only where t >= 200 or t >= 400 at
inference, did not win the probes back (0.781, 0.769 at seed 0), so the lost passes are made at high noise.
The filter acts on the output, not the input, because the copied noise reaches x0_hat through the residual
stream of every layer, not only through the input projection.

Why x0 and not v: predicting v (x0_hat = sqrt(abar) x_t - sqrt(1 - abar) v, Salimans & Ho 2022) was tried
for 1,000 steps and left noise in every sample (the normalised features' mean |second difference| 2.09
against 0.125 in the data; one-step error at t = 300 0.18 against 0.15 for the x0 model). Karras et al.'s
skip with a smaller data scale (0.22, 0.39) still jittered 5.0-8.2 cm per frame^2 (joint positions; the data
0.55, the shipped x0 model 2.8). A skip hands the network the 263-channel noise to cancel through its
128-channel stream, which these runs did not learn to do.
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
    that path runs a masked softmax that measured 1.6-2x slower on a 2-core CPU than the regular layers,
    which call scaled_dot_product_attention (DDIM-10 sampling of 32 motions: 4.3 s -> 2.1-2.5 s for
    ``mdm_t2m``, 9.6 s -> 5.8-6.1 s for ``spatial_cycle``; same numbers to 1e-6)."""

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
    (see the module docstring for why the shipped model needs it and what it measured).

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
