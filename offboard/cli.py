"""``offboard``: fly, simulate, design and plot L1 adaptive offboard missions.

    offboard fly MISSION [--connect URL] ...     fly a mission (built-in emulator when no vehicle is given)
    offboard serve MISSION [--connect URL] ...   the companion daemon: the pilot engages it in the air
    offboard shadow MISSION [--connect URL] ...  the law on a live vehicle, never commanding it
    offboard check [--connect URL] ...           pre-flight check of PX4's configuration for rate+thrust offboard
    offboard simulate MISSION ...                in-process closed loop, no MAVLink
    offboard design MISSION ...                  the L1 design report: norms, bounds, sampled-data stability
    offboard plot LOGDIR [--out FILE.png]        plot a flight log
    offboard campaign CAMPAIGN.yaml ...          robustness campaign over an uncertainty set (docs/campaigns.md)
"""

from __future__ import annotations

import argparse
import json
import sys

from . import mission as mission_mod

EXIT_BAD_INPUT = 2


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission YAML file (or a name in missions/)")
    p.add_argument("--scenario", help="plant: preset name or scenario YAML (default: the mission's)")
    p.add_argument("--vehicle", help="nominal airframe: vehicle name or YAML (default: the mission's)")
    p.add_argument("--controller", choices=mission_mod.CONTROLLERS, help="default: the mission's")
    p.add_argument("--rate", type=float, help="control rate in Hz (default: the mission's; l1-onboard: 1000)")
    p.add_argument("--inner-loop", choices=("pid", "first_order", "fopdt"),
                   help="plant rate loop (default: the scenario's, PX4's on the SIH twin; fopdt: the vehicle "
                        "file's fitted rate_loop)")
    p.add_argument("--position-every", type=int, default=1, metavar="N",
                   help="refresh position/velocity every N control periods (PX4 at 250 Hz asked: 2)")
    p.add_argument("--delay", type=int, help="command delay in control periods (default 1; l1-onboard 0)")
    p.add_argument("--warmup", type=float, default=0.0,
                   help="seconds of hover at the first reference point before the mission clock starts")
    p.add_argument("--physics-hz", type=float, default=1000.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--summary", metavar="FILE.json", help="write the summary JSON here")
    p.add_argument("--plot", metavar="FILE.png", help="plot x_T, this controller and --baseline (Fig. 3 view)")
    p.add_argument("--baseline", choices=mission_mod.CONTROLLERS, default=None,
                   help="controller drawn beside the chosen one in --plot (default: backstepping, or l1)")


def simulate_main(args: argparse.Namespace) -> int:
    from plant_emulator.scenario import ScenarioError

    from . import simulate

    try:
        m = mission_mod.load(args.mission, vehicle=args.vehicle)
        name = args.controller or m.controller
        rate = args.rate or (1000.0 if name == "l1-onboard" else None)
        kw = dict(scenario=args.scenario, rate_hz=rate, inner_loop=args.inner_loop, delay_steps=args.delay,
                  physics_hz=args.physics_hz, seed=args.seed, warmup_s=args.warmup,
                  position_every=args.position_every)
        res = simulate.run(m, controller=name, **kw)
    except (mission_mod.MissionError, ScenarioError) as e:
        print(f"offboard simulate: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    s = res.summary
    print(json.dumps(s, indent=2))
    if args.summary:
        simulate.write_summary(s, args.summary)
    if args.plot:
        base = args.baseline or ("backstepping" if name != "backstepping" else "l1")
        brate = 1000.0 if base == "l1-onboard" else (rate if name != "l1-onboard" else None)
        other = simulate.run(m, controller=base, **{**kw, "rate_hz": brate, "delay_steps": None})
        simulate.plot([res, other], args.plot, title=f"{m.name} on {s['scenario']}")
        print(f"plot written to {args.plot}", file=sys.stderr)
    return 1 if s.get("diverged") else 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="offboard", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    from . import check, design, fly, plotlog, serve

    p = sub.add_parser("fly", help="fly a mission on PX4 (or the built-in emulator) over MAVLink")
    fly.add_arguments(p)
    p.set_defaults(func=fly.fly_main)

    p = sub.add_parser("serve", help="the companion daemon: shadow, engage on the pilot's OFFBOARD switch, hand back")
    serve.add_arguments(p)
    p.set_defaults(func=serve.serve_main)

    p = sub.add_parser("shadow", help="run the law on a live vehicle without ever commanding it, log both")
    serve.add_arguments(p, shadow=True)
    p.set_defaults(func=lambda a: serve.serve_main(a, shadow=True))

    p = sub.add_parser("check", help="pre-flight check of a PX4 vehicle's configuration for rate+thrust offboard "
                                     "(reads parameters and streams, commands nothing)")
    check.add_arguments(p)
    p.set_defaults(func=check.check_main)

    p = sub.add_parser("simulate", help="in-process closed-loop simulation, no MAVLink")
    _simulate_arguments(p)
    p.set_defaults(func=simulate_main)

    p = sub.add_parser("design", help="L1 design report: norms, condition (53), bounds, sampled-data stability")
    design.add_arguments(p)
    p.set_defaults(func=design.design_main)

    p = sub.add_parser("plot", help="plot a flight log directory")
    plotlog.add_arguments(p)
    p.set_defaults(func=plotlog.plot_main)

    from .campaign import cli as campaign_cli

    p = sub.add_parser("campaign", help="robustness campaign: many runs over an uncertainty set, with a report")
    campaign_cli.add_arguments(p)
    p.set_defaults(func=campaign_cli.campaign_main)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
