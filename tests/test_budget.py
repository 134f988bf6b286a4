"""The anytime curve: its points and schedules, bad budgets, and a stopped run that resumes."""
from __future__ import annotations

import json

import pytest

from humous_lite.evaluation import budget, generation, reports
from humous_lite.evaluation.budget import GUIDED_METHOD, point_profile, points, run_budget, schedule
from humous_lite.evaluation.protocol import PROFILES


def test_schedule_passes_through_the_full_profile_and_the_paper():
    assert schedule(40) == PROFILES["full"].refine.warmup
    assert schedule(400) == PROFILES["paper"].refine.warmup
    assert [schedule(s) for s in (1, 10, 20, 100, 200)] == [1, 2, 5, 25, 50]


def test_points_and_profiles():
    pts = points((10, 20), (10, 100), ("ours",))
    assert pts == [("ours", 10), ("ours", 20), (GUIDED_METHOD, 10), (GUIDED_METHOD, 100)]
    p = point_profile("ours", 100)
    assert (p.refine.steps, p.refine.warmup, p.samples_per_cell, p.methods) == (100, 25, 1, ("ours",))
    g = point_profile(GUIDED_METHOD, 1000)
    assert (g.refine.ddim_steps, g.refine.steps) == (1000, PROFILES["full"].refine.steps)
    assert p.max_frames == PROFILES["full"].max_frames and p.seed == PROFILES["full"].seed


@pytest.mark.parametrize("kwargs, match", [
    ({"iterations": (20, 10)}, r"iterations: expected increasing"),
    ({"iterations": (0, 10)}, r"iterations: expected an integer >= 1"),
    ({"guided_steps": ()}, r"guided_steps: expected increasing"),
    ({"methods": ("omnicontrol_lite",)}, r"methods: expected refining methods"),
    ({"methods": ("nope",)}, r"methods: expected refining methods"),
])
def test_bad_budgets_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        points(**kwargs)


@pytest.mark.slow
def test_a_stopped_run_resumes_without_losing_a_chunk(tmp_path, monkeypatch):
    smoke = PROFILES["smoke"]
    real = generation.generate_chunk
    made = []

    def counting(method, *a, **k):
        made.append(method)
        if method == GUIDED_METHOD:
            raise KeyboardInterrupt  # stopped in the middle of the run
        return real(method, *a, **k)
    monkeypatch.setattr(generation, "generate_chunk", counting)
    kw = dict(iterations=(1,), guided_steps=(2,), methods=("ours",), base=smoke, progress=False)
    with pytest.raises(KeyboardInterrupt):
        run_budget(tmp_path, **kw)
    first = sorted(p.name for p in (tmp_path / "budget" / "ours-1" / "partial").iterdir())
    assert first and not (tmp_path / "budget.json").exists()
    made.clear()
    monkeypatch.setattr(generation, "generate_chunk", lambda method, *a, **k: (made.append(method), real(method, *a, **k))[1])
    summary = run_budget(tmp_path, **kw)
    assert "ours" not in made and GUIDED_METHOD in made  # the finished point is read back, not made again
    assert sorted(p.name for p in (tmp_path / "budget" / "ours-1" / "partial").iterdir()) == first
    stored = json.loads((tmp_path / "budget.json").read_text())
    assert [(r["method"], r["budget"]) for r in stored["points"]] == [("ours", 1), (GUIDED_METHOD, 2)]
    assert all(r["worker_seconds_per_motion"] > 0 and r["cases"] == 4 for r in summary["points"])
    assert (tmp_path / "budget.png").stat().st_size > 10_000
    assert "| Ours (HuMouS) | 1 iterations | 1 |" in reports.budget_table(summary)
    readme, page = "\n".join(reports._budget_section(summary, False)), "\n".join(reports._budget_section(summary, True))
    assert "![The budget curve](results/smoke/budget.png)" in readme and "| Ours (HuMouS) |" not in readme
    assert "| Ours (HuMouS) | 1 iterations |" in page and reports._budget_section(None, True) == []
    from humous_lite.workshop.experiments_page import render
    page = render(summary)  # the record docs/experiments.md renders
    assert "The budget curve on 4 cases" in page and "Command: `humous budget`" in page


@pytest.mark.parametrize("argv, flag", [
    (["--iterations", "20,10"], "--iterations: expected increasing integers"),
    (["--iterations", "ten"], "--iterations: expected increasing integers"),
    (["--guided-steps", "0,10"], "--guided-steps: expected increasing integers"),
    (["--methods", "omnicontrol_lite"], "--methods: expected names from"),
    (["--samples-per-cell", "0"], "--samples-per-cell"),
    (["--workers", "0"], "--workers"),
    (["--data", "synthetic:abc:1"], "--data"),
])
def test_budget_cli_refuses_bad_flags_before_any_work(argv, flag, capsys, monkeypatch):
    from humous_lite import cli
    monkeypatch.setattr(budget, "run_budget", lambda *a, **k: pytest.fail("work started"))
    assert cli.main(["budget", *argv]) == 2
    assert flag in capsys.readouterr().err


def test_only_takes_points_of_the_curve_in_order():
    with pytest.raises(ValueError, match=r"only: expected \(method, budget\) pairs"):
        run_budget("/nonexistent", iterations=(1,), guided_steps=(2,), methods=("ours",), only=[("ours", 3)],
                   base=PROFILES["smoke"], progress=False)


def test_convergence_says_what_the_last_two_budgets_show():
    pts = [{"method": "ours", "budget": b, "unit": "iterations", "avg_err": e} for b, e in ((10, 0.2), (20, 0.1))]
    pts += [{"method": "dno_lite", "budget": b, "unit": "iterations", "avg_err": e} for b, e in ((10, 0.05), (20, 0.046))]
    pts += [{"method": "omnicontrol_lite", "budget": 10, "unit": "DDIM steps", "avg_err": 0.03}]
    states = reports.convergence({"points": pts})
    assert states == ["Ours (HuMouS): 0.200 m at 10, 0.100 m at 20 (still falling at 20 iterations)",
                      "DNO-lite: 0.050 m at 10, 0.046 m at 20 (levelled off by 20 iterations)"]


def test_the_tables_say_when_the_curve_shows_them_short_of_convergence():
    from humous_lite.evaluation.reports import budget_note
    results = {"profile": {"refine": {"steps": 40}}}
    def point(m, b, e, unit="iterations"):
        return {"method": m, "budget": b, "avg_err": e, "unit": unit}
    falling = {"points": [point("ours", 40, 0.039), point("ours", 100, 0.017), point("dno_lite", 40, 0.05),
                          point("dno_lite", 100, 0.045), point("omnicontrol_lite", 10, 0.049, "DDIM steps")]}
    note = budget_note(results, falling)
    assert note.startswith("**These tables stop the refinement at 40 iterations, before it has converged.**")
    assert "Ours (HuMouS) 0.039 m at 40 and 0.017 m at 100" in note and "DNO" not in note   # DNO moved < 1 cm
    assert "OmniControl-lite's best is 0.049 m (DDIM-10)" in note
    converged = {"points": [point("ours", 40, 0.039), point("ours", 100, 0.035)]}
    assert budget_note(results, converged) == "" and budget_note(results, None) == ""
    short = {"points": [point("ours", 10, 0.07), point("ours", 20, 0.05)]}   # the tables' 40 is not on the curve
    assert budget_note(results, short) == ""
