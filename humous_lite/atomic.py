"""Atomic writes: every file the package writes appears whole or not at all.

A reader (or a crash) never sees half a file: the data goes to a temporary file beside the target, in the
same folder so that the rename stays on one file system, and ``os.replace`` puts it in place. The
temporary file keeps the target's suffix, which numpy, torch and matplotlib read as the format, and is
removed when writing fails.

Temporaries are named ``.<stem>.tmp<pid><suffix>`` (folders ``.<name>.tmp<pid>``). They are removed in a
``finally`` block and, when the process gets SIGTERM, by a handler that then lets the signal end the
process as usual. What a SIGKILL leaves behind is swept at the next write to the same folder: only names of
that pattern, and only those whose process is gone (another writer's live temporary is never touched).

Files that belong together in one folder (weights and their manifest, a checkpoint and its checksum) are
committed as a group: once all are written, a journal ``.humous-commit.json`` listing the renames is put in
place (the commit point, itself one rename), the renames follow, and the journal is removed. A writer
killed between two renames leaves the journal, and the next read or write of that folder
(:func:`recover`) finishes the renames: the folder holds the old group or the new one, never a mix.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

TEMP_NAME = re.compile(r"^\.(?P<stem>.+)\.tmp(?P<pid>\d+)(?P<suffix>\.[^.]+)?$")
JOURNAL = ".humous-commit.json"
_LIVE: set[Path] = set()  # this process's temporaries, for the SIGTERM handler


def temp_path(path, folder: bool = False) -> Path:
    """The temporary name of ``path`` for this process (see the module docstring)."""
    path = Path(path)
    if folder:
        return path.with_name(f".{path.name}.tmp{os.getpid()}")
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def _remove(p: Path):
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def sweep(folder) -> list[Path]:
    """Remove the temporaries that dead writers left in ``folder``; returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    gone = []
    for p in folder.iterdir():
        m = TEMP_NAME.match(p.name)
        if m and int(m["pid"]) != os.getpid() and not _alive(int(m["pid"])):
            _remove(p)
            gone.append(p)
    return gone


def recover(folder) -> list[Path]:
    """Finish the renames of a group that a killed writer committed in ``folder``; returns the targets."""
    journal = Path(folder) / JOURNAL
    if not journal.is_file():
        return []
    try:
        pairs = json.loads(journal.read_text())
    except (OSError, ValueError) as e:
        raise OSError(f"{journal}: unreadable commit journal ({e}); remove it after checking the files it names") from e
    done = []
    for tmp, path in ((journal.parent / a, journal.parent / b) for a, b in pairs):
        if tmp.exists():  # not yet renamed when the writer died
            os.replace(tmp, path)
            done.append(path)
    journal.unlink()
    return done


def _commit(pairs: list[tuple[Path, Path]]):
    """Rename ``(tmp, target)`` pairs as one step (see the module docstring)."""
    folders = {path.parent for _, path in pairs}
    if len(pairs) == 1 or len(folders) > 1:  # one rename is atomic by itself; a journal covers one folder
        for tmp, path in pairs:
            os.replace(tmp, path)
        return
    folder = folders.pop()
    journal, journal_tmp = folder / JOURNAL, temp_path(folder / JOURNAL)
    try:
        journal_tmp.write_text(json.dumps([[tmp.name, path.name] for tmp, path in pairs]))
        os.replace(journal_tmp, journal)  # the commit point: from here on the group is the new one
    finally:
        journal_tmp.unlink(missing_ok=True)
    _LIVE.difference_update(tmp for tmp, _ in pairs)  # a SIGTERM now must not delete what recover needs
    for tmp, path in pairs:
        os.replace(tmp, path)
    journal.unlink()


def _on_sigterm(signum, frame):
    for p in list(_LIVE):
        _remove(p)
    signal.signal(signum, signal.SIG_DFL)  # then end as SIGTERM always does
    os.kill(os.getpid(), signum)


def _guard_sigterm():
    """Install the cleanup handler, unless someone else handles SIGTERM (or this is not the main thread)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)


@contextmanager
def staged(tmps: list[Path]):
    """Track ``tmps`` while the body writes them; whatever is left of them afterwards is removed."""
    _guard_sigterm()
    _LIVE.update(tmps)
    try:
        yield tmps
    finally:
        for tmp in tmps:
            _remove(tmp)
            _LIVE.discard(tmp)


@contextmanager
def atomic_paths(*paths, folder: bool = False):
    """Yield one temporary path per target; on a clean exit all are renamed onto their targets together.

    Used where files belong together (a checkpoint and its checksum): nothing is replaced until every
    one of them is written, then they are committed as one group (the journal of the module docstring).
    """
    paths = [Path(p) for p in paths]
    for parent in {p.parent for p in paths}:
        parent.mkdir(parents=True, exist_ok=True)
        recover(parent)  # before the sweep: a committed group's temporaries are not leftovers
        sweep(parent)
    with staged([temp_path(p, folder) for p in paths]) as tmps:
        yield tmps
        _commit(list(zip(tmps, paths)))


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on a clean exit it is renamed onto ``path``."""
    with atomic_paths(path) as (tmp,):
        yield tmp


def write_text(path, text: str) -> Path:
    """``Path.write_text``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)
