"""Independent tasks run serially, on local processes or on a Dask cluster.

One runner for every sweep of the package (``compare``'s runs, the fits of
a model comparison, the starts of a multi-start fit), so that all of them
take the same ``workers`` and ``scheduler`` arguments and give the results
of the serial run, in the order of the tasks.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Sequence

from .checks import positive_integer

__all__ = ["run_tasks", "check_parallel", "client_for"]


def check_parallel(workers, scheduler) -> None:
    """Refuse, before any work, both a worker count and a scheduler."""
    if scheduler is not None and workers != 1:
        raise ValueError("give workers (processes on this machine) or scheduler (a Dask cluster), not both")
    positive_integer("workers", workers)


def run_tasks(fn: Callable, tasks: Sequence, *, workers: int = 1, scheduler=None,
              progress: Callable[[int, int], None] | None = None) -> list:
    """``[fn(t) for t in tasks]``, serially, on ``workers`` local processes,
    or on the Dask cluster ``scheduler`` (an address or a
    ``distributed.Client``).

    ``fn`` must be a module-level function and the tasks picklable for the
    parallel forms. ``progress(done, total)`` is called as tasks finish.
    """
    check_parallel(workers, scheduler)
    if scheduler is not None:
        client = client_for(scheduler)
        return _on_cluster(client, fn, tasks, progress, own=not _is_client(scheduler))
    out: list = []
    if workers == 1:
        for task in tasks:
            out.append(fn(task))
            if progress is not None:
                progress(len(out), len(tasks))
        return out
    with ProcessPoolExecutor(max_workers=int(workers)) as pool:
        for result in pool.map(fn, tasks):
            out.append(result)
            if progress is not None:
                progress(len(out), len(tasks))
    return out


def _is_client(obj) -> bool:
    return type(obj).__name__ == "Client" and hasattr(obj, "submit")


def client_for(scheduler):
    """A ``distributed.Client`` for ``scheduler`` (an address or a Client),
    checked before any run."""
    if _is_client(scheduler):
        return scheduler
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"scheduler must be a Dask scheduler address such as 'tcp://127.0.0.1:8786' or a "
                         f"distributed.Client, got {scheduler!r}")
    try:
        from distributed import Client
    except ImportError:
        raise ImportError("a Dask cluster needs dask.distributed: pip install 'mrsuspension[cluster]'") from None
    try:
        return Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"scheduler {scheduler!r}: could not connect ({exc}); is a dask scheduler "
                         f"running there (dask scheduler; dask worker ADDRESS)?") from None


def _on_cluster(client, fn, tasks, progress, own: bool) -> list:
    """The results on a Dask cluster, in the order of ``tasks``."""
    from distributed import as_completed
    try:
        futures = client.map(fn, list(tasks), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        out: list = [None] * len(tasks)
        for done, fut in enumerate(as_completed(futures), 1):
            out[index[fut.key]] = fut.result()
            if progress is not None:
                progress(done, len(tasks))
        return out
    finally:
        if own:
            client.close()
