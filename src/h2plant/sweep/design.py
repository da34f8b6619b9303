"""Design points of a sweep: full factorial grid, Latin hypercube or Saltelli's Sobol' design.

A parameter is a range ``(low, high)`` (sampled continuously; ``levels`` evenly spaced values on
a grid) or a list of values (used as they are on a grid, picked by the sample's quantile
otherwise). Latin hypercube and Sobol' samples come from :mod:`scipy.stats.qmc`, scrambled
with the spec's seed, so a design repeats exactly.

The Sobol' design is Saltelli's (2002, 2010): two independent ``N x d`` matrices ``A`` and
``B`` (the two halves of one scrambled ``2d``-dimensional Sobol' sequence) and, for each
parameter ``i``, ``AB_i`` = ``A`` with column ``i`` from ``B``: ``N (d + 2)`` runs, from which
:mod:`.sensitivity` estimates first-order and total indices.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Parameter:
    name: str
    low: float | None = None  # a range ...
    high: float | None = None
    values: tuple | None = None  # ... or a list of values
    integer: bool = False

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map quantiles ``u`` in [0, 1) to parameter values."""
        if self.values is not None:
            k = np.minimum((np.asarray(u) * len(self.values)).astype(int), len(self.values) - 1)
            return np.asarray(self.values, float)[k]
        return self.low + np.asarray(u) * (self.high - self.low)


@dataclass(frozen=True)
class Point:
    """One design point: ``values`` (parameter -> value); ``block`` and ``sample`` place it in
    a Saltelli design ("A", "B", "AB<i>" with i the 1-based parameter number; "" otherwise)."""

    values: dict
    sample: int
    block: str = ""


def grid(params: list[Parameter], levels: int) -> list[Point]:
    axes = [p.values if p.values is not None else tuple(np.linspace(p.low, p.high, levels))
            for p in params]
    return [Point(dict(zip([p.name for p in params], map(float, combo))), j)
            for j, combo in enumerate(itertools.product(*axes))]


def lhs(params: list[Parameter], samples: int, seed: int) -> list[Point]:
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=len(params), seed=seed).random(samples)
    cols = [p.from_unit(u[:, i]) for i, p in enumerate(params)]
    return [Point({p.name: float(c[j]) for p, c in zip(params, cols)}, j)
            for j in range(samples)]


def saltelli(params: list[Parameter], samples: int, seed: int) -> list[Point]:
    """``samples`` (a power of 2) rows of A and B, and the d AB_i: ``samples (d + 2)`` points."""
    from scipy.stats import qmc

    d = len(params)
    m = int(round(np.log2(samples)))
    base = qmc.Sobol(d=2 * d, scramble=True, seed=seed).random_base2(m)
    A, B = base[:, :d], base[:, d:]
    blocks = {"A": A, "B": B}
    for i in range(d):
        ab = A.copy()
        ab[:, i] = B[:, i]
        blocks[f"AB{i + 1}"] = ab
    out = []
    for name, U in blocks.items():
        cols = [p.from_unit(U[:, i]) for i, p in enumerate(params)]
        for j in range(samples):
            out.append(Point({p.name: float(c[j]) for p, c in zip(params, cols)}, j, name))
    return out


def design(method: str, params: list[Parameter], samples: int, seed: int) -> list[Point]:
    if method == "grid":
        return grid(params, samples)
    if method == "lhs":
        return lhs(params, samples, seed)
    if method == "sobol":
        return saltelli(params, samples, seed)
    raise ValueError(f"method {method!r}: expected 'grid', 'lhs' or 'sobol'")


def n_points(method: str, params: list[Parameter], samples: int) -> int:
    if method == "grid":
        return int(np.prod([len(p.values) if p.values is not None else samples for p in params]))
    if method == "sobol":
        return samples * (len(params) + 2)
    return samples
