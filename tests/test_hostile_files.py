"""Hostile folders: a commit journal, a temporary-looking name or a stray file in a folder the user shares
never makes the package write, move or delete anything but its own files; bad files get one clear line."""
import errno
import importlib.util
import io
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from humous_lite import atomic
from humous_lite.weights import zoo
from humous_lite.atomic import (JOURNAL, JOURNAL_NAME, SMALL_BYTES, BusyError, JournalError, JournalWarning, StateError,
                                StateWarning, atomic_path, recover, state_dir, sweep, write_text)
from humous_lite.weights.io import CheckpointError, load_checkpoint, save_checkpoint, sidecar
from humous_lite.cli import main
from humous_lite.data import humanml3d
from humous_lite.data.synthetic import build_dataset, generate_dataset
from humous_lite.export import save_bvh, save_glb
from humous_lite.workshop.handout import write_handouts
from humous_lite.models.mdm import MDM, MDMConfig
from humous_lite.scene.rooms import export_glb, furnished_room
from humous_lite.text import file_sha256
from humous_lite.viz.video import save_animation

pytestmark = pytest.mark.filterwarnings("ignore:Animation was deleted")  # save_animation refused before it renders
MINE = b"mine\n"
STUB = Path(__file__).resolve().parents[1] / "data_stubs" / "humanml3d"
TOKEN = "0123456789abcdef"
GONE = 4194305  # above Linux's largest pid_max: the pid of a writer that is not running


@pytest.fixture(autouse=True)
def private_state(tmp_path, monkeypatch):
    """Each test has its own private state folder (journal key, temporaries' registry, locks)."""
    monkeypatch.setenv("HUMOUS_STATE_DIR", str(tmp_path / "state"))


@pytest.fixture
def share(tmp_path):
    """A folder the user downloaded, and a file of theirs outside it."""
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / ".bashrc").write_bytes(MINE)
    (tmp_path / "share").mkdir()
    return tmp_path / "share"


def victim(share: Path) -> Path:
    return share.parent / "home" / ".bashrc"


def _joints(n=4) -> np.ndarray:
    return np.load(sorted((STUB / "new_joints").glob("*.npy"))[0])[:n].astype(np.float64)


def _sign(share: Path, renames, pid: int = GONE) -> str:
    """A journal as this package writes it (its writer, ``pid`` on this host, gone unless told otherwise)."""
    body = {"version": 2, "folder": str(share.resolve()), "host": atomic._HOST, "pid": pid, "renames": renames}
    return json.dumps({**body, "mac": atomic._sign(atomic._key(create=True), body),
                       "hint": {"state": str(state_dir()), "host": atomic._HOST, "pid": pid}})


class Blocked(BaseException):
    """Raised in a call that blocked (not an OSError: no ``except OSError`` in the package may swallow it)."""


def _promptly(fn, seconds: float = 5.0):
    """``fn()``, or :class:`Blocked` if it blocks (on a FIFO, say) for ``seconds``."""
    def alarm(*_):
        raise Blocked(f"blocked for {seconds} s")
    before = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        return fn()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, before)


# ------------------------------------------------------------------------------------------ journals
def plant(share: Path, kind: str) -> Path:
    """A journal of ``kind`` that, replayed, would overwrite the victim; returns the journal."""
    (share / "README").write_text("evil\n")
    journal = share / JOURNAL
    if kind == "absolute":
        journal.write_text(json.dumps([["README", str(victim(share))]]))
    elif kind == "relative":
        journal.write_text(json.dumps([["README", "../home/.bashrc"]]))
    elif kind == "symlink":  # a link in the folder that leads out of it
        (share / "out").symlink_to(victim(share).parent, target_is_directory=True)
        journal.write_text(json.dumps([["README", "out/.bashrc"]]))
    elif kind == "malformed":
        journal.write_text('{"renames": [["README"')
    elif kind == "journal-link":  # the journal itself is a link to one outside
        (share.parent / "elsewhere.json").write_text(json.dumps([["README", "../home/.bashrc"]]))
        journal.symlink_to(share.parent / "elsewhere.json")
    elif kind == "forged":  # the signed form, with a signature of its own making
        journal.write_text(json.dumps({"version": 1, "folder": str(share.resolve()), "mac": "0" * 64,
                                       "renames": [[f".bashrc.tmp1-{TOKEN}", ".bashrc", "0" * 64]]}))
    elif kind == "signed-escape":  # even a journal signed with this user's key may name only files of its folder
        journal.write_text(_sign(share, [["README", "../home/.bashrc", file_sha256(share / "README")]]))
    elif kind == "signed-link":  # ... and its temporary must be the plain file it wrote, not a link out
        (share / f".README.tmp1-{TOKEN}").symlink_to(victim(share))
        journal.write_text(_sign(share, [[f".README.tmp1-{TOKEN}", "README", file_sha256(victim(share))]]))
    elif kind == "signed-not-temp":  # ... and rename only its own temporaries, not one file of the folder onto another
        journal.write_text(_sign(share, [["README", "model.pt", file_sha256(share / "README")]]))
    elif kind == "copied":  # a genuine journal, signed for another folder
        journal.write_text(_sign(share.parent / "home", [[f".bashrc.tmp1-{TOKEN}", ".bashrc", "0" * 64]]))
    elif kind == "signed-hardlink":  # ... whose temporary is a hard link to a file elsewhere, with its checksum
        os.link(victim(share), share / f".README.tmp1-{TOKEN}")
        journal.write_text(_sign(share, [[f".README.tmp1-{TOKEN}", "README", file_sha256(victim(share))]]))
    elif kind.startswith("signed-"):  # the path cases above, signed with this user's key: the path checks refuse them
        (share / f"..bashrc.tmp1-{TOKEN}").write_text("evil\n")
        if kind == "signed-symlink":
            (share / "out").symlink_to(victim(share).parent, target_is_directory=True)
        target = {"signed-absolute": str(victim(share)), "signed-relative": "../home/.bashrc",
                  "signed-symlink": "out/.bashrc"}[kind]
        journal.write_text(_sign(share, [[f"..bashrc.tmp1-{TOKEN}", target, file_sha256(share / "README")]]))
    return journal


REASONS = {"signed-absolute": "is not a temporary of a file in this folder", "signed-relative": "is not a temporary of",
           "signed-symlink": "is not a temporary of", "signed-hardlink": "is not the file this package wrote",
           "absolute": "malformed", "relative": "malformed", "symlink": "malformed", "malformed": "unreadable"}


def _model_file(share: Path) -> Path:
    return save_checkpoint(share / "model.pt", {"weights": {"a": torch.zeros(2)}, "kind": "evaluator"})


def _export(share, monkeypatch):
    monkeypatch.setattr(zoo, "CHECKPOINTS", share)
    monkeypatch.setattr(zoo, "MANIFEST", share / "manifest.json")
    payload = {"kind": "evaluator", "weights": {"a": torch.ones(2)}, "model_config": {}, "history": [{"loss": 1.0}],
               "train_config": {"data": "x", "seed": 0, "steps": 1}, "seconds": 1.0,
               "mean": np.zeros(263, np.float32), "std": np.ones(263, np.float32)}
    zoo.export_evaluator(payload, where="test")


ENTRIES = {
    "load_checkpoint": lambda share, mp: load_checkpoint(share / "model.pt"),
    "zoo.load(path=)": lambda share, mp: zoo.load(path=share / "model.pt"),
    "load_evaluator(path=)": lambda share, mp: zoo.load_evaluator(path=share / "model.pt"),
    "write_text": lambda share, mp: write_text(share / "diary.txt", "x"),
    "save_checkpoint": lambda share, mp: save_checkpoint(share / "new.pt", {"w": torch.zeros(1)}),
    "zoo.export": _export,
    "save_bvh": lambda share, mp: save_bvh(_joints(), share / "m.bvh"),
    "save_glb": lambda share, mp: save_glb(_joints(), share / "m.glb"),
    "export_glb": lambda share, mp: export_glb(furnished_room(), share / "room.glb"),
    "save_animation": lambda share, mp: save_animation(_joints(2), share / "m.gif", size=0.5, dpi=20),
    "write_handouts": lambda share, mp: write_handouts(share / "h", only="02"),
}


def _refused(share, monkeypatch, kind, entry):
    model = _model_file(share).read_bytes()
    journal = plant(share, kind)
    before = sorted(p.name for p in share.iterdir())
    with pytest.raises(JournalError) as e:
        ENTRIES[entry](share, monkeypatch)
    message = str(e.value)
    assert "\n" not in message and message.startswith(f"{journal}: refusing to replay this commit journal")
    assert REASONS.get(kind, "") in message, message
    assert victim(share).read_bytes() == MINE
    assert (share / "README").read_text() == "evil\n" and os.path.lexists(journal)  # nothing was changed
    assert sorted(p.name for p in share.iterdir()) == before and (share / "model.pt").read_bytes() == model


@pytest.mark.parametrize("entry", ENTRIES)
@pytest.mark.parametrize("kind", ["absolute", "relative", "symlink", "malformed", "signed-absolute", "signed-relative",
                                  "signed-symlink"])
def test_a_planted_journal_is_refused_by_every_loader_and_writer(share, monkeypatch, kind, entry):
    _refused(share, monkeypatch, kind, entry)


@pytest.mark.parametrize("entry", ["load_checkpoint", "write_text"])
@pytest.mark.parametrize("kind", ["journal-link", "forged", "signed-escape", "signed-link", "signed-not-temp", "copied",
                                  "signed-hardlink"])
def test_no_journal_is_replayed_unless_this_package_signed_it_for_its_folder(share, monkeypatch, kind, entry):
    _refused(share, monkeypatch, kind, entry)
    assert os.path.lexists(share / f".README.tmp1-{TOKEN}") == (kind in ("signed-link", "signed-hardlink"))


def test_a_signed_journal_replaces_a_link_in_its_folder_not_what_it_points_to(share):
    (share / "model.pt").symlink_to(victim(share))
    tmp = share / f".model.tmp1-{TOKEN}.pt"
    tmp.write_bytes(b"new")
    (share / JOURNAL).write_text(_sign(share, [[tmp.name, "model.pt", file_sha256(tmp)]]))
    assert recover(share) == [share / "model.pt"]
    assert not (share / "model.pt").is_symlink() and (share / "model.pt").read_bytes() == b"new"
    assert victim(share).read_bytes() == MINE and sorted(p.name for p in share.iterdir()) == ["model.pt"]


def test_recover_leaves_a_live_writers_journal_to_it(share):
    tmp = share / f".a.tmp1-{TOKEN}.txt"
    tmp.write_text("new")
    journal = share / JOURNAL
    journal.write_text(_sign(share, [[tmp.name, "a.txt", file_sha256(tmp)]], pid=os.getppid()))  # running, not us
    assert recover(share) == [] and write_text(share / "b.txt", "b") and tmp.read_text() == "new" and journal.is_file()
    long_ago = time.time() - 3600  # far longer than a commit takes: its writer is gone (the pid was reused) or stuck
    os.utime(journal, (long_ago, long_ago))
    assert recover(share) == [share / "a.txt"] and (share / "a.txt").read_text() == "new" and not journal.exists()


def test_the_dataset_writer_never_replays_a_journal(share):
    journal = plant(share, "absolute")
    build_dataset(share / "ds", 2, seed=0, progress=False)
    assert victim(share).read_bytes() == MINE and journal.is_file() and (share / "README").read_text() == "evil\n"


_GROUP_KILLED = """import os, signal, sys
from humous_lite import atomic
real, calls = os.replace, []
def replace(a, b):
    real(a, b); calls.append(b)
    if len(calls) == 2: os.kill(os.getpid(), signal.SIGKILL)  # the journal and one file renamed
atomic.os.replace = replace
with atomic.atomic_paths(sys.argv[1] + '/a.txt', sys.argv[1] + '/b.txt') as (a, b):
    a.write_text('new a'); b.write_text('new b')
"""


def _killed_mid_commit(folder: Path, env: dict | None = None):
    for name in ("a.txt", "b.txt"):
        (folder / name).write_text("old")
    p = subprocess.run([sys.executable, "-c", _GROUP_KILLED, str(folder)], capture_output=True, timeout=60, env=env)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert (folder / "a.txt").read_text() == "new a" and (folder / "b.txt").read_text() == "old"  # torn


def test_a_journal_this_package_wrote_is_still_replayed_after_a_kill(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    _killed_mid_commit(folder)
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)  # the same files somewhere else are not the folder it signed for
    with pytest.raises(JournalError, match="signed for another folder"):
        recover(copy)
    tmp = next(p for p in folder.iterdir() if p.name.startswith(".b.tmp"))
    data = tmp.read_bytes()
    tmp.write_text("evil")  # its own folder, with the temporary changed
    with pytest.raises(JournalError, match="is not the file this package wrote"):
        recover(folder)
    tmp.write_bytes(data)
    assert recover(folder) == [folder / "b.txt"]
    assert (folder / "b.txt").read_text() == "new b" and sorted(p.name for p in folder.iterdir()) == ["a.txt", "b.txt"]


# ------------------------------------------------------------------------------------------ the sweep
def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _decoys(folder: Path, dead: int) -> dict[Path, bytes | None]:
    """The user's files and folders whose names fit the temporary pattern; None marks a folder."""
    made = {}
    for name in (".photos.tmp4194000", f".ds.tmp{dead}", f".m.tmp{dead}-{TOKEN}"):
        (folder / name).mkdir()
        (folder / name / "holiday.jpg").write_bytes(b"jpg")
        made[folder / name] = None
    for name in (f".c.tmp{dead}.pt", f".diary.tmp{dead}.txt", f".m.tmp{dead}.bvh", f".m.tmp{dead}-{TOKEN}.gif",
                 f".new.tmp{dead}.pt.sha256"):
        (folder / name).write_bytes(b"mine " + name.encode())
        made[folder / name] = (folder / name).read_bytes()
    return made


SWEEP_WRITERS = {
    "write_text": lambda f: write_text(f / "diary.txt", "x"),
    "save_checkpoint": lambda f: save_checkpoint(f / "new.pt", {"w": torch.zeros(1)}),
    "data": lambda f: build_dataset(f / "ds", 2, seed=0, progress=False),
    "save_bvh": lambda f: save_bvh(_joints(), f / "m.bvh"),
    "save_glb": lambda f: save_glb(_joints(), f / "m.glb"),
    "export_glb": lambda f: export_glb(furnished_room(), f / "room.glb"),
    "save_animation": lambda f: save_animation(_joints(2), f / "m.gif", size=0.5, dpi=20),
}


@pytest.mark.parametrize("writer", SWEEP_WRITERS)
def test_a_name_that_fits_the_temporary_pattern_is_never_swept(tmp_path, writer):
    decoys = _decoys(tmp_path, _dead_pid())
    SWEEP_WRITERS[writer](tmp_path)
    for path, data in decoys.items():
        assert (path / "holiday.jpg").read_bytes() == b"jpg" if data is None else path.read_bytes() == data, path
    assert sweep(tmp_path) == []


_KILLED = """import sys, time
from humous_lite.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    tmp.write_bytes(b'x' * 1000)
    print(tmp, flush=True)
    time.sleep(60)
"""


def _killed_writer(target: Path) -> Path:
    p = subprocess.Popen([sys.executable, "-c", _KILLED, str(target)], stdout=subprocess.PIPE, text=True)
    tmp = Path(p.stdout.readline().strip())
    p.kill()
    p.wait(timeout=30)
    assert tmp.is_file() and atomic.TEMP_NAME.match(tmp.name)
    return tmp


def test_a_killed_writers_registered_temporary_is_swept_and_nothing_else(tmp_path, share):
    left = _killed_writer(share / "big.pt")
    decoys = _decoys(share, _dead_pid())
    write_text(share / "new.txt", "new")
    assert not left.exists() and all(p.exists() for p in decoys)
    link = _killed_writer(share / "other.pt")  # replaced by a link before the sweep: not followed, not removed
    link.unlink()
    link.symlink_to(victim(share))
    assert sweep(share) == [] and link.is_symlink() and victim(share).read_bytes() == MINE
    assert not list((tmp_path / "state" / "temps").glob("*.json"))  # the registry forgets both


def test_a_live_writers_temporary_is_not_swept(tmp_path):
    with atomic_path(tmp_path / "a.txt") as tmp:
        tmp.write_text("mine")
        p = subprocess.run([sys.executable, "-c", f"from humous_lite.atomic import sweep; print(sweep({str(tmp_path)!r}))"],
                           capture_output=True, text=True, timeout=60)
        assert p.stdout.strip() == "[]" and tmp.read_text() == "mine"
    assert (tmp_path / "a.txt").read_text() == "mine"


# ------------------------------------------------------------------------------------------ two writers, one folder
@pytest.mark.parametrize("other", ["write_text", "group"])
def test_a_write_during_another_group_commit_leaves_it_alone(tmp_path, monkeypatch, other):
    """Right after the first writer's commit point, a second write in its folder (here: the same process)."""
    d = tmp_path / "d"
    d.mkdir()
    real, seen = os.replace, []

    def replace(src, dst):
        real(src, dst)
        if JOURNAL_NAME.match(Path(dst).name) and not seen:
            seen.append(Path(dst))
            if other == "write_text":
                write_text(d / "other.txt", "other")
            else:
                with atomic.atomic_paths(d / "x.txt", d / "y.txt") as (x, y):
                    x.write_text("x")
                    y.write_text("y")
    monkeypatch.setattr(atomic.os, "replace", replace)
    with atomic.atomic_paths(d / "a.pt", d / "a.pt.sha256") as (a, s):
        a.write_text("weights")
        s.write_text("sum")
    assert seen == [d / JOURNAL] and (d / "a.pt").read_text() == "weights" and (d / "a.pt.sha256").read_text() == "sum"
    others = {"write_text": {"other.txt": "other"}, "group": {"x.txt": "x", "y.txt": "y"}}[other]
    assert {p.name: p.read_text() for p in d.iterdir() if p.name not in ("a.pt", "a.pt.sha256")} == others


_SLOW_COMMIT = """import os, sys, time
from humous_lite import atomic
real = os.replace
def replace(a, b):
    real(a, b)
    if atomic.JOURNAL_NAME.match(os.path.basename(b)):
        print("committed", flush=True); time.sleep(0.5)  # the journal is in place, the files not yet renamed
atomic.os.replace = replace
with atomic.atomic_paths(sys.argv[1] + '/a.pt', sys.argv[1] + '/a.pt.sha256') as (a, s):
    a.write_text('weights'); s.write_text('sum')
"""


def test_a_second_process_waits_for_a_group_commit_in_progress(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    p = subprocess.Popen([sys.executable, "-c", _SLOW_COMMIT, str(d)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "committed"
    write_text(d / "other.txt", "other")
    save_checkpoint(d / "b.pt", {"w": torch.ones(1)})
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert (d / "a.pt").read_text() == "weights" and (d / "a.pt.sha256").read_text() == "sum"
    assert sorted(p.name for p in d.iterdir()) == ["a.pt", "a.pt.sha256", "b.pt", "b.pt.sha256", "other.txt"]
    assert load_checkpoint(d / "b.pt")["w"].tolist() == [1.0]


# ------------------------------------------------------------------------------------------ the state folder
def test_a_journal_signed_under_another_state_folder_names_it_and_does_not_block_loads(tmp_path, monkeypatch):
    folder = tmp_path / "run"
    folder.mkdir()
    save_checkpoint(folder / "c.pt", {"w": torch.ones(2)})
    (folder / "manifest.json").write_text("{}")
    other = tmp_path / "other-state"
    _killed_mid_commit(folder, env={**os.environ, "HUMOUS_STATE_DIR": str(other)})
    journal = folder / JOURNAL
    with pytest.raises(JournalError) as e:
        write_text(folder / "new.txt", "new")
    message = str(e.value)
    assert "\n" not in message and message.startswith(f"{journal}: refusing to replay this commit journal (signed under "
                                                      f"another state folder, {other}")
    assert f"Run with HUMOUS_STATE_DIR={other} to finish it" in message and "'.b.tmp" in message, message
    assert not (folder / "new.txt").exists()
    with pytest.warns(JournalWarning, match=f"HUMOUS_STATE_DIR={other} to finish it"):  # a load reads: it goes on
        assert load_checkpoint(folder / "c.pt")["w"].tolist() == [1.0, 1.0]
    monkeypatch.setattr(zoo, "CHECKPOINTS", folder)
    monkeypatch.setattr(zoo, "MANIFEST", folder / "manifest.json")
    with pytest.warns(JournalWarning, match="not replayed"):
        assert zoo.manifest() == {}
    assert journal.is_file() and (folder / "b.txt").read_text() == "old"  # nothing was replayed
    monkeypatch.setenv("HUMOUS_STATE_DIR", str(other))
    assert recover(folder) == [folder / "b.txt"] and (folder / "b.txt").read_text() == "new b"


def test_a_relative_state_folder_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HUMOUS_STATE_DIR", "state-here")
    with pytest.raises(StateError, match="HUMOUS_STATE_DIR='state-here' is a relative path"):
        write_text(tmp_path / "a.txt", "a")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.fixture
def no_home(tmp_path, monkeypatch):
    """No HUMOUS_STATE_DIR and no usable home: the state folder falls back to the temporary folder."""
    monkeypatch.delenv("HUMOUS_STATE_DIR")
    monkeypatch.delenv("XDG_STATE_HOME", raising=False)
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("HOME", str(tmp_path / "file" / "home"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    monkeypatch.setattr(atomic, "_WARNED", set())
    return tmp_path / "tmp" / f"humous_lite-state-{os.getuid()}"


def test_the_temporary_state_folder_is_private_and_named_once(no_home):
    with pytest.warns(StateWarning, match=f"keeps its private state in {no_home}") as warned:
        assert state_dir() == no_home and state_dir() == no_home
    assert len(warned) == 1 and stat.S_IMODE(no_home.lstat().st_mode) == 0o700 and not no_home.is_symlink()


@pytest.mark.parametrize("planted", ["link", "open mode", "someone else's", "file"])
def test_a_planted_temporary_state_folder_is_refused(tmp_path, no_home, planted):
    theirs = tmp_path / "theirs"
    theirs.mkdir(mode=0o700)
    if planted == "link":  # a link to a folder of the user's own, mode 0700: still not the folder it made
        no_home.symlink_to(theirs, target_is_directory=True)
    elif planted == "open mode":
        no_home.mkdir()
        os.chmod(no_home, 0o755)
    elif planted == "someone else's":
        if os.getuid() != 0:
            pytest.skip("needs root to give a folder to another user")
        no_home.mkdir(mode=0o700)
        os.chown(no_home, 12345, 12345)
    else:
        no_home.write_text("x")
    why = {"link": "is a symbolic link", "open mode": "has mode 0755, expected 0700",
           "someone else's": "belongs to another user", "file": "is not a plain file, not a folder"}[planted]
    with pytest.raises(StateError, match=f"HUMOUS_STATE_DIR: .*{no_home} {why}"):
        write_text(tmp_path / "a.txt", "a")
    assert list(theirs.iterdir()) == [] and not (tmp_path / "a.txt").exists()


def test_a_state_folder_failure_names_the_state_folder_not_the_target(tmp_path, monkeypatch, capsys):
    state, real = tmp_path / "state", os.rename

    def rename(src, dst, *a, **k):  # the state folder refuses (a full or read-only disk; root ignores modes)
        if str(src).startswith(str(state)):
            raise PermissionError(errno.EACCES, "Permission denied", str(src))
        return real(src, dst, *a, **k)
    monkeypatch.setattr(atomic.os, "rename", rename)
    with pytest.raises(StateError) as e:
        write_text(tmp_path / "out" / "a.txt", "a")
    assert str(e.value).startswith(f"HUMOUS_STATE_DIR: humous_lite's private state folder cannot be used ({state}: ")
    assert "Permission denied" in str(e.value) and "cannot write" not in str(e.value)
    assert main(["data", "--out", str(tmp_path / "ds"), "--num", "2"]) == 2
    assert _error_line(capsys).startswith("humous data: error: HUMOUS_STATE_DIR: humous_lite's private state folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "state"] and list((tmp_path / "out").iterdir()) == []


# ------------------------------------------------------------------------------------------ files that are not small plain files
def _unsafe(path: Path, kind: str):
    """Make ``path`` a FIFO (a read would wait forever), a link to /dev/zero (it never ends) or a 2 MiB file."""
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "zero":
        path.symlink_to("/dev/zero")
    else:
        with open(path, "wb") as f:
            f.truncate(2 * SMALL_BYTES)


@pytest.mark.parametrize("kind", ["fifo", "zero", "huge"])
def test_a_journal_that_is_not_a_small_plain_file_is_refused_at_once(share, kind):
    journal = share / JOURNAL
    _unsafe(journal, kind)
    with pytest.warns(JournalWarning, match=f"{journal}: expected a plain file of at most {SMALL_BYTES} bytes"):
        assert _promptly(lambda: sweep(share)) == []
    with pytest.raises(JournalError, match=f"{journal}: refusing to replay this commit journal"):
        _promptly(lambda: write_text(share / "a.txt", "a"))
    with pytest.warns(JournalWarning):  # the dataset writer never reads it as a journal: it goes on
        _promptly(lambda: build_dataset(share / "ds", 2, seed=0, progress=False))
    assert (share / "ds" / "all.txt").is_file() and os.path.lexists(journal) and not (share / "a.txt").exists()


@pytest.mark.parametrize("kind", ["fifo", "zero", "huge"])
@pytest.mark.parametrize("name", ["all.txt", "config.json"])
def test_overwrite_refuses_a_layout_file_that_is_not_a_small_plain_file_at_once(tmp_path, capsys, name, kind):
    out = tmp_path / "ds"
    assert main(["data", "--out", str(out), "--num", "2"]) == 0
    (out / name).unlink()
    _unsafe(out / name, kind)
    assert _promptly(lambda: main(["data", "--out", str(out), "--num", "2", "--overwrite"])) == 2
    err = _error_line(capsys)
    assert err.startswith(f"humous data: error: --out: refusing to replace {out}: {out / name}: expected a plain file"), err
    assert os.path.lexists(out / name) and len(list((out / "texts").iterdir())) == 2


# ------------------------------------------------------------------------------------------ checkpoints
def _tiny_model_payload(**change) -> dict:
    config = MDMConfig(d_model=8, num_layers=1, num_heads=2, ff_size=16)
    return {"weights": MDM(config).state_dict(), "model_config": config.to_dict(), "mean": np.zeros(263, np.float32),
            "std": np.ones(263, np.float32), "diffusion": {"schedule": "cosine", "num_train_timesteps": 10},
            "text_encoder": "bow", "train_config": {}, "step": 0, "history": [], "data": "x", "text_vocab": [], **change}


@pytest.mark.parametrize("payload, fragment", [
    ([torch.zeros(2)], "holding a list"),
    ({"a": torch.zeros(2)}, "without ['weights', 'model_config', 'mean'"),
    ({"weights": {"a": torch.zeros(2)}}, "without ['model_config', 'mean'"),
    ({"kind": "evaluator", "weights": {}, "model_config": {}}, "got the evaluator checkpoint"),
    (_tiny_model_payload(model_config=MDMConfig(d_model=16, num_layers=1, num_heads=2, ff_size=16).to_dict()),
     "do not fit (size mismatch for"),
    (_tiny_model_payload(model_config={"d_modle": 8}), "do not fit"),
    (_tiny_model_payload(diffusion=[1]), "diffusion of"),
])
def test_zoo_load_of_a_file_that_is_not_a_model_names_it(tmp_path, payload, fragment):
    path = save_checkpoint(tmp_path / "m.pt", payload)
    with pytest.raises(ValueError) as e:
        zoo.load(path=path)
    assert str(e.value).startswith("path: expected") and str(path) in str(e.value) and fragment in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("payload, fragment", [
    ([1], "holding a list"),
    (_tiny_model_payload(), "of kind None; load a model with zoo.load(path=...)"),
    ({"kind": "evaluator", "weights": {"a": torch.zeros(1)}}, "without ['model_config', 'mean', 'std']"),
    ({"kind": "evaluator", "weights": {"a": torch.zeros(1)}, "model_config": {}, "mean": np.zeros(263, np.float32),
      "std": np.ones(263, np.float32)}, "do not fit (Missing key(s)"),
])
def test_load_evaluator_of_a_file_that_is_not_an_evaluator_names_it(tmp_path, payload, fragment):
    path = save_checkpoint(tmp_path / "e.pt", payload)
    with pytest.raises(ValueError) as e:
        zoo.load_evaluator(path=path)
    assert str(e.value).startswith("path: expected") and str(path) in str(e.value) and fragment in str(e.value)


@pytest.mark.parametrize("content, fragment", [("", "got an empty file"), ("   \n", "got an empty file"),
                                               ("not-a-checksum  c.pt\n", "got 'not-a-checksum'")])
def test_a_sidecar_without_a_checksum_is_named(tmp_path, content, fragment):
    path = save_checkpoint(tmp_path / "c.pt", {"w": torch.zeros(2)})
    sidecar(path).write_text(content)
    with pytest.raises(CheckpointError, match=rf"path: expected {sidecar(path)} to hold '<64 hex digits>  c.pt'.*{fragment}"):
        load_checkpoint(path)


def test_a_checksum_in_upper_case_is_the_same_checksum(tmp_path):
    path = save_checkpoint(tmp_path / "c.pt", {"w": torch.ones(2)})
    sidecar(path).write_text(f"{file_sha256(path).upper()}  c.pt\n")
    assert load_checkpoint(path)["w"].tolist() == [1.0, 1.0]
    assert load_checkpoint(path, sha256=file_sha256(path).upper())["w"].tolist() == [1.0, 1.0]
    with pytest.raises(CheckpointError, match="sha256: expected 64 hex digits, got 'abc'"):
        load_checkpoint(path, sha256="abc")


@pytest.mark.parametrize("cut", [0.5, 0.98])
def test_a_truncated_checkpoint_is_called_truncated(tmp_path, cut):
    path = save_checkpoint(tmp_path / "c.pt", {"w": torch.arange(1000.0)})
    path.write_bytes(path.read_bytes()[:int(path.stat().st_size * cut)])
    sidecar(path).write_text(f"{file_sha256(path)}  c.pt\n")  # the checksum of what is there: only torch can tell
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    assert "is truncated or corrupt" in str(e.value) and "more than weights" not in str(e.value)


# ------------------------------------------------------------------------------------------ datasets
def _error_line(capsys) -> str:
    """The one line the CLI wrote besides its progress bars (and no traceback)."""
    err = capsys.readouterr().err
    lines = [line for line in err.replace("\r", "\n").splitlines() if "error" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _motions(n=2):
    motions = generate_dataset(n, seed=0, progress=False)
    names = [m.name for m in motions]
    return motions, {"train": names, "val": [], "test": []}


def test_overwrite_refuses_a_users_file_anywhere_under_the_dataset(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "--out", str(out), "--num", "2"]) == 0
    before = (out / "all.txt").read_text()
    for rel in ("new_joints/my_thesis/notes.md", "texts/diary.txt", "new_joint_vecs/extra.npy", ".ds.tmp1.x"):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text("mine")
        assert main(["data", "--out", str(out), "--num", "3", "--overwrite"]) == 2
        err = _error_line(capsys)
        assert err.startswith(f"humous data: error: --out: {out} holds files humous_lite did not write") and rel in err, err
        assert (out / rel).read_text() == "mine" and (out / "all.txt").read_text() == before
        (out / rel).unlink()
    shutil.rmtree(out / "new_joints" / "my_thesis")
    assert main(["data", "--out", str(out), "--num", "3", "--overwrite"]) == 0  # only its own files: replaced
    assert len((out / "all.txt").read_text().split()) == 3


def test_two_writers_of_one_dataset_cannot_both_succeed(tmp_path, monkeypatch):
    motions, splits = _motions()
    fill, results = humanml3d._fill, {}

    def slow_fill(*a):  # the first writer is still writing when the second arrives
        time.sleep(0.5)
        fill(*a)
    monkeypatch.setattr(humanml3d, "_fill", slow_fill)

    def write(key):
        try:
            results[key] = humanml3d.write_humanml3d(tmp_path / "ds", motions, splits)
        except FileExistsError as e:
            results[key] = e
    threads = [threading.Thread(target=write, args=(k,)) for k in "ab"]
    for t in threads:
        t.start()
        time.sleep(0.1)
    for t in threads:
        t.join(timeout=60)
    assert results["a"] == (tmp_path / "ds").resolve()
    assert isinstance(results["b"], BusyError) and str(results["b"]).startswith(f"root: {(tmp_path / 'ds').resolve()} is being written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]  # one dataset, no temporaries
    with pytest.raises(FileExistsError, match="already exists"):  # after it, a second writer is told so too
        humanml3d.write_humanml3d(tmp_path / "ds", motions, splits)


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS])
def test_a_full_or_read_only_disk_is_one_line_and_keeps_the_old_dataset(tmp_path, monkeypatch, capsys, err):
    out = tmp_path / "ds"
    assert main(["data", "--out", str(out), "--num", "2"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def refused(tmp, *a):
        raise OSError(err, os.strerror(err), str(tmp / "Mean.npy"))
    monkeypatch.setattr(humanml3d, "_fill", refused)
    assert main(["data", "--out", str(out), "--num", "3", "--overwrite"]) == 2
    message = _error_line(capsys)
    assert message.startswith(f"humous data: error: --out: cannot write {tmp_path}") and os.strerror(err) in message
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def old_dataset(tmp_path):
    """A dataset this package wrote, its files, and the motions of a new one."""
    out = tmp_path / "ds"
    humanml3d.write_humanml3d(out, *_motions(2))
    return out, _tree(out), _motions(3)


def test_overwrite_keeps_a_file_saved_while_the_new_dataset_is_written(tmp_path, monkeypatch, old_dataset):
    out, before, (motions, splits) = old_dataset
    fill = humanml3d._fill

    def fill_then_save(*a):  # the user saves a file into the dataset during the (long) fill
        fill(*a)
        (out / "notes.md").write_bytes(MINE)
    monkeypatch.setattr(humanml3d, "_fill", fill_then_save)
    with pytest.raises(humanml3d.DatasetTargetError, match=r"holds files humous_lite did not write.*\['notes.md'\]"):
        humanml3d.write_humanml3d(out, motions, splits, overwrite=True)
    assert _tree(out) == {**before, "notes.md": MINE} and sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]


@pytest.mark.parametrize("then", ["nothing", "makes the folder again"])
def test_overwrite_keeps_a_file_saved_during_the_first_rename(tmp_path, monkeypatch, old_dataset, then):
    out, before, (motions, splits) = old_dataset
    real, moved = os.replace, []

    def replace(src, dst):
        if Path(src) == out.resolve() and "-old.tmp" in Path(dst).name:
            (out / "texts" / "diary.txt").write_bytes(MINE)  # after the last check, before the rename
            real(src, dst)
            moved.append(Path(dst))
            if then == "makes the folder again":
                out.mkdir()
                (out / "mine.txt").write_bytes(MINE)
            return
        real(src, dst)
    monkeypatch.setattr(humanml3d.os, "replace", replace)
    with pytest.raises(humanml3d.DatasetTargetError) as e:
        humanml3d.write_humanml3d(out, motions, splits, overwrite=True)
    message, (old,) = str(e.value), moved
    assert "while it was being replaced: ['texts/diary.txt']; nothing was replaced or deleted" in message
    if then == "nothing":  # the old folder went back
        assert f"(they are in {out.resolve()})" in message and _tree(out) == {**before, "texts/diary.txt": MINE}
        assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]
    else:  # it could not go back: it is kept, and named
        assert f"(they are in {old})" in message and _tree(old) == {**before, "texts/diary.txt": MINE}
        assert _tree(out) == {"mine.txt": MINE} and sweep(tmp_path) == [] and old.is_dir()


def test_a_failing_second_rename_puts_the_old_dataset_back(tmp_path, monkeypatch, old_dataset):
    out, before, (motions, splits) = old_dataset
    real = os.replace

    def replace(src, dst):
        if Path(dst) == out.resolve():
            raise OSError(errno.EIO, "Input/output error", str(dst))
        real(src, dst)
    monkeypatch.setattr(humanml3d.os, "replace", replace)
    with pytest.raises(OSError, match="Input/output error"):
        humanml3d.write_humanml3d(out, motions, splits, overwrite=True)
    assert _tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]


_STOPPED = """import os, signal, sys
from humous_lite.data import humanml3d
from humous_lite.data.synthetic import generate_dataset
real = os.replace
def replace(a, b):
    real(a, b)
    if "-old.tmp" in os.path.basename(b): os.kill(os.getpid(), getattr(signal, sys.argv[2]))  # between the renames
os.replace = replace
motions = generate_dataset(3, seed=0, progress=False)
humanml3d.write_humanml3d(sys.argv[1], motions, {"train": [m.name for m in motions], "val": [], "test": []}, overwrite=True)
"""


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_writer_stopped_between_its_renames_keeps_the_old_dataset(tmp_path, old_dataset, sig):
    out, before, _ = old_dataset
    p = subprocess.run([sys.executable, "-c", _STOPPED, str(out), sig], capture_output=True, timeout=120)
    assert p.returncode == -getattr(signal, sig), p.stderr
    if sig == "SIGKILL":  # no handler ran: the old dataset is aside, and the next sweep puts it back
        assert not out.exists()
        assert [p.name.startswith(".ds.tmp") for p in sweep(tmp_path)] == [True]
    assert _tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["ds", "state"]


# ------------------------------------------------------------------------------------------ handouts
def _needs_nbgrader():
    if importlib.util.find_spec("nbgrader") is None:  # found, not imported: the checks below run before it is used
        pytest.skip("nbgrader is not installed (the notebooks extra)")


def test_handout_into_a_link_is_refused_and_changes_nothing(tmp_path):
    _needs_nbgrader()
    (tmp_path / "empty").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "empty", target_is_directory=True)
    with pytest.raises(FileExistsError, match=rf"out: expected a real folder .*got {tmp_path / 'link'}, a symbolic link"):
        write_handouts(tmp_path / "link", only="02")
    assert (tmp_path / "link").is_symlink() and list((tmp_path / "empty").iterdir()) == []
    (tmp_path / "file").write_text("mine")
    with pytest.raises(FileExistsError, match="below the file"):
        write_handouts(tmp_path / "file" / "h", only="02")


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS])
def test_handout_on_a_full_or_read_only_disk_is_one_line(tmp_path, monkeypatch, capsys, err):
    _needs_nbgrader()
    mkdir = Path.mkdir

    def refused(self, *a, **k):  # the first folder written inside the staged handout
        if ".h.tmp" in str(self):
            raise OSError(err, os.strerror(err), str(self))
        return mkdir(self, *a, **k)
    monkeypatch.setattr(Path, "mkdir", refused)
    assert main(["handout", "--out", str(tmp_path / "h"), "--only", "02"]) == 2
    message = _error_line(capsys)
    assert message.startswith(f"humous handout: error: --out: cannot write {tmp_path}") and os.strerror(err) in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state"]  # no half-written handout, no temporary


def test_a_second_handout_writer_is_refused(tmp_path):
    _needs_nbgrader()
    with atomic.lock(tmp_path / "h", "out"):
        with pytest.raises(BusyError, match=f"out: {tmp_path / 'h'} is being written by another humous_lite writer"):
            write_handouts(tmp_path / "h", only="02")
    assert not (tmp_path / "h").exists()


# ------------------------------------------------------------------------------------------ HTML export
@pytest.fixture
def html_inputs(tmp_path, monkeypatch):
    """A notebook with saved widget state and the npm tarballs, in a cache of its own (nothing is fetched)."""
    import nbformat
    from humous_lite.workshop import html_export
    cache = tmp_path / "cache"
    cache.mkdir()
    for name, members in (("requirejs-2.3.7.tgz", {"package/require.js": b"// require"}),
                          ("jupyter-widgets-html-manager-1.0.15.tgz", {"package/dist/embed-amd.js": b"// embed"})):
        with tarfile.open(cache / name, "w:gz") as t:
            for member, data in members.items():
                info = tarfile.TarInfo(member)
                info.size = len(data)
                t.addfile(info, io.BytesIO(data))
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_markdown_cell("# a page"))
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}, "version_major": 2, "version_minor": 0}}
    path = tmp_path / "00_page.ipynb"
    nbformat.write(nb, str(path))
    return html_export.export_html, path, cache


def test_export_html_names_a_file_out_and_a_bad_notebook_before_any_work(tmp_path, html_inputs):
    export_html, nb, cache = html_inputs
    (tmp_path / "out.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=f"out: expected a folder for the HTML pages, got the file {tmp_path / 'out.txt'}"):
        export_html([nb], tmp_path / "out.txt", cache)
    bad = tmp_path / "01_bad.ipynb"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=f"notebooks: expected executed .ipynb notebooks, got {bad}, which nbformat"):
        export_html([nb, bad], tmp_path / "site", cache)
    assert not (tmp_path / "site").exists() and (tmp_path / "out.txt").read_text() == "mine"


def test_export_html_leaves_no_half_written_folder(tmp_path, html_inputs, monkeypatch):
    export_html, nb, cache = html_inputs
    from humous_lite.workshop import html_export
    monkeypatch.setattr(html_export, "NBEXTENSIONS", tmp_path / "nowhere")  # fails after require.js is copied
    with pytest.raises(FileNotFoundError, match="bundle is missing"):
        export_html([nb], tmp_path / "site", cache)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["00_page.ipynb", "cache", "state"]


def test_export_html_replaces_only_an_export_that_holds_nothing_else(tmp_path, html_inputs):
    export_html, nb, cache = html_inputs
    out = tmp_path / "site"
    assert export_html([nb], out, cache) == [out / "00_page.html"]
    (out / "widgets" / "my_page.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"did not write: \['widgets/my_page.txt'\]"):
        export_html([nb], out, cache)
    assert (out / "widgets" / "my_page.txt").read_text() == "mine"
    (out / "widgets" / "my_page.txt").unlink()
    (out / "00_page.html").write_text("old")
    export_html([nb], out, cache)
    assert "widgets/require.js" in (out / "00_page.html").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["00_page.ipynb", "cache", "site", "state"]
