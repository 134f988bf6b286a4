"""The costs notebook 07 tabulates: bone wobble, the canonical start, R-precision through the evaluator's
embeddings, and the timing rule (one warm-up call, then the best of the timed ones)."""
import numpy as np
import pytest
import torch

from humous_lite.data.synthetic import generate_motion
from humous_lite.evaluation.motion_costs import CostMeter, bone_wobble, seconds_per_motion, start_offset
from humous_lite.rotations import yaw_matrix


def _clips(n=3, frames=60):
    return np.stack([generate_motion(0, i).joints[:frames] for i in range(n)])


def test_a_rigid_skeleton_does_not_wobble_and_a_stretched_one_does():
    j = _clips()
    lengths = [60, 50, 40]
    assert bone_wobble(j, lengths) < 0.01                     # the synthetic data is on a rigid skeleton (cm)
    stretched = j.copy()
    stretched[:, ::2, 15] += np.array([0.0, 0.03, 0.0])        # the head 3 cm higher every other frame
    assert bone_wobble(stretched, lengths) > 0.03                # one bone of 21 varies by centimetres
    # frames past a clip's length do not count
    padded = j.copy()
    padded[2, 40:] = 7.0
    assert bone_wobble(padded, lengths) == pytest.approx(bone_wobble(j, lengths))


def test_the_start_offset_is_frame_zeros_distance_and_heading():
    j = _clips()
    off, heading = start_offset(j)
    shifted = j + np.array([0.3, 0.0, -0.4])                   # 50 cm from the origin in xz, height ignored
    assert start_offset(shifted)[0] == pytest.approx(off + 50.0, abs=0.5)
    assert heading < 2.0                                       # the clips start facing +Z
    turned = j @ yaw_matrix(np.radians(30.0)).T
    assert start_offset(turned)[1] == pytest.approx(30.0, abs=2.0)


class _Evaluator:
    """Embeddings that put motion i on caption i (R-precision 1) or opposite it, the farthest of all (0)."""

    def __init__(self, sign=1.0):
        self.sign = sign

    def embed_text(self, captions):
        return torch.eye(len(captions))

    def embed_joints(self, joints, lengths):
        return self.sign * torch.eye(len(joints))


def test_cost_meter_reads_r_precision_from_the_embeddings():
    j = _clips(4)
    lengths = torch.tensor([60, 60, 60, 60])
    right = CostMeter(_Evaluator(), ["a"] * 4, lengths)
    wrong = CostMeter(_Evaluator(sign=-1.0), ["a"] * 4, lengths)
    assert right.batch == 4
    r, w = right([j]), wrong([j, j])
    assert r["R-precision top 3"] == 1.0 and w["R-precision top 3"] == 0.0
    assert list(r) == ["foot skating", "bone wobble (cm)", "start offset (cm)", "start heading (deg)", "R-precision top 3"]
    assert r["bone wobble (cm)"] == pytest.approx(bone_wobble(j, [60] * 4))


def test_seconds_per_motion_warms_up_then_keeps_the_best_call():
    calls = []
    durations = iter([0.0, 0.03, 0.01, 0.02])                 # warm-up, then three timed calls

    def run():
        calls.append(1)
        import time
        time.sleep(next(durations))
    best = seconds_per_motion(run, 2)
    assert len(calls) == 4
    assert 0.005 <= best < 0.012                               # the 0.01 s call over 2 motions, not the slower ones
    with pytest.raises(ValueError, match="motions: expected a positive int"):
        seconds_per_motion(run, 0)
