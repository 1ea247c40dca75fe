"""The Dask client of a sweep: a LocalCluster on this machine, or an existing scheduler."""

from __future__ import annotations

import os
from typing import Optional


def local_cluster(workers: int, dashboard: bool = False):
    """A ``distributed.LocalCluster`` of ``workers`` processes, one thread each, on 127.0.0.1.

    Every worker inherits this process's environment (one BLAS thread, see
    :mod:`mtt_bringup.blas_threads`). No dashboard unless ``dashboard`` (then on a free loopback
    port; its address is ``cluster.dashboard_link``).
    """
    from distributed import LocalCluster
    return LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True, host='127.0.0.1',
                        dashboard_address='127.0.0.1:0' if dashboard else None,
                        scheduler_kwargs={'dashboard': dashboard}, silence_logs=40)


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:
        return max(os.cpu_count() or 1, 1)


def connect(scheduler: Optional[str], workers: int, dashboard: bool = False):
    """``(client, cluster)``: a client of ``scheduler`` (cluster None), or of a new local cluster."""
    from distributed import Client
    if scheduler:
        return Client(scheduler, timeout='30s'), None
    cluster = local_cluster(workers, dashboard)
    return Client(cluster), cluster


__all__ = ['local_cluster', 'default_workers', 'connect']
