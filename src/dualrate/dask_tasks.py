"""The Dask side of :func:`dualrate.parallel.run_tasks`: the tasks on a Dask cluster.

Dask is an optional extra; without it, asking for it is one input error.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from dualrate.errors import InputError

CONNECT_TIMEOUT = "10s"
"""How long a scheduler at an address is tried before it is an input error."""


def on_dask(
    task: Callable[..., Any], wrapped: list[tuple[Any, ...]], address: str, workers: int
) -> Iterator[tuple[int, tuple[Any, float]]]:
    """``task(*w)`` for each ``w`` of ``wrapped`` on Dask distributed at ``address`` (or a
    ``LocalCluster`` of ``workers`` single-threaded processes for ``"local"``), as
    ``(index, result)`` in the order they finish; the client (and cluster) closed after."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise InputError(
            "--dask", "dask", "needs the optional extra: pip install 'dualrate[dask]'"
        ) from None
    cluster = None
    if address == "local":
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError("--dask", "address", f"cannot reach {address!r}: {exc}") from None
    try:
        futs = [client.submit(task, *w, pure=False) for w in wrapped]
        index = {f.key: i for i, f in enumerate(futs)}
        for f in dask_completed(futs):
            yield index[f.key], f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
