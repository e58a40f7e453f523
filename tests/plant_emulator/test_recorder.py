"""The tests' recorder (plant_emulator.recorder): onboard HEARTBEATs with their nav state, onboard
SET_ATTITUDE_TARGETs, every link's commands, simulated-time stamps, bounded memory."""

from __future__ import annotations

import pytest

from plant_emulator.commander import NavState
from plant_emulator.recorder import Recorder

from .conftest import ACC, ARM, IGNORE_ALL, RATES_ONLY, SET_MODE, Harness, M


def test_records_heartbeats_setpoints_and_commands_with_sim_time() -> None:
    rec = Recorder()
    h = Harness(recorder=rec, gcs_link=True)
    h.run(1.1, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.0), 0.1)
    h.sat(IGNORE_ALL)  # not a setpoint: recorded, not accepted
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.command(ARM, 1, link="gcs") == ACC
    h.run(1.0, lambda hh: hh.sat(RATES_ONLY, (0.1, 0, 0), 0.2), 0.1)
    hbs = rec.heartbeats()
    assert [r.t for r in hbs] == pytest.approx([0.0, 1.0, 2.0], abs=1e-6)  # the onboard link's, at 1 Hz
    assert hbs[-1].nav_state == NavState.OFFBOARD and hbs[-1].mode == "OFFBOARD" and hbs[-1].armed
    assert hbs[0].mode == "HOLD" and not hbs[0].armed and hbs[0].system_status == M.MAV_STATE_UNINIT
    assert [r.mode for r in rec.mode_changes()] == ["HOLD", "OFFBOARD"]
    sps = rec.setpoints()
    assert len(sps) == 22 and sum(not r.accepted for r in sps) == 1
    assert sps[-1].type_mask == RATES_ONLY and sps[-1].thrust == pytest.approx(0.2)
    assert sps[-1].rates == pytest.approx((0.1, 0.0, 0.0)) and sps[-1].src == (255, 190)
    assert len(rec.setpoints(1.5, 2.0)) == 5 and len(rec.setpoints(accepted=False)) == 1
    cmds = rec.commands()
    assert [(c.link, c.command) for c in cmds] == [("onboard", SET_MODE), ("gcs", ARM)]
    assert cmds[1].params == (1.0, 0, 0, 0, 0, 0, 0) and cmds[1].target == (1, 1) and cmds[1].t == pytest.approx(1.1)
    assert rec.commands(command=ARM, link="onboard") == [] and len(rec.commands(command=ARM, param1=1.0)) == 1


def test_memory_is_bounded() -> None:
    rec = Recorder(maxlen=10)
    h = Harness(recorder=rec)
    h.run(0.5, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.0), 0.01)
    assert len(rec.setpoints()) == 10 and rec.setpoints()[-1].t == pytest.approx(0.49, abs=0.011)
    rec.clear()
    assert rec.setpoints() == [] and rec.heartbeats() == []
