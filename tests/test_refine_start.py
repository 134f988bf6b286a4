"""Where the refinement starts: the new RefineConfig fields, the start diagnostic, and the departures they make."""
from __future__ import annotations

import pytest
import torch

from humous_lite.weights import zoo
from humous_lite.data.hints import make_hints
from humous_lite.evaluation.departures import INIT_READING, departures
from humous_lite.sampling.refine import RefineConfig, initial_noise, refine
from humous_lite.sampling.refine_start import start_grid, start_stats
from humous_lite.seeding import generators, randn_tensor


@pytest.fixture(scope="module")
def setup():
    model = zoo.load("spatial_cycle")
    torch.manual_seed(0)
    lengths = torch.tensor([24, 16])
    gt = torch.randn(2, 24, 22, 3).cumsum(1) * 0.02
    hint = make_hints(gt, lengths, joint="pelvis", density=5, generator=torch.Generator().manual_seed(0))
    x_T = randn_tensor((2, 24, 263), generators(0, 2), lengths)
    return model, ["a person walks forward", "a person jumps"], lengths, hint, x_T


@pytest.mark.parametrize("field, value, match", [
    ("init", "inversion_empty", r"config.init: expected one of \('inversion', 'random'\), got 'inversion_empty'"),
    ("init_text", "off", r"config.init_text: expected one of \('null', 'empty', 'caption'\), got 'off'"),
    ("init_cfg_scale", float("nan"), r"config.init_cfg_scale: expected a finite number"),
    ("inversion_steps", -1, r"config.inversion_steps: expected an integer >= 0"),
    ("gamma", -100.0, r"config.gamma: expected a number >= 0, got -100"),
    ("skate_weight", -5.0, r"config.skate_weight: expected a number >= 0"),
    ("block", 1000, r"config.block: expected an integer in 1\.\.64"),
    ("num_permutations", 10**9, r"config.num_permutations: expected at most 10000"),
    ("lr", 0.0, r"config.lr: expected a number > 0"),
    ("reward", "huber", r"config.reward: expected one of"),
])
def test_bad_fields_are_refused_by_name_before_any_work(setup, field, value, match):
    model, caps, lengths, hint, x_T = setup
    cfg = RefineConfig(**{field: value})
    with pytest.raises(ValueError, match=match):
        initial_noise(model, caps, lengths, hint, cfg, x_T=x_T)
    with pytest.raises(ValueError, match=match):
        refine(model, caps, lengths, hint, cfg, progress=False)


def test_the_null_condition_is_unguided_whatever_the_scale(setup):
    model, caps, lengths, hint, x_T = setup
    a = initial_noise(model, caps, lengths, hint, RefineConfig(init_text="null", ddim_steps=4), x_T=x_T)
    b = initial_noise(model, caps, lengths, hint, RefineConfig(init_text="null", ddim_steps=4, init_cfg_scale=7.0), x_T=x_T)
    c = initial_noise(model, caps, lengths, hint, RefineConfig(init_text="empty", ddim_steps=4), x_T=x_T)
    assert torch.equal(a, b)
    assert (a - c).abs().max() > 1e-3  # "" under guidance is another start
    assert RefineConfig().init_text == "null"


def test_start_stats_of_x_T_is_the_unrefined_sample(setup):
    model, caps, lengths, hint, x_T = setup
    s = start_stats(model, caps, lengths, hint, RefineConfig(init="random", ddim_steps=4), x_T)
    assert float(s["distance_to_unrefined"].max()) < 1e-6
    assert torch.allclose(s["z_corr_x_T"], torch.ones(2), atol=1e-6)
    assert (s["l_reg"] >= 4 * torch.log(torch.tensor(2.0)) - 1e-4).all()
    assert (s["step_cosine_reward"].abs() <= 1).all() and (s["grad_reward_norm"] > 0).all()
    inv = start_stats(model, caps, lengths, hint, RefineConfig(init_text="empty", ddim_steps=4), x_T)
    assert float(inv["distance_to_unrefined"].min()) > 1e-4  # the inverted start decodes to another motion


def test_the_grid_has_every_start_once():
    grid = start_grid((10, 20))
    assert len(grid) == 1 + 2 * (1 + 2 + 2)  # x_T; per K: null once, "" and caption with and without guidance
    assert grid["x_T"] == {"init": "random"}
    assert {g.get("init_text") for g in grid.values()} == {None, "null", "empty", "caption"}


def test_every_open_setting_is_a_departure_that_follows_the_defaults():
    d = departures()
    assert {"init_text", "guidance", "inversion_steps", "optimizer", "reward", "gamma", "omnicontrol_sampler",
            "dno_start", "text_encoder", "frozen_base", "cycle_loss"} <= set(d)
    defaults = RefineConfig()
    assert INIT_READING[defaults.init_text] in d["init_text"]
    assert f"lr {defaults.lr:g}" in d["optimizer"] and f"{defaults.gamma:g}" in d["gamma"]
    assert f"scale {defaults.cfg_scale:g}" in d["guidance"]
