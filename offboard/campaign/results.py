"""Resumable results: one row per run in ``results.parquet``, written as the runs arrive.

Each finished row is appended at once to ``journal.jsonl`` (a line per run, flushed), and every few
seconds the journal is folded into ``results.parquet`` (rewritten to a temporary file and renamed, so
the parquet file is always complete) and emptied. An interrupted campaign therefore loses no finished
run: :func:`load_rows` reads the parquet file plus the journal (a row present in both counts once).

``results.parquet`` is a plain Parquet file: ``pandas.read_parquet(DIR / "results.parquet")`` or
``polars.read_parquet(...)`` reads it directly.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .runner import FIGURES
from .spec import PARAMETERS

RESULTS = "results.parquet"
JOURNAL = "journal.jsonl"

_STR = ("run_id", "campaign", "mission", "mission_sha256", "controller", "mode", "scenario", "outcome", "message",
        "worker")
_INT = ("index", "sample", "seed", "delay_steps")
_BOOL = ("nominal",)


def schema() -> pa.Schema:
    """The results' columns: the run's identity, its parameter values (p_*), figures and outcome."""
    fields = [pa.field(k, pa.string()) for k in ("run_id", "campaign", "mission", "mission_sha256")]
    fields += [pa.field("index", pa.int64()), pa.field("sample", pa.int64()), pa.field("nominal", pa.bool_()),
               pa.field("controller", pa.string()), pa.field("mode", pa.string()), pa.field("scenario", pa.string()),
               pa.field("seed", pa.int64())]
    fields += [pa.field(f"p_{p}", pa.float64()) for p in PARAMETERS]
    fields += [pa.field("rate_hz", pa.float64()), pa.field("delay_steps", pa.int64())]
    fields += [pa.field(k, pa.float64()) for k in FIGURES]
    fields += [pa.field("outcome", pa.string()), pa.field("message", pa.string()), pa.field("worker", pa.string())]
    return pa.schema(fields)


def _clean(row: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for f in schema():
        v = row.get(f.name)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        elif v is not None and f.name in _INT:
            v = int(v)
        elif v is not None and pa.types.is_floating(f.type):
            v = float(v)
        out[f.name] = v
    return out


def to_table(rows: list[dict[str, Any]]) -> pa.Table:
    sch = schema()
    cols = {f.name: [r.get(f.name) for r in rows] for f in sch}
    return pa.table(cols, schema=sch)


def load_rows(out_dir: str | Path) -> list[dict[str, Any]]:
    """Every stored row (parquet and journal), one per run id, sorted by run index."""
    d = Path(out_dir)
    rows: dict[str, dict[str, Any]] = {}
    if (d / RESULTS).exists():
        for r in pq.read_table(d / RESULTS).to_pylist():
            rows[r["run_id"]] = r
    if (d / JOURNAL).exists():
        with open(d / JOURNAL) as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:  # a line cut by the interruption: that run is flown again
                    continue
                rows[r["run_id"]] = _clean(r)
    return sorted(rows.values(), key=lambda r: r["index"])


def load_frame(out_dir: str | Path):
    """The results as a pandas DataFrame (parquet and journal)."""
    return to_table(load_rows(out_dir)).to_pandas()


class ResultStore:
    """Appends rows as they arrive; see the module docstring.

    Args:
        out_dir: the campaign's output folder (created).
        flush_s: fold the journal into the parquet file at most this often.
    """

    def __init__(self, out_dir: str | Path, flush_s: float = 5.0):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.flush_s = flush_s
        self._rows = {r["run_id"]: r for r in load_rows(self.dir)}
        self._pending = 0
        self._last = time.monotonic()
        self._journal = open(self.dir / JOURNAL, "a")  # noqa: SIM115 - closed in close()

    @property
    def done(self) -> set[str]:
        return set(self._rows)

    @property
    def rows(self) -> list[dict[str, Any]]:
        return sorted(self._rows.values(), key=lambda r: r["index"])

    def add(self, row: dict[str, Any]) -> None:
        row = _clean(row)
        self._journal.write(json.dumps(row) + "\n")
        self._journal.flush()
        self._rows[row["run_id"]] = row
        self._pending += 1
        if time.monotonic() - self._last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write every row to results.parquet (atomically) and empty the journal."""
        self._last = time.monotonic()
        if not self._pending and (self.dir / RESULTS).exists():
            return
        tmp = self.dir / (RESULTS + ".tmp")
        pq.write_table(to_table(self.rows), tmp)
        os.replace(tmp, self.dir / RESULTS)
        self._journal.truncate(0)
        self._journal.seek(0)
        self._pending = 0

    def close(self) -> None:
        self.flush()
        self._journal.close()
        if (self.dir / JOURNAL).exists() and (self.dir / JOURNAL).stat().st_size == 0:
            (self.dir / JOURNAL).unlink()
