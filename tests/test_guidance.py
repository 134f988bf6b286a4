"""The guidance hook (humous_lite.guidance): gradient steps on what one sampler call returns."""
import torch

from humous_lite.guidance import gradient_steps, with_guidance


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
