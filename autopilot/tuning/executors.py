"""Where batch evaluations run: a local process pool (default) or a Dask cluster (docs/performance.md).

``open_executor("local", workers)`` is a ``concurrent.futures.ProcessPoolExecutor``;
``open_executor("dask://HOST:PORT")`` connects to a running ``dask.distributed`` scheduler and
hands back its ``concurrent.futures``-compatible executor, so PSO and Monte Carlo code maps
jobs the same way on either. The work is split the same way in both cases, and every job is
seeded, so a campaign gives the same numbers wherever it runs (a test checks it).
Dask is an optional extra: ``pip install -e ".[dask]"``.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

DASK_PREFIX = "dask://"


class ExecutorError(ValueError):
    """An unknown executor spec, or Dask asked for but not installed / not reachable."""


def parse_spec(spec: str | None) -> str:
    if spec is None or spec == "local":
        return "local"
    if spec.startswith(DASK_PREFIX) and ":" in spec[len(DASK_PREFIX):]:
        return spec
    raise ExecutorError(f"executor must be 'local' or 'dask://HOST:PORT', got {spec!r}")


@contextmanager
def open_executor(spec: str | None, workers: int = 2) -> Iterator[Executor]:
    spec = parse_spec(spec)
    if spec == "local":
        with ProcessPoolExecutor(max(1, workers)) as pool:
            yield pool
        return
    try:
        from distributed import Client
    except ImportError as exc:
        raise ExecutorError("a dask:// executor needs dask.distributed: "
                            'pip install -e ".[dask]"') from exc
    address = "tcp://" + spec[len(DASK_PREFIX):]
    try:
        client = Client(address, timeout=10)
    except OSError as exc:
        raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
    try:
        yield client.get_executor()
    finally:
        client.close()
