"""The guardian process alone (offboard/session/guardian.py): on a real UDP socket, what it sends when serve
asks, stalls or dies, and that a replaced frame list is the one it sends."""

from __future__ import annotations

import os
import socket
import time

import pytest

from offboard.session.guardian import GuardianLink


def _receiver() -> socket.socket:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    return rx


def _received(rx: socket.socket, quiet_s: float = 0.3) -> list[bytes]:
    out = []
    rx.settimeout(5.0)
    try:
        while True:
            out.append(rx.recv(512))
            rx.settimeout(quiet_s)
    except TimeoutError:
        return out


def _guardian(stall_s: float = 0.2) -> tuple[GuardianLink, socket.socket, socket.socket]:
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    rx = _receiver()
    g = GuardianLink(tx.fileno(), stall_s=stall_s, hold_s=0.2, rate_hz=50.0)
    g.destination(f"127.0.0.1:{rx.getsockname()[1]}")
    return g, tx, rx


def test_asked_it_sends_the_newest_frames_for_hold_s():
    g, tx, rx = _guardian()
    try:
        g.frames([b"old-1", b"old-2"])
        g.frames([b"new-1", b"new-2"], replace=True)
        g.engaged_step()
        g.stop_vehicle()
        got = _received(rx)
        assert 8 <= len(got) <= 12  # 0.2 s at 50 Hz
        assert set(got) == {b"new-1", b"new-2"}
        assert g.acted()
    finally:
        g.quit()
        tx.close()
        rx.close()


def test_a_stall_while_engaged_holds_and_idle_does_not():
    g, tx, rx = _guardian(stall_s=0.2)
    try:
        g.frames([b"hold"])
        g.engaged_step()
        g.idle()
        time.sleep(0.5)  # not engaged: silence is no stall
        rx.settimeout(0.2)
        with pytest.raises(TimeoutError):
            rx.recv(512)
        g.engaged_step()  # engaged, then silent past stall_s
        got = _received(rx)
        assert got and set(got) == {b"hold"}
    finally:
        g.quit()
        tx.close()
        rx.close()


def test_serve_gone_while_engaged_holds():
    g, tx, rx = _guardian(stall_s=5.0)
    try:
        g.frames([b"a"])
        g.frames([b"b"], replace=True)
        g.frames([b"c"])  # appended to the replaced list
        g.engaged_step()
        os.close(g._w)  # what serve's death does to the pipe
        got = _received(rx)
        assert got and set(got) == {b"b", b"c"}
        g.proc.wait(5.0)
        assert g.proc.returncode == 0
    finally:
        if g.proc.poll() is None:
            g.proc.kill()
        tx.close()
        rx.close()
