"""Sweeps on Dask distributed: a local cluster's settings, the client, and the cases in tasks.

:func:`dask_client` gives a client of an existing cluster or of a ``LocalCluster``
on this machine (single-threaded worker processes, bound to 127.0.0.1, forked with
the bench loaded); :func:`run_dask` hands it the cases in guided tasks
(:func:`chunk_sizes`) and passes each finished row on as it comes.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from harness.experiments.sweepcase import run_chunk, warm

CHUNK_MAX = 16  # cases per Dask task, at most (a finished task's rows are journalled together)
CHUNKS_PER_WORKER = 4  # a task takes this share of what is left per worker (guided: see chunk_sizes)


def local_start_method() -> str:
    """How a local cluster starts its workers: forked from this process on Linux (1.0-1.5 s sooner
    than spawned ones, which each import Dask and the bench again, and they close sooner too);
    elsewhere Dask's default, spawn (fork is not safe on macOS)."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


def local_cluster_config() -> dict[str, Any]:
    """Dask settings of a local cluster: its start method, and its diagnostics (for a dashboard the
    sweep does not open) at a slower pace, since on two cores every wake-up of a worker's or the
    scheduler's event loop is time taken from the cases (measured in three alternating pairs of
    2-worker runs of the 200-case population sweep: the cases' summed time 15.2-15.9 s with these,
    16.9-18.2 s with Dask's defaults)."""
    return {
        "distributed.worker.multiprocessing-method": local_start_method(),
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.admin.system-monitor.interval": "5s",
        "distributed.worker.memory.monitor-interval": "5s",
    }


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, or of a local cluster of ``workers`` processes
    (127.0.0.1), closed on the way out; None when ``workers`` <= 1 and no scheduler (run here).

    A local cluster forks its workers (:func:`local_start_method`): enter this before starting
    threads of one's own (a progress bar's), so that no lock they hold is copied held into a worker.
    """
    if workers <= 1 and scheduler is None:
        yield None
        return
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("sweeps on Dask need dask[distributed]: pip install 'wastegate-bench[sweep]'") from None
    cluster = None
    # a log line of Dask's scheduler thread written as a worker forks leaves the stream's lock held in
    # the worker, which hangs on its own first line (seen: StreamHandler.flush); below WARNING none
    dask_log = logging.getLogger("distributed")
    level = dask_log.level
    if scheduler is None and local_start_method() == "fork":
        dask_log.setLevel(max(level, logging.WARNING))
    try:
        if scheduler is None:
            with dask.config.set(local_cluster_config()):
                if local_start_method() == "fork":
                    warm()  # loaded once here, and the workers are forked with it: no import in each of them
                cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
                )
        try:
            client = Client(cluster if cluster is not None else scheduler)
        except BaseException:
            if cluster is not None:
                cluster.close()
            raise
        try:
            yield client
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        dask_log.setLevel(level)


def chunk_sizes(n: int, workers: int) -> list[int]:
    """Cases per task, in submission order: guided, each a ``1 / (CHUNKS_PER_WORKER * workers)`` share
    of the cases left (at most :data:`CHUNK_MAX`), down to single cases at the end.

    Long tasks first cost the scheduler little; short ones last keep the workers' finishing times
    within about one case of each other (with equal tasks of 6 cases, the 200-case population sweep's
    two workers finished 0.17-0.24 s apart).
    """
    sizes, left = [], n
    while left > 0:
        size = max(1, min(CHUNK_MAX, -(-left // (CHUNKS_PER_WORKER * workers))))
        sizes.append(size)
        left -= size
    return sizes


def run_dask(todo: list[dict[str, Any]], out: Path, done: Callable[[dict[str, Any]], None], client: Any) -> None:
    from dask.distributed import as_completed

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    chunks, start = [], 0
    for size in chunk_sizes(len(todo), workers):
        chunks.append(todo[start : start + size])
        start += size
    futures = [client.submit(run_chunk, chunk, str(out), pure=False) for chunk in chunks]
    for fut in as_completed(futures):
        for row in fut.result():
            done(row)
