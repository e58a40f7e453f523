"""Link faults on the emulator's impairment: 20 % loss, 5 ms jitter (which reorders), 5 % duplication in
both directions. The mission still completes, within 2x the tracking error of the same flight (same seed)
on a clean link.

The flights run on the wall clock (``--realtime``), as PX4 does: in lockstep the emulator waits up to 0.5 s
for the answer to each attitude sample it delivered, and the daemon does not answer a duplicated or
out-of-order sample (it is not a new tick), so lockstep would turn duplicates into silences PX4 never
makes. ``--stale-ms 400`` keeps a loaded test machine's scheduling from tripping the watchdog, whose own
threshold is tested in tests/offboard/test_flight.py."""

from __future__ import annotations

import pytest

from tests.offboard.test_flight import run_fly, short_mission

# 20 % of the datagrams lost: three 1 Hz heartbeats in a row go missing in about one flight in eight, which
# is the heartbeat check's business (tested at its threshold in test_flight.py), not this test's
FLAGS = ("--seed", "4", "--stale-ms", "400", "--realtime", "--emulator-arg=--estimator-startup-s=1",
         "--heartbeat-lost-s", "8")


@pytest.mark.slow
def test_lossy_jittery_link_still_flies_within_twice_the_clean_error(tmp_path):
    clean_dir, bad_dir = tmp_path / "clean", tmp_path / "bad"
    clean_dir.mkdir()
    bad_dir.mkdir()
    code, clean = run_fly(clean_dir, str(short_mission(clean_dir, duration=6.0)), *FLAGS)
    assert code == 0, clean["reason"]
    imp = bad_dir / "imp.yaml"
    imp.write_text("seed: 4\n"
                   "uplink: {loss: 0.2, jitter_s: 0.005, duplicate: 0.05}\n"
                   "downlink: {loss: 0.2, jitter_s: 0.005, duplicate: 0.05}\n")
    code, bad = run_fly(bad_dir, str(short_mission(bad_dir, duration=6.0)), *FLAGS,
                        f"--emulator-arg=--impairment={imp}")
    assert code == 0, bad["reason"]
    assert bad["completed"] is True and bad["failsafe"] is None
    link = bad["link"]
    assert link["dropped_duplicate"] > 0  # the duplicates arrived and were dropped
    assert bad["missed_periods"] > 0  # the losses were seen
    print(f"\nclean RMS {clean['rms_position_error_m'] * 100:.1f} cm, impaired RMS "
          f"{bad['rms_position_error_m'] * 100:.1f} cm, missed periods {bad['missed_periods']}, "
          f"duplicates dropped {link['dropped_duplicate']}, superseded {link['superseded']}")
    assert bad["rms_position_error_m"] <= 2.0 * clean["rms_position_error_m"]
