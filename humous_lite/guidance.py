"""Guidance while sampling: gradient steps on an objective, applied to what one sampler call returns.

Two of the package's samplers steer a pretrained model at test time without changing it, and both are
the same hook, :func:`with_guidance`, with a different objective, direction and step:

====================  ==================================  =========================================
                      OmniControl's spatial guidance      foot-contact guidance
                      (:mod:`humous_lite.omnicontrol`)    (:mod:`humous_lite.foot_guidance`)
====================  ==================================  =========================================
wraps                 one DDIM step, x_t -> mu = x_{t-1}  the denoiser, x_t -> x0_hat
objective             G: distance of the joints to hint   S: speed of the feet labelled planted
direction             the gradient, frame 0 zeroed        the gradient low-passed, root zeroed
step size             s * sigma_t^2 (fixed per step)      Polyak's step, strength * S / <grad S, d>
====================  ==================================  =========================================

Classifier-free guidance (:func:`humous_lite.diffusion.guided`, public name ``cfg_scale``) is a
different thing, a mix of two model calls, and takes no gradient.

The hook, for ``iterations(t)`` rounds on the wrapped call's output y (B, ...):

    g = grad_y sum_b objective(y)_b,   d = direction(g),   y <- y - step_size(t, objective(y), g, d) * d
"""
from __future__ import annotations

from typing import Callable

import torch

Tensor = torch.Tensor


def gradient_steps(y: Tensor, objective: Callable[[Tensor], Tensor], iterations: int,
                   step_size: Callable[[Tensor, Tensor, Tensor], Tensor | float],
                   direction: Callable[[Tensor], Tensor] | None = None) -> Tensor:
    """``iterations`` descent steps on ``objective(y) -> (B,)`` from ``y``; returns a detached tensor.

    ``step_size(value (B,), grad, direction) -> `` a number or a tensor that broadcasts against y.
    ``direction(grad)`` turns the gradient into the direction of the step (None: the gradient itself)."""
    y = y.detach()
    with torch.enable_grad():
        for _ in range(iterations):
            y = y.requires_grad_(True)
            value = objective(y)
            g, = torch.autograd.grad(value.sum(), y)
            d = g if direction is None else direction(g)
            y = (y.detach() - step_size(value.detach(), g, d) * d).detach()
    return y


def with_guidance(fn: Callable[[Tensor, Tensor], Tensor], objective: Callable[[Tensor], Tensor],
                  step_size: Callable[[Tensor, Tensor, Tensor, Tensor], Tensor | float],
                  iterations: int | Callable[[Tensor], int] = 1,
                  direction: Callable[[Tensor], Tensor] | None = None,
                  active: Callable[[Tensor], bool] | None = None):
    """Wrap ``fn(x_t, t (B,)) -> y`` (a denoiser or one sampler step) so that its output is corrected by
    :func:`gradient_steps` on ``objective``; works with any sampler loop.

    ``step_size(t, value, grad, direction)`` and ``iterations`` (a count, or a function of t) may depend on
    the timestep; ``active(t)`` says at which steps to guide (None: at every step)."""
    def f(x, t):
        y = fn(x, t)
        if active is not None and not active(t):
            return y
        k = iterations(t) if callable(iterations) else iterations
        return gradient_steps(y, objective, k, lambda v, g, d: step_size(t, v, g, d), direction)
    return f
