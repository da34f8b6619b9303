"""Measurement files: one test each, CSV or Parquet, checked before any run.

Columns: ``time`` [s], then any FMU inputs (the posts ``z_road_*``, the currents
``I_valve_*``; on the road ``steer``, ``F_drive``), then any FMU outputs, all SI, one row per
sample. An input that is not given keeps its FMU default. A CSV file has one header line of
column names; lines starting with ``#`` are comments.

Everything wrong is a :class:`~h2plant.modeldata.ModelDataError` naming the file, the column
(and row), the value and what was expected: an unknown column (with the closest names), a
column given twice, a value that is not a finite number, a time that does not increase, an
input outside the FMU's declared range, a sample step that the communication step does not
divide; a file with a header and no data rows is :class:`NoDataRows` ("file F has no data
rows").
"""

from __future__ import annotations

import csv
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..modeldata import ModelDataError

STEP_RTOL = 1e-6  # sample steps are multiples of the communication step to this (relative)


@dataclass(frozen=True)
class Measurement:
    """One test: its samples, the inputs given and the measured outputs (SI).

    Attributes
    ----------
    file : Path
    name : str
        Short name for reports and figures (the file's stem, made unique).
    time : ndarray, shape (n,)
        Sample times [s], strictly increasing.
    inputs : dict of str -> ndarray, shape (n,)
        FMU inputs given in the file.
    outputs : dict of str -> ndarray, shape (n,)
        Measured FMU outputs that the fit uses (those of the spec's ``[outputs]``).
    unused : tuple of str
        FMU output columns of the file that are not in ``[outputs]`` (not fitted).
    """

    file: Path
    name: str
    time: np.ndarray
    inputs: dict
    outputs: dict = field(default_factory=dict)
    unused: tuple = ()

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])


class NoDataRows(ValueError):
    """A measurement file with a header (or a Parquet schema) and no sample."""

    def __init__(self, path):
        super().__init__(f"file {path} has no data rows: expected one row per sample (time, "
                         "then the inputs and outputs) below the header")


def _read_table(path: Path) -> tuple[list[str], np.ndarray]:
    """Header names and an (n, ncol) float array; ModelDataError on unparsable cells."""
    if path.suffix.lower() == ".parquet":
        try:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
            raise ModelDataError(path, "<file>", type(exc).__name__, f"a Parquet file ({exc})") \
                from None
        names = list(table.column_names)
        if table.num_rows == 0:
            raise NoDataRows(path)
        cols = []
        for nm in names:
            try:
                cols.append(np.asarray(table.column(nm).to_numpy(zero_copy_only=False),
                                       dtype=float))
            except (TypeError, ValueError):
                raise ModelDataError(path, f"column {nm}", str(table.column(nm).type),
                                     "a numeric column") from None
        data = np.column_stack(cols) if cols else np.empty((0, 0))
        return names, data
    with open(path, newline="") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ModelDataError(path, "<header>", "", "a header line 'time,<input and output "
                             "names>' and one row per sample")
    names = [h.strip() for h in next(csv.reader([lines[0]]))]
    rows = list(csv.reader(lines[1:]))
    if not rows:
        raise NoDataRows(path)
    try:
        data = np.array(rows, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(names):
            raise ValueError
    except ValueError:  # find the culprit for the message
        for i, r in enumerate(rows, start=1):
            if len(r) != len(names):
                raise ModelDataError(path, f"data row {i}", len(r),
                                     f"{len(names)} values, one per header column") from None
            for j, cell in enumerate(r):
                try:
                    float(cell)
                except ValueError:
                    raise ModelDataError(path, f"column {names[j]}, data row {i}", cell,
                                         "a number") from None
        raise
    return names, data.reshape(len(rows), len(names))


def load_measurement(path, md, outputs: dict, *, design: bool = False,
                     name: str | None = None) -> Measurement:
    """Read and check one measurement file against the FMU's modelDescription ``md``.

    Parameters
    ----------
    path : str or Path
    md : fmpy ModelDescription
    outputs : dict
        The spec's ``[outputs]`` (output -> noise standard deviation).
    design : bool
        Experiment design (``--design``): a planned test, inputs only; output columns are
        allowed and ignored.
    name : str, optional
        Name in reports (default: the file's stem).
    """
    path = Path(path)
    names, data = _read_table(path)
    mv = {x.name: x for x in md.modelVariables}
    ins = [x.name for x in md.modelVariables if x.causality == "input"]
    outs = [x.name for x in md.modelVariables if x.causality == "output"]
    seen = set()
    for j, nm in enumerate(names):
        if nm in seen:
            raise ModelDataError(path, f"column {j + 1}", nm, "each column once")
        seen.add(nm)
        if nm == "time":
            continue
        if nm not in ins and nm not in outs:
            close = difflib.get_close_matches(nm, ["time", *ins, *outs], n=5, cutoff=0.6)
            hint = f" (similar: {', '.join(close)})" if close else ""
            raise ModelDataError(path, f"column {j + 1}", nm,
                                 f"'time', an input ({', '.join(ins)}) or an output of "
                                 f"{md.modelName}{hint}")
    if "time" not in names:
        raise ModelDataError(path, "<header>", names, "a column named 'time' [s]")
    if data.shape[0] < 3:
        raise ModelDataError(path, "<rows>", data.shape[0], "at least 3 samples")
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise ModelDataError(path, f"column {names[j]}, data row {i + 1}", float(data[i, j]),
                             "a finite number (no NaN or inf: drop or repair the sample)")
    t = data[:, names.index("time")]
    dt = np.diff(t)
    if not np.all(dt > 0):
        i = int(np.argmax(~(dt > 0)))
        raise ModelDataError(path, f"column time, data row {i + 2}", float(t[i + 1]),
                             f"a time after the previous row's {t[i]:.10g} s (strictly "
                             "increasing)")
    inputs, measured, unused = {}, {}, []
    for j, nm in enumerate(names):
        col = data[:, j]
        if nm in ins:
            x = mv[nm]
            lo = float(x.min) if x.min is not None else -math.inf
            hi = float(x.max) if x.max is not None else math.inf
            off = np.flatnonzero((col < lo) | (col > hi))
            if off.size:
                i = int(off[0])
                unit = f" {x.unit}" if getattr(x, "unit", None) else ""
                raise ModelDataError(path, f"column {nm}, data row {i + 1}", float(col[i]),
                                     f"a value in the range of input {nm}: [{lo:g}, {hi:g}]"
                                     f"{unit}")
            inputs[nm] = col.copy()
        elif nm in outs:
            if nm in outputs and not design:
                measured[nm] = col.copy()
            elif nm != "time":
                unused.append(nm)
    return Measurement(path, name or path.stem, t.copy(), inputs, measured, tuple(unused))


def communication_grid(meas: Measurement, step: float | None = None
                       ) -> tuple[float, np.ndarray]:
    """The FMU's communication step [s] and the index of each sample on its grid.

    The FMU steps from the first sample time on a uniform grid of ``step`` (default: the
    file's smallest sample step); every sample must fall on that grid.

    Returns
    -------
    h : float
    index : ndarray of int, shape (n,)
        ``time[k] = time[0] + index[k] h``.
    """
    t = meas.time
    dt = np.diff(t)
    h = float(step) if step is not None else float(dt.min())
    ratio = dt / h
    k = np.rint(ratio)
    off = np.flatnonzero((k < 1) | (np.abs(ratio - k) > STEP_RTOL * np.maximum(k, 1)))
    if off.size:
        i = int(off[0])
        how = ("the [solver] communication_step" if step is not None else
               "the file's smallest sample step, the default communication step")
        raise ModelDataError(meas.file, f"column time, data row {i + 2}", float(dt[i]),
                             f"a sample step that is a whole multiple of {how} {h:.10g} s; "
                             "set [solver] communication_step to a step that divides every "
                             "sample step")
    index = np.concatenate([[0], np.cumsum(k.astype(np.int64))])
    return h, index


def write_measurement(path, time, columns: dict) -> Path:
    """Write a measurement file (CSV, or Parquet if ``path`` ends in .parquet):
    ``time`` then ``columns`` (name -> array) in their order, 10 significant digits in CSV."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = ["time", *columns]
    arr = np.column_stack([np.asarray(time, float)] + [np.asarray(v, float)
                                                        for v in columns.values()])
    if path.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({n: arr[:, i] for i, n in enumerate(names)}), path)
    else:
        np.savetxt(path, arr, delimiter=",", fmt="%.10g", header=",".join(names), comments="")
    return path
