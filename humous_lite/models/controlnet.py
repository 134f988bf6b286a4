"""The spatial branch P and its injection into a frozen MDM (paper Sec. 3.2), ControlNet-style.

    hint (B, N, 22, 3) m --HintNormalizer--> (B, N, 66) ++ mask (B, N, 22) --Linear-GELU-Linear--+ (hinted frames)
    x_t --input_proj (copied)--+--> frame tokens;  t, text --time_mlp, text_proj (copied)--> condition token
    [condition token; frame tokens] + positions --> L encoder layers (copied from the MDM) --> b_1 .. b_L
    main MDM:  h = embed(x_t, t, c_t);  for i in 1..L:  h = layer_i(h);  h = h + inject_i(h, b_i)

Injections: ``"cross_attention"`` (the paper's: main tokens attend to b_i; keys are the condition token and
the hinted frames; pre-norm, residual, zero-initialised output) or ``"additive"`` (OmniControl's zero linear).
Zero initialisation makes the combined model equal the pretrained MDM before training.
Where the paper is silent: P also reads x_t and t (as ControlNet's copy and OmniControl's branch do);
"after every self-attention layer" is after each whole transformer layer; only the injection outputs
start at zero (the hint projection is random, so both get a gradient); the unconditional pass of
classifier-free guidance drops the text in the MDM and P but keeps the hint, as OmniControl does.
What was tried, and what the branch alone achieves: docs/experiments.md, "The spatial branch used alone".
"""
from __future__ import annotations

import copy

import torch
from torch import nn

from ..data.hints import Hint, HintNormalizer
from ..skeleton import NUM_JOINTS
from .mdm import MDM, no_fastpath

INJECTIONS = ("cross_attention", "additive")


class SpatialBranch(nn.Module):
    """P: a trainable copy of the MDM encoder that reads the hint, x_t, t and the text."""

    def __init__(self, base: MDM, hint_mean, hint_std):
        super().__init__()
        c = base.config
        self.normalizer = HintNormalizer(hint_mean, hint_std)
        self.hint_proj = nn.Sequential(nn.Linear(NUM_JOINTS * 3 + NUM_JOINTS, c.d_model), nn.GELU(),
                                       nn.Linear(c.d_model, c.d_model))
        self.input_proj = copy.deepcopy(base.input_proj)
        self.time_mlp = copy.deepcopy(base.time_mlp)
        self.text_proj = copy.deepcopy(base.text_proj)
        self.layers = copy.deepcopy(base.layers)
        self.dropout = nn.Dropout(c.dropout)
        self.frame_condition = c.frame_condition
        self.register_buffer("pos_table", base.pos_table.clone(), persistent=False)
        self.register_buffer("time_table", base.time_table.clone(), persistent=False)
        for p in self.parameters():  # the copy is trainable even when the source MDM is frozen
            p.requires_grad_(True)

    def forward(self, x: torch.Tensor, t: torch.Tensor, hint: Hint, text: torch.Tensor,
                pad: torch.Tensor | None) -> list[torch.Tensor]:
        """Per layer ``(B, N + 1, d)``; token 0 is the condition token. ``text`` is already dropped where unconditional."""
        frame_on = hint.frame_mask[..., None].to(x.dtype)
        feats = torch.cat([self.normalizer(hint), hint.mask.to(x.dtype)], -1)
        tokens = self.input_proj(x) + self.hint_proj(feats) * frame_on  # frames without control get no hint feature
        cond = self.time_mlp(self.time_table[t]) + self.text_proj(text)
        if self.frame_condition:  # as the MDM it copies
            tokens = tokens + cond[:, None]
        h = torch.cat([cond[:, None], tokens], 1)
        h = self.dropout(h + self.pos_table[: h.shape[1]])
        outs = []
        for layer in self.layers:
            h = layer(h, src_key_padding_mask=pad)
            outs.append(h)
        return outs


class CrossAttentionInjection(nn.Module):
    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        nn.init.zeros_(self.attn.out_proj.weight)
        nn.init.zeros_(self.attn.out_proj.bias)

    def forward(self, h, b, keys):
        """``keys = (index (B, K), off (B, K))``: the K key tokens of each sample and which are padding."""
        index, off = keys
        if index.shape[1] < b.shape[1]:
            b = b.gather(1, index[..., None].expand(-1, -1, b.shape[-1]))
        out, _ = self.attn(self.norm(h), b, b, key_padding_mask=off, need_weights=False)
        return h + out


class AdditiveInjection(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.linear = nn.Linear(d, d)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, h, b, keys):
        return h + self.linear(b)


class SpatialMDM(nn.Module):
    """D(x_t, t, c_t, c_s): a frozen MDM plus the spatial branch. Predicts x0 ``(B, N, 263)`` like the MDM."""

    def __init__(self, base: MDM, hint_mean, hint_std, injection: str = "cross_attention", train_base: bool = False):
        super().__init__()
        if injection not in INJECTIONS:
            raise ValueError(f"injection: expected one of {INJECTIONS}, got {injection!r}")
        self.base, self.injection, self.train_base = base, injection, train_base
        self.config = base.config
        c = base.config
        self.branch = SpatialBranch(base, hint_mean, hint_std)
        if injection == "cross_attention":
            self.inject = nn.ModuleList(CrossAttentionInjection(c.d_model, c.num_heads, c.dropout) for _ in base.layers)
        else:
            self.inject = nn.ModuleList(AdditiveInjection(c.d_model) for _ in base.layers)
        for p in base.parameters():
            p.requires_grad_(train_base)

    def train(self, mode: bool = True):
        super().train(mode)
        if not self.train_base:
            self.base.eval()  # the locked copy is a fixed function: no dropout
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def new_parameters(self) -> list[nn.Parameter]:
        """The layers with no pretrained counterpart: the injections and the hint projection."""
        return list(self.inject.parameters()) + list(self.branch.hint_proj.parameters())

    def branch_outputs(self, x, t, hint: Hint, text: torch.Tensor, mask: torch.Tensor | None = None, uncond=False,
                       generator: torch.Generator | None = None):
        """P's per-layer outputs, the gathered cross-attention keys and the text-dropout decision for a batch."""
        b, n = x.shape[:2]
        # the MDM's own rule; the frozen base is in eval mode, so the training flag comes from here
        keep = self.base.text_keep(text, uncond, generator, training=self.training)
        pad = MDM.key_padding(mask, b, n, text.device)
        outs = self.branch(x, t, hint, text * keep[:, None].to(text.dtype), pad)
        key_off = torch.zeros(b, n + 1, dtype=torch.bool, device=text.device)
        key_off[:, 1:] = ~hint.frame_mask
        if pad is not None:
            key_off |= pad
        return {"outs": outs, "keys": self.key_tokens(key_off), "keep": keep}

    @staticmethod
    def key_tokens(key_off: torch.Tensor):
        """The cross-attention keys, gathered: ``(index (B, K), off (B, K))`` with K the most valid keys of
        any sample (the condition token and the hinted frames). A masked key adds exactly nothing to the
        softmax, so attending to the K gathered tokens equals attending to all N + 1 with the mask, at
        K / (N + 1) of the cost: 6 instead of 197 keys for 5 keyframes of a 196-frame motion."""
        valid = ~key_off
        k = int(valid.sum(1).max())
        if k == key_off.shape[1]:
            return torch.arange(k, device=key_off.device).expand(key_off.shape[0], k), key_off
        # stable sort: the valid tokens first, in their order
        index = torch.argsort((~valid).to(torch.int8), dim=1, stable=True)[:, :k]
        return index, key_off.gather(1, index)

    def forward(self, x, t, text, mask=None, hint: Hint | None = None, uncond=False,
                generator: torch.Generator | None = None):
        """x0_hat ``(B, N, 263)`` from x_t, timesteps ``(B,)``, text ``(B, text_dim)``, ``mask (B, N)`` and the hint."""
        b, n, d = x.shape
        if d != self.config.feature_dim or n > self.config.max_frames:
            raise ValueError(f"x: expected shape (B, N <= {self.config.max_frames}, {self.config.feature_dim}), got {tuple(x.shape)}")
        if hint is None:
            raise ValueError("hint: a SpatialMDM needs a hint (positions, mask); pass an all-False mask for none")
        if hint.positions.shape[:2] != (b, n):
            raise ValueError(f"hint.positions: expected (B={b}, N={n}, 22, 3) like x, got {tuple(hint.positions.shape)}")
        with no_fastpath():
            branch = self.branch_outputs(x, t, hint, text, mask, uncond, generator)
            base = self.base
            h = base.embed_motion(x, base.embed_condition(t, text, ~branch["keep"]))
            pad = MDM.key_padding(mask, b, n, x.device)
            for layer, inject, out in zip(base.layers, self.inject, branch["outs"]):
                h = inject(layer(h, src_key_padding_mask=pad), out, branch["keys"])
        return base.decode(h, t, mask)

    def num_parameters(self, trainable_only: bool = False) -> int:
        return sum(p.numel() for p in (self.trainable_parameters() if trainable_only else self.parameters()))

    def flops_per_forward(self, n_frames: int | None = None, n_keys: int | None = None) -> int:
        """Main MDM + branch + injections for one clip (multiply-adds count 2). ``n_keys``: the
        cross-attention's keys (the condition token and the hinted frames; default all N + 1 tokens)."""
        c = self.config
        n = (n_frames or c.max_frames) + 1
        k = n if n_keys is None else n_keys
        inj = 2 * (2 * n + 2 * k) * c.d_model ** 2 + 4 * n * k * c.d_model if self.injection == "cross_attention" \
            else 2 * n * c.d_model ** 2
        return int(2 * self.base.flops_per_forward(n_frames) + c.num_layers * inj)
