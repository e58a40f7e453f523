"""Fixtures of the daemon's tests (tests/reliability uses them too, through its own conftest)."""

from __future__ import annotations

import pytest

from offboard.fly import free_udp_port
from plant_emulator.server import EmulatorServer


@pytest.fixture
def emulator():
    """``make(scenario="px4_sih_quadx", **EmulatorServer kwargs) -> (server, port)``: an in-thread emulator
    (lockstep unless ``lockstep=False``) on a free port, sending to ``port``, where the daemon listens;
    whose state the test can read and poke. Stopped at the end of the test."""
    servers = []

    def make(scenario: str = "px4_sih_quadx", **kw) -> tuple[EmulatorServer, int]:
        port = free_udp_port()
        kw.setdefault("lockstep", True)
        srv = EmulatorServer(scenario=scenario, bind=("127.0.0.1", 0), peer=("127.0.0.1", port), **kw)
        srv.start()
        servers.append(srv)
        return srv, port

    yield make
    for s in servers:
        s.stop()
