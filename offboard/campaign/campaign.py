"""Running a campaign: tasks, executor, resumable results, the report.

    result = run_campaign(load_campaign("tiny"), "out/tiny", workers=2)
    result = run_campaign(c, "out/tiny", scheduler="tcp://10.0.0.5:8786", resume=True)

The output folder holds ``campaign.json`` (what was asked, the mission revisions, one entry per session
with its executor, workers, wall time and simulated seconds), ``results.parquet`` (+ ``journal.jsonl``
while running), ``report.md``, ``summary.json`` and the plots.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .executors import Progress, connect, run_dask, run_processes, run_serial
from .report import META, write_report
from .results import ResultStore, load_rows
from .runner import make_tasks, scenario_path
from .spec import Campaign


class CampaignStateError(RuntimeError):
    """The output folder holds another campaign, or results that --resume was not asked to continue."""


@dataclass
class CampaignResult:
    out_dir: Path
    total: int
    done: int  # rows stored (this session and before)
    flown: int  # runs flown in this session
    failures: int
    wall_s: float
    sim_s: float
    interrupted: bool
    report: Path | None


def _git_info(path: str) -> dict[str, Any] | None:
    p = Path(path).resolve()
    try:
        top = subprocess.run(["git", "-C", str(p.parent), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=10)
        if top.returncode != 0:
            return None
        commit = subprocess.run(["git", "-C", str(p.parent), "log", "-1", "--format=%H", "--", str(p)],
                                capture_output=True, text=True, timeout=10).stdout.strip()
        head = subprocess.run(["git", "-C", str(p.parent), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(p.parent), "status", "--porcelain", "--", str(p)],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return {"commit": commit or None, "head": head or None, "dirty": bool(dirty),
                "untracked": dirty.startswith("??")}
    except (OSError, subprocess.SubprocessError):
        return None


def _meta(c: Campaign, tasks) -> dict[str, Any]:
    scen: dict[str, dict] = {}
    plants: dict[str, dict] = {}
    for t in tasks:
        if t.spec.mission not in scen:
            scen[t.spec.mission] = t.scenario_data
            p = scenario_path(t.scenario_name)
            text = p.read_text() if p.is_file() else json.dumps(t.scenario_data, sort_keys=True)
            plants[t.spec.mission] = {"name": t.scenario_name, "path": str(p) if p.is_file() else None,
                                      "sha256": hashlib.sha256(text.encode()).hexdigest(),
                                      "git": _git_info(str(p)) if p.is_file() else None}
    return {
        "name": c.name, "description": c.description, "seed": c.seed, "mode": c.mode, "source": c.source,
        "fingerprint": c.fingerprint(), "n_runs": c.n_runs, "n_samples": c.n_samples,
        "controllers": list(c.controllers), "parameters": {k: {"kind": d.kind, "args": list(d.args)}
                                                           for k, d in c.parameters.items()},
        "criteria": {"rms_factor": c.criteria_factor, "share": c.criteria_share},
        "missions": [{"key": m.key, "path": m.path, "sha256": m.sha256, "data": m.data, "git": _git_info(m.path)}
                     for m in c.missions],
        "scenarios": scen,
        "plants": plants,
        "sessions": [],
    }


def run_campaign(c: Campaign, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                 client: Any = None, resume: bool = False, progress: bool = True, report: bool = True,
                 limit: int | None = None, stream=None, processes: bool | None = None,
                 connect_timeout_s: float = 20.0) -> CampaignResult:
    """Fly every run of ``c`` not yet stored in ``out_dir`` and write the report.

    workers: local processes (default: the machine's cores; 0 or 1 runs in this process).
    scheduler: a Dask scheduler address (tcp://HOST:PORT); client: an existing distributed.Client.
    connect_timeout_s: how long to keep trying to reach ``scheduler`` before giving up, s.
    resume: continue the campaign stored in out_dir (it must be the same campaign).
    limit: fly at most this many runs now (the rest on a later --resume).
    processes: force a process pool (True, even of one worker) or this process (False); None: a pool when
    workers > 1.
    Ctrl-C stops the campaign: finished runs are kept, the result says ``interrupted``.
    """
    d = Path(out_dir)
    tasks = make_tasks(c)
    meta_path = d / META
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        old = {m["key"]: m["sha256"] for m in meta.get("missions", [])}
        changed = [m.key for m in c.missions if m.key in old and old[m.key] != m.sha256]
        if changed and meta.get("name") == c.name:
            raise CampaignStateError(f"{d}: mission {', '.join(changed)} changed since these results were flown "
                                     "(results of two revisions would mix): use another --out")
        if meta.get("fingerprint") != c.fingerprint():
            raise CampaignStateError(f"{d} holds campaign {meta.get('name')!r} ({meta.get('fingerprint')}), not this "
                                     f"one ({c.name!r}, {c.fingerprint()}): use another --out")
        if load_rows(d) and not resume:
            raise CampaignStateError(f"{d} already holds results of this campaign: --resume continues it, or use "
                                     "another --out")
    else:
        meta = None
    own_client = None
    if scheduler is not None and client is None:
        client = own_client = connect(scheduler, connect_timeout_s)  # before anything is written
    if meta is None:
        d.mkdir(parents=True, exist_ok=True)
        meta = _meta(c, tasks)
    store = ResultStore(d)
    todo = [t for t in tasks if t.spec.run_id not in store.done]
    if limit is not None:
        todo = todo[:max(0, limit)]
    if client is not None:
        kind, n = "dask", max(1, sum(client.nthreads().values()))
        rows = run_dask(todo, client)
    else:
        n = (os.cpu_count() or 1) if workers is None else workers
        if processes is False or (processes is None and n <= 1):
            kind, n, rows = "serial", 1, run_serial(todo)
        else:
            kind, rows = "processes", run_processes(todo, n)
    bar = Progress(len(store.done) + len(todo), done=len(store.done), stream=stream) if progress else None
    started = _dt.datetime.now().isoformat(timespec="seconds")
    t0 = time.monotonic()
    flown = failures = 0
    sim = 0.0
    interrupted = False
    try:
        for row in rows:
            store.add(row)
            flown += 1
            sim += float(row.get("sim_s") or 0.0)
            failures += row.get("outcome") != "ok"
            if bar:
                bar.update(row)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        close = getattr(rows, "close", None)
        if close is not None:
            try:
                close()
            except KeyboardInterrupt:  # a second Ctrl-C while the workers stop
                interrupted = True
        store.close()
        if bar:
            bar.close()
        wall = time.monotonic() - t0
        address = scheduler
        if address is None and client is not None:
            address = str(getattr(getattr(client, "scheduler", None), "address", None))
        meta["sessions"].append({"started": started, "executor": kind, "workers": n, "address": address,
                                 "runs": flown, "sim_s": sim, "wall_s": wall, "interrupted": interrupted})
        tmp = meta_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(meta, indent=1, default=str) + "\n")
        os.replace(tmp, meta_path)
        if own_client is not None:
            own_client.close()
    rep = write_report(d) if report and not interrupted else None
    return CampaignResult(out_dir=d, total=len(tasks), done=len(store.done), flown=flown, failures=failures,
                          wall_s=wall, sim_s=sim, interrupted=interrupted, report=rep)
