"""Campaign tasks on Dask: a scheduler address, or ``local`` for an in-machine LocalCluster.

``map_on_dask(fn, tasks, address)`` submits ``fn(*task)`` for every task and yields the results in
completion order (the callers sort by their own keys, so the order never reaches a result). The
tasks carry their seeds (the seed tree is a function of campaign seed, scenario and run index),
so a result does not depend on which worker ran it: a campaign on Dask writes the same
summary.json as on the process pool.

``address``: ``local`` starts a :class:`distributed.LocalCluster` with one single-threaded worker
process per core (or ``local:N`` for N workers); anything else is a scheduler address such as
``tcp://10.0.0.5:8786`` (docs/fleet.md: ``dask scheduler`` / ``dask worker`` on other machines;
every worker needs forktrack installed and the scenario files at the same paths).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence

from .errors import ForktrackError


def _client(address: str):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ForktrackError(
            "Dask is not installed; install the 'cluster' extra (pip install 'forktrack[cluster]')",
            field="--dask",
        ) from None
    if address == "local" or address.startswith("local:"):
        n = os.cpu_count() or 1
        if address.startswith("local:"):
            try:
                n = int(address.removeprefix("local:"))
            except ValueError:
                raise ForktrackError(f"expected local or local:N, got {address!r}", field="--dask") from None
            if n < 1:
                raise ForktrackError(f"needs at least 1 worker, got {n}", field="--dask")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)  # fmt: skip
        return Client(cluster), cluster
    try:
        return Client(address, timeout="20s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise ForktrackError(f"cannot reach the Dask scheduler {address!r}: {exc}", field="--dask") from None


def map_on_dask(
    fn: Callable, tasks: Sequence[tuple], address: str, progress: Callable[[int, int], None] | None = None
) -> Iterator:
    """Yield ``fn(*task)`` for every task, computed on the Dask cluster at ``address``."""
    from distributed import as_completed

    client, cluster = _client(address)
    try:
        futures = [client.submit(fn, *task, pure=False) for task in tasks]
        for done, fut in enumerate(as_completed(futures), start=1):
            yield fut.result()
            if progress:
                progress(done, len(tasks))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
