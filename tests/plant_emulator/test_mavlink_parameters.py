"""Parameters: the store's bytewise INT32 encoding and the param protocol (plant_emulator.mavlink_parameters)."""

from __future__ import annotations

import struct

import pytest

from plant_emulator.px4 import (
    ParamStore,
)

from .conftest import (
    NAN,
    M,
)

# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------


def test_param_store_bytewise_int() -> None:
    ps = ParamStore()
    wire = ps.wire_value("COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 5
    ps.set_from_wire("COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0])
    assert ps["COM_OBL_RC_ACT"] == 4
    ps.set_from_wire("COM_OF_LOSS_T", 0.5)
    assert ps["COM_OF_LOSS_T"] == 0.5
    with pytest.raises(KeyError):
        ps.set("NOPE", 1)


def test_param_protocol(harness) -> None:
    h = harness()
    hover = h.px4.params["MPC_THR_HOVER"]
    assert hover == pytest.approx(0.4905, abs=1e-3)  # 9.81 N of 20 N, linear curve
    replies = h.send(h.tx.param_request_list_encode(1, 1))
    values = [r for r in replies if r.get_type() == "PARAM_VALUE"]
    assert len(values) == len(h.px4.params) == values[0].param_count
    assert sorted(v.param_index for v in values) == list(range(len(values)))
    by_name = {v.param_id: v for v in values}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT", "MPC_THR_HOVER",
            "THR_MDL_FAC", "MAV_FWDEXTSP", "MAV_TYPE", "SYS_AUTOSTART"} <= set(by_name)
    assert by_name["COM_OBL_RC_ACT"].param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", by_name["MAV_TYPE"].param_value))[0] == 2
    assert by_name["COM_OF_LOSS_T"].param_type == M.MAV_PARAM_TYPE_REAL32
    # read by name and by index
    r = h.send(h.tx.param_request_read_encode(1, 1, b"COM_DISARM_LAND", -1))
    assert r[0].param_value == pytest.approx(2.0)
    idx = r[0].param_index
    r = h.send(h.tx.param_request_read_encode(1, 1, b"", idx))
    assert r[0].param_id == "COM_DISARM_LAND"
    # set: echoed, used
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].get_type() == "PARAM_VALUE" and r[0].param_value == 0.5
    assert h.px4.params["COM_OF_LOSS_T"] == 0.5
    four = struct.unpack("<f", struct.pack("<i", 4))[0]
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OBL_RC_ACT", four, M.MAV_PARAM_TYPE_INT32))
    assert h.px4.params["COM_OBL_RC_ACT"] == 4
    # NaN float: refused, old value echoed
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OF_LOSS_T", NAN, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].param_value == 0.5
    # unknown name: no PARAM_VALUE, a STATUSTEXT
    r = h.send(h.tx.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert [x.get_type() for x in r] == ["STATUSTEXT"]
    # wrong system: ignored
    assert h.send(h.tx.param_request_list_encode(9, 1)) == []
    r = h.send(h.tx.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
    assert r[0].param_id == "_HASH_CHECK" and r[0].param_type == M.MAV_PARAM_TYPE_UINT32
