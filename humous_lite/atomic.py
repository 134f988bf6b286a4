"""Atomic writes: every file the package writes appears whole or not at all, and nothing else is touched.

Data goes to a temporary beside the target (one file system, so ``os.replace`` is atomic), named
``.<stem>.tmp<pid>-<token><suffix>`` (folders ``.<name>.tmp<pid>-<token>``); the suffix stays, as numpy,
torch and matplotlib read it as the format. Shared folders are hostile, so what the package trusts lives
in a private per-user state folder (:func:`state_dir`), never beside the data. Each temporary is
registered there before it exists: :func:`sweep` removes only registered temporaries of dead writers, and
puts a folder that held a target's previous contents back on the target if its writer stopped midway.
Files that belong together (a checkpoint and its checksum) commit as a group, under the folder's lock: a
journal ``.humous-commit*.json`` (the commit point, one rename) lists the renames, then they follow. It is
signed (HMAC-SHA256) with a key of the state folder and records the folder, its writer (host, pid) and
each temporary's sha256. :func:`recover` finishes a group only if its writer is gone and the signature,
the folder and every temporary check out; any other journal is refused with one line and left alone.
Files read from shared folders are read only as plain files of at most 1 MiB (:func:`read_small`).
"""
from __future__ import annotations

import errno
import hashlib
import hmac
import json
import os
import re
import secrets
import shlex
import shutil
import signal
import socket
import stat
import tempfile
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: an exclusive lock file instead
    fcntl = None

TEMP_NAME = re.compile(r"^\.(?P<stem>.+)\.tmp(?P<pid>\d+)(?:-(?P<token>[0-9a-f]{16}))?(?P<suffix>\.[^.]+)?$")
JOURNAL = ".humous-commit.json"  # a group's journal; a second one in the same folder gets a token
JOURNAL_NAME = re.compile(r"^\.humous-commit(?:-[0-9a-f]{16})?\.json$")
SMALL_BYTES = 1 << 20            # the most :func:`read_small` reads (journals, registry entries, layout files)
LOCK_WAIT_SECONDS = 60.0         # how long a writer waits for a folder another writer is committing in
_COMMIT_SECONDS = 60.0           # a journal older than this has no live writer: a commit takes a moment
_DISK_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}
_HOST = socket.gethostname()
_LIVE: dict[Path, Path] = {}     # this process's temporaries and their registry entries (for SIGTERM and sweep)
_RESTORE: dict[Path, Path] = {}  # those that hold a target's previous contents, and the target
_COMMITTING: set[Path] = set()   # the journals of this process's commits in progress
_HELD = threading.local()        # the folder locks this thread holds, and how deeply
_WARNED: set[str] = set()


class JournalError(ValueError):
    """A commit journal this package did not sign for its folder, or one it cannot read."""


class JournalWarning(UserWarning):
    """A journal left alone: signed under another state folder (read-only paths), or not readable (sweep)."""


class WriteError(OSError, ValueError):
    """A write that the disk refused (read-only, full, no permission); what was there is kept."""


class StateError(WriteError):
    """The package's private state folder (``HUMOUS_STATE_DIR``) cannot be used; the target was not touched."""


class StateWarning(UserWarning):
    """The state folder is a temporary-folder one (it may not survive a reboot)."""


class BusyError(FileExistsError):
    """Another writer holds the target."""


class UnsafeFileError(ValueError):
    """A file the package reads that is not a plain file of at most :data:`SMALL_BYTES` (a FIFO, a device,
    a link, a huge file): refused by name, never opened in a way that could block or follow."""

    def __init__(self, path, why: str):
        self.path, self.why = Path(path), why
        super().__init__(f"{path}: expected a plain file of at most {SMALL_BYTES} bytes, got {why}; refusing to read it")


class _ForeignJournal(JournalError):
    """A journal signed under another state folder (its unsigned hint says which)."""


# ------------------------------------------------------------------------------------------ reading safely
def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device")):
        if test(mode):
            return name
    return "not a plain file"


def _open_plain(path: Path, single: bool = False) -> int:
    """A read-only descriptor of ``path`` if it is a plain file (with ``single``: one with no other hard link);
    links are not followed and a FIFO is not waited for."""
    st = os.lstat(path)
    if not stat.S_ISREG(st.st_mode):
        raise UnsafeFileError(path, _kind(st.st_mode))
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.ENXIO):
            raise UnsafeFileError(path, "a file that changed while it was opened") from None
        raise
    now = os.fstat(fd)
    if not stat.S_ISREG(now.st_mode) or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino) or (single and now.st_nlink != 1):
        os.close(fd)
        raise UnsafeFileError(path, "a file with another hard link" if stat.S_ISREG(now.st_mode) and single
                              else "a file that changed while it was opened")
    return fd


def read_small(path, limit: int = SMALL_BYTES) -> bytes:
    """The bytes of ``path`` if it is a plain file of at most ``limit`` bytes, else an :class:`UnsafeFileError`
    naming it. A missing file is a FileNotFoundError; nothing blocks (FIFOs) or follows links."""
    path = Path(path)
    fd = _open_plain(path)
    with os.fdopen(fd, "rb") as f:
        if os.fstat(fd).st_size > limit:
            raise UnsafeFileError(path, f"a file of {os.fstat(fd).st_size} bytes")
        data = f.read(limit + 1)
    if len(data) > limit:
        raise UnsafeFileError(path, f"a file of more than {limit} bytes")
    return data


def _sha256(path: Path, single: bool = False) -> str:
    h = hashlib.sha256()
    with os.fdopen(_open_plain(path, single), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ------------------------------------------------------------------------------------------ private state
def _state_error(detail: str, code: int | None = None) -> StateError:
    out = StateError(f"HUMOUS_STATE_DIR: humous_lite's private state folder cannot be used ({detail}); nothing was "
                     "written. Set HUMOUS_STATE_DIR to an absolute folder of yours that only you can write")
    out.errno = code
    return out


@contextmanager
def _in_state(base: Path, what: str):
    """An OSError in the state folder is a :class:`StateError` naming it, not an error of the target."""
    try:
        yield
    except StateError:
        raise
    except OSError as e:
        raise _state_error(f"{base}: cannot {what}: {e.strerror or e}", e.errno) from None


def _unusable(base: Path, strict: bool) -> str | None:
    """Why ``base`` cannot be the state folder, or None. ``strict`` (a shared temporary folder): it must be a
    real folder, not a link, owned by this user, mode 0700."""
    posix = hasattr(os, "getuid")
    try:
        if strict:
            try:
                os.mkdir(base, 0o700)
            except FileExistsError:
                pass
            st = os.lstat(base)
        else:
            base.mkdir(parents=True, exist_ok=True, mode=0o700)
            st = base.stat()
    except OSError as e:
        return f"{base}: {e.strerror or e}"
    if not stat.S_ISDIR(st.st_mode):
        return f"{base} is {_kind(st.st_mode)}, not a folder"
    if posix and st.st_uid != os.getuid():
        return f"{base} belongs to another user"
    if posix and strict and stat.S_IMODE(st.st_mode) != 0o700:
        return f"{base} has mode {stat.S_IMODE(st.st_mode):04o}, expected 0700"
    if posix and st.st_mode & 0o022:
        return f"{base} may be written by others"
    return None


def state_dir() -> Path:
    """This user's private folder: ``$HUMOUS_STATE_DIR`` (absolute), else ``$XDG_STATE_HOME/humous_lite``, else
    ``~/.local/state/humous_lite``, else (with a warning) ``<temporary folder>/humous_lite-state-<uid>``."""
    explicit = os.environ.get("HUMOUS_STATE_DIR")
    if explicit:
        base = Path(explicit).expanduser()
        if not base.is_absolute():
            raise _state_error(f"HUMOUS_STATE_DIR={explicit!r} is a relative path, which names another folder in "
                               "every working directory; expected an absolute one")
        why = _unusable(base, strict=False)
        if why:
            raise _state_error(f"HUMOUS_STATE_DIR={explicit!r}: {why}")
        return base
    xdg, home = os.environ.get("XDG_STATE_HOME"), os.path.expanduser("~")
    uid = os.getuid() if hasattr(os, "getuid") else os.getlogin()
    candidates = ([Path(xdg) / "humous_lite"] if xdg and os.path.isabs(xdg) else []) + \
        ([Path(home) / ".local" / "state" / "humous_lite"] if os.path.isabs(home) else [])
    whys = []
    for base in candidates:
        why = _unusable(base, strict=False)
        if why is None:
            return base
        whys.append(why)
    base = Path(tempfile.gettempdir()) / f"humous_lite-state-{uid}"
    why = _unusable(base, strict=True)
    if why is not None:
        raise _state_error("; ".join(whys + [why]))
    if str(base) not in _WARNED:
        _WARNED.add(str(base))
        warnings.warn(f"humous_lite keeps its private state in {base} ({'; '.join(whys) or 'no home folder'}), which may "
                      "not survive a reboot; set HUMOUS_STATE_DIR to a folder of yours", StateWarning, stacklevel=3)
    return base


def _key(create: bool) -> bytes | None:
    """The per-user key that signs commit journals (created on first use when ``create``)."""
    base = state_dir()
    path = base / "journal.key"
    with _in_state(base, "use the journal key"):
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
        try:
            data = read_small(path, 64)
            st = os.lstat(path)
        except UnsafeFileError as e:
            raise _state_error(f"{path}: the journal key is {e.why}; remove it") from None
    if hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o077 or len(data) != 32):
        raise _state_error(f"{path}: expected a private 32-byte key of yours (mode 0600), got {len(data)} bytes, "
                           f"mode {stat.S_IMODE(st.st_mode):04o}; remove it")
    return data


def _register(tmp: Path, restore: Path | None = None, entry: Path | None = None) -> Path:
    """Record ``tmp`` (and, for a folder holding a target's previous contents, that target) as this
    process's; ``entry`` rewrites an existing record. Only ``os.rename``: callers watch ``os.replace``."""
    base = state_dir()
    folder = base / "temps"
    with _in_state(base, "register a temporary"):
        folder.mkdir(exist_ok=True, mode=0o700)
        entry = entry or folder / f"{secrets.token_hex(8)}.json"
        part = entry.with_name(f"{entry.stem}.{secrets.token_hex(4)}.part")
        record = {"path": str(tmp), "pid": os.getpid(), "host": _HOST, **({"restore": str(restore)} if restore else {})}
        part.write_text(json.dumps(record))
        os.rename(part, entry)
    return entry


def _registered():
    """``(entry, path, host, pid, restore)`` for every readable registry entry."""
    folder = state_dir() / "temps"
    if not folder.is_dir():
        return
    for entry in folder.glob("*.json"):
        try:
            rec = json.loads(read_small(entry))
            restore = Path(rec["restore"]) if isinstance(rec.get("restore"), str) else None
            yield entry, Path(rec["path"]), str(rec.get("host", _HOST)), int(rec["pid"]), restore
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue


# ------------------------------------------------------------------------------------------ locks
def _lock_path(name: str) -> Path:
    base = state_dir()
    with _in_state(base, "create its lock folder"):
        (base / "locks").mkdir(exist_ok=True, mode=0o700)
    return base / "locks" / f"{hashlib.sha256(name.encode()).hexdigest()[:32]}.lock"


def _acquire(path: Path, wait: float, busy: BusyError) -> int:
    """An open descriptor holding the lock file ``path``, waiting up to ``wait`` seconds; else ``busy``."""
    deadline, pause = time.monotonic() + wait, 0.005
    with _in_state(path.parent.parent, "open a lock"):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600) if fcntl is not None else None
    while True:
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held per open file: a second open, even a thread's, fails
                return fd
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            return fd
        except (BlockingIOError, FileExistsError):
            if time.monotonic() >= deadline:
                if fd is not None and fcntl is not None:
                    os.close(fd)
                raise busy from None
            time.sleep(pause)
            pause = min(pause * 2, 0.05)


def _release(fd: int, path: Path):
    os.close(fd)  # releases a flock
    if fcntl is None:
        path.unlink(missing_ok=True)


@contextmanager
def lock(target, what: str = "path", wait: float = 0.0):
    """Hold the lock of ``target`` for this user while the body writes it; a second writer (process or
    thread) gets a :class:`BusyError` at once (or after ``wait`` seconds of waiting for the first one)
    instead of silently replacing the first one's work."""
    target = Path(target).expanduser().resolve()
    path = _lock_path(str(target))
    fd = _acquire(path, wait, BusyError(f"{what}: {target} is being written by another humous_lite writer; wait for "
                                        "it to finish or choose another target"))
    try:
        yield target
    finally:
        _release(fd, path)


@contextmanager
def _folder_lock(folder: Path):
    """The lock under which a folder's journals are written, replayed and its temporaries swept; re-entrant
    in a thread, waited for (up to :data:`LOCK_WAIT_SECONDS`) across threads and processes."""
    folder = Path(folder).resolve()
    path = _lock_path(f"folder:{folder}")
    held = _HELD.__dict__.setdefault("depth", {})
    if held.get(path):
        held[path] += 1
        try:
            yield
        finally:
            held[path] -= 1
        return
    fd = _acquire(path, LOCK_WAIT_SECONDS, BusyError(f"{folder}: another humous_lite writer has been committing files "
                                                     f"there for {LOCK_WAIT_SECONDS:.0f} s; try again when it has finished"))
    held[path] = 1
    try:
        yield
    finally:
        del held[path]
        _release(fd, path)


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


def _writer_alive(host: str, pid: int) -> bool:
    """True unless the writer is known to be gone (a writer on another host cannot be asked: alive)."""
    return host != _HOST or pid == os.getpid() or _alive(pid)


def _put_back(old: Path, target: Path) -> bool:
    """Rename ``old`` (a target's previous contents) back onto ``target`` if ``target`` is missing."""
    if os.path.lexists(target):
        return False
    try:
        os.rename(old, target)
    except OSError:
        return False
    return True


def _journals(folder: Path) -> list[Path]:
    try:
        return sorted(folder / n for n in os.listdir(folder) if JOURNAL_NAME.match(n))
    except OSError:
        return []


def _journal_names(folder: Path) -> set[str]:
    """The names the journals in ``folder`` list (read only to leave them alone); an unsafe journal file is
    an :class:`UnsafeFileError`."""
    names = set()
    for journal in _journals(folder):
        try:
            doc = json.loads(read_small(journal))
        except UnsafeFileError:
            raise
        except (OSError, ValueError):  # gone, or not a journal this package wrote: it lists nothing of ours
            continue
        rows = doc.get("renames") if isinstance(doc, dict) else None
        for row in rows if isinstance(rows, list) else []:
            names |= {n for n in (row[:2] if isinstance(row, list) else []) if isinstance(n, str)}
    return names


def sweep(folder) -> list[Path]:
    """Remove the registered temporaries that dead writers left in ``folder``; returns what was removed.

    Only paths this package registered before creating them (see the module docstring) are candidates:
    a file or folder the package did not name and register is never removed, whatever its name. One that
    held a target's previous contents goes back onto the target if the target is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    with _folder_lock(folder):
        return _sweep(folder)


def _sweep(folder: Path) -> list[Path]:
    try:
        pending = _journal_names(folder)
    except UnsafeFileError as e:
        warnings.warn(f"{e}; nothing in {folder} was swept", JournalWarning, stacklevel=3)
        return []
    here, gone = folder.resolve(), []
    for entry, path, host, pid, restore in _registered():
        if path.parent != here or path.name in pending or _writer_alive(host, pid):
            continue
        if os.path.lexists(path) and not path.is_symlink():  # never ours: a link
            if restore is None:
                _remove(path)
                gone.append(path)
            elif not _put_back(path, restore):
                warnings.warn(f"{path}: kept; it holds the earlier contents of {restore}, which a writer that stopped "
                              f"was replacing; remove it if {restore} is complete", JournalWarning, stacklevel=3)
        entry.unlink(missing_ok=True)
    return gone


# ------------------------------------------------------------------------------------------ the journal
def _sign(key: bytes, body: dict) -> str:
    return hmac.new(key, json.dumps(body, sort_keys=True, separators=(",", ":")).encode(), "sha256").hexdigest()


def _plain_name(name) -> bool:
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name and "\0" not in name
            and not (os.altsep and os.altsep in name) and os.sep not in name and not os.path.isabs(name)
            and not JOURNAL_NAME.match(name))


def _shown(text, limit: int = 200) -> str:
    """``text`` fit for a one-line message (a path from an unverified file)."""
    text = str(text)[:limit]
    return text if text.isprintable() else repr(text)


_SIGNED = {1: ("version", "folder", "renames"), 2: ("version", "folder", "host", "pid", "renames")}


def _well_formed(doc) -> bool:
    if not (isinstance(doc, dict) and doc.get("version") in _SIGNED and isinstance(doc.get("mac"), str)):
        return False
    keys = set(_SIGNED[doc["version"]]) | {"mac"}
    return (set(doc) in (keys, keys | {"hint"}) and isinstance(doc["folder"], str) and isinstance(doc["renames"], list)
            and all(isinstance(r, list) and len(r) == 3 and all(isinstance(x, str) for x in r) for r in doc["renames"])
            and (doc["version"] == 1 or (isinstance(doc["host"], str) and type(doc["pid"]) is int)))


def _verified(folder: Path, journal: Path) -> dict | None:
    """``journal`` if this package signed it for ``folder`` (None: it is gone); else a :class:`JournalError`."""
    def refuse(why: str, kind=JournalError):
        raise kind(f"{journal}: refusing to replay this commit journal ({why}); nothing was changed. "
                   "humous_lite replays only journals it signed for this folder: remove the file if you did not expect it")
    try:
        data = read_small(journal)
    except FileNotFoundError:
        return None
    except UnsafeFileError as e:
        refuse(f"{e.why}, not a plain file of at most {SMALL_BYTES} bytes")
    except OSError as e:
        refuse(f"unreadable: {e.strerror or type(e).__name__}")
    try:
        doc = json.loads(data)
    except ValueError as e:
        refuse(f"unreadable: {type(e).__name__}")
    if not _well_formed(doc):
        refuse("malformed: expected the signed form this package writes")
    key = _key(create=False)
    if key is None or not hmac.compare_digest(_sign(key, {k: doc[k] for k in _SIGNED[doc["version"]]}), doc["mac"]):
        hint = doc.get("hint")
        here = str(state_dir())
        if isinstance(hint, dict) and isinstance(hint.get("state"), str) and hint["state"] != here:
            temps = [_shown(r[0]) for r in doc["renames"] if _plain_name(r[0])][:5]
            writer = f"pid {_shown(hint.get('pid'), 20)} on {_shown(hint.get('host'), 60)}"
            raise _ForeignJournal(
                f"{journal}: refusing to replay this commit journal (signed under another state folder, "
                f"{_shown(hint['state'])}, by {writer}; this one is {here}); nothing was changed. Run with "
                f"HUMOUS_STATE_DIR={shlex.quote(_shown(hint['state']))} to finish it, or remove it and its temporaries {temps}")
        refuse("not signed by humous_lite for this user")
    if doc["folder"] != str(folder.resolve()):
        refuse(f"signed for another folder, {doc['folder']!r}")
    names = [n for r in doc["renames"] for n in r[:2]]
    for tmp_name, name, digest in doc["renames"]:
        if not (_plain_name(tmp_name) and _plain_name(name)) or not _is_temp_of(tmp_name, name):
            refuse(f"{tmp_name!r} -> {name!r} is not a temporary of a file in this folder")
        tmp, target = folder / tmp_name, folder / name
        if os.path.lexists(tmp):
            try:
                ok = _sha256(tmp, single=True) == digest  # a plain file, no link, no other hard link: the one written
            except (UnsafeFileError, OSError):
                ok = False
            if not ok:
                refuse(f"{tmp_name!r} is not the file this package wrote")
        if target.is_dir() and not target.is_symlink():
            refuse(f"{name!r} is a folder")
    if len(set(names)) != len(names):
        refuse("a name is listed twice")
    return doc


def _in_progress(journal: Path, doc: dict) -> bool:
    """True while the commit that wrote ``journal`` may still be running (see the module docstring)."""
    if journal.parent.resolve() / journal.name in _COMMITTING:
        return True
    if doc["version"] == 1 or doc["pid"] == os.getpid() and doc["host"] == _HOST:  # this process's: not running
        return False
    try:
        fresh = time.time() - os.lstat(journal).st_mtime < _COMMIT_SECONDS
    except OSError:
        return True  # gone already: its writer finished it
    return fresh and _writer_alive(doc["host"], doc["pid"])


def recover(folder, on_foreign: str = "raise") -> list[Path]:
    """Finish the groups that this package committed in ``folder`` and whose writer was killed; returns the
    targets. A journal it did not sign for this folder is a :class:`JournalError`; a live writer's is left
    to it. ``on_foreign="warn"`` (read-only paths): a journal signed under another state folder, or a state
    folder that cannot be used, is a :class:`JournalWarning` and nothing is replayed."""
    if on_foreign not in ("raise", "warn"):
        raise ValueError(f"on_foreign: expected 'raise' or 'warn', got {on_foreign!r}")
    folder = Path(folder)
    if not _journals(folder):
        return []
    try:
        with _folder_lock(folder):
            checked = []
            for journal in _journals(folder):  # everything is checked before anything is renamed
                try:
                    doc = _verified(folder, journal)
                except _ForeignJournal as e:
                    if on_foreign == "raise":
                        raise
                    warnings.warn(f"{e}; not replayed", JournalWarning, stacklevel=2)
                    continue
                if doc is not None and not _in_progress(journal, doc):
                    checked.append((journal, doc))
            done = []
            for journal, doc in checked:
                for tmp_name, name, _ in doc["renames"]:
                    if os.path.lexists(folder / tmp_name):  # not yet renamed when the writer died
                        try:
                            os.replace(folder / tmp_name, folder / name)
                        except FileNotFoundError:  # renamed meanwhile (by a writer this lock does not cover)
                            continue
                        done.append(folder / name)
                journal.unlink(missing_ok=True)
            return done
    except StateError as e:
        if on_foreign == "raise":
            raise
        warnings.warn(f"{e}; the commit journals in {folder} were not replayed", JournalWarning, stacklevel=2)
        return []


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
    body = {"version": 2, "folder": str(folder.resolve()), "host": _HOST, "pid": os.getpid(),
            "renames": [[tmp.name, path.name, _sha256(tmp)] for tmp, path in pairs]}
    doc = {**body, "mac": _sign(_key(create=True), body), "hint": {"state": str(state_dir()), "host": _HOST, "pid": os.getpid()}}
    with _folder_lock(folder):
        name = JOURNAL if not os.path.lexists(folder / JOURNAL) else f".humous-commit-{secrets.token_hex(8)}.json"
        journal, mine = folder / name, folder.resolve() / name
        _COMMITTING.add(mine)
        try:
            with staged([temp_path(journal)]) as (journal_tmp,):
                journal_tmp.write_text(json.dumps(doc))
                os.replace(journal_tmp, journal)  # the commit point: from here on the group is the new one
            placed = os.lstat(journal)
            for tmp, _ in pairs:  # the journal owns them now: neither SIGTERM, nor the sweep, nor an error removes them
                entry = _LIVE.pop(tmp, None)
                if entry is not None:
                    entry.unlink(missing_ok=True)
            for (tmp, path), (_, _, digest) in zip(pairs, body["renames"]):
                try:
                    os.replace(tmp, path)
                except FileNotFoundError:  # replayed by another writer (one that could not see this one alive)
                    if not (os.path.isfile(path) and _sha256(path) == digest):
                        raise
            now = os.lstat(journal) if os.path.lexists(journal) else None
            if now is not None and (now.st_dev, now.st_ino) == (placed.st_dev, placed.st_ino):  # never another's journal
                journal.unlink()
        finally:
            _COMMITTING.discard(mine)


# ------------------------------------------------------------------------------------------ writing
def _clean_up(tmp: Path):
    """Remove this process's temporary ``tmp``; one holding a target's previous contents goes back instead
    (or, if the target is there again, is kept and named)."""
    entry, target = _LIVE.pop(tmp, None), _RESTORE.pop(tmp, None)
    if entry is None:
        return
    if target is not None and os.path.lexists(tmp) and not tmp.is_symlink():
        if not _put_back(tmp, target):
            warnings.warn(f"{tmp}: kept; it holds the earlier contents of {target}, which could not be put back",
                          JournalWarning, stacklevel=3)
    else:
        _remove(tmp)
    entry.unlink(missing_ok=True)


def _on_sigterm(signum, frame):
    for p in list(_LIVE):
        _clean_up(p)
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


def _normal(p) -> Path:
    return Path(p).parent.resolve() / Path(p).name


def hold_previous(old, target):
    """``old``, a folder this process staged, is about to take ``target``'s previous contents: until
    :func:`previous_superseded`, an error, SIGTERM or a later sweep puts it back onto ``target`` instead of
    removing it (where ``target`` is missing)."""
    old = _normal(old)
    _LIVE[old] = _register(old, restore=Path(target).absolute(), entry=_LIVE[old])
    _RESTORE[old] = Path(target).absolute()


def previous_superseded(old):
    """``target`` has its new contents: ``old`` is again a temporary, removed when the staging ends."""
    old = _normal(old)
    _LIVE[old] = _register(old, entry=_LIVE[old])
    _RESTORE.pop(old, None)


def keep(tmp):
    """Forget ``tmp``: neither the end of the staging, nor SIGTERM, nor a sweep touches it any more."""
    tmp = _normal(tmp)
    _RESTORE.pop(tmp, None)
    entry = _LIVE.pop(tmp, None)
    if entry is not None:
        entry.unlink(missing_ok=True)


def restore_previous(old) -> bool:
    """Put ``old`` back onto its target now (True), or keep it where it is (False; see :func:`keep`)."""
    old = _normal(old)
    target = _RESTORE.get(old)
    done = target is not None and _put_back(old, target)
    keep(old)
    return done


@contextmanager
def staged(tmps: list[Path], what: str | None = None):
    """Register ``tmps`` while the body writes them; whatever is left of them afterwards is removed.

    A disk that refuses the write (read-only, full) becomes a :class:`WriteError` naming ``what`` (the
    caller's argument) and the target; a state folder that cannot be used, a :class:`StateError`."""
    tmps = [_normal(t) for t in tmps]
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
        for t in tmps:  # not committed to a journal
            _clean_up(t)


@contextmanager
def atomic_paths(*paths, folder: bool = False, what: str | None = None):
    """Yield one temporary path per target; on a clean exit all are renamed onto their targets together.

    Used where files belong together (a checkpoint and its checksum): nothing is replaced until every
    one of them is written, then they are committed as one group (the journal of the module docstring).
    """
    paths = [Path(p) for p in paths]
    for parent in sorted({p.parent for p in paths}):
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            if e.errno in _DISK_ERRNOS:
                raise _disk_error(e, parent, what) from None
            raise
        with _folder_lock(parent):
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
