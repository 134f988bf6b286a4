"""The learning-rate schedule: warm-up, peak, end value, both shapes, and the values the shipped recipes used."""
import math

import pytest

from humous_lite.models import evaluator
from humous_lite.sampling import refine
from humous_lite import train
from humous_lite.schedules import warmup_cosine


def test_cosine_after_the_warmup():
    f = [warmup_cosine(s, 1000, 100, 2.0, floor=0.1) for s in range(1100)]
    assert f[0] == 2.0 / 100 and f[99] == 2.0 and f[100] == 2.0          # linear to the peak, then the cosine
    assert abs(f[550] - 2.0 * (0.1 + 0.9 * 0.5)) < 1e-12                  # half-way down
    assert f[1000] == f[1099] == 2.0 * 0.1                                # the floor, and it stays
    assert all(a >= b for a, b in zip(f[100:], f[101:]))


def test_cosine_from_the_start():
    f = [warmup_cosine(s, 400, 100, 0.1, cosine_from="start") for s in range(400)]
    assert f[0] == 0.1 * (1 / 100) * 0.5 * (1 + math.cos(0.0))
    assert max(f) < 0.1 and f[-1] < 1e-5 and f.index(max(f)) == 99      # the cosine already bites during warm-up


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="cosine_from: expected one of"):
        warmup_cosine(1, 10, 2, 1.0, cosine_from="end")
    with pytest.raises(ValueError, match="floor: expected 0 with cosine_from='start'"):
        warmup_cosine(1, 10, 2, 1.0, floor=0.1, cosine_from="start")


def test_the_trainers_use_it():
    cfg = train.TrainConfig(steps=1000, warmup=100, lr=3e-4)
    assert train.lr_cosine_after_warmup(550, cfg) == warmup_cosine(550, 1000, 100, 3e-4, floor=0.1)
    rc = refine.RefineConfig(steps=400, warmup=100)
    assert refine.lr_warmup_times_cosine(123, rc) == warmup_cosine(123, 400, 100, rc.lr, cosine_from="start")
    ec = evaluator.EvaluatorTrainConfig(steps=300, warmup=30)
    assert [evaluator.lr_warmup_times_cosine(s, ec) for s in (0, 29, 150, 299)] == \
        [warmup_cosine(s, 300, 30, ec.lr, cosine_from="start") for s in (0, 29, 150, 299)]
    assert evaluator.lr_warmup_times_cosine(150, ec) != warmup_cosine(150, 300, 30, ec.lr)    # the other shape differs there
