"""Concurrency: FMU instances stepped at the same time in threads give bitwise the results of
solo runs (fmpy's ctypes calls release the GIL, so the C code of the instances really runs
concurrently on several cores).

The instances of one FMU share one loaded library (one unzip folder): its constant model data,
the CasADi functions' memory slots and the solver tableaux are shared, everything mutable is per
instance (c_src/h2fmu_instance.h). This checks it.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))
import lifecycle as L  # noqa: E402

N = 4          # concurrent instances
STEPS = 20     # communication steps of 10 ms each
H = 0.01


def _concurrent(jobs):
    """Run ``jobs`` (fmu, unzip_dir, index) in one thread each, started together."""
    barrier = threading.Barrier(len(jobs))
    times, out, errors = {}, {}, []

    def work(fmu, unzip, index):
        try:
            out[index] = L.drive(fmu, unzip, index, STEPS, H, barrier=barrier, times=times)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
            barrier.abort()

    threads = [threading.Thread(target=work, args=job) for job in jobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not errors, errors
    # all runs were stepping at the same time at some moment
    assert max(t0 for t0, _ in times.values()) < min(t1 for _, t1 in times.values())
    return out


def _same_bits(a, b):
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def unzipped(built_fmus):
    return {k: L.extract(built_fmus[k]) for k in ("H2Road", "RefRoad")}


def test_four_instances_in_threads_match_solo_runs_bitwise(built_fmus, unzipped):
    fmu, unzip = built_fmus["H2Road"], unzipped["H2Road"]
    solo = {i: L.drive(fmu, unzip, i, STEPS, H) for i in range(N)}
    # the runs differ from each other (else equality would prove little)
    assert not np.array_equal(solo[0][0], solo[1][0])
    conc = _concurrent([(fmu, unzip, i) for i in range(N)])
    for i in range(N):
        assert _same_bits(conc[i][0], solo[i][0]), f"outputs of run {i} differ"
        assert _same_bits(conc[i][1], solo[i][1]), f"final states of run {i} differ"
        assert np.all(np.isfinite(solo[i][0]))


def test_two_different_fmus_in_one_process_concurrently(built_fmus, unzipped):
    jobs = [(built_fmus["H2Road"], unzipped["H2Road"], 0),
            (built_fmus["RefRoad"], unzipped["RefRoad"], 1)]
    solo = {i: L.drive(f, u, i, STEPS, H) for f, u, i in jobs}
    conc = _concurrent(jobs)
    for i in (0, 1):
        assert _same_bits(conc[i][0], solo[i][0]) and _same_bits(conc[i][1], solo[i][1])
