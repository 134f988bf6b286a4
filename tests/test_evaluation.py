"""The evaluation protocol and the reproduce run: statistics, verdicts, the smoke profile, resuming."""
import json

import numpy as np
import pytest
import torch

from humous_lite import evaluation as ev
from humous_lite.metrics import r_precision


def test_per_sample_r_precision_matches_guo_batches_in_expectation():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(160, 16))
    m = t + rng.normal(scale=1.6, size=t.shape)  # a noisy match: R-precision well between chance and 1
    batch = np.mean([r_precision(t, m, seed=s) for s in range(200)], axis=0)
    per = ev.r_precision_per_sample(t, m, draws=40).mean(0)
    print(f"\nbatches of 32: {np.round(batch, 3)}, per sample: {np.round(per, 3)}")
    assert 0.2 < batch[2] < 0.95
    assert np.abs(per - batch).max() < 0.03
    assert (ev.r_precision_per_sample(t, t, draws=2) == 1).all()
    with pytest.raises(ValueError, match="batch_size = 32"):
        ev.r_precision_per_sample(t[:10], m[:10])


def test_density_average_and_stratified_bootstrap():
    density = np.array([1, 1, 1, 100])
    per = {k: np.zeros(4) for k in ev.COLUMNS + ev.EXTRA}
    per["avg_err"] = np.array([0.0, 0.0, 0.0, 1.0])
    per["embedding"] = np.eye(4)
    s = ev.summarize(per, np.arange(4), density, boot=200)
    assert s["avg_err"]["value"] == pytest.approx(0.5)   # mean of the density means, not 0.25
    assert s["avg_err"]["ci95"] == pytest.approx([0.5, 0.5])  # each stratum keeps its own cases
    assert s["avg_err"]["resolvable"] is False   # ... and density 100 has only one: that interval says nothing
    d = ev.paired_difference(per, {**per, "avg_err": np.zeros(4)}, "avg_err", np.arange(4), density)
    assert d["detectable"] is None and ev.verdict(d, lower_is_better=True).startswith("undecidable")
    assert s["diversity"]["value"] == pytest.approx(np.sqrt(2))


def test_all_is_the_mean_of_the_single_joint_rows_with_a_stratified_interval():
    rng = np.random.default_rng(0)
    joint = np.repeat(["pelvis", "head", "left_wrist"], 10)
    density = np.tile(np.repeat([1, 100], 5), 3)
    per = {k: rng.random(30) for k in ev.COLUMNS + ev.EXTRA}
    per["embedding"] = rng.normal(size=(30, 4))
    rows = np.arange(30)
    whole = ev.summarize(per, rows, density, boot=300, group=joint)
    by_joint = [ev.summarize(per, rows[joint == j], density, boot=10) for j in ("pelvis", "head", "left_wrist")]
    for k in ev.COLUMNS:  # "All" is the mean of the rows, not the mean over their cases
        assert whole[k]["value"] == pytest.approx(np.mean([b[k]["value"] for b in by_joint]))
    lo, hi = whole["avg_err"]["ci95"]
    assert lo < whole["avg_err"]["value"] < hi and whole["avg_err"]["resolvable"]  # five cases per cell: a real interval
    worse = {**per, "avg_err": per["avg_err"] + 0.3}
    d = ev.paired_difference(worse, per, "avg_err", rows, density, group=joint)
    assert d["value"] == pytest.approx(0.3) and d["detectable"] == pytest.approx(0.0, abs=1e-9)  # a constant shift
    noisy = {**per, "avg_err": per["avg_err"] + rng.normal(0, 0.1, 30)}
    d = ev.paired_difference(noisy, per, "avg_err", rows, density, group=joint)
    assert 0.02 < d["detectable"] < 0.2  # about 2.8 x 0.1 / sqrt(30)


@pytest.mark.slow
def test_the_bootstrap_is_widened_for_small_cells_to_the_analytic_standard_error():
    """Five cases per cell: the plain stratified bootstrap spreads a row's mean by sqrt(4/5) of its standard
    error; the widened one matches the analytic sqrt(sum_h s_h^2 / n_h) / H (s_h with n_h - 1)."""
    rng = np.random.default_rng(1)
    joint = np.repeat(["pelvis", "head", "left_wrist"], 10)
    density = np.tile(np.repeat([1, 100], 5), 3)
    diff = rng.normal(0, 0.1, 30)
    a, b = {"avg_err": diff}, {"avg_err": np.zeros(30)}
    rows = np.arange(30)
    assert ev.small_strata_factor(rows, density, joint) == pytest.approx(np.sqrt(5 / 4))
    key = np.array([f"{j}|{d}" for j, d in zip(joint, density)])
    # "All": the mean over 3 joints of the mean over 2 densities of each cell's mean (1/6 of each cell mean)
    analytic = np.sqrt(sum(diff[key == k].var(ddof=1) / 5 for k in np.unique(key))) / 6
    d = ev.paired_difference(a, b, "avg_err", rows, density, boot=4000, group=joint)
    assert d["detectable"] / ev.DETECTABLE_SE == pytest.approx(analytic, rel=0.06)
    assert d["detectable"] / ev.DETECTABLE_SE / ev.small_strata_factor(rows, density, joint) < 0.95 * analytic
    per = {k: 1.0 + diff for k in ev.COLUMNS + ev.EXTRA}   # a row's own interval, away from the metric's bounds
    per["embedding"] = rng.normal(size=(30, 4))
    lo, hi = ev.summarize(per, rows, density, boot=4000, group=joint)["avg_err"]["ci95"]
    assert (hi - lo) / (2 * 1.96) == pytest.approx(analytic, rel=0.08)
    rate = {**per, "traj_err_50cm": (np.arange(30) % 5 == 0).astype(float)}  # one hit per cell: a rate of 0.2
    lo, hi = ev.summarize(rate, rows, density, boot=500, group=joint)["traj_err_50cm"]["ci95"]
    assert 0.0 <= lo <= 0.2 <= hi <= 1.0   # widened, yet inside the metric's range


@pytest.mark.parametrize("grouped", [False, True])
def test_the_bootstrap_means_at_once_are_the_means_one_resample_at_a_time(grouped):
    """The bootstrap takes every resample's row mean at once; each equals, to the last bit, the row mean of that
    resample alone (unequal cells, cells of over 8 cases where numpy sums pairwise, rows in shuffled order,
    float32 values); no resamples give no means."""
    from humous_lite.evaluation.statistics import _draws, _row_mean, _row_means
    rng = np.random.default_rng(3)
    sizes = {("pelvis", 1): 3, ("pelvis", 25): 17, ("head", 1): 9, ("head", 25): 40, ("head", 100): 5}
    cells = [cell for cell, n in sizes.items() for _ in range(n)]
    order = rng.permutation(len(cells))
    joint, density = np.array([c[0] for c in cells])[order], np.array([c[1] for c in cells])[order]
    rows = np.sort(rng.choice(len(cells), 60, replace=False))
    group = joint if grouped else None
    draws = _draws(rows, density, np.random.default_rng(0), group, 50)
    assert draws.shape == (50, 60) and len(np.unique(draws)) > 30
    for values in (rng.random(len(cells)), (rng.random(len(cells)) < 0.3).astype(float),
                   rng.random(len(cells)).astype(np.float32)):
        at_once = _row_means(values, draws, rows, density, group)
        one_by_one = np.array([_row_mean(values, r, density, group) for r in draws])
        np.testing.assert_array_equal(at_once, one_by_one)
        assert np.std(at_once) > 0
    none = _draws(rows, density, np.random.default_rng(0), group, 0)
    assert none.shape == (0, 60) and _row_means(values, none, rows, density, group).shape == (0,)


def test_verdicts():
    assert ev.verdict({"value": -0.02, "ci95": [-0.03, -0.01]}, lower_is_better=True) == "holds"
    assert ev.verdict({"value": -0.02, "ci95": [-0.03, 0.01]}, lower_is_better=True) == "holds (not significant)"
    assert ev.verdict({"value": 0.02, "ci95": [0.01, 0.03]}, lower_is_better=True) == "reversed"
    assert ev.verdict({"value": 0.02, "ci95": [0.01, 0.03]}, lower_is_better=False) == "holds"
    assert ev.verdict({"value": 0.0, "ci95": [0.0, 0.0]}, lower_is_better=False).startswith("tie")
    assert ev.verdict({"value": -0.02, "ci95": [-0.02, -0.02], "resolvable": False}, lower_is_better=True).startswith("undecidable")
    assert ev.paper_holds("avg_err", ("table2", "full", "no_cycle")) == "yes (0.0371 vs 0.0399)"
    assert ev.paper_holds("foot_skating", ("table2", "no_initialization", "full")).startswith("no")


def test_bad_arguments():
    with pytest.raises(ValueError, match="profile: expected one of"):
        ev.evaluate("huge")
    for device in ("tpu", "meta", "cuda:x", ""):
        with pytest.raises(ValueError, match=rf"^device: expected cpu, cuda, cuda:N or mps, got {device!r}"):
            ev.evaluate("smoke", device=device)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"^device: 'cuda' asked for, but this machine has no CUDA device"):
            ev.evaluate("smoke", device="cuda")
    from dataclasses import replace
    smoke = ev.PROFILES["smoke"]
    with pytest.raises(ValueError, match=r"profile.refine.early_stop_tol: expected 0 in an evaluation .*got 0.01"):
        ev.evaluate(replace(smoke, refine=replace(smoke.refine, early_stop_tol=0.01)))
    with pytest.raises(ValueError, match=r"profile.joints: expected at least one single joint besides 'all', got \('all',\)"):
        ev.evaluate(replace(smoke, joints=("all",)))


def test_cluster_arguments_are_checked():
    from humous_lite.evaluation.cluster import dask_client
    for kw, msg in (({"workers": 0}, r"workers: expected an integer >= 1, got 0"),
                    ({"workers": True}, r"workers: expected an integer >= 1, got True"),
                    ({"workers": 2, "scheduler": "tcp://h:1"}, r"workers, scheduler: give one of them"),
                    ({"scheduler": " "}, r"scheduler: expected an address")):
        with pytest.raises(ValueError, match=msg), dask_client(**kw):
            pass
    with dask_client() as client:
        assert client is None   # the serial run
    pytest.importorskip("distributed")
    import socket
    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens there
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(ConnectionError, match=rf"^scheduler: no Dask scheduler answered at 'tcp://127.0.0.1:{port}' within 2 s"), \
            dask_client(scheduler=f"tcp://127.0.0.1:{port}", timeout=2):
        pass


def test_reproduce_refuses_update_readme_for_another_profile_before_running(monkeypatch, capsys):
    from humous_lite import cli, evaluation
    monkeypatch.setattr(evaluation, "evaluate", lambda *a, **k: pytest.fail("ran the evaluation"))
    assert cli.main(["reproduce", "--profile", "smoke", "--update-readme"]) == 2
    assert "--update-readme: the README's block holds the full profile's results; got --profile smoke" in capsys.readouterr().err


def test_reproduce_workers_reach_the_evaluation(monkeypatch, capsys):
    """``humous reproduce --workers 2`` hands evaluate() a client of two single-thread workers."""
    pytest.importorskip("distributed")
    from humous_lite import cli, evaluation
    seen = {}

    def fake(profile, client=None, **kw):
        info = client.scheduler_info()["workers"]
        seen.update(workers=len(info), threads=sorted(w["nthreads"] for w in info.values()))
        return {"cases": 0, "generation_seconds": {}, "wall_seconds": 0.0, "claims": []}
    monkeypatch.setattr(evaluation, "evaluate", fake)
    assert cli.main(["reproduce", "--profile", "smoke", "--workers", "2"]) == 0
    assert seen == {"workers": 2, "threads": [1, 1]}
    assert cli.main(["reproduce", "--profile", "smoke", "--workers", "0"]) == 2
    assert "workers: expected an integer >= 1, got 0" in capsys.readouterr().err


def test_reproduce_scheduler_connects_to_an_existing_cluster(monkeypatch):
    """``humous reproduce --scheduler ADDRESS`` hands evaluate() a client of the cluster at that address (here
    an in-process one, standing in for a cluster that dask-jobqueue started)."""
    distributed = pytest.importorskip("distributed")
    from humous_lite import cli, evaluation
    seen = {}

    def fake(profile, client=None, **kw):
        seen.update(address=client.scheduler.address, workers=len(client.scheduler_info()["workers"]),
                    run_by=evaluation._run_by(client))
        return {"cases": 0, "generation_seconds": {}, "wall_seconds": 0.0, "claims": []}
    monkeypatch.setattr(evaluation, "evaluate", fake)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        assert cli.main(["reproduce", "--profile", "smoke", "--scheduler", cluster.scheduler_address]) == 0
        assert seen == {"address": cluster.scheduler_address, "workers": 1,
                        "run_by": {"kind": "scheduler", "workers": 1, "scheduler": cluster.scheduler_address}}


@pytest.mark.slow
def test_the_cost_estimate_counts_what_is_left_to_make():
    """Sample-iterations = refined cases x iterations over the chunks still to make; minutes follow from the
    timed seconds per sample-iteration, and perfect scaling divides them by the workers."""
    from humous_lite.weights import zoo
    from humous_lite.evaluation.methods import METHODS
    profile = ev.PROFILES["smoke"]
    cases = ev.load_cases(profile, zoo.load_evaluator().meta["train_config"]["data"])
    refining = [m for m in profile.methods if METHODS[m][1] == "refine"]
    todo = [(m, idx) for m in profile.methods for idx in ev.chunks(cases, profile.chunk)]
    c = ev.cost_estimate(profile, cases, todo, workers=2)
    assert c["pending_sample_iterations"] == len(refining) * len(cases["caption"]) * profile.refine.steps
    assert c["seconds_per_sample_iteration"] > 0 and c["refining_methods"] == len(refining)
    assert c["serial_minutes"] == pytest.approx(c["pending_sample_iterations"] * c["seconds_per_sample_iteration"] / 60, rel=0.01, abs=0.1)
    assert c["perfect_scaling_minutes"] == pytest.approx(c["serial_minutes"] / 2, abs=0.1)
    half = ev.cost_estimate(profile, cases, [t for t in todo if t[0] == refining[0]])
    assert half["pending_sample_iterations"] == len(cases["caption"]) * profile.refine.steps


def test_data_on_another_scale_is_refused(tmp_path):
    """``--data``: a folder whose Mean/Std are not the checkpoints' is refused by name (the data stub has its own)."""
    from humous_lite.data import stub_path
    with pytest.raises(ValueError, match=r"^data: .*Mean.npy / Std.npy differ .*the checkpoint '\w+'"):
        ev.check_statistics(str(stub_path()))
    with pytest.raises(FileNotFoundError, match=r"^data: expected a HumanML3D folder with Mean.npy"):
        ev.check_statistics(str(tmp_path))
    ev.check_statistics("synthetic:2000:1")  # the checkpoints' own data


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    return out, ev.evaluate("smoke", out=out, progress=False)


@pytest.mark.slow
def test_smoke_run_writes_every_output(smoke):
    out, res = smoke
    for name in ("results.json", "table1.csv", "table2.csv", "tables.md", "error_vs_density.png", "skating_vs_error.png",
                 "claims_forest.png"):
        assert (out / name).stat().st_size > 100, name
    stored = json.loads((out / "results.json").read_text())
    assert stored["clock"] == ("cpu" if torch.get_num_threads() == 1 else "wall")   # the serial run's one clock
    assert set(stored["table1"]) == {"ours", "ours_paper_loss", "omnicontrol_lite", "dno_lite", "real"}
    assert set(stored["table1"]["ours"]) == {"pelvis", "All", "all_at_once"}
    assert stored["table1"]["ours"]["All"] == stored["table1"]["ours"]["pelvis"] | {"n": 2}  # one single joint here
    assert all("detectable" in c["difference"] for c in stored["claims"])
    assert stored["code_version"] == ev.code_version()  # which generating code made these motions
    assert stored["chunks"] == {"total": len(ev.PROFILES["smoke"].methods), "made_now": len(ev.PROFILES["smoke"].methods)}
    md = (out / "tables.md").read_text()
    for label in ("OmniControl-lite", "DNO-lite", "w/o cycle", "w/o spatial", "w/o initialization", "w/o regularization"):
        assert label in md
    real = res["table2"]["real"]
    assert real["avg_err"]["value"] == 0 and real["foot_skating"]["value"] < 0.05  # ground truth meets its own hint
    assert {c["id"] for c in res["claims"]} == {c[0] for c in ev.CLAIMS}
    assert all(np.isfinite(res["table2"][m]["avg_err"]["value"]) for m in res["table2"])


@pytest.mark.slow
def test_smoke_run_resumes_from_partial_results(smoke):
    out, res = smoke
    partial = sorted((out / "partial").glob("*.npz"))
    assert len(partial) == len(ev.PROFILES["smoke"].methods)   # 4 cases: one chunk per method
    stamps = {p: p.stat().st_mtime_ns for p in partial}
    victim = out / "partial" / "ours-000.npz"
    np.savez(victim, **(dict(np.load(victim)) | {"fingerprint": np.array("stale")}))  # a chunk from another run
    victim_stamp = victim.stat().st_mtime_ns
    again = ev.evaluate("smoke", out=out, progress=False)
    for p in partial:
        if p != victim:
            assert p.stat().st_mtime_ns == stamps[p], f"{p.name} was regenerated"
    assert victim.stat().st_mtime_ns != victim_stamp  # the stale chunk was generated again ...
    assert again["chunks"]["made_now"] == 1 and "resumed: the last session made 1 of its" in ev.readme_block(again)
    # ... to float round-off (two threads reduce in varying order: repeated calls differ by about 4e-7 m)
    a, b = again["table1"]["ours"]["all_at_once"]["avg_err"], res["table1"]["ours"]["all_at_once"]["avg_err"]
    assert a["value"] == pytest.approx(b["value"], abs=1e-5) and a["ci95"] == pytest.approx(b["ci95"], abs=1e-5)


@pytest.mark.slow
def test_a_two_worker_dask_cluster_gives_the_serial_results(smoke, tmp_path):
    """The chunks as tasks of a local 2-worker cluster (one thread each): the same motions and tables as the
    serial run, to float round-off (one thread and two reduce in different orders)."""
    distributed = pytest.importorskip("distributed")
    out, res = smoke
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        par = ev.evaluate("smoke", out=tmp_path, progress=False, client=client)
    assert par["workers"] == 2 and res["workers"] == 0
    assert par["run_by"] == {"kind": "local cluster", "workers": 2, "scheduler": None} and res["run_by"]["kind"] == "serial"
    for m in ev.PROFILES["smoke"].methods:
        a, b = (np.load(d / "partial" / f"{m}-000.npz")["joints"] for d in (out, tmp_path))
        np.testing.assert_allclose(b, a, atol=1e-5, err_msg=m)
    rows = [(("table1", m, s), cols) for m, by in res["table1"].items() for s, cols in by.items()]
    rows += [(("table2", m), cols) for m, cols in res["table2"].items()]
    for where, cols in rows:
        other = par[where[0]][where[1]] if len(where) == 2 else par[where[0]][where[1]][where[2]]
        for metric, v in cols.items():
            if isinstance(v, dict):
                got = other[metric]
                assert got["value"] == pytest.approx(v["value"], abs=1e-4, nan_ok=True), (where, metric)
                assert got["ci95"] == pytest.approx(v["ci95"], abs=1e-4, nan_ok=True), (where, metric)
    assert [c["verdict"] for c in par["claims"]] == [c["verdict"] for c in res["claims"]]


@pytest.mark.slow
def test_every_departure_is_in_one_list_and_the_readme_states_each(smoke):
    """t_thre, the inversion's start, the foot term and Eq. 10's junction target in the package's list, the
    iteration count in the profile's; the README's block states all of them in those words."""
    from humous_lite.evaluation.departures import departures
    d = departures()
    assert {"t_thre", "inversion_start", "foot_term", "junction_target", "stop_below"} <= set(d)
    full = ev.departures(ev.PROFILES["full"])
    assert "40 refinement iterations (paper: 400), warm-up 10" in full
    assert {d["t_thre"], d["inversion_start"], d["foot_term"], d["stop_below"]} <= set(full)
    _, res = smoke
    block = ev.readme_block(res)
    for sentence in list(d.values()) + res["departures"]:
        assert sentence in block, sentence


def test_readme_tables_are_generated_from_the_stored_results(tmp_path):
    repo = ev.REPO
    stored = repo / "results" / "full" / "results.json"
    if not stored.is_file():
        pytest.skip("results/full/results.json not shipped in this checkout")
    budget = ev.reports.load_budget(stored.parent)
    block = ev.readme_block(json.loads(stored.read_text()), budget)
    assert block in (repo / "README.md").read_text(), "README's tables differ from results/full: run humous readme"
    assert (repo / "RESULTS.md").read_text() == ev.results_page(json.loads(stored.read_text()), budget), "RESULTS.md is stale: run humous readme"
    readme = tmp_path / "README.md"
    readme.write_text("intro\n" + ev.README_BEGIN + "\nold\n" + ev.README_END + "\nrest\n")
    ev.update_readme(json.loads(stored.read_text()), readme)
    assert readme.read_text() == "intro\n" + block + "\nrest\n"
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="no generated block"):
        ev.update_readme({}, readme)


def test_the_readme_takes_only_the_full_profile(tmp_path):
    """A smoke run's tables never land in the README's results:full block or RESULTS.md."""
    readme = tmp_path / "README.md"
    readme.write_text("intro\n" + ev.README_BEGIN + "\nold\n" + ev.README_END + "\n")
    with pytest.raises(ValueError, match="expected the full profile's results .* got the 'smoke' profile's"):
        ev.update_readme({"profile": {"name": "smoke"}}, readme)
    assert readme.read_text().count("old") == 1 and not (tmp_path / "RESULTS.md").exists()


def test_code_version_follows_the_generating_code(tmp_path):
    """A stored chunk's fingerprint includes the code that made it: editing refinement changes the version."""
    import shutil
    root = tmp_path / "pkg"
    for name in ev.GENERATING_CODE:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ev.PACKAGE / name, root / name)
    before = ev.code_version(root)
    assert before == ev.code_version() and len(before) == 16
    (root / "sampling/refine.py").write_text((root / "sampling/refine.py").read_text() + "\n# changed\n")
    assert ev.code_version(root) != before


@pytest.mark.parametrize("data, match", [("", r"data: expected"), ("synthetic:abc:1", r"data: expected"),
                                         ("/nonexistent/HumanML3D", r"data: expected .* not there")])
def test_evaluate_refuses_bad_data_before_making_its_folder(tmp_path, data, match):
    out = tmp_path / "results"
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        ev.evaluate("smoke", out=out, data=data, progress=False)
    assert not out.exists()


def test_a_chunk_on_one_cpu_thread_counts_its_own_cpu_time_not_the_wall(monkeypatch):
    """One torch thread: a chunk counts the CPU time it spent (a busy loop) and not the time it waited (a
    sleep, what another job sharing the cores looks like); with two threads it is timed by the wall clock."""
    import time
    from humous_lite.evaluation import generation

    def works_then_waits(method, captions, lengths, hint, config, **kw):
        t = time.thread_time()
        while time.thread_time() - t < 0.3:   # 0.3 s of this thread's CPU, however busy the cores are
            pass
        time.sleep(0.5)
        return torch.zeros(len(captions), int(lengths.max()), 22, 3)
    monkeypatch.setattr(generation, "generate", works_then_waits)
    lengths, hint = torch.tensor([8, 6]), torch.zeros(2, 8, 22, 3)
    before = torch.get_num_threads()
    try:
        joints, seconds, clock = generation.generate_chunk("ours", ["a", "b"], lengths, hint, None, [0, 1], threads=1)
        assert joints.shape == (2, 8, 22, 3) and clock == "cpu" and 0.3 <= seconds < 0.6, seconds
        _, seconds, clock = generation.generate_chunk("ours", ["a", "b"], lengths, hint, None, [0, 1], threads=2)
        assert clock == "wall" and seconds >= 0.8, seconds
    finally:
        torch.set_num_threads(before)
    assert generation.clock_of("cpu", 1) == "cpu" and generation.clock_of("cuda:0", 1) == "wall"


def test_the_provenance_names_the_clock_the_chunks_were_timed_with():
    from humous_lite.evaluation.reports import _provenance
    base = {"profile": {"name": "full"}, "machine": "m", "threads": 2, "workers": 2, "date": "d", "cases": 3,
            "wall_seconds": 60.0, "generation_seconds": {"ours": 120.0, "dno_lite": 60.0}}
    assert "3 CPU-minutes to generate (every chunk's CPU time" in _provenance({**base, "clock": "cpu"})
    assert "3 worker-minutes to generate (every chunk's time," in _provenance(base)   # runs before the clock key
