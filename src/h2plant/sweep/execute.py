"""Run a sweep's runs in parallel: local worker processes, or a dask.distributed cluster.

Both back ends take the same tasks ``(input hash, experiment index, parameters)`` and call
``on_result(hash, row)`` in the calling process as each run finishes, in completion order.

``local``
    a :class:`concurrent.futures.ProcessPoolExecutor` whose processes receive the FMUs' bytes
    and the experiments once, at start-up. A worker process that dies (killed, out of memory)
    breaks the pool; the runs that had not reported are submitted again to a new pool (at most
    ``MAX_RESTARTS`` times).
``dask``
    a :class:`distributed.Client` on a new ``LocalCluster`` (``"local"``: ``workers``
    processes of one thread each) or on an existing scheduler (``"tcp://host:8786"``). The FMU
    bytes are scattered to every worker once (``broadcast=True``; a worker that joins or
    restarts later fetches them from a peer); each run is one task keyed by its input hash (and
    attempt), one attempt live at a time, so the scheduler never holds a run twice. A task
    whose worker dies is rescheduled by the scheduler on another worker; a task dask gives up
    on (its scattered inputs lost with a dead worker, say) is submitted again with the FMUs
    scattered anew, at most ``max_tries`` times.

At most ``window`` runs are in flight at once (more are submitted as runs finish), so a
sweep of a million runs does not build a million futures.
"""

from __future__ import annotations

import multiprocessing
import os

MAX_RESTARTS = 3

# -- local processes -------------------------------------------------------------------------

_G: dict = {}


def _init(blobs, experiments, kpis):
    _G.update(blobs=blobs, experiments=experiments, kpis=kpis)


def _local_task(h, i, params):
    from .runs import run_one

    exp = _G["experiments"][i]
    return h, run_one(_G["blobs"][exp.variant], exp, params, _G["kpis"][i])


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


_SPAWN = multiprocessing.get_context("spawn")


def run_local(tasks, blobs, experiments, kpis, on_result, *, workers: int,
              window: int | None = None) -> None:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    todo = list(tasks)
    window = window or max(4 * workers, 16)
    restarts = 0
    while todo:
        done_hashes = set()
        # spawned, not forked: a fork of a process with threads (a dask client, a caller's
        # thread pool, the FMU's) can copy a held lock into the child, which then waits on it
        # forever (seen: the worker-kill test hung with the child in futex_wait)
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=_SPAWN, initializer=_init,
                                   initargs=(blobs, experiments, kpis))
        try:
            it = iter(todo)
            pending = {}

            def top_up(pool=pool, it=it, pending=pending):
                while len(pending) < window:
                    try:
                        h, i, p = next(it)
                    except StopIteration:
                        return
                    pending[pool.submit(_local_task, h, i, p)] = h

            top_up()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    pending.pop(f)
                    h, row = f.result()  # BrokenProcessPool if a worker died
                    done_hashes.add(h)
                    on_result(h, row)
                top_up()
            todo = []
        except BrokenProcessPool:
            # the surviving workers may wait forever on a queue lock the dead one held
            # (CPython's pool cannot recover): end them, then start a new pool
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
            pool.shutdown(wait=False, cancel_futures=True)
            restarts += 1
            todo = [t for t in todo if t[0] not in done_hashes]
            if restarts > MAX_RESTARTS:
                from ..cli import RunError

                raise RunError(f"worker processes died {restarts} times; {len(todo)} runs "
                                   "not done (re-run the same command to resume)") from None
            continue
        except BaseException:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


# -- dask.distributed ------------------------------------------------------------------------


def open_client(dask: str, workers: int):
    """``(client, cluster or None)`` for ``--dask local`` or ``--dask ADDRESS``."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - declared dependency
        raise ValueError("--dask: dask.distributed is not installed "
                         "(pip install 'dask[distributed]')") from None
    if dask == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        return Client(cluster), cluster
    try:
        return Client(dask, timeout="20s"), None
    except OSError as exc:
        raise ValueError(f"--dask {dask}: cannot reach a dask scheduler there ({exc}); start "
                         "one with `dask scheduler` and workers with `dask worker ADDRESS`") \
            from None


def _dask_task(blob, exp, params, kpis, h):
    from .runs import run_one

    return h, run_one(blob, exp, params, kpis)


def run_dask(tasks, blobs, experiments, kpis, on_result, *, client,
             window: int | None = None, max_tries: int = 3) -> None:
    """Run ``tasks`` on ``client``'s cluster. A task dask itself loses (its worker died and
    took data with it, say) is submitted again with freshly scattered FMUs, up to
    ``max_tries`` times, then stored as failed with dask's message."""
    from distributed import as_completed

    nthreads = sum(client.nthreads().values()) or 1
    window = window or max(4 * nthreads, 16)
    shared = {}

    def scatter():
        shared["blobs"] = client.scatter(dict(blobs), broadcast=True, hash=False)
        shared["exps"] = client.scatter(list(experiments), broadcast=True, hash=False)

    scatter()
    it = iter(tasks)
    ac = as_completed()
    live = {}

    def submit(h, i, p, attempt):
        f = client.submit(_dask_task, shared["blobs"][experiments[i].variant],
                          shared["exps"][i], p, kpis[i], h,
                          key=f"h2plant-sweep-{h}-{attempt}", pure=False)
        live[f.key] = (h, i, p, attempt)
        ac.add(f)

    def submit_next() -> bool:
        try:
            h, i, p = next(it)
        except StopIteration:
            return False
        submit(h, i, p, 0)
        return True

    for _ in range(window):
        if not submit_next():
            break
    for f in ac:
        h, i, p, attempt = live.pop(f.key)
        try:
            _, row = f.result()
        except Exception as exc:  # noqa: BLE001 - dask lost the task, not the FMU's failure
            f.release()
            if attempt + 1 < max_tries:
                scatter()
                submit(h, i, p, attempt + 1)
                continue
            row = dict.fromkeys(kpis[i]) | {
                "status": "failed", "message": f"dask: {type(exc).__name__}: {exc}"[:2000],
                "wall_time": None, "sim_time": None, "finished": None}
        f.release()
        on_result(h, row)
        submit_next()
