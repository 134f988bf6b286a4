"""The static figures students compare with: a motion against its hint, a metric against density, the claims' forest plot."""
import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from humous_lite.evaluation.protocol import LOWER_IS_BETTER  # noqa: E402
from humous_lite.evaluation.reports import VERDICT_COLORS, claims_figure, plot_claims  # noqa: E402
from humous_lite.paths import REPO  # noqa: E402
from humous_lite.viz import plot_against_hint, plot_by_density  # noqa: E402


def _walk(n=60):
    j = np.zeros((n, 22, 3))
    j[:, :, 1] = 1.0
    j[:, 0, 0] = np.sin(np.linspace(0, 2, n))
    j[:, 0, 2] = np.linspace(0, 2, n)
    mask = np.zeros((n, 22), bool)
    mask[[5, 20, 40], 0] = True
    pos = np.where(mask[..., None], j + np.array([0.03, 0.0, 0.04]), 0.0)   # 5 cm off at every hint
    return j, pos, mask


def test_the_hint_figure_draws_each_hint_and_gives_the_distance_at_it():
    j, pos, mask = _walk()
    far = j.copy()
    far[:, 0, 0] += 0.2
    axes = plot_against_hint({"near": j, "far (shorter)": far[:45]}, (pos, mask))
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels[0] == "near: 5.0 cm" and labels[-1] == "hint"
    assert labels[1].startswith("far (shorter): ") and float(labels[1].split(": ")[1].split()[0]) > 15
    hint_x = axes[1].collections[0].get_offsets()
    assert sorted(hint_x[:, 0].tolist()) == [5, 20, 40]                     # the height panel: the hint frames
    segments = [l for l in axes[0].lines if l.get_color() == "0.6"]
    assert len(segments) == 3 + 3                                          # one per hint point and motion
    plt.close("all")


@pytest.mark.parametrize("bad, match", [
    ({}, "motions: expected a non-empty dict"),
    ({"a": np.zeros((5, 21, 3))}, r"motions\['a'\]: expected \(N, 22, 3\)"),
])
def test_the_hint_figure_refuses_bad_motions(bad, match):
    _, pos, mask = _walk()
    with pytest.raises(ValueError, match=match):
        plot_against_hint(bad, (pos, mask))


def test_the_hint_figure_refuses_an_empty_or_missing_hint():
    j, pos, mask = _walk()
    with pytest.raises(ValueError, match="hints: expected at least one constrained entry"):
        plot_against_hint({"a": j}, (pos, np.zeros_like(mask)))
    with pytest.raises(ValueError, match=r"hints: expected \(positions \(60, 22, 3\), mask \(60, 22\)\) or a one-motion Hint, got None"):
        plot_against_hint({"a": j}, None)


def test_a_clip_that_ends_before_every_hint_says_so():
    j, pos, mask = _walk()
    axes = plot_against_hint({"whole": j, "cut": j[:4]}, (pos, mask))
    assert [t.get_text() for t in axes[0].get_legend().get_texts()][1] == "cut: no hint within its 4 frames"
    plt.close("all")


def test_the_density_figure_draws_the_band_and_every_series():
    s = {"text only": {d: (0.5, 0.4, 0.6) for d in (1, 2, 5, 25, 100)},
         "spatial": {d: (0.3, 0.25, 0.35) for d in (1, 2, 5, 25, 100)}}
    ax = plot_by_density(s, band="text only")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1 kf", "2 kf", "5 kf", "25 %", "100 %"]
    assert "text only (95 % interval)" in [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close("all")
    with pytest.raises(ValueError, match=r"band: expected one of the series' labels \['spatial', 'text only'\], got 'txt'"):
        plot_by_density(s, band="txt")
    with pytest.raises(ValueError, match=r"series\['spatial'\]\[1\]: expected finite \(value, lo, hi\) with lo <= value <= hi"):
        plot_by_density({"spatial": {1: (0.3, 0.35, 0.4)}})
    with pytest.raises(ValueError, match=r"series\['spatial'\]: expected densities among \(1, 2, 5, 25, 100\), got 2.5"):
        plot_by_density({"spatial": {2.5: (0.3, 0.2, 0.4)}})


def test_the_forest_plot_has_a_row_per_claim_on_the_claimed_side(tmp_path):
    path = REPO / "results" / "full" / "results.json"
    if not path.is_file():
        pytest.skip("no stored full results")
    results = json.loads(path.read_text())
    fig = claims_figure(results)
    assert sum(len(ax.get_yticklabels()) for ax in fig.axes) == len(results["claims"]) > 0
    for claim in results["claims"]:    # difference is better - worse: drawn on the claim's side, errors in cm
        ax = next(a for a in fig.axes if claim["claim"] in [t.get_text() for t in a.get_yticklabels()])
        y = [t.get_text() for t in ax.get_yticklabels()].index(claim["claim"])
        x = next(float(l.get_xdata()[0]) for l in ax.lines if len(l.get_xdata()) == 1 and l.get_ydata()[0] == y)
        sign = -1 if claim["metric"] in LOWER_IS_BETTER else 1
        assert x == pytest.approx(sign * (100 if claim["metric"] == "avg_err" else 1) * claim["difference"]["value"])
        if claim["verdict"] in ("holds", "holds (not significant)", "does not hold (not significant)", "reversed"):
            assert (x > 0) == claim["verdict"].startswith("holds"), claim
    assert set(c["verdict"] for c in results["claims"]) <= set(VERDICT_COLORS)
    plt.close(fig)
    plot_claims(results, tmp_path)
    assert (tmp_path / "claims_forest.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="results\\['claims'\\]: expected at least one judged claim, got none"):
        claims_figure({**results, "claims": []})
