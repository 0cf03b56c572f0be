"""Where sweep tasks run: a local process pool (default) or a Dask distributed cluster.

Dask distributed was chosen over Ray: it is pure Python on PyPI (``pip install 'tacmamba-toolkit[sweep-cluster]'``),
its ``LocalCluster`` starts in seconds on a laptop, and the same code talks to a cluster scheduler by address.
Every task spawns its own mesher child, so Dask workers must be allowed children: start them with
``DASK_DISTRIBUTED__WORKER__DAEMON=False`` (``--dask local`` sets it).

Each engine calls ``on_result(result)`` in the parent as every task finishes, in completion order.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from tacbase.errors import require_module

from .point import _row, evaluate_task

DASK_INSTALL = "pip install 'dask[distributed]' (or the toolkit's extra: pip install -e '.[sweep-cluster]')"


def _worker_died(task: dict, why: str) -> dict:
    return {"rows": [_row(pid, p, "failed", why) for pid, p in task["points"]], "verification": None}


def _run_pool(queue: list[dict], workers: int, on_result: Callable[[dict], None], task_fn: Callable) -> list[dict]:
    """Run the tasks of `queue` (popped as they start) on a fresh pool of `workers` spawned processes until the
    queue is empty or a worker dies; returns the tasks that had not finished when it died (empty if none did)."""
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
    futures: dict = {}
    try:
        # keep at most `workers` tasks in flight, so a dying worker can only take those with it
        while queue or futures:
            while queue and len(futures) < workers:
                try:
                    futures[ex.submit(task_fn, queue[0])] = queue[0]
                except BrokenProcessPool:  # a worker died since the last wait: the pool refuses new tasks
                    if not futures:  # nothing in flight to blame; the caller goes on with a new pool
                        ex.shutdown(wait=False, cancel_futures=True)
                        return []
                    break
                queue.pop(0)
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            broken = False
            for f in done:
                try:
                    result = f.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                on_result(result)
                futures.pop(f)
            if broken:  # every unfinished future of a broken pool fails the same way, whichever task killed it
                ex.shutdown(wait=False, cancel_futures=True)
                return list(futures.values())
    except BaseException:  # Ctrl-C or a bug: do not wait for running tasks; finished rows are stored
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    return []


def run_local(tasks: Sequence[dict], workers: int, on_result: Callable[[dict], None],
              task_fn: Callable[[dict], dict] = evaluate_task) -> None:
    """Run `tasks` on `workers` spawned processes (``task_fn``: the module-level function a worker runs).

    A worker that dies (killed, out of memory, a native crash) breaks the whole pool, and the pool cannot say
    which of its tasks did it; so the tasks in flight then are run again one at a time, each in its own
    process, and only a task that kills its worker again fails. The rest of the queue goes on in a new pool.
    """
    queue = list(tasks)
    while queue:
        for t in _run_pool(queue, workers, on_result, task_fn):
            if _run_pool([t], 1, on_result, task_fn):
                on_result(_worker_died(t, "worker process died (killed or crashed) while solving"))


def run_dask(tasks: Sequence[dict], address: str, workers: int, on_result: Callable[[dict], None]) -> None:
    """Run `tasks` on a Dask cluster at `address` (``local``: a LocalCluster of `workers` processes here)."""
    require_module("distributed", DASK_INSTALL)
    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    cluster = None
    with dask.config.set({"distributed.worker.daemon": False}):
        if address == "local":
            os.environ.setdefault("DASK_DISTRIBUTED__WORKER__DAEMON", "False")
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(address)
        try:
            futures = {client.submit(evaluate_task, t, pure=False): t for t in tasks}
            for f in as_completed(futures):
                t = futures[f]
                try:
                    on_result(f.result())
                except KilledWorker as exc:  # the worker died; any other exception is a bug and propagates
                    on_result(_worker_died(t, f"dask worker died while solving: {exc}"))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
