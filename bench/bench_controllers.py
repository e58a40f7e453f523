"""Times ``update()`` of every controller on a realistic state stream (prints numbers; not a test).

Usage: python bench/bench_controllers.py [--n 5000] [--mission missions/paper_fig3.yaml]
The offboard law's median must stay at or under 100 us on the project's 2-core machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from offboard import mission as mission_mod
from offboard.control.types import VehicleState


def bench(name: str, m, n: int, rate: float) -> dict:
    ctrl = m.build_controller(name, rate)
    rng = np.random.default_rng(0)
    states, refs = [], []
    for k in range(n):
        t = k / rate
        r = m.trajectory.sample(t % m.trajectory.duration)
        q = np.array([1.0, *rng.normal(0, 0.02, 3)])
        states.append(
            VehicleState(t, r.position + rng.normal(0, 0.02, 3), r.velocity + rng.normal(0, 0.05, 3),
                         q / np.linalg.norm(q), rng.normal(0, 0.1, 3), r.acceleration + rng.normal(0, 0.2, 3))
        )
        refs.append(r)
    ctrl.reset(states[0], refs[0])
    dts = []
    for s, r in zip(states, refs):
        t0 = time.perf_counter_ns()
        ctrl.update(s, r)
        dts.append((time.perf_counter_ns() - t0) / 1000.0)
    dts = dts[100:]
    return {
        "controller": name,
        "median_us": statistics.median(dts),
        "p99_us": float(np.percentile(dts, 99)),
        "mean_us": statistics.fmean(dts),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--mission", default="missions/paper_fig3.yaml")
    a = ap.parse_args()
    m = mission_mod.load(a.mission)
    print(f"{'controller':14s} {'median us':>10s} {'p99 us':>10s} {'mean us':>10s}")
    for name, rate in [("l1", 250.0), ("l1-paper", 250.0), ("backstepping", 250.0), ("pid", 250.0),
                       ("l1-onboard", 1000.0)]:
        r = bench(name, m, a.n, rate)
        print(f"{r['controller']:14s} {r['median_us']:10.1f} {r['p99_us']:10.1f} {r['mean_us']:10.1f}")
    s = m.trajectory
    t0 = time.perf_counter()
    for k in range(2000):
        s.sample(k * 0.004)
    print(f"trajectory.sample: {(time.perf_counter() - t0) / 2000 * 1e6:.1f} us per call")


if __name__ == "__main__":
    main()
