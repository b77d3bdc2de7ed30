"""Running a campaign on what the user has — an in-process pool (all cores by default) or Dask (a
scheduler's address, or a LocalCluster on 127.0.0.1 with the dashboard off) — resumably.

Rows go to ``DIR/parts/part-*.parquet`` in chunks as runs finish (each chunk written to a temporary file
and renamed: a killed campaign leaves whole chunks only); at start the run_ids already on disk are
skipped, so an interrupted campaign continues from what it has. The end merges every chunk into
``DIR/runs.parquet``, one row per run, sorted by run_id. A pool whose worker dies
(``BrokenProcessPool``) is replaced and the unfinished runs resubmitted; Dask reschedules a dead worker's
tasks itself. Nothing but the ``wall_s`` and ``worker`` columns depends on where or in which order a run
ran.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.campaign.config import Campaign, RunSpec
from offboard.campaign.metrics import METRICS
from offboard.campaign.run import TIMING_COLUMNS, compute_batch
from offboard.errors import UsageError
from offboard.worker_pool import parent_bound_pool

__all__ = ["Summary", "columns", "read_results", "run_campaign"]

log = logging.getLogger(__name__)
MAX_POOL_RESTARTS = 10


@dataclass(frozen=True, slots=True)
class Summary:
    runs: int
    failed: int
    wall_s: float
    runs_per_s: float
    stable_fraction: dict[str, float]
    computed_now: int
    pool_restarts: int

    def as_json(self) -> dict[str, Any]:
        return {"runs": self.runs, "failed": self.failed, "wall_s": round(self.wall_s, 3),
                "runs_per_s": round(self.runs_per_s, 3), "stable_fraction": self.stable_fraction,
                "computed_now": self.computed_now, "pool_restarts": self.pool_restarts}


def columns(campaign: Campaign) -> list[str]:
    cols = ["run_id", "params", *campaign.axis_names, "noise_seed", "error"]
    cols += [f"{v}_{m}" for v in campaign.variants for m in METRICS]
    return [*cols, *TIMING_COLUMNS]


def _schema(campaign: Campaign) -> Any:
    import pyarrow as pa

    fields = [pa.field("run_id", pa.int64()), pa.field("params", pa.string())]
    fields += [pa.field(a, pa.float64()) for a in campaign.axis_names]
    fields += [pa.field("noise_seed", pa.int64()), pa.field("error", pa.string())]
    for v in campaign.variants:
        fields += [pa.field(f"{v}_stable", pa.bool_()), pa.field(f"{v}_diverged", pa.bool_())]
        fields += [pa.field(f"{v}_{m}", pa.float64()) for m in METRICS if m not in ("stable", "diverged")]
    fields += [pa.field("wall_s", pa.float64()), pa.field("worker", pa.string())]
    return pa.schema(fields)


class _ChunkWriter:
    def __init__(self, parts: Path, campaign: Campaign, every: int) -> None:
        self.parts = parts
        self.schema = _schema(campaign)
        self.cols = columns(campaign)
        self.every = max(1, every)
        self.rows: list[dict[str, Any]] = []
        self.last = time.monotonic()
        self.seq = 0

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if len(self.rows) >= self.every or time.monotonic() - self.last > 2.0:
            self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.rows:
            return
        table = pa.Table.from_pylist([{c: r.get(c) for c in self.cols} for r in self.rows], schema=self.schema)
        self.seq += 1
        final = self.parts / f"part-{os.getpid()}-{time.time_ns()}-{self.seq:05d}.parquet"
        tmp = final.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, final)
        self.rows = []
        self.last = time.monotonic()


def read_results(path: Path) -> Any:
    """A results directory (its runs.parquet, else its chunks) or a Parquet file, as a pyarrow Table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if path.is_dir():
        full = path / "runs.parquet"
        if full.exists():
            return pq.read_table(full)
        parts = sorted((path / "parts").glob("part-*.parquet"))
        if not parts:
            raise UsageError(f"{path}: no runs.parquet and no parts/: not a campaign's results")
        return pa.concat_tables([pq.read_table(p) for p in parts])
    if path.is_file():
        return pq.read_table(path)
    raise UsageError(f"{path}: no such results")


def _done_ids(parts: Path) -> set[int]:
    import pyarrow.parquet as pq

    done: set[int] = set()
    for p in parts.glob("part-*.parquet"):
        try:
            done.update(int(x) for x in pq.read_table(p, columns=["run_id"]).column("run_id").to_pylist())
        except Exception:  # a chunk that is not a whole Parquet file: ignore it (its runs are redone)
            log.warning("ignoring unreadable chunk %s", p)
    return done


def _batches(todo: list[RunSpec], workers: int) -> list[list[RunSpec]]:
    """Consecutive runs in batches: the fast path's cost per run falls with the batch (per run, 10 s at 1 ms:
    148 ms in batches of 64, 33 ms in batches of 512 on the 2-core VM), so at most 512, two per worker."""
    size = max(1, min(512, math.ceil(len(todo) / (2 * workers))))
    return [todo[i : i + size] for i in range(0, len(todo), size)]


def _pool_rows(todo: list[RunSpec], workers: int, engine: str) -> Iterator[tuple[dict[str, Any], int]]:
    """Rows as their batch finishes; a dead worker costs no run (the pool is replaced, the rest resubmitted)."""
    left = {s.run_id: s for s in todo}
    restarts = 0
    while left:
        with parent_bound_pool(workers) as pool:
            futures = {pool.submit(compute_batch, b, engine): b for b in _batches(list(left.values()), workers)}
            broken = False
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        rows = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    for row in rows:
                        left.pop(row["run_id"], None)
                        yield row, restarts
                if broken:
                    break
        if broken:
            restarts += 1
            log.warning("a worker died: %d runs resubmitted to a new pool", len(left))
            if restarts > MAX_POOL_RESTARTS:
                raise RuntimeError(f"the pool broke {restarts} times; giving up with {len(left)} runs left")


def _dask_rows(todo: list[RunSpec], scheduler: str, workers: int, engine: str) -> Iterator[tuple[dict[str, Any], int]]:
    import importlib

    dist: Any = importlib.import_module("distributed")  # untyped: used through Any
    Client, LocalCluster, as_completed = dist.Client, dist.LocalCluster, dist.as_completed
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=10)
    try:
        futures = client.map(compute_batch, _batches(todo, workers), engine=engine, pure=False, retries=3)
        for f in as_completed(futures):
            for row in f.result():
                yield row, 0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_campaign(
    campaign: Campaign, out: Path, *, workers: int | None = None, scheduler: str | None = None,
    progress: bool = True,
) -> Summary:
    import pyarrow as pa
    import pyarrow.parquet as pq

    t0 = time.perf_counter()
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    specs = campaign.runs()
    done = _done_ids(parts)
    todo = [s for s in specs if s.run_id not in done]
    n_workers = workers or os.cpu_count() or 1
    writer = _ChunkWriter(parts, campaign, every=max(1, len(specs) // 50))
    rows: Iterable[tuple[dict[str, Any], int]]
    if not todo:
        rows = iter(())
    elif scheduler is not None:
        rows = _dask_rows(todo, scheduler, n_workers, campaign.engine)
    else:
        rows = _pool_rows(todo, n_workers, campaign.engine)
    bar = None
    if progress:
        with contextlib.suppress(ImportError):
            from tqdm import tqdm

            bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", file=sys.stderr)
    restarts = 0
    computed = 0
    try:
        for row, n_restarts in rows:
            restarts = n_restarts
            writer.add(row)
            computed += 1
            if bar is not None:
                bar.update(1)
    finally:
        writer.flush()
        if bar is not None:
            bar.close()
    if any(parts.glob("part-*.parquet")):
        table = read_results(out)
    else:
        table = pa.Table.from_pylist([], schema=_schema(campaign))
    table = table.sort_by("run_id")
    ids = table.column("run_id").to_pylist()
    if len(set(ids)) != len(ids):  # a run written twice (a chunk flushed just before a kill): keep one
        keep, seen = [], set()
        for i, rid in enumerate(ids):
            if rid not in seen:
                seen.add(rid)
                keep.append(i)
        table = table.take(keep)
    tmp = out / "runs.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, out / "runs.parquet")
    wall = time.perf_counter() - t0
    errors = table.column("error").to_pylist()
    ok = [i for i, e in enumerate(errors) if e is None]
    stable = {}
    for v in campaign.variants:
        col = table.column(f"{v}_stable").to_pylist()
        vals = [bool(col[i]) for i in ok]
        stable[v] = round(sum(vals) / len(vals), 6) if vals else math.nan
    return Summary(runs=table.num_rows, failed=len(errors) - len(ok), wall_s=wall,
                   runs_per_s=computed / wall if wall > 0 else math.nan, stable_fraction=stable,
                   computed_now=computed, pool_restarts=restarts)
