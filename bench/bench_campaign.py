"""Campaign throughput: simulated flight-seconds per wall-second per core, and scaling from 1 to 2 workers.

    nice -n 19 .venv/bin/python bench/bench_campaign.py [--samples N] [--skip-scaling] [--skip-single]

1. One in-process run per controller (the campaign's fast path: offboard.simulate.run on the mission
   with the campaign's closed-form trajectory), 250 Hz control: sim-s per CPU-s of the run's thread
   (what one core delivers) and per wall-s. Missions: figure8 and hop_sih on the SIH twin (250 Hz SIH
   ticks), paper_fig3 on the generic plant (1 kHz RK4 + 1 kHz rate PID).
2. The SIH twin alone (advance 4 ms + measure), per simulated second, with its kernels as Python (the emulator)
   and compiled by numba (plant_emulator.jit: what offboard simulate and the campaigns use when numba is
   installed).
3. Scaling: the same small campaign (hop_sih, l1 + pid) on a local process pool of 1 and 2 workers and
   on a Dask LocalCluster of 1 and 2 workers: sim-s per wall-s, per core (wall includes process start-up).
   For the local pool also the worker processes' whole CPU time next to the runs' own (their threads'):
   the difference is start-up and any CPU burnt outside the runs (e.g. BLAS threads spinning), which the
   machine's speed does not hide the way it hides a wall-time difference.

Numbers, not assertions: the machine's load (printed) changes them.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard import mission, simulate  # noqa: E402
from offboard.campaign import load_rows, parse_campaign, run_campaign  # noqa: E402
from offboard.campaign.spec import CAMPAIGN_DIR  # noqa: E402


def single_runs() -> None:
    from plant_emulator import jit

    print(f"== one in-process run, 250 Hz control (sim-s per CPU-s of the run = per core); SIH twin compiled: "
          f"{jit.available()} ==")
    cases = [("figure8", ("l1", "backstepping", "pid")), (str(CAMPAIGN_DIR / "hop_sih.yaml"), ("l1", "pid")),
             ("paper_fig3", ("l1", "pid"))]
    for name, ctrls in cases:
        m = mission.load(name)
        simulate.run(m, controller=ctrls[0], duration=0.5)  # imports, caches
        for c in ctrls:
            w0, c0 = time.perf_counter(), time.thread_time()
            res = simulate.run(m, controller=c, rate_hz=250.0)
            dc, dw = time.thread_time() - c0, time.perf_counter() - w0
            s = res.summary
            print(f"  {Path(name).stem:11s} {c:13s} plant {s['vehicle_model']:10s} {s['duration_s']:5.1f} sim-s  "
                  f"cpu {dc:6.2f} s -> {s['duration_s'] / dc:6.1f} sim-s/CPU-s   wall {dw:6.2f} s -> "
                  f"{s['duration_s'] / dw:6.1f} sim-s/wall-s")


def plant_alone() -> None:
    from plant_emulator import jit
    from plant_emulator.scenario import load_scenario
    from plant_emulator.vehicle import make_vehicle

    sc = load_scenario("px4_sih_quadx", overrides={"wind": {"mean_mps": [3, 0, 0], "gust_sigma_mps": 1.0}})
    ini = replace(sc.initial, landed=False, position=np.array([0.0, 0.0, -1.5]), thrust_n=sc.hover_thrust_n)
    was = jit.enabled()
    for compiled in (False, True):
        if compiled and not jit.enable():
            print("== the SIH twin alone, compiled: numba is not installed ==")
            continue
        if not compiled:
            jit.disable()
        print(f"== the SIH twin alone: advance(4 ms) + measure(), kernels {'compiled' if compiled else 'as Python'} ==")
        veh = make_vehicle(replace(sc, initial=ini), 1000.0, None, 0)
        n = 2500
        c0 = time.thread_time()
        for k in range(n):
            veh.command_rates([0.1 * np.sin(0.01 * k), 0.0, 0.0], sc.hover_thrust_n)
            veh.advance(0.004)
            veh.measure()
        dc = time.thread_time() - c0
        print(f"  {n * 0.004:.0f} sim-s in {dc:.3f} CPU-s: {n * 0.004 / dc:.0f} sim-s/CPU-s "
              f"({1e6 * dc / n:.1f} us per tick)")
    if was:
        jit.enable()


def _children_cpu() -> float:
    """CPU time (user + system) of this process's finished child processes, s."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def scaling(samples: int) -> None:
    print(f"== scaling: hop_sih, l1 + pid, {samples} samples + nominal ==")
    data = {"name": "bench", "seed": 1, "missions": [str(CAMPAIGN_DIR / "hop_sih.yaml")], "controllers": ["l1", "pid"],
            "samples": samples, "warmup_s": 1.0,
            "parameters": {"mass_ratio": {"uniform": [0.8, 1.2]}, "wind_mps": {"uniform": [0, 4]}}}
    c = parse_campaign(data, "bench")
    tmp = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    results = {}
    try:
        for kind, n in (("processes", 1), ("processes", 2), ("dask", 1), ("dask", 2)):
            out = tmp / f"{kind}{n}"
            extra = ""
            if kind == "processes":
                ch0 = _children_cpu()
                t0 = time.perf_counter()
                r = run_campaign(c, out, workers=n, processes=True, progress=False, report=False)
                wall = time.perf_counter() - t0
                extra = f"; the worker processes' whole CPU {_children_cpu() - ch0:.1f} s"
            else:
                from distributed import Client, LocalCluster

                with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as lc, \
                        Client(lc) as client:
                    client.run(lambda: __import__("offboard.campaign.runner"))  # worker imports outside the timing
                    t0 = time.perf_counter()
                    r = run_campaign(c, out, client=client, progress=False, report=False)
                    wall = time.perf_counter() - t0
            rows = load_rows(out)
            sim = sum(x["sim_s"] for x in rows)
            cpu = sum(x["cpu_s"] for x in rows)
            results[(kind, n)] = rows
            print(f"  {kind:9s} x{n}: {r.flown} runs, {sim:.0f} sim-s in {wall:.1f} wall-s -> {sim / wall:6.1f} "
                  f"sim-s/wall-s, {sim / wall / n:6.1f} per core   (runs' CPU {cpu:.1f} s -> {sim / cpu:.1f} "
                  f"sim-s/CPU-s{extra})")
        ref = results[("processes", 1)]
        same = all(
            all(a[k] == b[k] for k in a if k not in ("cpu_s", "wall_s", "worker"))
            for rows in results.values() for a, b in zip(ref, rows))
        print(f"  identical results across the four executors: {same}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()}, {os.cpu_count()} cores, nice {os.nice(0)}")
    if not a.skip_single:
        single_runs()
        plant_alone()
    if not a.skip_scaling:
        scaling(a.samples)


if __name__ == "__main__":
    main()
