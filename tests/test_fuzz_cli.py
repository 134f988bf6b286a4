"""Hostile command lines: every bad value of every ``humous`` subcommand gets one line naming the flag as
typed, the expected form and the value (exit code 2), before any work; nothing is written."""
from __future__ import annotations

import errno
import json
import socket
import time

import pytest

from humous_lite import cli
from humous_lite.cli import main

class WorkStarted(BaseException):
    """Raised by every expensive entry point: a row that reaches one did work before its check."""


@pytest.fixture
def no_work(monkeypatch):
    """Every function that starts real work (generation, training, notebooks, evaluation, a cluster) refuses."""
    from humous_lite.workshop import doctor, full_check, handout, html_export, runner
    from humous_lite import evaluation
    from humous_lite.weights import recipes
    from humous_lite.data import synthetic
    from humous_lite.evaluation import reports

    def refuse(*a, **k):
        raise WorkStarted

    for module, name in [(synthetic, "generate_dataset"), (doctor, "speed"), (full_check, "fingerprint"),
                         (runner, "run_notebooks"), (full_check, "run_notebooks"), (evaluation, "evaluate"),
                         (recipes, "train_recipe"), (recipes, "train_evaluator"), (html_export, "to_html"),
                         (html_export, "vendor_widgets"), (handout, "student_copy"), (reports, "write_text")]:
        monkeypatch.setattr(module, name, refuse)
    try:
        import distributed
    except ImportError:  # the optional extra: no cluster can start anyway
        return
    monkeypatch.setattr(distributed, "LocalCluster", refuse)


@pytest.fixture
def places(tmp_path):
    """Paths the rows refer to: a file, an empty folder, a folder of (fake) executed notebooks, a new path."""
    (tmp_path / "file").write_text("mine")
    (tmp_path / "empty").mkdir()
    (tmp_path / "executed").mkdir()
    (tmp_path / "executed" / "00_intro.ipynb").write_text("{}")
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "notes.md").write_text("mine")
    (tmp_path / "list.json").write_text("[]")
    (tmp_path / "smoke.json").write_text(json.dumps({k: {"name": "smoke"} for k in cli.RESULTS_KEYS}))
    (tmp_path / "hollow.json").write_text(json.dumps({k: {"name": "full"} for k in cli.RESULTS_KEYS}))
    return {"file": tmp_path / "file", "empty": tmp_path / "empty", "executed": tmp_path / "executed",
            "new": tmp_path / "new", "ds": tmp_path / "ds", "list": tmp_path / "list.json",
            "smoke": tmp_path / "smoke.json", "hollow": tmp_path / "hollow.json", "tmp": tmp_path}


def _run(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own checks (types, choices)
        rc = e.code
    return rc, capsys.readouterr().err


NEGATIVE, ZERO, NOT_INT, UNDER_FILE, IS_FILE, IS_FOLDER, MISSING, UNKNOWN, MALFORMED, ABSURD, EMPTY, CLASH = (
    "negative", "zero", "non-integer", "path under a file", "a file for a folder", "a folder for a file",
    "missing", "unknown name", "malformed", "absurd", "empty", "clash")

# (subcommand, flag as typed, class, argv with {places}, what the message must hold besides the flag)
ROWS = [
    ("data", "--num", ZERO, "data --out {new} --num 0", "expected a number of motions >= 1, got 0"),
    ("data", "--num", NEGATIVE, "data --out {new} --num -1", "expected a number of motions >= 1, got -1"),
    ("data", "--num", NOT_INT, "data --out {new} --num 2.5", "invalid int value: '2.5'"),
    ("data", "--num", ABSURD, "data --out {new} --num 1000000000000", "fits the disk"),
    ("data", "--seed", NEGATIVE, "data --out {new} --num 2 --seed -1", "expected an integer >= 0, got -1"),
    ("data", "--seed", NOT_INT, "data --out {new} --num 2 --seed abc", "invalid int value: 'abc'"),
    ("data", "--split", ZERO, "data --out {new} --num 2 --split 0,0,1", "train fraction"),
    ("data", "--split", ABSURD, "data --out {new} --num 4 --split 0.1,0.4,0.5", "got '0.1,0.4,0.5'"),
    ("data", "--split", MALFORMED, "data --out {new} --num 2 --split 0.5,0.5", "got '0.5,0.5'"),
    ("data", "--out", UNDER_FILE, "data --out {file}/sub --num 2", "under the file"),
    ("data", "--out", IS_FILE, "data --out {file} --num 2", "which is a file"),
    ("data", "--out", EMPTY, "data --out '' --num 2", "expected a dataset folder"),
    ("data", "--overwrite", CLASH, "data --out {ds} --num 2", "pass --overwrite"),
    ("notebooks", "--timeout", ZERO, "notebooks --out {new} --timeout 0", "expected an integer >= 1, got 0"),
    ("notebooks", "--timeout", NEGATIVE, "notebooks --out {new} --timeout -5", "expected an integer >= 1, got -5"),
    ("notebooks", "--timeout", NOT_INT, "notebooks --out {new} --timeout 1.5", "invalid int value: '1.5'"),
    ("notebooks", "--only", UNKNOWN, "notebooks --out {new} --only zz", "got 'zz'"),
    ("notebooks", "--only", EMPTY, "notebooks --out {new} --only ,", "got ','"),
    ("notebooks", "--only", EMPTY, "notebooks --out {new} --only ''", "got ''"),
    ("notebooks", "--out", EMPTY, "notebooks --out ''", "expected a folder path, got ''"),
    ("notebooks", "--out", UNDER_FILE, "notebooks --out {file}/nb", "under the file"),
    ("notebooks", "--out", IS_FILE, "notebooks --out {file}", "which is a file"),
    ("notebooks", "--profile", UNKNOWN, "notebooks --profile medium", "invalid choice: 'medium'"),
    ("verify-full", "--timeout", ZERO, "verify-full --out {new} --timeout 0", "expected an integer >= 1, got 0"),
    ("verify-full", "--timeout", NOT_INT, "verify-full --out {new} --timeout x", "invalid int value: 'x'"),
    ("verify-full", "--out", UNDER_FILE, "verify-full --out {file}/v", "under the file"),
    ("export-html", "--executed", MISSING, "export-html --executed {new} --out {tmp}/h", "which is not there"),
    ("export-html", "--executed", IS_FILE, "export-html --executed {file} --out {tmp}/h", "which is a file"),
    ("export-html", "--executed", EMPTY, "export-html --executed {empty} --out {tmp}/h", "holds no notebooks"),
    ("export-html", "--only", UNKNOWN, "export-html --executed {executed} --only 05 --out {tmp}/h", "got '05'"),
    ("export-html", "--out", UNDER_FILE, "export-html --executed {executed} --out {file}/h", "under the file"),
    ("export-html", "--out", IS_FILE, "export-html --executed {executed} --out {file}", "which is a file"),
    ("export-html", "--out", CLASH, "export-html --executed {executed} --out {ds}", "not empty"),
    ("handout", "--out", UNDER_FILE, "handout --out {file}/h", "under the file"),
    ("handout", "--out", IS_FILE, "handout --out {file}", "which is a file"),
    ("handout", "--out", EMPTY, "handout --out ''", "expected a folder path, got ''"),
    ("handout", "--out", CLASH, "handout --out {ds}", "not empty"),
    ("handout", "--only", UNKNOWN, "handout --out {new} --only zz", "got 'zz'"),
    ("handout", "--only", EMPTY, "handout --out {new} --only ''", "got ''"),
    ("readme", "--results", MISSING, "readme --results '{{}}'", "got '{}', which is not there"),
    ("readme", "--results", IS_FOLDER, "readme --results {empty}", "which is a folder"),
    ("readme", "--results", MALFORMED, "readme --results {file}", "which is not JSON"),
    ("readme", "--results", MALFORMED, "readme --results {list}", "holds a list"),
    ("readme", "--results", UNKNOWN, "readme --results {smoke}", "the 'smoke' profile's results"),
    ("readme", "--results", MALFORMED, "readme --results {hollow}", "which does not render"),
    ("zoo-train", "NAME", UNKNOWN, "zoo-train nope", "mdm_t2m, mdm_t2m_base"),
    ("zoo-train", "--profile", UNKNOWN, "zoo-train mdm_t2m --profile medium", "invalid choice: 'medium'"),
    ("zoo-train", "--out", UNDER_FILE, "zoo-train mdm_t2m --profile smoke --out {file}/x.pt", "under the file"),
    ("zoo-train", "--out", IS_FOLDER, "zoo-train mdm_t2m --profile smoke --out {empty}", "which is a folder"),
    ("zoo-train", "--out", CLASH, "zoo-train evaluator --profile smoke --out {new}.pt", "got it with evaluator"),
    ("zoo-train", "--resume", CLASH, "zoo-train evaluator --profile smoke --resume", "got it with evaluator"),
    ("reproduce", "--workers", ZERO, "reproduce --profile smoke --workers 0", "expected an integer >= 1, got 0"),
    ("reproduce", "--workers", NEGATIVE, "reproduce --profile smoke --workers -3", "expected an integer >= 1, got -3"),
    ("reproduce", "--workers", NOT_INT, "reproduce --profile smoke --workers two", "invalid int value: 'two'"),
    ("reproduce", "--workers", ABSURD, "reproduce --profile smoke --workers 100000", "got 100000"),
    ("reproduce", "--scheduler", MALFORMED, "reproduce --profile smoke --scheduler 'not an address'",
     "expected an address such as 'tcp://host:8786' (a Dask scheduler's), got 'not an address'"),
    ("reproduce", "--scheduler", MALFORMED, "reproduce --profile smoke --scheduler tcp://host", "got 'tcp://host'"),
    ("reproduce", "--scheduler", ABSURD, "reproduce --profile smoke --scheduler tcp://host:99999", "got 'tcp://host:99999'"),
    ("reproduce", "--scheduler", EMPTY, "reproduce --profile smoke --scheduler ''", "got ''"),
    ("reproduce", "--scheduler", CLASH, "reproduce --profile smoke --workers 2 --scheduler tcp://a:1", "--workers"),
    ("reproduce", "--data", MALFORMED, "reproduce --profile smoke --data synthetic:abc:1", "got 'synthetic:abc:1'"),
    ("reproduce", "--data", MALFORMED, "reproduce --profile smoke --data synthetic:5", "got 'synthetic:5'"),
    ("reproduce", "--data", ZERO, "reproduce --profile smoke --data synthetic:0:1", "got 'synthetic:0:1'"),
    ("reproduce", "--data", NEGATIVE, "reproduce --profile smoke --data synthetic:5:-1", "got 'synthetic:5:-1'"),
    ("reproduce", "--data", MISSING, "reproduce --profile smoke --data {new}", "which is not there"),
    ("reproduce", "--data", IS_FILE, "reproduce --profile smoke --data {file}", "which is a file"),
    ("reproduce", "--data", EMPTY, "reproduce --profile smoke --data {empty}", "lacks Mean.npy"),
    ("reproduce", "--data", EMPTY, "reproduce --profile smoke --data ''", "got ''"),
    ("reproduce", "--device", UNKNOWN, "reproduce --profile smoke --device tpu", "expected cpu, cuda, cuda:N or mps, got 'tpu'"),
    ("reproduce", "--out", UNDER_FILE, "reproduce --profile smoke --out {file}/r", "under the file"),
    ("reproduce", "--out", IS_FILE, "reproduce --profile smoke --out {file}", "which is a file"),
    ("reproduce", "--out", EMPTY, "reproduce --profile smoke --out ''", "expected a folder path, got ''"),
    ("reproduce", "--update-readme", CLASH, "reproduce --profile smoke --update-readme", "got --profile smoke"),
    ("reproduce", "--profile", UNKNOWN, "reproduce --profile huge", "invalid choice: 'huge'"),
    ("doctor", "--bogus", UNKNOWN, "doctor --bogus", "unrecognized arguments: --bogus"),
    ("humous", "command", UNKNOWN, "nope", "invalid choice: 'nope'"),
]


@pytest.mark.parametrize("command, flag, kind, argv, must", ROWS, ids=[f"{r[0]} {r[1]} {r[2]}" for r in ROWS])
def test_a_bad_value_is_one_line_naming_its_flag(no_work, places, capsys, command, flag, kind, argv, must):
    import shlex
    before = {p: p.read_bytes() if p.is_file() else sorted(p.iterdir()) for p in places["tmp"].iterdir()}
    rc, err = _run(capsys, shlex.split(argv.format(**places)))
    assert rc == 2, err
    assert err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err, err
    assert flag in err.split("error:", 1)[1], err
    assert must in err, err
    assert not places["new"].exists() and not (places["tmp"] / "h").exists()
    assert {p: p.read_bytes() if p.is_file() else sorted(p.iterdir()) for p in places["tmp"].iterdir()} == before


def test_the_flag_not_the_python_argument_is_named(no_work, places, capsys):
    """Messages raised by the library ("root:", "overwrite=True") come back in the command line's words."""
    rc, err = _run(capsys, ["data", "--out", str(places["ds"]), "--num", "2"])
    assert rc == 2 and err.startswith("humous data: error: --out: ") and "overwrite=True" not in err
    rc, err = _run(capsys, ["export-html", "--executed", str(places["executed"]), "--out", str(places["ds"])])
    assert rc == 2 and err.startswith(f"humous export-html: error: --out: {places['ds']} is not empty")


def test_a_full_disk_is_one_line(monkeypatch, places, capsys):
    from humous_lite.data import synthetic

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(places["new"] / "Mean.npy"))
    monkeypatch.setattr(synthetic, "build_dataset", full)
    rc, err = _run(capsys, ["data", "--out", str(places["new"]), "--num", "2"])
    assert rc == 2 and err == f"humous data: error: cannot write {places['new'] / 'Mean.npy'}: No space left on device\n"


def test_a_scheduler_that_does_not_answer_fails_in_seconds(no_work, capsys):
    pytest.importorskip("distributed")
    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens there
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    t = time.perf_counter()
    rc, err = _run(capsys, ["reproduce", "--profile", "smoke", "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert rc == 2 and f"--scheduler: no Dask scheduler answered at 'tcp://127.0.0.1:{port}' within 5 s" in err, err
    assert time.perf_counter() - t < 30


@pytest.mark.parametrize("kw", [{"timeout": 0}, {"connect_timeout": -1}, {"connect_timeout": float("nan")},
                                {"timeout": float("inf")}, {"connect_timeout": "5"}])
def test_cluster_waits_are_positive_seconds(kw):
    from humous_lite.evaluation.cluster import dask_client
    name = next(iter(kw))
    with pytest.raises(ValueError, match=rf"^{name}: expected seconds > 0, got"), dask_client(scheduler="tcp://h:1", **kw):
        pass


def test_scheduler_addresses_of_every_transport_pass_the_form_check():
    from humous_lite.evaluation.cluster import check_address
    for address in ["tcp://head:8786", "head:8786", "tls://10.0.0.1:8786", "tcp://[::1]:8786", "inproc://10.0.0.1/5/1"]:
        assert check_address(address) == address
    for address in ["not an address", "tcp://head", "head:0", "tcp://head:70000", "", None, 8786]:
        with pytest.raises(ValueError, match=r"^scheduler: expected an address such as 'tcp://host:8786'"):
            check_address(address)


@pytest.mark.parametrize("spec", ["synthetic:abc:1", "synthetic:0:1", "synthetic:5:-1", "synthetic:5", "synthetic:1:2:3",
                                  "", None, 3])
def test_a_malformed_data_spec_names_data_from_python(spec, tmp_path):
    from humous_lite.data.spec import check_data, resolve_data
    for call in (lambda: resolve_data(spec, cache_root=tmp_path), lambda: check_data(spec)):
        with pytest.raises(ValueError, match=r"^data: expected a HumanML3D folder or 'synthetic:<num motions >= 1>:"):
            call()
    assert not any(tmp_path.iterdir())


def test_a_data_spec_names_the_argument_it_came_as(tmp_path):
    from humous_lite.data.spec import check_data, parse_synthetic
    assert parse_synthetic("synthetic:2000:1") == (2000, 1) and parse_synthetic(str(tmp_path)) is None
    assert check_data(str(tmp_path)) == str(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"^--data: .*, which is not there$"):
        check_data(str(tmp_path / "nope"), "--data")
    with pytest.raises(FileNotFoundError, match=r"^train_config.data: .*which lacks Mean.npy, Std.npy, new_joint_vecs, "
                                                r"texts, train.txt$"):
        check_data(str(tmp_path), "train_config.data", split="train")
