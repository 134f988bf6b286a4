"""Chaining through a scene with the shipped spatial model: the mechanics, on a cheap budget.

The quality checks (actions within 10 cm, no pops, skating) need the full refinement budget;
``benchmarks/bench_scene.py`` runs them, and docs/experiments.md ("Chaining through a scene") keeps the figures.
"""
import numpy as np
import pytest

from humous_lite.weights import zoo
from humous_lite.sampling.refine import RefineConfig
from humous_lite.scene import chain, default_action_points, floor_occupancy, furnished_room, plan_chain
from humous_lite.scene.plan import to_canonical


@pytest.fixture(scope="module")
def chained():
    model = zoo.load("spatial_cycle")
    occ = floor_occupancy(furnished_room(), cell=0.1)
    start, points = default_action_points()
    plan = plan_chain(occ, start, points[:2])
    cfg = RefineConfig(steps=2, ddim_steps=4, warmup=1)
    return plan, chain(model, plan, cfg, q=10, j=20, progress=False)


@pytest.mark.slow
def test_chain_layout_and_splice(chained):
    plan, res = chained
    q, j = 10, 20
    lengths = [s.length for s in plan.segments]
    assert res.joints.shape == (sum(lengths) + (len(lengths) - 1) * j, 22, 3)
    assert np.isfinite(res.joints).all()
    assert len(res.transitions) == len(lengths) - 1
    for k, tr in enumerate(res.transitions):
        seg, nxt = res.segments[k], res.segments[k + 1]
        assert seg["end"] == tr["start"] and tr["end"] == nxt["start"] and tr["end"] - tr["start"] == 2 * q + j
        # the spliced motion keeps segment k up to the overlap and segment k+1 after it, untouched
        np.testing.assert_allclose(res.joints[seg["start"]:seg["end"]], seg["joints"][q if k else 0:len(seg["joints"]) - q])
        np.testing.assert_allclose(res.joints[nxt["start"]:nxt["start"] + 5], nxt["joints"][q:q + 5])
        # the dense target of Eq. 10 is the neighbours' own frames
        np.testing.assert_allclose(tr["target"][:q], seg["joints"][-q:])
        np.testing.assert_allclose(tr["target"][-q:], nxt["joints"][:q])


@pytest.mark.slow
def test_segments_start_where_the_plan_says(chained):
    plan, res = chained
    for seg, info in zip(plan.segments, res.segments):
        # every generated motion starts at the origin of its canonical frame, so in the scene at origin_xz
        np.testing.assert_allclose(info["joints"][0, 0, [0, 2]], seg.origin_xz, atol=1e-4)
        canon = to_canonical(info["joints"], seg.origin_xz, seg.yaw)
        assert abs(canon[0, 0, 0]) < 1e-4 and abs(canon[0, 0, 2]) < 1e-4


@pytest.mark.slow
def test_report_measures_the_checks(chained):
    plan, res = chained
    rep = res.report(plan)
    assert set(rep) >= {"root_frames_in_obstacles", "action_reach_m", "junction_step_ratio", "foot_skating"}
    assert len(rep["action_reach_m"]) == 2 and len(rep["junction_step_ratio"]) == len(res.transitions)
    # the check can fail: move the whole motion into the table and the root is inside an obstacle
    moved = type(res)(res.joints.copy(), res.segments, res.transitions)
    moved.joints[:, :, 0] += 1.5 - moved.joints[:, :1, 0]
    moved.joints[:, :, 2] += 0.8 - moved.joints[:, :1, 2]
    assert moved.report(plan)["root_frames_in_obstacles"] == len(moved.joints)


def test_chain_rejects_short_segments():
    occ = floor_occupancy(furnished_room(), cell=0.1)
    start, points = default_action_points()
    plan = plan_chain(occ, start, points[:1])
    with pytest.raises(ValueError, match="shorter than 2q"):
        chain(None, plan, RefineConfig(steps=1), q=150)
