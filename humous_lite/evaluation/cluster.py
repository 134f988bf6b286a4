"""Where the evaluation's chunks run: here, one after another, or as tasks of a Dask distributed cluster.

    with dask_client(workers=2) as client:          # a local cluster of two single-thread worker processes
        evaluate("full", client=client)
    with dask_client(scheduler="tcp://head:8786"):  # an existing cluster, e.g. one dask-jobqueue started on SLURM

Single-thread workers, because two one-thread processes side by side measured faster here than one
process with two threads (docs/experiments.md, "What the evaluation costs").
"""
from __future__ import annotations

from contextlib import contextmanager


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, timeout: float = 120):
    """A ``distributed.Client`` for ``workers`` local single-thread workers or the cluster at ``scheduler``
    (its address), closed on exit; ``None`` (the serial run) when neither is given. Waits until the
    workers have joined, so that what the run reports about them is true from its first line."""
    if workers is not None and scheduler is not None:
        raise ValueError(f"workers, scheduler: give one of them, got workers={workers!r} and scheduler={scheduler!r}")
    if workers is None and scheduler is None:
        yield None
        return
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ValueError(f"scheduler: expected an address such as 'tcp://host:8786', got {scheduler!r}")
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
        try:
            client = Client(scheduler, timeout=timeout)
        except OSError as e:  # distributed's "Timed out trying to connect", a refused connection
            raise ConnectionError(f"scheduler: no Dask scheduler answered at {scheduler!r} within {timeout:g} s ({e})") from e
        with client:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except TimeoutError as e:
                raise ConnectionError(f"scheduler: no worker joined the cluster at {scheduler!r} within {timeout:g} s") from e
            yield client
