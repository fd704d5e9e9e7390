"""``--scheduler local|dask|dask://HOST:PORT``: parsing it, and a Dask client for the run.

Tasks are module-level functions called with paths and plain values, so that any worker (a
process of a ``LocalCluster``, or a machine of a shared cluster seeing the same file system)
can run them; their results come back in submission order.
"""

from __future__ import annotations

import contextlib
import logging
import secrets
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from softprop_data.errors import SchedulerError

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["CONNECT_TIMEOUT_S", "Scheduler", "SchedulerError", "dask_client", "parse_scheduler", "run_tasks"]

CONNECT_TIMEOUT_S = 10.0
_PREFIX = "dask://"
Result = TypeVar("Result")


@dataclass(frozen=True)
class Scheduler:
    """Where the work runs: ``local``, or Dask (``address`` None: a ``LocalCluster`` started for the run)."""

    kind: Literal["local", "dask"]
    address: str | None = None  # tcp://HOST:PORT of an existing Dask scheduler

    def __str__(self) -> str:
        if self.address is None:
            return self.kind
        return _PREFIX + self.address.removeprefix("tcp://")


def parse_scheduler(text: str | Scheduler) -> Scheduler:
    """``local``, ``dask`` or ``dask://HOST:PORT`` as a :class:`Scheduler`; anything else is a ``SchedulerError``."""
    if isinstance(text, Scheduler):
        return text
    value = text.strip()
    if value in ("local", "dask"):
        return Scheduler(value)  # type: ignore[arg-type]
    if value.startswith(_PREFIX):
        host, _, port = value.removeprefix(_PREFIX).rpartition(":")
        if host and "/" not in host and port.isdigit() and 0 < int(port) < 65536:
            return Scheduler("dask", f"tcp://{host}:{int(port)}")
    raise SchedulerError(
        f"scheduler {text!r} is not one softprop-data knows; use local, dask (a local cluster for this run) "
        "or dask://HOST:PORT (a running Dask scheduler, e.g. dask://10.0.0.5:8786)"
    )


@contextlib.contextmanager
def dask_client(scheduler: Scheduler, workers: int, timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Client]:
    """A client of a ``LocalCluster`` of ``workers`` single-threaded processes, or of the cluster at the address."""
    from distributed import Client, LocalCluster

    if scheduler.kind != "dask":
        raise SchedulerError(f"scheduler {scheduler} runs in this process; there is no Dask cluster to connect to")
    if scheduler.address is None:
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's health and metrics routes still listen: on a free local port, not 8787
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    try:
        client = Client(scheduler.address, timeout=timeout_s)
    except (OSError, TimeoutError) as error:
        raise SchedulerError(
            f"{scheduler}: no Dask scheduler answered within {timeout_s:g} s ({error}); start one "
            "(`dask scheduler`, then `dask worker ADDRESS` on each machine) or use --scheduler dask"
        ) from error
    with client:
        if not client.nthreads():
            raise SchedulerError(
                f"{scheduler}: the Dask cluster has no worker, so nothing would run; start workers "
                f"(`dask worker {scheduler.address}`) and rerun"
            )
        yield client


def run_tasks(
    client: Client,
    name: str,
    function: Callable[..., Result],
    arguments: Sequence[tuple[Any, ...]],
    done: Callable[[Result], None] | None = None,
    stop: Callable[[], None] | None = None,
) -> list[Result]:
    """``function(*args)`` for each ``args`` on the cluster, results in the order given.

    ``done`` is told of each result as it arrives. The first task to fail ends the run and its error
    is raised here: a ``SoftPropError`` keeps its type and message; a worker that died becomes a
    ``SchedulerError`` naming the task. The other tasks are cancelled; with ``stop``, which must make the
    tasks yet to start return at once, they are stopped that way and waited for instead, because
    Dask cannot interrupt a running task and a task that writes files must be over before its
    folder is removed.
    """
    from distributed import KilledWorker, as_completed

    token = secrets.token_hex(4)
    futures = [
        client.submit(function, *args, key=f"softprop-{name}-{token}-{index}", pure=False)
        for index, args in enumerate(arguments)
    ]
    results: dict[Any, Result] = {}  # by task key
    try:
        for future in as_completed(futures):
            results[future.key] = future.result()
            if done is not None:
                done(results[future.key])
    except KilledWorker as error:
        _end(client, futures, stop)
        raise SchedulerError(
            f"{name}: a Dask worker died running task {error.task} (out of memory or killed); "
            "give the workers more memory or fewer frames per task, then rerun"
        ) from error
    except BaseException:
        _end(client, futures, stop)
        raise
    return [results[future.key] for future in futures]


def _end(client: Client, futures: Sequence[Any], stop: Callable[[], None] | None) -> None:
    from distributed import wait

    if stop is None:
        client.cancel([future for future in futures if not future.done()])
        return
    stop()
    wait(futures)
