"""Atomic writes: every file the package writes appears whole or not at all, and nothing else is touched.

The data goes to a temporary beside the target (one file system, so ``os.replace`` is atomic) named
``.<stem>.tmp<pid>-<token><suffix>`` (folders ``.<name>.tmp<pid>-<token>``); it keeps the suffix, which
numpy, torch and matplotlib read as the format. Folders a user shares are hostile, so what the package
trusts lives in a private per-user state folder (:func:`state_dir`, mode 0700), never beside the data:

* Each temporary is registered there (``temps/<token>.json``: its path and writer pid) before it exists
  and unregistered once renamed or removed. :func:`sweep` removes only registered temporaries of dead
  writers: a name that merely fits the pattern is never touched, whatever it is.
* Files that belong together (a checkpoint and its checksum) commit as a group: a journal
  ``.humous-commit.json`` (the commit point, one rename) lists the renames, then they follow. It is
  signed (HMAC-SHA256) with a key kept in the state folder and records its folder's resolved path and
  each temporary's sha256. :func:`recover` finishes a group whose writer was killed only if the
  signature, the folder and every temporary check out and every name is a plain file of that folder;
  any other journal (copied, downloaded, malformed) is refused with one line and nothing is changed.
"""
from __future__ import annotations

import errno
import hashlib
import hmac
import json
import os
import re
import secrets
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: an exclusive lock file instead
    fcntl = None

TEMP_NAME = re.compile(r"^\.(?P<stem>.+)\.tmp(?P<pid>\d+)(?:-(?P<token>[0-9a-f]{16}))?(?P<suffix>\.[^.]+)?$")
JOURNAL = ".humous-commit.json"
_JOURNAL_MAX_BYTES = 1 << 20
_DISK_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}
_LIVE: dict[Path, Path] = {}  # this process's temporaries and their registry entries (for SIGTERM and sweep)


class JournalError(ValueError):
    """A commit journal this package did not sign for its folder, or one it cannot read."""


class WriteError(OSError, ValueError):
    """A write that the disk refused (read-only, full, no permission); what was there is kept."""


class BusyError(FileExistsError):
    """Another writer holds the target."""


# ------------------------------------------------------------------------------------------ private state
def state_dir() -> Path:
    """This user's private folder: ``$HUMOUS_STATE_DIR``, else ``$XDG_STATE_HOME/humous_lite``, else
    ``~/.local/state/humous_lite``; a temporary-folder one if that cannot be created."""
    explicit = os.environ.get("HUMOUS_STATE_DIR")
    if explicit:
        candidates = [Path(explicit).expanduser().absolute()]
    else:
        xdg, home = os.environ.get("XDG_STATE_HOME"), os.path.expanduser("~")
        uid = os.getuid() if hasattr(os, "getuid") else os.getlogin()
        candidates = ([Path(xdg) / "humous_lite"] if xdg and os.path.isabs(xdg) else []) + \
            ([Path(home) / ".local" / "state" / "humous_lite"] if os.path.isabs(home) else []) + \
            [Path(tempfile.gettempdir()) / f"humous_lite-state-{uid}"]
    why = ""
    for base in candidates:
        try:
            base.mkdir(parents=True, exist_ok=True, mode=0o700)
            st = base.stat()
        except OSError as e:
            why = f"{base}: {e.strerror}"
            continue
        if hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o022):
            why = f"{base} belongs to someone else or others may write it"
            continue
        return base
    raise WriteError(f"HUMOUS_STATE_DIR: expected a private writable folder for the package's state, got none ({why}); "
                     "set HUMOUS_STATE_DIR to a folder of yours")


def _private_file(path: Path, size: int) -> bytes:
    st = path.lstat()
    if not path.is_file() or path.is_symlink() or (hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o077)):
        raise JournalError(f"{path}: the package's key must be a private file of yours (mode 0600); remove it")
    data = path.read_bytes()
    if len(data) != size:
        raise JournalError(f"{path}: expected a {size}-byte key, got {len(data)} bytes; remove it")
    return data


def _key(create: bool) -> bytes | None:
    """The per-user key that signs commit journals (created on first use when ``create``)."""
    path = state_dir() / "journal.key"
    if not os.path.lexists(path):
        if not create:
            return None
        part = path.with_name(f".journal.key.{os.getpid()}-{secrets.token_hex(8)}")
        fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(secrets.token_bytes(32))
        try:
            os.link(part, path)  # never replaces a key another process made meanwhile
        except FileExistsError:
            pass
        except OSError:  # a file system without hard links
            if not os.path.lexists(path):
                os.rename(part, path)
        finally:
            part.unlink(missing_ok=True)
    return _private_file(path, 32)


def _register(tmp: Path) -> Path:
    folder = state_dir() / "temps"
    folder.mkdir(exist_ok=True, mode=0o700)
    entry = folder / f"{secrets.token_hex(8)}.json"
    part = entry.with_suffix(".part")
    part.write_text(json.dumps({"path": str(tmp), "pid": os.getpid()}))
    os.rename(part, entry)  # the entry's name is new: nothing is replaced
    return entry


def _registered():
    """``(entry, path, pid)`` for every readable registry entry."""
    folder = state_dir() / "temps"
    if not folder.is_dir():
        return
    for entry in folder.glob("*.json"):
        try:
            rec = json.loads(entry.read_text())
            yield entry, Path(rec["path"]), int(rec["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            continue


# ------------------------------------------------------------------------------------------ temporaries
def temp_path(path, folder: bool = False) -> Path:
    """A new temporary name for ``path``, unique to this call (see the module docstring)."""
    path = Path(path)
    tag = f"tmp{os.getpid()}-{secrets.token_hex(8)}"
    if folder:
        return path.with_name(f".{path.name}.{tag}")
    return path.with_name(f".{path.stem}.{tag}{path.suffix}")


def _is_temp_of(tmp_name: str, name: str) -> bool:
    """True if ``tmp_name`` is a name :func:`temp_path` gives a file ``name``."""
    p = Path(name)
    return re.fullmatch(re.escape(f".{p.stem}.tmp") + r"\d+-[0-9a-f]{16}" + re.escape(p.suffix), tmp_name) is not None


def _remove(p: Path):
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif os.path.lexists(p):
        p.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):  # someone else's live process; or not a pid at all
        return True
    return True


def _journal_names(folder: Path) -> set[str]:
    """The names a journal in ``folder`` lists (read only to leave them alone)."""
    try:
        return {n for row in json.loads((folder / JOURNAL).read_text())["renames"] for n in row[:2] if isinstance(n, str)}
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return set()


def sweep(folder) -> list[Path]:
    """Remove the registered temporaries that dead writers left in ``folder``; returns what was removed.

    Only paths this package registered before creating them (see the module docstring) are candidates:
    a file or folder the package did not name and register is never removed, whatever its name."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    here, pending, gone = folder.resolve(), _journal_names(folder), []
    for entry, path, pid in _registered():
        if path.parent != here or pid == os.getpid() or _alive(pid) or path.name in pending:
            continue
        if os.path.lexists(path) and not path.is_symlink():  # never ours: a link
            _remove(path)
            gone.append(path)
        entry.unlink(missing_ok=True)
    return gone


# ------------------------------------------------------------------------------------------ the journal
def _sign(key: bytes, body: dict) -> str:
    return hmac.new(key, json.dumps(body, sort_keys=True, separators=(",", ":")).encode(), "sha256").hexdigest()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _plain_name(name) -> bool:
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name and "\0" not in name
            and not (os.altsep and os.altsep in name) and os.sep not in name and not os.path.isabs(name) and name != JOURNAL)


def _verified(folder: Path, journal: Path) -> list[tuple[str, str]]:
    """The renames of ``journal`` if this package signed it for ``folder``; else a :class:`JournalError`."""
    def refuse(why: str):
        raise JournalError(f"{journal}: refusing to replay this commit journal ({why}); nothing was changed. "
                           "humous_lite replays only journals it signed for this folder: remove the file if you did not expect it")
    if journal.is_symlink() or not journal.is_file():
        refuse("not a plain file")
    if journal.stat().st_size > _JOURNAL_MAX_BYTES:
        refuse(f"larger than {_JOURNAL_MAX_BYTES} bytes")
    try:
        doc = json.loads(journal.read_bytes())
    except (OSError, ValueError) as e:
        refuse(f"unreadable: {type(e).__name__}")
    if not (isinstance(doc, dict) and set(doc) == {"version", "folder", "renames", "mac"} and doc["version"] == 1
            and isinstance(doc["folder"], str) and isinstance(doc["mac"], str) and isinstance(doc["renames"], list)
            and all(isinstance(r, list) and len(r) == 3 and all(isinstance(x, str) for x in r) for r in doc["renames"])):
        refuse("malformed: expected the signed form this package writes")
    key = _key(create=False)
    body = {k: doc[k] for k in ("version", "folder", "renames")}
    if key is None or not hmac.compare_digest(_sign(key, body), doc["mac"]):
        refuse("not signed by humous_lite for this user")
    if doc["folder"] != str(folder.resolve()):
        refuse(f"signed for another folder, {doc['folder']!r}")
    names = [n for r in doc["renames"] for n in r[:2]]
    for tmp_name, name, digest in doc["renames"]:
        if not (_plain_name(tmp_name) and _plain_name(name)) or not _is_temp_of(tmp_name, name):
            refuse(f"{tmp_name!r} -> {name!r} is not a temporary of a file in this folder")
        tmp, target = folder / tmp_name, folder / name
        if os.path.lexists(tmp) and (tmp.is_symlink() or not tmp.is_file() or _sha256(tmp) != digest):
            refuse(f"{tmp_name!r} is not the file this package wrote")
        if target.is_dir() and not target.is_symlink():
            refuse(f"{name!r} is a folder")
    if len(set(names)) != len(names):
        refuse("a name is listed twice")
    return [(a, b) for a, b, _ in doc["renames"]]


def recover(folder) -> list[Path]:
    """Finish the renames of a group that this package committed in ``folder`` before its writer was
    killed; returns the targets. A journal it did not sign for this folder is a :class:`JournalError`."""
    folder = Path(folder)
    journal = folder / JOURNAL
    if not os.path.lexists(journal):
        return []
    renames = _verified(folder, journal)  # everything is checked before anything is renamed
    done = []
    for tmp_name, name in renames:
        if os.path.lexists(folder / tmp_name):  # not yet renamed when the writer died
            os.replace(folder / tmp_name, folder / name)
            done.append(folder / name)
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
    for tmp, _ in pairs:
        if tmp.is_symlink() or not tmp.is_file():
            raise ValueError(f"{tmp}: a group commit covers files only")
    body = {"version": 1, "folder": str(folder.resolve()),
            "renames": [[tmp.name, path.name, _sha256(tmp)] for tmp, path in pairs]}
    journal, journal_tmp = folder / JOURNAL, temp_path(folder / JOURNAL)
    with staged([journal_tmp]):
        journal_tmp.write_text(json.dumps({**body, "mac": _sign(_key(create=True), body)}))
        os.replace(journal_tmp, journal)  # the commit point: from here on the group is the new one
    for tmp, _ in pairs:  # the journal owns them now: neither SIGTERM, nor the sweep, nor an error removes them
        entry = _LIVE.pop(tmp, None)
        if entry is not None:
            entry.unlink(missing_ok=True)
    for tmp, path in pairs:
        os.replace(tmp, path)
    journal.unlink()


# ------------------------------------------------------------------------------------------ writing
def _on_sigterm(signum, frame):
    for p, entry in list(_LIVE.items()):
        _remove(p)
        entry.unlink(missing_ok=True)
    signal.signal(signum, signal.SIG_DFL)  # then end as SIGTERM always does
    os.kill(os.getpid(), signum)


def _guard_sigterm():
    """Install the cleanup handler, unless someone else handles SIGTERM (or this is not the main thread)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)


def _disk_error(e: OSError, where: Path, what: str | None) -> WriteError:
    detail = f"{e.strerror or e}" + (f": {e.filename}" if e.filename else "")
    out = WriteError(f"{what + ': ' if what else ''}cannot write {where} ({detail}); nothing was replaced, what was there is kept")
    out.errno = e.errno
    return out


@contextmanager
def staged(tmps: list[Path], what: str | None = None):
    """Register ``tmps`` while the body writes them; whatever is left of them afterwards is removed.

    A disk that refuses the write (read-only, full) becomes a :class:`WriteError` naming ``what`` (the
    caller's argument) and the target."""
    tmps = [Path(t).parent.resolve() / Path(t).name for t in tmps]
    taken = [t for t in tmps if os.path.lexists(t)]
    if taken:
        raise FileExistsError(f"{taken[0]}: exists and was not written by this writer; refusing to use it as a temporary")
    _guard_sigterm()
    try:
        for t in tmps:
            _LIVE[t] = _register(t)
        yield tmps
    except WriteError:
        raise
    except OSError as e:
        if e.errno in _DISK_ERRNOS:
            raise _disk_error(e, tmps[0].parent, what) from None
        raise
    finally:
        for t in tmps:
            entry = _LIVE.pop(t, None)
            if entry is not None:  # not committed to a journal
                _remove(t)
                entry.unlink(missing_ok=True)


@contextmanager
def atomic_paths(*paths, folder: bool = False, what: str | None = None):
    """Yield one temporary path per target; on a clean exit all are renamed onto their targets together.

    Used where files belong together (a checkpoint and its checksum): nothing is replaced until every
    one of them is written, then they are committed as one group (the journal of the module docstring).
    """
    paths = [Path(p) for p in paths]
    for parent in {p.parent for p in paths}:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            if e.errno in _DISK_ERRNOS:
                raise _disk_error(e, parent, what) from None
            raise
        recover(parent)  # before the sweep: a committed group's temporaries are not leftovers
        sweep(parent)
    with staged([temp_path(p, folder) for p in paths], what) as tmps:
        yield tmps
        _commit(list(zip(tmps, paths)))


@contextmanager
def atomic_path(path, what: str | None = None):
    """Yield a temporary path beside ``path``; on a clean exit it is renamed onto ``path``."""
    with atomic_paths(path, what=what) as (tmp,):
        yield tmp


def write_text(path, text: str, what: str | None = None) -> Path:
    """``Path.write_text``, atomically."""
    with atomic_path(path, what) as tmp:
        tmp.write_text(text)
    return Path(path)


@contextmanager
def lock(target, what: str = "path"):
    """Hold the lock of ``target`` for this user while the body writes it; a second writer (process or
    thread) gets a :class:`BusyError` at once instead of silently replacing the first one's work."""
    target = Path(target).expanduser().resolve()
    folder = state_dir() / "locks"
    folder.mkdir(exist_ok=True, mode=0o700)
    path = folder / f"{hashlib.sha256(str(target).encode()).hexdigest()[:32]}.lock"
    busy = BusyError(f"{what}: {target} is being written by another humous_lite writer; wait for it to finish or choose another target")
    if fcntl is None:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            raise busy from None
        try:
            yield target
        finally:
            os.close(fd)
            path.unlink(missing_ok=True)
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held per open file: a second open, even a thread's, fails
        except BlockingIOError:
            raise busy from None
        yield target
    finally:
        os.close(fd)  # releases the lock
