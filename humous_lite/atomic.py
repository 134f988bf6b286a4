"""Atomic writes: every file the package writes appears whole or not at all.

A reader (or a crash) never sees half a file: the data goes to a temporary file beside the target, in the
same folder so that the rename stays on one file system, and ``os.replace`` puts it in place. The
temporary file keeps the target's suffix, which numpy, torch and matplotlib read as the format, and is
removed when writing fails.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on a clean exit it is renamed onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path, text: str) -> Path:
    """``Path.write_text``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)
