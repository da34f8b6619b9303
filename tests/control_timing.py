"""CPU per control step of a controller on random sensor samples (shared by the MPC tests)."""

from __future__ import annotations

import time

import numpy as np


def median_step_cpu(ctrl, steps: int, seed: int = 3, skip: int = 50) -> float:
    """Median process time [s] of ``ctrl.step`` over ``steps`` random samples of the eight
    production sensors (four body accelerations ~1 m/s2, four stroke rates ~0.05 m/s) at the
    controller's own ``dt``, the first ``skip`` steps left out (caches warming up)."""
    rng = np.random.default_rng(seed)
    ys = rng.standard_normal((steps, 8)) * np.r_[np.full(4, 1.0), np.full(4, 0.05)]
    times = []
    for k, y in enumerate(ys):
        tic = time.process_time()
        ctrl.step(ctrl.dt * k, y)
        times.append(time.process_time() - tic)
    return float(np.median(times[skip:]))
