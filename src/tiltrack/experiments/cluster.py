"""The Dask client the studies run on: a running scheduler's, or a `LocalCluster` of worker
processes on loopback, closed with the client (one home for how a study gets its workers)."""

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from tiltrack.params import ParameterError

__all__ = ["dask_client"]


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A Dask client, closed (and its local cluster with it) on leaving.

    Parameters
    ----------
    scheduler : str, optional
        A running scheduler's address; by default a `LocalCluster` of `workers` processes of
        one thread each (one a core), on 127.0.0.1, its dashboard on a free port.
    workers : int, optional

    Yields
    ------
    distributed.Client
    """
    from dask.distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0")
    try:
        try:
            client = Client(scheduler if cluster is None else cluster)
        except OSError as exc:  # no scheduler there, or none that answers: the user's input
            raise ParameterError(f"--scheduler: cannot reach {scheduler} ({exc})") from None
        with client:
            yield client
    finally:
        if cluster is not None:
            cluster.close()
