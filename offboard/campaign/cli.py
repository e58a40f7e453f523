"""``offboard campaign CAMPAIGN.yaml [--workers N] [--scheduler ADDRESS] [--out DIR] [--resume]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_NO_CLUSTER = 3
EXIT_INTERRUPTED = 130


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", help="campaign YAML file (or a name in missions/campaigns/)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the machine's cores; 1: in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed cluster (tcp://HOST:PORT)")
    p.add_argument("--connect-timeout", type=float, default=20.0, metavar="S",
                   help="how long to keep trying to reach the --scheduler, s (default 20)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: campaign-out/NAME)")
    p.add_argument("--resume", action="store_true", help="continue the campaign stored in --out")
    p.add_argument("--limit", type=int, metavar="N", help="fly at most N runs now (continue later with --resume)")
    p.add_argument("--report-only", action="store_true", help="only (re)write the report from the stored results")
    p.add_argument("--no-progress", action="store_true", help="no progress line")


def campaign_main(args: argparse.Namespace) -> int:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        print("offboard campaign: needs pyarrow: pip install 'l1-offboard[campaign]'", file=sys.stderr)
        return 1
    from .campaign import CampaignStateError, run_campaign
    from .report import write_report
    from .spec import CampaignError, load_campaign

    try:
        c = load_campaign(args.campaign)
    except CampaignError as e:
        print(f"offboard campaign: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else Path("campaign-out") / c.name
    if args.report_only:
        if not (out / "campaign.json").exists():
            print(f"offboard campaign: {out} holds no campaign results", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"report written to {write_report(out)}", file=sys.stderr)
        return 0
    if not args.connect_timeout > 0:  # also NaN
        print("offboard campaign: --connect-timeout: expected a number of seconds > 0", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers is not None and args.workers < 0:
        print("offboard campaign: --workers: expected a number >= 0", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"campaign {c.name}: {c.n_runs} runs ({c.n_samples} samples x {len(c.controllers)} controllers x "
          f"{len(c.missions)} missions), mode {c.mode}, out {out}", file=sys.stderr)
    try:
        res = run_campaign(c, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           progress=not args.no_progress, limit=args.limit,
                           connect_timeout_s=args.connect_timeout)
    except (CampaignError, CampaignStateError) as e:
        print(f"offboard campaign: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RuntimeError as e:  # no scheduler, or the campaign extra missing
        print(f"offboard campaign: {e}", file=sys.stderr)
        return EXIT_NO_CLUSTER
    per_core = res.sim_s / res.wall_s if res.wall_s > 0 else 0.0
    print(f"{res.flown} runs flown ({res.failures} failed), {res.done}/{res.total} stored; "
          f"{res.sim_s:.0f} sim-s in {res.wall_s:.1f} wall-s ({per_core:.1f} sim-s per wall-s)", file=sys.stderr)
    if res.interrupted:
        print(f"interrupted: finished runs are kept; continue with --resume --out {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if res.report is not None:
        print(f"report written to {res.report}", file=sys.stderr)
    return 0
