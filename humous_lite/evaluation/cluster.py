"""Where the evaluation's chunks run: here, one after another, or as tasks of a Dask distributed cluster.

    with dask_client(workers=2) as client:          # a local cluster of two single-thread worker processes
        evaluate("full", client=client)
    with dask_client(scheduler="tcp://head:8786"):  # an existing cluster, e.g. one dask-jobqueue started on SLURM

Single-thread workers, because two one-thread processes side by side ran faster here than one
process with two threads (docs/experiments.md, "What the evaluation costs").
"""
from __future__ import annotations

import re
from contextlib import contextmanager

DEVICES = "cpu, cuda, cuda:N or mps"
_DEVICE = re.compile(r"cpu(?::0)?|cuda(?::\d{1,3})?|mps(?::0)?")
CONNECT_SECONDS = 5.0  # how long a scheduler has to answer: a wrong address fails in seconds, not minutes
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})|inproc://\S+")


def check_address(scheduler, name: str = "scheduler") -> str:
    """``scheduler`` unchanged if it has the form of a Dask address, ``[tcp://]host:port`` (or tls, ws, wss,
    ucx, inproc); nothing is contacted."""
    m = _ADDRESS.fullmatch(scheduler) if isinstance(scheduler, str) else None
    if m is None or (m[2] is not None and not 1 <= int(m[2]) <= 65535):
        raise ValueError(f"{name}: expected an address such as 'tcp://host:8786' (a Dask scheduler's), got {scheduler!r}")
    return scheduler


def check_device(device, name: str = "device") -> str:
    """``device`` as torch names it (``"cuda:1"``), if it is one of :data:`DEVICES` and this machine has it
    (:func:`~humous_lite.checks.as_device`); the check that the evaluation, its workers and
    ``--device`` share. ``"meta"`` is refused: an evaluation needs numbers. Nothing is moved."""
    if not (isinstance(device, str) or type(device).__name__ == "device") or not _DEVICE.fullmatch(str(device)):
        raise ValueError(f"{name}: expected {DEVICES}, got {device!r}")  # "meta" too: an evaluation needs numbers
    from ..checks import as_device  # lazy: a mistyped flag is answered without loading torch
    dev = as_device(device, name)
    return "cpu" if dev.type == "cpu" else str(dev)  # "cpu:0" is the CPU: the shipped path, the same cache


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, timeout: float = 120,
                connect_timeout: float = CONNECT_SECONDS):
    """A ``distributed.Client`` for ``workers`` local single-thread workers or the cluster at ``scheduler``
    (its address), closed on exit; ``None`` (the serial run) when neither is given. Waits until the
    workers have joined (up to ``timeout`` s), so that what the run reports about them is true from its
    first line; the scheduler must answer within ``connect_timeout`` s (or ``timeout``, if shorter)."""
    if workers is not None and scheduler is not None:
        raise ValueError(f"workers, scheduler: give one of them, got workers={workers!r} and scheduler={scheduler!r}")
    if workers is None and scheduler is None:
        yield None
        return
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    if scheduler is not None:
        check_address(scheduler)
    for name, seconds in (("timeout", timeout), ("connect_timeout", connect_timeout)):
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not 0 < seconds < float("inf"):
            raise ValueError(f"{name}: expected seconds > 0, got {seconds!r}")
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:  # the optional extra
        raise ImportError("workers/scheduler: Dask distributed is not installed; pip install 'humous_lite[scale]'") from e
    if workers is not None:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.wait_for_workers(workers, timeout=timeout)
            yield client
    else:
        connect = min(connect_timeout, timeout)
        try:
            client = Client(scheduler, timeout=connect)
        except OSError as e:  # distributed's "Timed out trying to connect", a refused connection
            raise ConnectionError(f"scheduler: no Dask scheduler answered at {scheduler!r} within {connect:g} s ({e})") from e
        with client:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except TimeoutError as e:
                raise ConnectionError(f"scheduler: no worker joined the cluster at {scheduler!r} within {timeout:g} s") from e
            yield client
