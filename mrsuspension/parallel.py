"""Independent tasks run serially, on local processes or on a Dask cluster.

One runner for every sweep of the package (``compare``'s runs, the fits of
a model comparison, the starts of a multi-start fit), so that all of them
take the same ``workers`` and ``scheduler`` arguments and give the results
of the serial run, in the order of the tasks.

Local processes are never more than the tasks (``workers=1000`` for 2 tasks
starts 2), a count above the machine's cores is run but warned about, and
one whose processes would not fit in memory is refused.

A Dask cluster runs the code it is sent: the tasks travel as pickles, which
the workers execute, and results come back the same way. Connect only to a
scheduler you trust (your own cluster, over ``tls://`` with distributed's
security configuration where the network is shared); anyone who can reach a
scheduler can run code on its workers, and a scheduler can run code in its
clients.
"""

from __future__ import annotations

import os
import re
import warnings
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Sequence

from .checks import BadInput, positive_integer, refuse_memory

__all__ = ["run_tasks", "check_parallel", "client_for", "check_scheduler_address", "cores", "ClusterUnavailable",
           "CONNECT_TIMEOUT", "WORKER_MEMORY"]

#: Seconds to wait for a scheduler to answer before giving up.
CONNECT_TIMEOUT = 10.0

#: Memory a worker process takes before its task [bytes]: Python, numpy,
#: CasADi and the package imported (about 0.2 GB measured).
WORKER_MEMORY = 250e6

_INSTALL = "pip install 'mrsuspension[cluster]'"


class ClusterUnavailable(BadInput):
    """``scheduler=`` cannot be used: dask.distributed is not installed, or
    no scheduler answers at the address."""


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_parallel(workers, scheduler) -> None:
    """Refuse, before any work, both a worker count and a scheduler, and a
    scheduler address that cannot be one."""
    if scheduler is not None and workers != 1:
        raise BadInput("give workers (processes on this machine) or scheduler (a Dask cluster), not both")
    positive_integer("workers", workers)
    if scheduler is not None and not _is_client(scheduler):
        check_scheduler_address(scheduler)


#: A scheduler address: an optional protocol, a host, and a port.
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z][a-z0-9+.-]*)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[^:/\s\[\]]+)"
                      r"(?::(?P<port>[^/]*))?/?$")


def check_scheduler_address(scheduler) -> str:
    """``scheduler`` if it reads as a Dask scheduler address
    (``tcp://host:port``, ``tls://host:port``, ``host:port``), with a port
    from 1 to 65535; :class:`~mrsuspension.checks.BadInput` otherwise."""
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise BadInput(f"scheduler must be a Dask scheduler address such as 'tcp://127.0.0.1:8786' or a "
                       f"distributed.Client, got {scheduler!r}"[:300])
    if scheduler.strip().startswith("inproc://"):
        return scheduler.strip()
    m = _ADDRESS.match(scheduler.strip())
    if m is None:
        raise BadInput(f"scheduler {scheduler!r}: not an address; give PROTOCOL://HOST:PORT, for example "
                       f"'tcp://10.0.0.5:8786'"[:300])
    scheme, port = m.group("scheme"), m.group("port")
    if scheme is not None and scheme not in ("tcp", "tls", "inproc", "ucx", "ws", "wss"):
        raise BadInput(f"scheduler {scheduler!r}: unknown protocol {scheme!r}; give tcp:// or tls://"[:300])
    if port is not None and port != "" and not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise BadInput(f"scheduler {scheduler!r}: the port must be a number from 1 to 65535, got {port!r}"[:300])
    return scheduler.strip()


def _pool_size(workers: int, tasks: int) -> int:
    """Processes to start: no more than the tasks; warned above the cores,
    refused if they would not fit in memory."""
    n = max(1, min(int(workers), tasks))
    have = cores()
    if n > have:
        warnings.warn(f"workers = {workers} is more than the {have} cores this machine gives this process: the "
                      f"runs share them and take no less time", RuntimeWarning, stacklevel=3)
    refuse_memory(n * WORKER_MEMORY, f"{n} worker processes", f"give fewer workers (this machine has {have} cores)")
    return n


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
    workers = _pool_size(workers, len(tasks)) if workers != 1 else 1
    if workers == 1:
        for task in tasks:
            out.append(fn(task))
            if progress is not None:
                progress(len(out), len(tasks))
        return out
    pool = ProcessPoolExecutor(max_workers=int(workers))
    try:
        for result in pool.map(fn, tasks):
            out.append(result)
            if progress is not None:
                progress(len(out), len(tasks))
    except BaseException:
        # Ctrl-C, SIGTERM or a failed task: the running tasks (a tuning can
        # take minutes) are abandoned, not waited for, and their processes
        # end with the command (a signal to the parent alone never reaches them)
        processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown forgets them
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        raise
    pool.shutdown()
    return out


def _is_client(obj) -> bool:
    return type(obj).__name__ == "Client" and hasattr(obj, "submit")


def client_for(scheduler, timeout: float | None = None):
    """A ``distributed.Client`` for ``scheduler`` (an address or a Client),
    checked before any run.

    Raises
    ------
    ClusterUnavailable
        dask.distributed is not installed (the message gives the install
        command), or no scheduler answers at the address within ``timeout``
        seconds (default :data:`CONNECT_TIMEOUT`): a port that listens but
        never answers gives up too.
    BadInput
        Not an address.
    """
    if _is_client(scheduler):
        return scheduler
    address = check_scheduler_address(scheduler)
    try:
        from distributed import Client
    except ImportError:
        raise ClusterUnavailable(f"a Dask cluster (scheduler=) needs dask.distributed, which is not installed: "
                                 f"{_INSTALL}") from None
    timeout = CONNECT_TIMEOUT if timeout is None else float(timeout)
    failure = _probe(address, timeout)
    if failure is not None:
        raise ClusterUnavailable(f"scheduler {address!r}: no Dask scheduler answered within {timeout:g} s "
                                 f"({failure}); is one running there (dask scheduler; dask worker ADDRESS), and "
                                 f"is the port right?")
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ClusterUnavailable(f"scheduler {address!r}: could not connect ({exc}); is a dask scheduler "
                                 f"running there (dask scheduler; dask worker ADDRESS)?") from None


def _probe(address: str, timeout: float) -> str | None:
    """``None`` if a scheduler at ``address`` completes distributed's
    handshake within ``timeout`` s, else what went wrong. Asynchronous, on
    its own thread and event loop, so a peer that accepts the connection
    and never answers (where the synchronous Client waits for ever) is
    given up on, and the attempt cancelled."""
    import asyncio
    import threading

    from distributed import Client

    out: dict = {}

    async def attempt():
        client = Client(address, asynchronous=True, timeout=timeout)
        try:
            await asyncio.wait_for(client, timeout)
            out["ok"] = True
        except asyncio.TimeoutError:
            out["error"] = "timed out"
        except (OSError, ValueError, TypeError) as exc:
            out["error"] = f"{type(exc).__name__}: {exc}"
        finally:
            try:
                await asyncio.wait_for(client.close(), timeout)
            except (asyncio.TimeoutError, OSError, RuntimeError):
                pass

    def run():
        try:
            asyncio.run(attempt())
        except Exception as exc:  # noqa: BLE001 - reported as the failure
            out.setdefault("error", f"{type(exc).__name__}: {exc}")

    thread = threading.Thread(target=run, name="mrsuspension-scheduler-probe", daemon=True)
    thread.start()
    thread.join(3 * timeout + 1)
    if out.get("ok"):
        return None
    return out.get("error", "timed out")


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
