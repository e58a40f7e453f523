"""Fuzzing both MAVLink receive paths: the daemon's (offboard.link.MavLink.handle_datagram) and the
emulator's (EmulatorServer's decode + PX4 handling), with seeded inputs.

Inputs, per parser (``FUZZ_N``, default 100,000; ``L1_FUZZ_N`` sets it, e.g. 1,000,000 for the long run):
random bytes of random length; valid frames of the messages each side acts on, with absurd field values
(NaN, +-inf, 1e38, zero and non-unit quaternions, timestamps going backwards and wrapping); those frames
bit-flipped, truncated, with a wrong CRC, or glued together. After every input neither side has raised,
and nothing invalid got in: the daemon's samples and status stay finite, the emulator's setpoint and
vehicle state stay finite and its link keeps working. The figures are printed (``-s``) for docs/results.md.
"""

from __future__ import annotations

import math
import os
import random

import numpy as np
import pytest

from offboard.link import LinkConfig, MavLink, mavlink
from plant_emulator.server import EmulatorServer

FUZZ_N = int(os.environ.get("L1_FUZZ_N", "100000"))
NAN, INF = float("nan"), float("inf")
ABSURD = [NAN, INF, -INF, 1e38, -1e38, 0.0, -0.0, 1e-45, 3.0e9]


def _absurd(rng: random.Random, ok: float) -> float:
    return rng.choice(ABSURD) if rng.random() < 0.5 else ok


def _u32(rng: random.Random) -> int:
    return rng.choice([0, 1, 0xFFFFFFFF, 0x7FFFFFFF, rng.getrandbits(32)])


def _telemetry(rng: random.Random, mav) -> bytes:
    """A valid frame of what the daemon reads, with absurd values mixed in."""
    k = rng.randrange(7)
    a = lambda ok=0.0: _absurd(rng, ok)  # noqa: E731
    if k == 0:
        q = rng.choice([[a(1.0), a(), a(), a()], [0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]])
        m = mav.attitude_quaternion_encode(_u32(rng), *q, a(), a(), a(), [a()] * 4)
    elif k == 1:
        m = mav.local_position_ned_encode(_u32(rng), a(), a(), a(-1.0), a(), a(), a())
    elif k == 2:
        m = mav.highres_imu_encode(rng.getrandbits(64), a(), a(), a(-9.81), a(), a(), a(), a(), a(), a(), a(),
                                   a(), a(), a(), rng.getrandbits(16), rng.getrandbits(8))
    elif k == 3:
        m = mav.heartbeat_encode(rng.choice([2, 6, 26, 255]), rng.choice([0, 8, 12, 3]), rng.getrandbits(8),
                                 _u32(rng), rng.getrandbits(8))
    elif k == 4:
        m = mav.extended_sys_state_encode(rng.getrandbits(8), rng.getrandbits(8))
    elif k == 5:
        m = mav.command_ack_encode(rng.getrandbits(16), rng.getrandbits(8), rng.getrandbits(8),
                                   rng.getrandbits(31), rng.getrandbits(8), rng.getrandbits(8))
    else:
        m = mav.hil_state_quaternion_encode(rng.getrandbits(64), [a(1.0), a(), a(), a()], a(), a(), a(),
                                            rng.getrandbits(31) - 2**30, rng.getrandbits(31) - 2**30,
                                            rng.getrandbits(31) - 2**30, rng.getrandbits(15), 0, 0, 0, 0, 0,
                                            0, 0)
    return bytes(m.pack(mav))


def _commands(rng: random.Random, mav) -> bytes:
    """A valid frame of what the emulator acts on, with absurd values mixed in."""
    k = rng.randrange(5)
    a = lambda ok=0.0: _absurd(rng, ok)  # noqa: E731
    if k == 0:
        q = rng.choice([[a(1.0), a(), a(), a()], [0.0, 0.0, 0.0, 0.0], [5.0, 1.0, 0.0, 0.0]])
        m = mav.set_attitude_target_encode(_u32(rng), 1, 1, rng.getrandbits(8), q, a(), a(), a(), a(0.5))
    elif k == 1:
        cmd = rng.choice([400, 176, 511, 512, 21, 22, 246, rng.getrandbits(16)])
        m = mav.command_long_encode(1, rng.choice([0, 1]), cmd, rng.getrandbits(8), *[a(1.0) for _ in range(7)])
    elif k == 2:  # absurd control parameters; physical ones only with values PX4's metadata refuses
        name = rng.choice([b"MC_ROLLRATE_P", b"MC_PITCHRATE_I", b"COM_OF_LOSS_T", b"MAV_FWDEXTSP", b"X" * 16,
                           b"SIH_MASS", b"SIH_IXX"])
        value = rng.choice([0.0, -1.0, NAN, INF, -INF]) if name.startswith(b"SIH") else a(0.15)
        m = mav.param_set_encode(1, 1, name, value, rng.randrange(1, 11))
    elif k == 3:
        m = mav.set_position_target_local_ned_encode(_u32(rng), 1, 1, 1, rng.getrandbits(16), *[a() for _ in range(11)])
    else:
        m = mav.timesync_encode(rng.getrandbits(63) * rng.choice([1, -1]), rng.getrandbits(63))
    return bytes(m.pack(mav))


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    k = rng.randrange(6)
    b = bytearray(frame)
    if k == 0 and b:  # bit flips
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif k == 1:  # truncated
        b = b[: rng.randrange(len(b))]
    elif k == 2 and len(b) > 2:  # wrong CRC
        b[-1] ^= 0xA5
    elif k == 3:  # glued to garbage
        b = b + bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 40)))
    elif k == 4 and len(b) > 1:  # a lying length byte
        b[1] = rng.getrandbits(8)
    return bytes(b)


def _inputs(rng: random.Random, n: int, valid, src: tuple[int, int]) -> object:
    tx = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    for _ in range(n):
        r = rng.random()
        if r < 0.25:
            yield bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
        elif r < 0.6:
            yield valid(rng, tx)
        elif r < 0.9:
            yield _mutate(rng, valid(rng, tx))
        else:
            yield valid(rng, tx) + valid(rng, tx)


def _finite(*xs) -> bool:
    return all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in xs if x is not None)


@pytest.mark.slow
def test_fuzz_the_daemon_receive_path() -> None:
    link = MavLink(LinkConfig(url="udpin:127.0.0.1:0", target_system=1)).open()
    try:
        rng = random.Random(20261215)
        crashes = invalid = 0
        for data in _inputs(rng, FUZZ_N, _telemetry, (1, 1)):
            try:
                link.handle_datagram(data, ("127.0.0.1", 14580))
            except Exception:  # noqa: BLE001 - counted: the assertion below names the figure
                crashes += 1
            att, pos, imu = link._new_tick[-1] if link._new_tick else None, link._pos, link._imu
            bad = (att is not None and not _finite(att.q, att.rates, att.t)) or \
                (pos is not None and not _finite(pos.position, pos.velocity, pos.t)) or \
                (imu is not None and not _finite(imu.specific_force, imu.t))
            invalid += bool(bad)
            if link._new_tick and len(link._new_tick) > 64:
                link._new_tick = link._new_tick[-1:]
        s = link.stats
        print(f"\ndaemon parser: {FUZZ_N} inputs, {crashes} crashes, {invalid} invalid samples let in, "
              f"{s.messages} messages, {s.bad_frames} bad frames, {s.dropped_nonfinite} non-finite dropped")
        assert crashes == 0 and invalid == 0
        assert s.messages > FUZZ_N // 10 and s.dropped_nonfinite > 0 and s.bad_frames > 0
        # still a working link: a good attitude sample after all that is taken
        tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        link._new_tick = []
        link.handle_datagram(bytes(tx.attitude_quaternion_encode(123456, 1, 0, 0, 0, 0, 0, 0, [0] * 4).pack(tx)))
        assert link._new_tick and link._new_tick[-1].q[0] == 1.0
    finally:
        link.close()


@pytest.mark.slow
def test_fuzz_the_emulator_receive_path() -> None:
    srv = EmulatorServer(bind=("127.0.0.1", 0), peer=None, lockstep=True, estimator_startup_s=0.0)
    try:
        px4 = srv.px4
        accepted: list = []
        forward = px4.receiver.on_setpoint

        def record(sp, t):  # every setpoint the emulator acts on
            accepted.append(sp)
            forward(sp, t)

        px4.receiver.on_setpoint = record
        rng = random.Random(15122026)
        crashes = bad_state = 0
        t = 0.0
        for i, data in enumerate(_inputs(rng, FUZZ_N, _commands, (255, 190))):
            try:
                for m in srv._decode(data):
                    px4.handle(m, t)
                px4.take_outbox()
            except Exception:  # noqa: BLE001 - counted
                crashes += 1
            if i % 500 == 0:  # let the vehicle fly on whatever got through
                t += 0.004
                srv.vehicle.advance(0.004)
                px4.on_time(srv.vehicle.t)
                px4.take_outbox()
                st = srv.vehicle.state
                bad_state += not _finite(st.position, st.velocity, st.quaternion, st.body_rates)
        bad_sp = sum(1 for sp in accepted if not (_finite(sp.thrust, sp.q) and 0.0 <= sp.thrust <= 1.0
                                                  and all(r is None or math.isfinite(r) for r in sp.rates)))
        print(f"\nemulator parser: {FUZZ_N} inputs, {crashes} crashes, {bad_state} non-finite vehicle states, "
              f"{len(accepted)} setpoints acted on ({bad_sp} non-finite or out of range), "
              f"{srv._rx_bad} bad datagrams/frames")
        assert crashes == 0 and bad_state == 0 and bad_sp == 0
        assert srv._rx_bad > 0 and accepted
        assert math.isfinite(srv.vehicle.t)
        params = srv.vehicle.px4_params()
        assert params["SIH_MASS"][1] == 1.0 and params["SIH_IXX"][1] == 0.025  # refused, every time
    finally:
        srv.stop()
