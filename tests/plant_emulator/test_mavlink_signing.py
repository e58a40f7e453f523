"""MAVLink 2 signing on the emulator's link: signed frames out, only correctly signed frames acted on."""

from __future__ import annotations

import hashlib
import time

import pytest

from plant_emulator.mavlink_signing import EPOCH_2015, SigningKey
from plant_emulator.px4 import mavlink

from .conftest import RATES_ONLY, MavClient

M = mavlink
ACC = M.MAV_RESULT_ACCEPTED
ARM, SET_MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE
KEY = SigningKey.from_text("correct horse battery staple")


def _sign(cli: MavClient, key: bytes, link_id: int = 7) -> None:
    s = cli.tx.signing
    s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id
    s.timestamp = int((time.time() - EPOCH_2015) * 100_000)


def _acks(cli: MavClient, cmd: int, mark: int) -> list:
    return [m for _, m in cli.log[mark:] if m.get_type() == "COMMAND_ACK" and m.command == cmd]


def _ignored(cli: MavClient, cmd: int, *params: float) -> bool:
    """Send a COMMAND_LONG; True if no COMMAND_ACK came within 1 s (wall)."""
    mark = len(cli.log)
    p = list(params) + [0.0] * (7 - len(params))
    cli.send(cli.tx.command_long_encode(1, 1, cmd, 0, *p))
    return not cli.pump_until(lambda c: bool(_acks(c, cmd, mark)), 1.0)


def test_key_from_hex_passphrase_and_file(tmp_path) -> None:
    raw = bytes(range(32))
    assert SigningKey.from_text(raw.hex()).key == raw
    assert SigningKey.from_text("pass phrase").key == hashlib.sha256(b"pass phrase").digest()
    (tmp_path / "raw.key").write_bytes(raw)
    (tmp_path / "hex.key").write_text(raw.hex() + "\n")
    assert SigningKey.from_file(tmp_path / "raw.key").key == raw
    assert SigningKey.from_file(tmp_path / "hex.key").key == raw
    (tmp_path / "bin.key").write_bytes(b"\xff\xfe" * 20)
    with pytest.raises(ValueError, match="neither 32 raw bytes nor text"):
        SigningKey.from_file(tmp_path / "bin.key")
    with pytest.raises(ValueError, match="empty"):
        SigningKey.from_text("  ")


def test_signed_link_end_to_end(emulator) -> None:
    srv, cli = emulator(signing=KEY)
    # everything the emulator sends is signed with the key
    hb = cli.last["HEARTBEAT"]
    assert hb.get_msgbuf()[2] & 0x01  # MAVLINK_IFLAG_SIGNED (the client's parser has no key to check it)
    check = M.MAVLink(None)
    check.signing.secret_key = KEY.key
    check.signing.allow_unsigned_callback = lambda _m, _i: False
    assert check.decode(bytearray(hb.get_msgbuf())).get_type() == "HEARTBEAT"  # raises on a bad signature
    assert cli.pump_until(lambda c: c.sim_t > 1.05)
    # unsigned: ignored (no ACK), counted
    assert _ignored(cli, SET_MODE, 1, 6)
    assert srv.stats().signing["unsigned_refused"] >= 1
    # a wrong key: ignored
    _sign(cli, bytes(32))
    assert _ignored(cli, SET_MODE, 1, 6)
    bad0 = srv.stats().signing["bad_signature"]
    assert bad0 >= 1
    # the right key: acted on
    _sign(cli, KEY.key)
    cli.setpoint = lambda c: (RATES_ONLY, (0.0, 0.0, 0.0), 0.0)
    cli.pump_for_sim(1.2)  # a signed setpoint stream: OFFBOARD is allowed
    assert cli.command(SET_MODE, 1, 6) == ACC
    assert srv.status().mode == "OFFBOARD"
    # a captured signed ARM, replayed: refused by its timestamp
    frame = cli.tx.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(cli.tx)
    cli.setpoint = lambda c: None
    mark = len(cli.log)
    cli.send_raw(frame)
    cli.pump_until(lambda c: bool(_acks(c, ARM, mark)), 3.0)
    assert _acks(cli, ARM, mark)[-1].result == ACC
    assert cli.command(ARM, 0) == ACC  # disarm again (signed)
    mark = len(cli.log)
    cli.send_raw(frame)  # the same bytes again
    cli.pump_for_sim(0.5)
    assert not _acks(cli, ARM, mark) and not srv.status().armed
    assert srv.stats().signing["bad_signature"] > bad0
