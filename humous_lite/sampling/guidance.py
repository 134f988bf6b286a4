"""Guidance while sampling: gradient steps on an objective, applied to what one sampler call returns.

    g = grad_y sum_b objective(y)_b,   d = direction(g),   y <- y - step_size(t, objective(y), g, d) * d

:func:`with_guidance` runs ``iterations(t)`` such rounds; two samplers are this hook with their own parts:

====================  ==================================  =========================================
                      OmniControl's spatial guidance      foot-contact guidance (``foot_guidance``)
====================  ==================================  =========================================
wraps                 one DDIM step, x_t -> mu = x_{t-1}  the denoiser, x_t -> x0_hat
objective             G: distance of the joints to hint   S: speed of the feet labelled planted
direction             the gradient, frame 0 zeroed        the gradient low-passed, root zeroed
step size             s * sigma_t^2 (fixed per step)      Polyak's, at most 1 / lambda (``stable``)
====================  ==================================  =========================================
Classifier-free guidance (:func:`humous_lite.diffusion.guided`) mixes two model calls, with no gradient.
"""
from __future__ import annotations

import math
from typing import Callable

import torch

Tensor = torch.Tensor


def gradient_steps(y: Tensor, objective: Callable[[Tensor], Tensor], iterations: int,
                   step_size: Callable[[Tensor, Tensor, Tensor], Tensor | float],
                   direction: Callable[[Tensor], Tensor] | None = None, stable: int = 0,
                   momentum: float = 0.0) -> Tensor:
    """``iterations`` descent steps on ``objective(y) -> (B,)`` from ``y``; returns a detached tensor.

    ``step_size(value (B,), grad, direction) -> `` a number or a tensor that broadcasts against y.
    ``direction(grad)`` turns the gradient into the direction of the step (None: the gradient itself).
    ``stable`` > 0: each sample's step is at most 1 / lambda, with lambda its :func:`largest_curvature`
    (``stable`` power iterations at the starting y). A longer step multiplies the components of highest
    curvature by |1 - step * lambda| > 1 at every iteration, so that round-off in y (1e-7) grows into
    centimetres and a sample's result depends on the batch's arithmetic. ``momentum`` beta: Polyak's heavy
    ball, y <- y - step * d + beta (y - y_previous), which keeps the capped steps fast along the flat
    directions (about 1 / (1 - beta) times the step there) and, with beta < 1, still stable."""
    y = y.detach()
    previous = y
    cap = None
    if stable:
        lam = largest_curvature(y, objective, direction, stable)
        cap = torch.where(lam > 0, 1 / lam.clamp_min(1e-30), torch.full_like(lam, math.inf))
        cap = cap.reshape((len(y),) + (1,) * (y.ndim - 1))
    with torch.enable_grad():
        for _ in range(iterations):
            y = y.requires_grad_(True)
            value = objective(y)
            g, = torch.autograd.grad(value.sum(), y)
            d = g if direction is None else direction(g)
            e = step_size(value.detach(), g, d)
            if cap is not None:
                e = torch.minimum(torch.as_tensor(e, dtype=y.dtype, device=y.device), cap)
            moved = y.detach() - e * d
            if momentum:
                moved = moved + momentum * (y.detach() - previous)
            y, previous = moved.detach(), y.detach()
    return y


def largest_curvature(y: Tensor, objective: Callable[[Tensor], Tensor],
                      direction: Callable[[Tensor], Tensor] | None = None, iterations: int = 10) -> Tensor:
    """``(B,)``: each sample's largest eigenvalue of direction(Hessian of the objective at y), by power
    iteration from the first direction, with Hessian-vector products by double backward. Each sample's
    estimate uses that sample alone; it approaches the eigenvalue from below."""
    direction = (lambda g: g) if direction is None else direction
    norm = lambda v: v.flatten(1).norm(dim=1).reshape((len(v),) + (1,) * (v.ndim - 1))
    y = y.detach().requires_grad_(True)
    lam = torch.zeros(len(y), dtype=y.dtype, device=y.device)
    with torch.enable_grad():
        g, = torch.autograd.grad(objective(y).sum(), y, create_graph=True)
        v = direction(g.detach().clone())
        for _ in range(iterations):
            n = norm(v)
            if not (n > 0).any():
                break
            v = torch.where(n > 0, v / n.clamp_min(1e-30), v)
            hv, = torch.autograd.grad(g, y, grad_outputs=v, retain_graph=True)
            v = direction(hv)
            lam = norm(v).reshape(-1)
    return lam.detach()


def with_guidance(fn: Callable[[Tensor, Tensor], Tensor], objective: Callable[[Tensor], Tensor],
                  step_size: Callable[[Tensor, Tensor, Tensor, Tensor], Tensor | float],
                  iterations: int | Callable[[Tensor], int] = 1,
                  direction: Callable[[Tensor], Tensor] | None = None,
                  active: Callable[[Tensor], bool] | None = None, stable: int = 0, momentum: float = 0.0):
    """Wrap ``fn(x_t, t (B,)) -> y`` (a denoiser or one sampler step) so that its output is corrected by
    :func:`gradient_steps` on ``objective``; works with any sampler loop.

    ``step_size(t, value, grad, direction)`` and ``iterations`` (a count, or a function of t) may depend on
    the timestep; ``active(t)`` says at which steps to guide (None: at every step); ``stable`` and
    ``momentum`` as in :func:`gradient_steps`."""
    def f(x, t):
        y = fn(x, t)
        if active is not None and not active(t):
            return y
        k = iterations(t) if callable(iterations) else iterations
        return gradient_steps(y, objective, k, lambda v, g, d: step_size(t, v, g, d), direction, stable, momentum)
    return f
