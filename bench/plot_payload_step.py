"""Draw the payload step of tests/px4_sitl/test_payload_step.py: the error of each controller around the step.

    python bench/plot_payload_step.py [--results build/px4_sitl] [--out docs/img/payload_step_sitl.png]

It reads build/px4_sitl/payload-{l1,backstepping,px4}/result.json (written by tests/px4_sitl/payload_step.py)
and prints each one's figures beside the picture.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LABELS = {"l1": "L1 (this law)", "backstepping": "backstepping, nonadaptive", "px4": "PX4's own position controller"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "build" / "px4_sitl")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "payload_step_sitl.png")
    ap.add_argument("--title", default="PX4 v1.15.2 SITL SIH: SIH_MASS 1.0 -> 1.3 kg at t = 0, mid-hover")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 3.6), dpi=110)
    found = 0
    for c, label in LABELS.items():
        p = args.results / f"payload-{c}" / "result.json"
        if not p.is_file():
            print(f"{c}: no {p}", file=sys.stderr)
            continue
        res = json.loads(p.read_text())
        s, f = res.get("series"), res.get("figures") or {}
        if not s:
            print(f"{c}: no series in {p} ({res.get('errors')})", file=sys.stderr)
            continue
        found += 1
        ax.plot(s["t_s"], [100 * e for e in s["err_m"]], lw=1.2,
                label=f"{label}: peak {100 * f['peak_m']:.1f} cm")
        print(f"{c}: {json.dumps(f)}")
    if not found:
        print("nothing to draw", file=sys.stderr)
        return 1
    ax.axvline(0.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("time since the step [s]")
    ax.set_ylabel("|position - reference| [cm]\n(PX4's estimate)")
    ax.set_title(args.title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
