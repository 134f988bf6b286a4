"""The two learning-rate schedules: warm-up, peak, end value, and the values the shipped recipes used."""
import math

from humous_lite import refine, train
from humous_lite.schedules import warmup_then_cosine, warmup_times_cosine


def test_warmup_then_cosine_shape():
    f = [warmup_then_cosine(s, 1000, 100, 2.0, floor=0.1) for s in range(1100)]
    assert f[0] == 2.0 / 100 and f[99] == 2.0 and f[100] == 2.0          # linear to the peak, then the cosine
    assert abs(f[550] - 2.0 * (0.1 + 0.9 * 0.5)) < 1e-12                  # half-way down
    assert f[1000] == f[1099] == 2.0 * 0.1                                # the floor, and it stays
    assert all(a >= b for a, b in zip(f[100:], f[101:]))


def test_warmup_times_cosine_shape():
    f = [warmup_times_cosine(s, 400, 100, 0.1) for s in range(400)]
    assert f[0] == 0.1 * (1 / 100) * 0.5 * (1 + math.cos(0.0))
    assert max(f) < 0.1 and f[-1] < 1e-5 and f.index(max(f)) == 99      # the cosine already bites during warm-up


def test_the_trainers_use_them():
    cfg = train.TrainConfig(steps=1000, warmup=100, lr=3e-4)
    assert train.lr_at(550, cfg) == warmup_then_cosine(550, 1000, 100, 3e-4, floor=0.1)
    rc = refine.RefineConfig(steps=400, warmup=100)
    assert refine.lr_at(123, rc) == warmup_times_cosine(123, 400, 100, rc.lr)
