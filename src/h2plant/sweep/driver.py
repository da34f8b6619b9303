"""A whole sweep: spec -> FMUs -> design -> runs (skipping those already stored) -> results,
sensitivity table and figures."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..progress import Progress
from .design import design
from .spec import SweepSpec, check_parameters
from .store import ResultStore, input_hash


@dataclass
class SweepReport:
    total: int
    skipped: int
    ran: int
    failed: int
    elapsed: float
    store: ResultStore
    hashes: tuple = ()  # the input hashes of the spec's runs
    new: tuple = ()  # the input hashes of the runs made by this call (the others were stored)

    def rows(self) -> list[dict]:
        """The stored rows of this spec's runs (the folder may hold others)."""
        return [self.store.rows[h] for h in self.hashes if h in self.store.rows]

    def failed_rows(self) -> list[tuple[dict, bool]]:
        """``[(row, made now)]`` of this spec's failed runs, in run order: ``made now`` is
        False for a run stored as failed by an earlier sweep into the same folder."""
        new = set(self.new)
        return [(r, r["input_hash"] in new) for r in self.rows() if r["status"] != "ok"]


def plan(spec: SweepSpec, fmus: dict):
    """``[(hash, experiment index, params, meta)]`` of every run of the spec, in design order."""
    from .spec import model_description

    guid = {v: model_description(fmus[v]).guid for v in spec.variants}
    points = design(spec.method, list(spec.parameters), spec.samples, spec.seed)
    out = []
    run = 0
    for i, exp in enumerate(spec.experiments):
        kp = spec.kpis_of(exp)
        fp = exp.fingerprint()
        for pt in points:
            h = input_hash(guid[exp.variant], fp, pt.values, kp)
            out.append((h, i, pt.values, {"run": run, "experiment": exp.key,
                                           "sample": pt.sample, "block": pt.block}))
            run += 1
    return out


def run_sweep(spec: SweepSpec, fmus: dict, out, *, workers: int, dask=None,
              retry_failed: bool = False, stream=None, on_row=None,
              flush_interval: float = 2.0) -> SweepReport:
    """Run the spec's runs that ``out/results.parquet`` does not hold yet.

    ``dask``: None (local processes), ``"local"``, an address, or a ready
    :class:`distributed.Client`. ``on_row(row)`` is called after each stored row (tests,
    benchmark)."""
    from . import execute
    from .runs import FmuBlob

    check_parameters(spec, fmus)
    tasks = plan(spec, fmus)
    store = ResultStore(out, [p.name for p in spec.parameters], spec.kpis,
                        interval=flush_interval)
    skip = {"ok", "failed"} if not retry_failed else {"ok"}
    todo = [t for t in tasks if store.status_of(t[0]) not in skip]
    meta = {t[0]: (t[2], t[3]) for t in todo}
    stream = stream or sys.stderr
    if todo and len(todo) < len(tasks):  # (nothing to do: the command says so)
        stream.write(f"{out}/results.parquet holds {len(tasks) - len(todo)} of the "
                     f"{len(tasks)} runs: running the other {len(todo)}\n")
    tic = time.monotonic()
    failed = 0
    if todo:
        blobs = {v: FmuBlob.read(v, fmus[v]) for v in spec.variants}
        kpis = [spec.kpis_of(e) for e in spec.experiments]
        # in a log at most one line every 5 s: a sweep of thousands of runs stays readable
        bar = Progress(len(todo), "runs", stream=stream, every=5.0)

        def on_result(h, row):
            nonlocal failed
            params, m = meta[h]
            full = {**m, **params, **row, "input_hash": h}
            store.add(full)
            failed += row["status"] != "ok"
            bar.step(m["experiment"], ok=row["status"] == "ok")
            if on_row is not None:
                on_row(full)

        triples = [(h, i, p) for h, i, p, _ in todo]
        try:
            if dask is None:
                execute.run_local(triples, blobs, list(spec.experiments), kpis, on_result,
                                  workers=min(workers, len(triples)))
            else:
                client, cluster = (dask, None) if not isinstance(dask, str) else \
                    execute.open_client(dask, workers)
                try:
                    execute.run_dask(triples, blobs, list(spec.experiments), kpis, on_result,
                                     client=client)
                finally:
                    if isinstance(dask, str):
                        client.close()
                        if cluster is not None:
                            cluster.close()
        finally:
            store.close()
    else:
        store.close()
    return SweepReport(len(tasks), len(tasks) - len(todo), len(todo), failed,
                       time.monotonic() - tic, store, tuple(t[0] for t in tasks),
                       tuple(t[0] for t in todo))


def analyse(spec: SweepSpec, out, hashes=None, header: str = "") -> list[Path]:
    """Sensitivity table (``sensitivity.csv``, ``sensitivity.md``) and figures from the
    stored results; returns the files written.

    ``hashes``: the input hashes of the spec's runs (:attr:`SweepReport.hashes`); given, only
    those rows are analysed (the folder may hold runs of another spec or of other
    ``--params``). ``header``: a line for the top of ``sensitivity.md``."""
    from . import figures, sensitivity
    from .store import read_results

    out = Path(out)
    table = read_results(out)
    if hashes is not None:
        import pyarrow as pa
        import pyarrow.compute as pc

        table = table.filter(pc.is_in(table.column("input_hash"),
                                      value_set=pa.array(list(hashes), pa.string())))
    rows = sensitivity.analyse(spec, table)
    written = sensitivity.write(rows, spec, out, header=header)
    written += figures.draw(spec, table, rows, out)
    return written
