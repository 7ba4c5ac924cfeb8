"""Where the batches of a large grid run: in this process, in local processes, or on Dask.

A grid is split into batches (:func:`split`); each batch is one call of a pure, picklable function
on plain data (configuration dicts in, metric dicts out), so the same code runs in this process,
in a :class:`concurrent.futures.ProcessPoolExecutor`, or on a Dask cluster (the optional extra
``dask``: ``pip install 'vsis-hil[dask]'``), local (``scheduler="local"``, a
:class:`distributed.LocalCluster`) or remote (``scheduler="tcp://host:8786"``). Results come back
in grid order whatever the order the batches finish in.
"""

from __future__ import annotations

import concurrent.futures as cf
from typing import Any, Callable, Sequence

from vsis_hil.errors import ConfigError

__all__ = ["split", "map_batches"]


def split(items: Sequence[Any], batch_size: int) -> list[list[Any]]:
    """``items`` in consecutive batches of at most ``batch_size``."""
    if batch_size < 1:
        raise ConfigError("batch_size", f"expected >= 1, got {batch_size}")
    return [list(items[i:i + batch_size]) for i in range(0, len(items), batch_size)]


def _dask_client(scheduler: str, workers: int):
    try:
        from distributed import Client, LocalCluster
    except ImportError as err:
        raise ConfigError("scheduler", "expected the optional extra 'dask' (pip install 'vsis-hil[dask]') for "
                                       f"--scheduler {scheduler}, got no dask.distributed installed") from err
    if scheduler == "local":
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        return Client(cluster), cluster
    return Client(scheduler), None


def map_batches(fn: Callable[[Any], Any], batches: Sequence[Any], *, scheduler: str | None = None,
                workers: int = 1, progress: bool = False, desc: str = "batches") -> list[Any]:
    """``[fn(b) for b in batches]``, run where ``scheduler`` and ``workers`` say.

    Parameters
    ----------
    fn : callable
        A module-level function (picklable) of one batch.
    batches : sequence
    scheduler : None, "local" or a Dask scheduler address
        None: this machine without Dask (``workers`` 1: this process; more: a process pool).
    workers : int
        Local processes (or local Dask workers).
    progress : bool
        A tqdm bar over finished batches.
    """
    batches = list(batches)
    bar = None
    if progress and len(batches) > 1:
        from tqdm import tqdm

        bar = tqdm(total=len(batches), desc=desc, unit="batch")
    try:
        if scheduler is None and workers <= 1:
            out = []
            for b in batches:
                out.append(fn(b))
                if bar is not None:
                    bar.update(1)
            return out
        if scheduler is None:
            results: list[Any] = [None] * len(batches)
            with cf.ProcessPoolExecutor(max_workers=workers) as pool:
                futures = {pool.submit(fn, b): i for i, b in enumerate(batches)}
                for fut in cf.as_completed(futures):
                    results[futures[fut]] = fut.result()
                    if bar is not None:
                        bar.update(1)
            return results
        client, cluster = _dask_client(scheduler, workers)
        try:
            from distributed import as_completed

            futures = client.map(fn, batches, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            results = [None] * len(batches)
            for fut in as_completed(futures):
                results[index[fut.key]] = fut.result()
                if bar is not None:
                    bar.update(1)
            return results
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        if bar is not None:
            bar.close()
