"""The forward model of a fit: one FMU run per (test, parameter set), returning the whole
output trace at the test's samples, in parallel on local processes or dask.distributed.

A sweep run returns KPIs; a fit needs the traces, so this is a thin task type of its own on the
sweep's machinery: the FMU travels as an :class:`h2plant.sweep.runs.FmuBlob` (bytes, so remote
workers need no shared file system), every worker process extracts and instantiates it once
and resets it between runs (:func:`h2plant.sweep.runs.acquire`), dask clients come from
:func:`h2plant.sweep.execute.open_client`. The tests (inputs on the communication grid) are sent
to each worker once: at pool start-up for local processes, scattered (broadcast) for dask.

Stepping convention (as :func:`h2plant.scenarios.runner.run_case`): the FMU initialises at
the first sample (static equilibrium for the inputs there), then before each
``fmi2DoStep(t_j, h)`` the inputs are set to their values at ``t_j`` and, with
``inputs = "linear"``, their slopes to ``t_{j+1}`` (``fmi2SetRealInputDerivatives``: the FMU
follows the linear interpolant of the samples); ``"hold"`` holds each sample. Outputs are read
at the samples' communication points.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..cli import RunError
from ..sweep.runs import RunFailed, raise_run_failed  # the sweep's: an FMU call refused


@dataclass(frozen=True)
class TestRun:
    """Everything a worker needs to run one measurement file (picklable).

    Attributes
    ----------
    name : str
    t : ndarray, shape (m + 1,)
        Communication points [s].
    input_names : tuple of str
        FMU inputs the test drives (the others keep their defaults).
    u : ndarray, shape (m + 1, n_in)
        Their values at the communication points.
    slopes : ndarray, shape (m, n_in) or None
        Their slopes on each step (``inputs = "linear"``), None to hold.
    index : ndarray of int, shape (n,)
        The communication point of each sample.
    outputs : tuple of str
        The outputs returned by default (the test's measured ones).
    start : dict
        Start values set before every run: held parameters and solver settings.
    """

    name: str
    t: np.ndarray
    input_names: tuple
    u: np.ndarray
    slopes: np.ndarray | None
    index: np.ndarray
    outputs: tuple
    start: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def make_test(meas, step: float | None, outputs, start: dict, inputs_mode: str) -> TestRun:
    """A :class:`TestRun` from a :class:`~h2plant.identify.data.Measurement`: the inputs
    interpolated (``"linear"``) or held (``"hold"``) onto the communication grid."""
    from .data import communication_grid

    h, index = communication_grid(meas, step)
    m = int(index[-1])
    t = meas.time[0] + h * np.arange(m + 1)
    t[index] = meas.time  # the samples' own times, exactly
    names = tuple(meas.inputs)
    if names:
        cols = []
        for nm in names:
            v = meas.inputs[nm]
            if inputs_mode == "linear":
                cols.append(np.interp(t, meas.time, v))
            else:  # each sample held until the next one
                k = np.searchsorted(meas.time, t, side="right") - 1
                cols.append(v[np.clip(k, 0, v.size - 1)])
        u = np.column_stack(cols)
        slopes = np.diff(u, axis=0) / np.diff(t)[:, None] if inputs_mode == "linear" else None
    else:
        u = np.zeros((m + 1, 0))
        slopes = None
    return TestRun(meas.name, t, names, u, slopes, index, tuple(outputs), dict(start))


def _step_loop(inst, test: TestRun, names) -> np.ndarray:
    from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

    f = inst.fmu._functions
    c = inst.fmu.component
    set_real, get_real, do_step = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
    set_der = f["fmi2SetRealInputDerivatives"]
    nin, nout = len(test.input_names), len(names)
    vr_in = (fmi2ValueReference * max(nin, 1))(*inst.vr(test.input_names))
    vr_out = (fmi2ValueReference * nout)(*inst.vr(names))
    order = (fmi2Integer * max(nin, 1))(*([1] * nin))
    buf_in = (fmi2Real * max(nin, 1))()
    buf_der = (fmi2Real * max(nin, 1))()
    buf_out = (fmi2Real * nout)()
    u_np = np.ctypeslib.as_array(buf_in)[:nin]
    d_np = np.ctypeslib.as_array(buf_der)[:nin]
    y_np = np.ctypeslib.as_array(buf_out)
    Y = np.empty((test.index.size, nout))
    is_sample = np.zeros(test.t.size, bool)
    is_sample[test.index] = True
    row = 0
    if get_real(c, vr_out, nout, buf_out) > 1:
        raise_run_failed(inst, "fmi2GetReal after initialisation", 3)
    Y[row] = y_np
    row += 1
    t = test.t
    for j in range(t.size - 1):
        if nin:
            u_np[:] = test.u[j]
            st = set_real(c, vr_in, nin, buf_in)
            if st > 1:
                raise_run_failed(inst, f"fmi2SetReal at t = {t[j]:.6g} s", st)
            if test.slopes is not None:
                d_np[:] = test.slopes[j]
                st = set_der(c, vr_in, nin, order, buf_der)
                if st > 1:
                    raise_run_failed(inst, f"fmi2SetRealInputDerivatives at t = {t[j]:.6g} s", st)
        st = do_step(c, t[j], t[j + 1] - t[j], 1)
        if st > 1:
            raise_run_failed(inst, f"fmi2DoStep at t = {t[j]:.6g} s", st)
        if is_sample[j + 1]:
            get_real(c, vr_out, nout, buf_out)
            Y[row] = y_np
            row += 1
    return Y


def simulate_test(blob, test: TestRun, params: dict, overrides: dict | None = None,
                  outputs=None) -> dict:
    """One run of ``test`` on this process's instance of ``blob``.

    Returns
    -------
    dict
        ``status`` ("ok" or "failed"), ``message`` (the FMU's reason if failed), ``y``
        (ndarray (n_samples, n_outputs) or None), ``outputs`` (their names), ``wall`` [s].
    """
    from ..sweep.runs import acquire, release

    tic = time.perf_counter()
    names = tuple(outputs) if outputs is not None else test.outputs
    out = {"status": "ok", "message": "", "y": None, "outputs": names}
    ld = None
    try:
        ld = acquire(blob)
        inst = ld.fresh()
        if names == ("*",):
            names = tuple(inst.outputs)
            out["outputs"] = names
        start = {**test.start, **(overrides or {}), **params}
        start.update({nm: float(test.u[0, i]) for i, nm in enumerate(test.input_names)})
        try:
            inst.initialize(start_time=float(test.t[0]), values=start)
        except Exception as exc:  # noqa: BLE001 - the FMU's own reason is in the message
            raise RunFailed(f"initialisation refused: {exc}") from None
        try:
            out["y"] = _step_loop(inst, test, names)
        finally:
            try:
                inst.fmu.fmi2Terminate(inst.fmu.component)
            except Exception:  # noqa: BLE001 - reset follows anyway
                pass
    except Exception as exc:  # noqa: BLE001 - reported to the estimator, never raised here
        msg = str(exc) if isinstance(exc, RunFailed) else f"{type(exc).__name__}: {exc}"
        out.update(status="failed", message=f"{test.name}: {msg}"[:2000], y=None)
    finally:
        if ld is not None:
            release(ld)
    out["wall"] = time.perf_counter() - tic
    return out


# -- local processes -------------------------------------------------------------------------

_G: dict = {}


def _init(blob, tests):
    _G.update(blob=blob, tests=tests)


def _local_task(i, params, overrides, outputs):
    return simulate_test(_G["blob"], _G["tests"][i], params, overrides, outputs)


def _warm(_k):
    from ..fmu import sim  # noqa: F401 - imports fmpy in the worker before the first run

    time.sleep(0.05)
    return 0


def _dask_task(blob, test, params, overrides, outputs):
    return simulate_test(blob, test, params, overrides, outputs)


class Runner:
    """Runs :class:`TestRun` s on an FMU in parallel and returns whole output traces.

    :meth:`run` takes a batch of jobs and returns when all of them are done, in order; it is
    thread-safe, so that the starts of a multi-start (one thread each) share the workers.

    Local processes (``dask=None``): a :class:`concurrent.futures.ProcessPoolExecutor` of
    ``workers`` processes, each given the FMU's bytes and the tests once at start-up (its
    initializer) and holding one FMU instance that is reset between runs
    (:func:`h2plant.sweep.runs.acquire`). The workers are started in the constructor, before
    the caller starts any thread (forking a process that has threads is unsafe) and so that
    the first timed runs do not pay for their start-up. A worker that dies (killed, out of
    memory) breaks the pool: the runs of the batch that had not returned are submitted again
    to a new pool, at most ``MAX_RESTARTS`` times, then :class:`h2plant.cli.RunError`.

    This pool is the fit's own rather than :func:`h2plant.sweep.execute.run_local`, whose tasks
    are a sweep's (an experiment and a KPI table per run, results through a callback in
    completion order, one caller): a fit needs the traces back, batch by batch, from several
    threads at once. Its restart rule is the sweep's.

    Dask (``dask`` = "local", an address or a Client): the client of
    :func:`h2plant.sweep.execute.open_client`; the FMU's bytes and each test are scattered to
    every worker once (broadcast) and every run is one task (``retries=2`` if its worker
    dies).

    Parameters
    ----------
    blob : h2plant.sweep.runs.FmuBlob
    tests : list of TestRun
    workers : int
        Local worker processes (``dask=None``) or LocalCluster workers (``dask="local"``).
    dask : None, "local", an address ("tcp://host:8786") or a distributed.Client
    """

    MAX_RESTARTS = 3

    def __init__(self, blob, tests, *, workers: int = 1, dask=None):
        self.blob, self.tests, self.workers = blob, list(tests), max(1, int(workers))
        self.lock = threading.Lock()
        self.runs = 0  # FMU runs done
        self.failed = 0
        self.run_seconds = 0.0  # their wall time on the workers, summed
        self.sim_seconds = 0.0  # simulated time, summed
        self.busy_seconds = 0.0  # wall time the caller spent waiting for runs
        self._pool = None
        self._gen = 0
        self._restarts = 0
        self._client = self._cluster = None
        self.dask = dask
        if dask is None:
            self._start_pool()
        else:
            from ..sweep.execute import open_client

            if isinstance(dask, str):
                self._client, self._cluster = open_client(dask, self.workers)
            else:
                self._client = dask
            self._blob_f = self._client.scatter(blob, broadcast=True, hash=False)
            self._tests_f = [self._client.scatter(t, broadcast=True, hash=False)
                             for t in self.tests]

    @property
    def where(self) -> str:
        if self.dask is None:
            return f"{self.workers} local worker process(es)"
        if self._client is not None:
            n = sum(self._client.nthreads().values())
            return f"dask ({'LocalCluster' if self.dask == 'local' else self.dask}, {n} " \
                   "worker threads)"
        return "dask"

    @property
    def slots(self) -> int:
        """Runs that can go at the same time."""
        if self._client is not None:
            return max(1, sum(self._client.nthreads().values()))
        return self.workers

    def _start_pool(self):
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init,
                                         initargs=(self.blob, self.tests))
        # start every worker now, before any caller thread exists (fork after threads is
        # unsafe) and so that the first timed runs do not pay for the start-up
        list(self._pool.map(_warm, range(self.workers)))
        self._gen += 1

    def _restart(self, gen):
        with self.lock:
            if gen != self._gen:  # another thread restarted it already
                return
            self._restarts += 1
            if self._restarts > self.MAX_RESTARTS:
                raise RunError(f"worker processes died {self._restarts} times; giving up")
            for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
                proc.kill()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start_pool()

    def run(self, jobs) -> list[dict]:
        """Run ``jobs`` = ``[(test index, params, overrides, outputs)]`` and return their
        results (:func:`simulate_test`) in order. ``outputs`` None: the test's own."""
        jobs = list(jobs)
        if not jobs:
            return []
        tic = time.perf_counter()
        if self._client is not None:
            futs = [self._client.submit(_dask_task, self._blob_f, self._tests_f[i], p, o, out,
                                        pure=False, retries=2) for i, p, o, out in jobs]
            results = self._client.gather(futs)
        else:
            from concurrent.futures.process import BrokenProcessPool

            results = [None] * len(jobs)
            todo = list(range(len(jobs)))
            while todo:
                gen = self._gen
                futs = {k: self._pool.submit(_local_task, *jobs[k]) for k in todo}
                try:
                    for k, f in futs.items():
                        results[k] = f.result()
                    todo = []
                except BrokenProcessPool:
                    todo = [k for k in todo if results[k] is None]
                    self._restart(gen)
        wall = time.perf_counter() - tic
        with self.lock:
            self.runs += len(results)
            self.failed += sum(r["status"] != "ok" for r in results)
            self.run_seconds += sum(r["wall"] for r in results)
            self.sim_seconds += sum(self.tests[j[0]].duration for j in jobs)
            self.busy_seconds += wall
        return results

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None and isinstance(self.dask, str):
            self._client.close()
            if self._cluster is not None:
                self._cluster.close()
            self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
