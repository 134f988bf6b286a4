"""OmniControl's spatial guidance (the OmniControl-lite baseline of Table 1)."""
import torch

from humous_lite.weights import zoo
from humous_lite.data.hints import Hint, make_hints
from humous_lite.sampling.omnicontrol import guidance_objective, guidance_step, guided_ddim_sample
from humous_lite.metrics import control_errors
from humous_lite.representation import features_to_joints


def _walk(n=40):
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.5, n)
    return j


def test_objective_is_a_sum_of_distances_and_frame0_stays():
    model = zoo.load("spatial_additive")
    n = 12
    mu = torch.randn(1, n, 263, generator=torch.Generator().manual_seed(0)) * 0.3
    joints = features_to_joints(model.normalizer.denormalize(mu))
    mask = torch.zeros(1, n, 22, dtype=torch.bool)
    mask[0, [0, 5, 11], 0] = True
    target = joints.detach().clone()
    target[..., 0] += 0.3                                  # every target 30 cm off along x
    g = guidance_objective(mu, Hint(target * mask[..., None], mask), model.normalizer)
    assert torch.allclose(g, torch.tensor([0.9]), atol=1e-4)  # three entries x 0.3 m
    stepped = guidance_step(mu, Hint(target * mask[..., None], mask), model.normalizer, 0.05, 3)
    assert torch.equal(stepped[:, 0], mu[:, 0]) and not torch.equal(stepped[:, 1:], mu[:, 1:])


def test_guided_sampling_pulls_the_motion_onto_the_hint():
    """Pooled over three starting noises: one noise alone is a noisy measure (with the current
    ``spatial_additive`` the ratio is 0.39, 0.05 and 0.12 for noises 0, 1 and 2; pooled 0.15)."""
    model = zoo.load("spatial_additive")
    n = 40
    h = make_hints(_walk(n), [n, n], joint=0, density=5, generator=torch.Generator().manual_seed(0))
    caps = ["a person walks forward"] * 2
    e0 = e1 = 0.0
    for seed in range(3):
        x_T = torch.randn(2, n, 263, generator=torch.Generator().manual_seed(seed))
        _, plain = model.sample(caps, [n, n], steps=10, x_T=x_T, hint=h)
        _, pulled = guided_ddim_sample(model, caps, [n, n], h, steps=10, x_T=x_T)
        e0 += control_errors(plain.numpy(), h.positions.numpy(), h.mask.numpy())["avg_err"]
        e1 += control_errors(pulled.numpy(), h.positions.numpy(), h.mask.numpy())["avg_err"]
    assert e1 < 0.2 * e0, (e0, e1)
