"""``DIR/results.parquet``: one row per finished run, written as runs finish, resumable.

The file is rewritten whole, atomically (a temporary file in the same folder, then
``os.replace``), at most every ``interval`` seconds while runs finish and once at the end, so
a sweep interrupted at any moment leaves a complete, readable file holding every run that had
been flushed; an unflushed run is simply run again on resume. Rows are keyed by ``input_hash``
(a SHA-256 of what determines the run: FMU, experiment, parameter values, KPI list), so a
run is never stored twice. ``results.csv`` is the same table, written with every flush.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path

META = ("run", "experiment", "sample", "block")
TAIL = ("status", "message", "wall_time", "sim_time", "finished", "input_hash")


def input_hash(fmu_guid: str, experiment_fingerprint: dict, params: dict, kpis) -> str:
    doc = {"fmu": fmu_guid, "experiment": experiment_fingerprint,
           "params": {k: float(v).hex() for k, v in sorted(params.items())},
           "kpis": sorted(kpis)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


class ResultStore:
    def __init__(self, folder, params, kpis, *, interval: float = 2.0):
        self.folder = Path(folder)
        self.path = self.folder / "results.parquet"
        self.csv = self.folder / "results.csv"
        self.params, self.kpis = list(params), list(kpis)
        self.interval = interval
        self.rows: dict[str, dict] = {}
        self._extra: list[str] = []  # columns of earlier rows the current spec lacks
        self._dirty = False
        self._last = time.monotonic()
        if self.path.exists():
            self._load()

    def _load(self):
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(self.path)
        except Exception as exc:  # noqa: BLE001 - say which file and why
            raise ValueError(f"{self.path}: cannot read the earlier results ({exc}); move it "
                             "away to start afresh") from None
        if "input_hash" not in table.column_names:
            raise ValueError(f"{self.path}: no input_hash column: not a results file of "
                             "`h2plant sweep`")
        known = set(META) | set(TAIL) | set(self.params) | set(self.kpis)
        self._extra = [c for c in table.column_names if c not in known]
        for row in table.to_pylist():
            self.rows[row["input_hash"]] = row

    def status_of(self, h: str) -> str | None:
        r = self.rows.get(h)
        return None if r is None else r["status"]

    def add(self, row: dict) -> None:
        self.rows[row["input_hash"]] = row
        self._dirty = True
        if time.monotonic() - self._last >= self.interval:
            self.flush()

    @property
    def columns(self) -> list[str]:
        return [*META, *self.params, *self.kpis, *self._extra, *TAIL]

    def table(self):
        import pyarrow as pa

        types = {"run": pa.int64(), "sample": pa.int64(), "experiment": pa.string(),
                 "block": pa.string(), "status": pa.string(), "message": pa.string(),
                 "input_hash": pa.string()}
        schema = pa.schema([(c, types.get(c, pa.float64())) for c in self.columns])
        rows = sorted(self.rows.values(), key=lambda r: (r.get("run", 0), r["input_hash"]))
        data = {c: [_clean(r.get(c), types.get(c)) for r in rows] for c in self.columns}
        return pa.table(data, schema=schema)

    def flush(self) -> None:
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        self.folder.mkdir(parents=True, exist_ok=True)
        table = self.table()
        for path, write in ((self.path, lambda p: pq.write_table(table, p)),
                            (self.csv, lambda p: pcsv.write_csv(table, p))):
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            write(tmp)
            os.replace(tmp, path)
        self._dirty = False
        self._last = time.monotonic()

    def close(self) -> None:
        if self._dirty or not self.path.exists():
            self.flush()


def _clean(v, typ):
    if typ is None:  # float column: None for "not applicable", NaN kept as null too
        if v is None:
            return None
        v = float(v)
        return None if math.isnan(v) else v
    return v


def read_results(folder_or_file):
    """The results table (pyarrow) of a sweep folder or file."""
    import pyarrow.parquet as pq

    p = Path(folder_or_file)
    return pq.read_table(p / "results.parquet" if p.is_dir() else p)
