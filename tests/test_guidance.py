"""The guidance hook (humous_lite.sampling.guidance): gradient steps on what one sampler call returns."""
import torch

from humous_lite.sampling.guidance import gradient_steps, with_guidance


def _quadratic(target):
    return lambda y: 0.5 * ((y - target) ** 2).flatten(1).sum(1)


def test_gradient_steps_on_a_quadratic_close_the_gap_geometrically():
    target = torch.randn(2, 5, 3, generator=torch.Generator().manual_seed(0))
    y0 = torch.zeros(2, 5, 3)
    y = gradient_steps(y0, _quadratic(target), 3, lambda v, g, d: 0.5)
    assert torch.allclose(y, target * (1 - 0.5 ** 3), atol=1e-6)
    assert not y.requires_grad and torch.equal(y0, torch.zeros(2, 5, 3))  # the input is left alone


def test_direction_and_per_sample_steps_are_applied():
    target = torch.ones(2, 4, 3)
    def keep_frame0(g):
        g[:, 0] = 0.0
        return g
    y = gradient_steps(torch.zeros(2, 4, 3), _quadratic(target), 1, lambda v, g, d: torch.tensor([1.0, 0.0])[:, None, None],
                       keep_frame0)
    assert torch.equal(y[0, 0], torch.zeros(3)) and torch.equal(y[0, 1:], torch.ones(3, 3))
    assert torch.equal(y[1], torch.zeros(4, 3))                 # a zero step moves nothing


def test_with_guidance_acts_only_when_active_and_counts_iterations_per_step():
    target = torch.ones(1, 2, 3)
    calls = []
    def fn(x, t):
        calls.append(int(t[0]))
        return x
    f = with_guidance(fn, _quadratic(target), lambda t, v, g, d: 0.5, iterations=lambda t: int(t[0]),
                      active=lambda t: int(t[0]) > 0)
    x = torch.zeros(1, 2, 3)
    assert torch.equal(f(x, torch.tensor([0])), x)              # inactive: the wrapped output as it is
    assert torch.allclose(f(x, torch.tensor([2])), target * 0.75)  # two iterations at t = 2
    assert calls == [0, 2]
    # Polyak's step needs the objective's value: it reaches the step rule
    seen = []
    with_guidance(fn, _quadratic(target), lambda t, v, g, d: seen.append(v.clone()) or 0.0)(x, torch.tensor([5]))
    assert torch.allclose(seen[0], torch.tensor([3.0]))


def test_the_two_instances_are_the_loops_they_replaced():
    """OmniControl's step and the foot correction, written out as plain loops, equal the hook's instances bit for bit."""
    from scipy.ndimage import gaussian_filter1d

    from humous_lite.weights import zoo
    from humous_lite.data.hints import Hint
    from humous_lite.sampling.foot_guidance import MOMENTUM, STABLE_ITERATIONS, FootGuidance, foot_sliding, plant_feet
    from humous_lite.sampling.omnicontrol import guidance_objective, guidance_step
    from humous_lite.representation import features_to_joints

    norm = zoo.load("spatial_additive").normalizer
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(2, 16, 263, generator=g) * 0.5
    mask = torch.zeros(2, 16, 22, dtype=torch.bool)
    mask[:, [3, 9, 15], 0] = True
    hint = Hint(torch.randn(2, 16, 22, 3, generator=g) * mask[..., None], mask)
    step = torch.tensor([0.3, 0.05])[:, None, None]

    x = mu
    for _ in range(4):                                   # OmniControl: fixed step, frame 0 held
        x = x.detach().requires_grad_(True)
        grad, = torch.autograd.grad(guidance_objective(x, hint, norm).sum(), x)
        grad[:, 0] = 0.0
        x = (x - step * grad).detach()
    assert torch.equal(guidance_step(mu, hint, norm, step, 4), x)

    frames = torch.arange(16)[None] < torch.tensor([16, 11])[:, None]
    cfg = FootGuidance(iterations=3)
    held = torch.minimum(torch.arange(16)[None], (frames.sum(1) - 1)[:, None])  # a clip's last frame, held into its padding

    def low_pass(grad):
        d = grad.gather(1, held[..., None].expand_as(grad))
        d = torch.as_tensor(gaussian_filter1d(d.numpy(), cfg.sigma, axis=1, mode="nearest")) * frames[..., None]
        d[..., 0:4] = 0.0
        return d

    def sliding(x):
        f = norm.denormalize(x)
        return foot_sliding(f, features_to_joints(f), frames)

    x = mu.detach().requires_grad_(True)                 # the cap: 1 / the largest eigenvalue of low_pass(Hessian)
    grad, = torch.autograd.grad(sliding(x).sum(), x, create_graph=True)
    v = low_pass(grad.detach())
    for _ in range(STABLE_ITERATIONS):
        v = v / v.flatten(1).norm(dim=1)[:, None, None]
        hv, = torch.autograd.grad(grad, x, grad_outputs=v, retain_graph=True)
        v = low_pass(hv)
    cap = 1 / v.flatten(1).norm(dim=1)
    x = previous = mu.detach()
    for k in range(cfg.iterations):                      # foot guidance: Polyak's step on the low-passed gradient,
        x = x.detach().requires_grad_(True)              # capped, with heavy-ball momentum
        s = sliding(x)
        grad, = torch.autograd.grad(s.sum(), x)
        d = low_pass(grad)
        slope = (grad * d).flatten(1).sum(1)
        eta = torch.where(slope > 0, cfg.strength * s.detach() / slope.clamp_min(1e-12), torch.zeros_like(slope))
        moved = x.detach() - torch.minimum(eta, cap)[:, None, None] * d
        if k:
            moved = moved + MOMENTUM * (x.detach() - previous)
        x, previous = moved, x.detach()
    assert torch.equal(plant_feet(mu, norm, frames, cfg), x.detach())
