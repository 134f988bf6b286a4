"""Where the refinement starts: what G(z_init) already is, and where the first Adam step goes (Sec. 3.4).

    x_T --G--> unrefined motion --DDIM inversion (text: null | "" | caption, guided or not)--> z_init
    z_init --G (real caption and hint)--> the motion the refinement starts from

The paper wants a start that "meets the hint coarsely and keeps the text". :func:`start_stats` measures,
per sample, what decides that: the hint error of G(z_init) (m), its distance to the unrefined motion (m),
L_reg(z_init) of Eq. 8 (minimum 4 ln 2), z_init's std and correlation with x_T, and, at the first
iteration, the norms of the reward's and the regulariser's gradients and the cosine between Adam's first
step and the reward's descent direction (1: the step follows the reward; 0: it ignores it). Adam's first
step is -lr g / |g| entry-wise (m_hat = g, v_hat = g^2), the sign of the normalised total gradient.
"""
from __future__ import annotations

from dataclasses import replace

import torch

from ..losses import foot_contact_loss, planted_labels
from .refine import (RefineConfig, _check_config, ddim_chain, initial_noise, permutation_size, probability_regularizer,
                     reward)
from ..representation import features_to_joints
from .setup import prepare

#: the starts of the sweep: label -> RefineConfig overrides (the steps are added per K)
START_TEXTS = {"null": "null condition", "empty": '""', "caption": "real caption"}


def start_grid(inversion_steps=(10, 20, 50)) -> dict[str, dict]:
    """x_T, and inversion with {null, "", caption} x {no guidance, the sampler's CFG} x K inversion steps.

    The null condition is the unguided text-off model whatever the scale, so it appears once per K."""
    grid = {"x_T": {"init": "random"}}
    for k in inversion_steps:
        for text in START_TEXTS:
            for guidance in ((None,) if text == "null" else (1.0, None)):
                label = f"inversion {START_TEXTS[text]}" + ("" if text == "null" else
                                                            (", no guidance" if guidance == 1.0 else ", CFG")) + f", K={k}"
                grid[label] = {"init": "inversion", "init_text": text, "init_cfg_scale": guidance, "inversion_steps": k}
    return grid


def _cosine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = a.flatten(1), b.flatten(1)
    return (a * b).sum(1) / (a.norm(dim=1) * b.norm(dim=1)).clamp_min(1e-12)


def start_stats(model, captions, lengths, hint, config: RefineConfig, x_T: torch.Tensor, spatial: bool = True) -> dict:
    """Per-sample figures of one start (see the module docstring): a dict of ``(B,)`` tensors, plus
    ``joints`` of G(z_init) and ``unrefined`` of G(x_T), each ``(B, N, 22, 3)``."""
    _check_config(config)
    s = prepare(model, captions, lengths, hint, steps=config.ddim_steps, cfg_scale=config.cfg_scale, seed=config.seed,
                x_T=x_T, spatial=spatial)
    lengths, hint, mask, x_T = s.lengths, s.hint, s.mask, s.x_T
    z0 = initial_noise(model, captions, lengths, hint, config, spatial, x_T=x_T)
    fm = mask[..., None].to(z0.dtype)
    den, sched = s.denoiser, s.scheduler
    params = list(model.model.parameters())
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        with torch.no_grad():
            unrefined = features_to_joints(model.normalizer.denormalize(ddim_chain(den, x_T, sched) * fm))
        z = z0.clone().requires_grad_(True)
        feats = model.normalizer.denormalize(ddim_chain(den, z, sched) * fm)
        joints = features_to_joints(feats)
        terms = {"reward": reward(joints, hint, config.reward)}
        terms["skate"] = config.skate_weight * foot_contact_loss(joints, planted_labels(feats), lengths)
        gen = torch.Generator().manual_seed(config.seed + 1)
        l_reg = probability_regularizer(z, lengths, config.block, config.num_permutations, gen,
                                        size=permutation_size(model, config.block))
        terms["reg"] = config.gamma * l_reg
        grads = {}
        for i, (name, value) in enumerate(terms.items()):
            grads[name] = torch.autograd.grad(value.sum(), z, retain_graph=i < len(terms) - 1, allow_unused=True)[0]
            grads[name] = (torch.zeros_like(z) if grads[name] is None else grads[name]) * fm
    finally:
        for p, f in zip(params, flags):
            p.requires_grad_(f)
    total = grads["reward"] + grads["reg"] + grads["skate"]
    if config.normalize_grad:
        total = total / total.flatten(1).norm(dim=1).clamp_min(1e-12)[:, None, None]
    step = -(total / (total.abs() + 1e-8)) * fm  # Adam's first step, up to lr (eps 1e-8 of torch's Adam)
    dist = ((joints.detach() - unrefined).norm(dim=-1).mean(-1) * mask).sum(1) / lengths.to(s.device)
    zs = [z0[i, :lengths[i]].flatten() for i in range(len(lengths))]
    xs = [x_T[i, :lengths[i]].flatten() for i in range(len(lengths))]
    return {"hint_error": terms["reward"].detach(), "distance_to_unrefined": dist, "l_reg": l_reg.detach(),
            "z_std": torch.stack([v.std() for v in zs]),
            "z_corr_x_T": torch.stack([torch.corrcoef(torch.stack([a, b]))[0, 1] for a, b in zip(zs, xs)]),
            "grad_reward_norm": grads["reward"].flatten(1).norm(dim=1),
            "grad_reg_norm": grads["reg"].flatten(1).norm(dim=1),
            "grad_skate_norm": grads["skate"].flatten(1).norm(dim=1),
            "step_cosine_reward": _cosine(step, -grads["reward"]),
            "joints": joints.detach(), "unrefined": unrefined}


def start_config(base: RefineConfig, overrides: dict) -> RefineConfig:
    """``base`` with one start of :func:`start_grid` (validated)."""
    cfg = replace(base, **overrides)
    _check_config(cfg)
    return cfg
