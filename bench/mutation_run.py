"""A mutation run over the safety rules: one-line mutations, each must make a test fail.

Each mutation disables or weakens one rule of the daemon's safety list (``offboard/session/safety.py``, the
programs, ``offboard serve``'s engagement rules), one PX4
rule the emulator imitates (``plant_emulator``) or the thrust mapping, in a copy of the committed tree
(``git archive HEAD``; the working tree is never touched). For each, pytest runs the tests written for
that rule (a daemon rule: those only, each at its threshold), and for the emulator's rules and the thrust
mapping also the rest of that package's tests, stopping at the first failure (``-x``). A mutation that
none of them catches *survives*; the run prints each outcome and the survivors, and writes them as JSON
(``--out``).

    python bench/mutation_run.py                  # all mutations (about 15 minutes on 2 cores)
    python bench/mutation_run.py --only tilt,gap  # some of them, by name
    python bench/mutation_run.py --list

Run it on an idle machine: some of the killing tests fly in real time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SAFETY = "offboard/session/safety.py"
CORE = "offboard/session/core.py"
FLY = "offboard/programs/takeoff_land.py"
SERVE = "offboard/serve.py"
MACHINE = "offboard/session/engagement.py"
FLIGHT_TESTS: list[str] = []  # the daemon's rules: their own tests (killers) only
EMU_TESTS = ["tests/plant_emulator"]
THRUST_TESTS = ["tests/offboard/test_mission.py", "tests/plant_emulator/test_actuators.py", "tests/control"]


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str
    old: str  # must occur exactly once in the file
    new: str
    rule: str
    killers: tuple[str, ...] = ()  # run first
    suites: tuple[str, ...] = field(default_factory=lambda: tuple(FLIGHT_TESTS))


def _t(name: str) -> str:
    return f"tests/offboard/test_flight.py::{name}"


def _s(name: str) -> str:
    return f"tests/offboard/test_safety.py::{name}"


def _v(name: str) -> str:
    return f"tests/offboard/test_serve.py::{name}"


def _e(name: str) -> str:
    return f"tests/offboard/test_engagement.py::{name}"


MUTATIONS: tuple[Mutation, ...] = (
    Mutation('gap', SAFETY, 'if math.isfinite(gap) and gap > self.limit_s:', 'if False:',
             'vehicle-clock gap between ticks', (_s('test_clock_gap'), _t('test_the_vehicle_clock_gap_check_alone'))),
    Mutation('silence', SAFETY, 'quiet = v.now - v.last_tick_rx\n        if quiet > self.limit_s:',
             'quiet = v.now - v.last_tick_rx\n        if False:', 'wall-clock silence watchdog',
             (_s('test_telemetry_silence'), _t('test_the_silence_watchdog_alone'))),
    Mutation('position_age', SAFETY, 'if v.state is None or age > self.limit_s:', 'if v.state is None:',
             'position sample age', (_s('test_position_stale'), _t('test_position_dropout_triggers_hold'))),
    Mutation('stale_default', CORE, 'self.stale_limit = self.cfg.stale_limit_s or max(0.1, 5.0 / self.rate_hz)',
             'self.stale_limit = self.cfg.stale_limit_s or max(0.9, 5.0 / self.rate_hz)', 'default stale limit 0.1 s',
             (_t('test_the_stale_watchdog_at_its_default_limit'),)),
    Mutation('tilt', SAFETY, 'if 1.0 - 2.0 * (qx * qx + qy * qy) / n2 < self._cos:  # R[2, 2]', 'if False:',
             'tilt limit', (_s('test_tilt'), _t('test_tilt_and_body_rate_limits_at_their_thresholds'))),
    Mutation('body_rate', SAFETY, '        if w > self.max_rad_s:', '        if False:', 'body-rate limit',
             (_s('test_body_rate'),)),
    Mutation('tracking', SAFETY, 'if v.mission and v.error_m is not None and v.error_m > self.limit_m:', 'if False:',
             'tracking-error limit', (_s('test_tracking_error'), _t('test_tracking_error_limit_and_warning'))),
    Mutation('nonfinite_state', SAFETY, 'if v.state is not None and not v.state.is_finite():', 'if False:',
             'non-finite state', (_s('test_non_finite_state'), 'tests/reliability/test_setpoint_properties.py')),
    Mutation('nonfinite_output', CORE, '        if not sp.is_finite():', '        if False:',
             'non-finite controller output', ('tests/reliability/test_setpoint_properties.py',)),
    Mutation('geofence', SAFETY, '            if rel < lo[i] or rel > (hi[i] if i < 2 else floor):',
             '            if False:', 'geofence', (_s('test_geofence_around_home'), _t('test_geofence_breach_triggers_hold'))),
    Mutation('heartbeat_loss', SAFETY, 'quiet = v.now - v.heartbeat_rx\n        if quiet > self.limit_s:',
             'quiet = v.now - v.heartbeat_rx\n        if False:', 'heartbeat loss',
             (_s('test_heartbeat_loss'), _t('test_heartbeat_loss_at_its_default_limit'))),
    Mutation('disarm_in_air', FLY,
             '                self._release(ExitCode.FAILSAFE, "vehicle disarmed in the air (kill switch or PX4 failsafe)")',
             '                pass', 'disarm in the air', (_t('test_disarmed_in_the_air_stops_commanding'),)),
    Mutation('safe_action_land', FLY,
             '            return LAND\n        return LAND if self.cfg.safe_action == "land" else HOLD',
             '            return LAND\n        return HOLD', '--safe-action land',
             (_t('test_telemetry_loss_triggers_the_safe_action'),)),
    Mutation('land_during_landing', FLY, '        if self.phase in _LANDING:\n            return LAND',
             '        if False:\n            return LAND', 'Land as the safe action while landing',
             (_t('test_a_failsafe_while_landing_asks_for_land'),)),
    Mutation('rate_rebuild', CORE,
             'if math.isfinite(delivered) and abs(delivered - rate) > self.cfg.rate_tolerance * rate:', 'if False:',
             'controller rebuilt for the delivered rate', (_t('test_rate_rebuild_and_refusal_at_the_10_percent_tolerance'),)),
    Mutation('rate_refusal', CORE, '            if why:\n                self._rate_refused(f"PX4 delivers',
             '            if False:\n                self._rate_refused(f"PX4 delivers', 'design check refusing a rate',
             (_t('test_rate_rebuild_and_refusal_at_the_10_percent_tolerance'),)),
    Mutation('landing_timeout', FLY, '        if t > self._land_deadline:', '        if False:', 'landing timeout',
             (_t('test_landing_timeout_at_its_default_limit'),)),
    Mutation('takeoff_check', FLY, 'if climbed_m < self.min_fraction * want or', 'if False and',
             'take-off that does not happen', (_s('test_takeoff_check_at_its_thresholds'),
                                               _t('test_a_take_off_that_does_not_happen_ends_disarmed_on_the_ground'))),
    Mutation('takeoff_share', 'offboard/session/config.py', '    takeoff_min_fraction: float = 0.3 ',
             '    takeoff_min_fraction: float = 0.03 ', "the take-off check's 30 % share",
             (_t('test_a_take_off_that_climbs_a_little_and_hangs_ends_disarmed'),)),
    Mutation('armed_at_connect', FLY, '        if link.status.armed:  # before anything is sent: no stream request, no setpoint',
             '        if False:', 'refuse an armed vehicle', ('tests/reliability/test_process_faults.py',)),
    Mutation('reboot', FLY, '        if link.stats.reboots != self._reboots:', '        if False:', 'autopilot reboot',
             ('tests/reliability/test_process_faults.py',)),
    Mutation('log_failure', CORE, '                    self._on_log_failure()', '                    pass',
             'log write failure in flight', ('tests/reliability/test_process_faults.py',)),
    Mutation('left_offboard', FLY,
             'if self._offboard_seen and st.mode != OFFBOARD and st.heartbeat_seq > self._hb_seq_mark:', 'if False:',
             'PX4 leaving OFFBOARD', (_t('test_px4_leaving_offboard_stops_commanding_and_never_fights'),)),
    # offboard serve
    Mutation('holdoff_streams', SERVE, '            self._shadow_tick(tick, send=False)  # kept warm, nothing sent',
             '            self._shadow_tick(tick, send=True)', 'nothing streamed in the hold-off and the lockout',
             (_v('test_three_engagements_handbacks_and_never_arms'),)),
    Mutation('holdoff_time', MACHINE, '            if v.t < self._holdoff_until:', '            if False:',
             'the 2 s hold-off', (_e('test_holdoff_lasts_its_time_then_shadow_again'),)),
    Mutation('lockout_on_failsafe', MACHINE,
             '            if v.offboard_intended:\n                return self.lockout(f"PX4 left OFFBOARD in a failsafe',
             '            if False:\n                return self.lockout(f"PX4 left OFFBOARD in a failsafe',
             'a failsafe exit locks out', (_e('test_leaving_offboard_hands_back_or_locks_out'),)),
    Mutation('standby_intention', MACHINE,
             '        if v.offboard_intended:\n            return self.lockout(f"a failsafe with OFFBOARD intended',
             '        if False:\n            return self.lockout(f"a failsafe with OFFBOARD intended',
             'never stream into an intention of OFFBOARD', (_e('test_standby_never_streams_into_an_offboard_intention'),)),
    Mutation('own_request', MACHINE,
             '        if req is not None and self._request_seen and chosen == req:\n            return None', '',
             "serve's own safe-mode request is not the pilot's choice",
             (_e('test_our_own_safe_mode_request_is_not_the_pilots_choice'),)),
    Mutation('stale_intention', SERVE, '        elif st.current_mode == st.mode:', '        else:',
             "CURRENT_MODE's intention only when it agrees with a newer heartbeat",
             (_e('test_view_takes_the_newer_of_heartbeat_and_current_mode'),)),
    Mutation('never_arm', 'offboard/link.py', 'if self.forbid_arming and int(command) in _ARMING_COMMANDS:', 'if False:',
             "serve's link refuses to arm", ('tests/offboard/test_link.py::test_a_link_that_must_never_arm_refuses_to',)),
    Mutation('guardian', SERVE, '            self.guardian.engaged_step()', '            pass',
             'the guardian brakes a killed serve', (_v('test_serve_killed_while_engaged'),)),
    Mutation('shadow_thrust', 'offboard/control/backstepping.py',
             '        self.T = min(max(float(applied_thrust_n), self.T_min), self.T_max)\n        return self.update(state, ref)',
             '        return self.update(state, ref)', "the shadow's warm-up on PX4's applied thrust",
             ('tests/control/test_backstepping.py::test_shadow_warm_up_makes_the_switch_bumpless',)),
    Mutation('udp_port_busy', 'offboard/link.py', '    _check_udp_port_free(url)\n', '',
             'second daemon on the same port', ('tests/reliability/test_process_faults.py',)),
    Mutation('pin_autopilot', 'offboard/link.py', '                self._pin_autopilot(conn, sender)', '                pass',
             'autopilot address pinned', ('tests/offboard/test_link.py',)),
    Mutation(
        'offboard_only', 'plant_emulator/flight_mode_manager.py',
        '        if nav != NavState.OFFBOARD:\n            return',
        '        if False:\n            return',
        'setpoints act only in OFFBOARD',
        ('tests/plant_emulator/test_flight_mode_manager.py::test_a_rate_setpoint_outside_offboard_is_ignored_at_once',),
        tuple(EMU_TESTS),
    ),
    Mutation(
        'offboard_loss', 'plant_emulator/commander.py',
        'return t < self.last_proof_of_life + max(0.0, self.params.values["COM_OF_LOSS_T"]) - EPS_T',
        'return t < self.last_proof_of_life + 10.0 * max(0.0, self.params.values["COM_OF_LOSS_T"]) - EPS_T',
        'offboard-loss failsafe after COM_OF_LOSS_T',
        ('tests/plant_emulator/test_commander.py::test_offboard_loss_holds_position',), tuple(EMU_TESTS),
    ),
    Mutation(
        'arm_not_ready', 'plant_emulator/commander.py',
        '        self.estimator_ready = estimator_ready\n',
        '        self.estimator_ready = lambda t: True\n',
        "arming refused while EKF2 starts (canArm repeats the mode requirements' estimator check: mutating one alone "
        "is an equivalent mutant, so the estimator's readiness is mutated at its source, which both read)",
        ('tests/plant_emulator/test_commander.py::test_arming_rejected_until_ready_then_accepted',), tuple(EMU_TESTS),
    ),
    Mutation(
        'arm_mode', 'plant_emulator/commander.py',
        '        if not self.can_arm(nav, t):\n            self._log("Arming denied: Resolve system health failures first"',
        '        if False:\n            self._log("Arming denied: Resolve system health failures first"',
        'arming refused when the mode cannot run (no offboard stream)',
        ('tests/plant_emulator/test_commander.py::test_offboard_disarmed_is_accepted_but_arming_needs_the_stream',),
        tuple(EMU_TESTS),
    ),
    Mutation(
        'thrust_model', 'offboard/mission.py',
        '        f = self.thr_mdl_fac if self.kind == "px4_quadratic" else 0.0\n'
        '        if f <= 0.0:\n            return r',
        '        f = 0.0\n        if f <= 0.0:\n            return r',
        "THR_MDL_FAC in the daemon's thrust mapping",
        ('tests/offboard/test_mission.py::test_thrust_models_roundtrip',), tuple(THRUST_TESTS),
    ),
    Mutation(
        'emulator_thrust_model', 'plant_emulator/actuators.py',
        '    return rel_from_motor_command(u, act.thr_mdl_fac)',
        '    return rel_from_motor_command(u, 0.0)',
        "THR_MDL_FAC in the emulator's inverse mapping",
        ('tests/plant_emulator/test_actuators.py',), tuple(THRUST_TESTS),
    ),
)


def _copy_tree(dest: Path) -> None:
    """The committed tree (HEAD) into dest."""
    data = subprocess.run(["git", "archive", "--format=tar", "HEAD"], cwd=ROOT, check=True, capture_output=True).stdout
    tar = dest.with_suffix(".tar")
    tar.write_bytes(data)
    with tarfile.open(tar) as tf:
        tf.extractall(dest, filter="data")
    tar.unlink()


def _apply(tree: Path, m: Mutation) -> str:
    p = tree / m.path
    text = p.read_text()
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(f"mutation {m.name}: the line occurs {n} times in {m.path} (must be once): stale list?")
    p.write_text(text.replace(m.old, m.new))
    return text


def _pytest(tree: Path, args: list[str], timeout_s: float) -> tuple[int, str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *args], cwd=tree,
                           env=env, capture_output=True, text=True, timeout=timeout_s)
        code, out = r.returncode, r.stdout + r.stderr
    except subprocess.TimeoutExpired:
        code, out = -1, "timeout"
    return code, out, time.perf_counter() - t0


def _first_failure(out: str) -> str:
    for line in out.splitlines():
        if line.startswith("FAILED ") or line.startswith("ERROR "):
            return line.split(" - ")[0]
    return out.strip().splitlines()[-1] if out.strip() else ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="comma-separated mutation names")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--out", default="build/mutation_run.json")
    ap.add_argument("--timeout-s", type=float, default=1200.0, help="per mutation")
    args = ap.parse_args(argv)
    muts = list(MUTATIONS)
    if args.list:
        for m in muts:
            print(f"{m.name:22s} {m.path:40s} {m.rule}")
        return 0
    if args.only:
        want = set(args.only.split(","))
        unknown = want - {m.name for m in muts}
        if unknown:
            raise SystemExit(f"unknown mutation(s): {sorted(unknown)}")
        muts = [m for m in muts if m.name in want]
    results = []
    with tempfile.TemporaryDirectory(prefix="l1-mutation-") as tmp:
        tree = Path(tmp) / "tree"
        _copy_tree(tree)
        where = subprocess.run([sys.executable, "-c", "import offboard, plant_emulator; print(offboard.__file__)"],
                               cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True,
                               text=True, check=True).stdout.strip()
        if not where.startswith(str(tree)):
            raise SystemExit(f"the copy's packages are not the ones imported ({where}): cannot mutate safely")
        for m in muts:
            original = _apply(tree, m)
            try:
                tests = list(dict.fromkeys([*m.killers, *m.suites]))
                code, out, dt = _pytest(tree, tests, args.timeout_s)
            finally:
                (tree / m.path).write_text(original)
            outcome = "killed" if code not in (0, 5) else "SURVIVED"
            if code == -1:
                outcome = "timeout"
            elif "SyntaxError" in out or "IndentationError" in out or code in (3, 4):
                outcome = "INVALID"  # the mutant does not even import: a bad mutation, not a kill
            by = _first_failure(out) if outcome == "killed" else ""
            results.append({"name": m.name, "file": m.path, "rule": m.rule, "outcome": outcome, "by": by,
                            "seconds": round(dt, 1)})
            print(f"{outcome:9s} {m.name:22s} {dt:6.0f} s  {by}", flush=True)
    survivors = [r for r in results if r["outcome"] != "killed"]
    out_path = ROOT / args.out
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps({"commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, text=True,
                                                              capture_output=True).stdout.strip(),
                                    "results": results}, indent=2) + "\n")
    print(f"\n{len(results) - len(survivors)} of {len(results)} mutations killed; survivors: "
          f"{', '.join(r['name'] for r in survivors) or 'none'}  ({out_path})")
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
