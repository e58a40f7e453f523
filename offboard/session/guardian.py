"""The guardian: a small process beside ``offboard serve`` that stops the vehicle when serve dies or stalls
while engaged (standard library only, so that it starts in milliseconds and has nothing to break).

Why: in body-rate OFFBOARD, PX4 flies the companion's last setpoint until COM_OF_LOSS_T (1 s) has passed
without one, then its offboard-loss failsafe. The last setpoint's body rates go on turning the vehicle for
that second: on PX4 v1.15.2 SITL a ``kill -9`` of serve mid-hover tilted the vehicle 46 deg and carried it
2.9 m before PX4's Position mode caught it (measured through tests/px4_sitl/serve_scenario.py).

What it does: serve hands it, through a pipe, a duplicate of its link (the UDP socket, whose address PX4
has latched as its partner, or the serial port), the autopilot's address, and ready-made MAVLink frames of
a SET_POSITION_TARGET_LOCAL_NED (encoded by serve, which holds pymavlink and the link's sequence): at first
a zero-velocity hold; while engaged, every 0.1 s, a position hold at PX4's newest position estimate with zero
velocity (a velocity hold drifts with EKF2's velocity bias: 0.2 m/s on PX4 SITL SIH). While serve is engaged
it writes one byte per control step. When the pipe closes (serve died) or stays silent for ``stall_s`` (serve
stalled) while engaged, or when serve asks (its own watchdog tripped), the guardian streams the newest frames
for ``hold_s``: PX4 switches its offboard control to position and mc_pos_control brakes the vehicle to a stop
there. Then it falls silent, and PX4's own
offboard-loss failsafe (COM_OBL_RC_ACT) follows COM_OF_LOSS_T later, with the user's intended mode still
OFFBOARD, so that the pilot's next mode change is seen by serve (docs/serve.md).

Protocol (serve -> guardian, on the pipe): ``D`` + 2-byte length + ``host:port`` (UDP destination; empty for a
serial fd), ``F`` + 2-byte length + frame bytes (one frame each, sent in turn), ``R`` (forget the frames: new
ones follow), ``E`` (an engaged control step),
``I`` (not engaged), ``X`` (stop the vehicle now), ``Q`` (quit: serve exits normally); guardian -> serve, on a
second pipe: ``H`` when it stopped the vehicle (serve, if alive, stops commanding). Run as a file (the package's
imports stay out of it): ``python guardian.py --link-fd N --pipe-fd M [--back-fd B] [--stall-s S] [--hold-s S]``.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import struct
import sys
import time

__all__ = ["GuardianLink", "main", "velocity_hold_mask"]


def velocity_hold_mask() -> int:
    """SET_POSITION_TARGET_LOCAL_NED type_mask: position, acceleration and yaw ignored; velocity and yaw rate
    used (POSITION_TARGET_TYPEMASK X/Y/Z 1, 2, 4; AX/AY/AZ 64, 128, 256; YAW 1024)."""
    return 1 | 2 | 4 | 64 | 128 | 256 | 1024


class GuardianLink:
    """serve's side: spawns the guardian and talks to it. Every write is best effort (a dead guardian must
    never stop a flight); ``alive`` says whether it runs."""

    def __init__(self, link_fd: int, stall_s: float = 0.4, hold_s: float = 0.5, rate_hz: float = 50.0) -> None:
        import subprocess

        r, w = os.pipe()  # serve -> guardian
        br, bw = os.pipe()  # guardian -> serve: "H" when it stopped the vehicle
        self._w, self._back = w, br
        # run as a file, not as a module: the package's imports (numpy, pymavlink) stay out of it
        cmd = [sys.executable, os.path.abspath(__file__), "--link-fd", str(link_fd), "--pipe-fd", str(r),
               "--back-fd", str(bw), "--stall-s", f"{stall_s:g}", "--hold-s", f"{hold_s:g}", "--rate-hz",
               f"{rate_hz:g}"]
        self.proc = subprocess.Popen(cmd, pass_fds=(link_fd, r, bw), stdin=subprocess.DEVNULL,
                                     start_new_session=True)  # not in serve's process group: a kill of it spares us
        os.close(r)
        os.close(bw)
        os.set_blocking(w, False)
        os.set_blocking(br, False)
        self._engaged = False

    def acted(self) -> bool:
        """Whether the guardian stopped the vehicle since the last call (serve had stalled)."""
        try:
            data = os.read(self._back, 64)
        except (BlockingIOError, OSError):
            return False
        return b"H" in data

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._w, data)
        except (BlockingIOError, BrokenPipeError, OSError):
            pass

    def destination(self, host_port: str) -> None:
        b = host_port.encode()
        self._write(b"D" + struct.pack("<H", len(b)) + b)

    def frames(self, frames: list[bytes], replace: bool = False) -> None:
        """Hand the guardian its hold frames (``replace``: instead of those it has)."""
        data = b"R" if replace else b""
        for f in frames:
            data += b"F" + struct.pack("<H", len(f)) + f
        self._write(data)  # one write: the guardian never holds an empty list between R and F

    def engaged_step(self) -> None:
        self._engaged = True
        self._write(b"E")

    def idle(self) -> None:
        if self._engaged:
            self._engaged = False
            self._write(b"I")

    def stop_vehicle(self) -> None:
        self._engaged = False
        self._write(b"X")

    def quit(self) -> None:
        self._write(b"Q")
        try:
            os.close(self._w)
        except OSError:
            pass
        try:
            self.proc.wait(2.0)
        except Exception:  # noqa: BLE001 - a guardian that does not quit is killed
            self.proc.kill()


# ---- the guardian process ----------------------------------------------------------------------------


class _Guardian:
    def __init__(self, link_fd: int, pipe_fd: int, stall_s: float, hold_s: float, rate_hz: float,
                 back_fd: int | None = None) -> None:
        self.pipe = pipe_fd
        self.back = back_fd
        self.stall_s, self.hold_s, self.period = stall_s, hold_s, 1.0 / rate_hz
        self.sock: socket.socket | None = None
        self.link_fd = link_fd
        try:
            self.sock = socket.socket(fileno=os.dup(link_fd))
        except OSError:
            self.sock = None  # a serial port: plain writes
        self.dest: tuple[str, int] | None = None
        self.frames: list[bytes] = []
        self.replacing = False
        self.engaged = False
        self.last_step = 0.0
        self.buf = b""

    def say(self, text: str) -> None:
        sys.stderr.write(f"guardian: {text}\n")
        sys.stderr.flush()

    def send(self, frame: bytes) -> None:
        try:
            if self.sock is not None and self.dest is not None:
                self.sock.sendto(frame, self.dest)
            elif self.sock is None:
                os.write(self.link_fd, frame)
        except OSError:
            pass

    def hold(self, why: str) -> None:
        if not self.frames or (self.sock is not None and self.dest is None):
            self.say(f"{why}: no frames or destination yet; nothing sent")
            return
        n = max(1, int(round(self.hold_s / self.period)))
        if self.back is not None:
            try:
                os.write(self.back, b"H")
            except OSError:
                pass
        self.say(f"{why}: hold setpoints for {self.hold_s:g} s, then silence (PX4's offboard-loss "
                 "failsafe follows)")
        t0 = time.monotonic()
        for k in range(n):
            self.send(self.frames[k % len(self.frames)])
            delay = t0 + (k + 1) * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self.engaged = False

    def _parse(self) -> bool:
        """Handle whole messages in the buffer; False on Q."""
        b = self.buf
        i = 0
        while i < len(b):
            c = b[i:i + 1]
            if c in (b"D", b"F"):
                if len(b) < i + 3:
                    break
                (n,) = struct.unpack("<H", b[i + 1:i + 3])
                if len(b) < i + 3 + n:
                    break
                payload = b[i + 3:i + 3 + n]
                if c == b"D":
                    host, _, port = payload.decode().rpartition(":")
                    self.dest = (host, int(port)) if host else None
                elif self.replacing:  # the first frame after R replaces the list: never an empty one
                    self.frames, self.replacing = [payload], False
                else:
                    self.frames.append(payload)
                i += 3 + n
                continue
            i += 1
            if c == b"R":
                self.replacing = True
            elif c == b"E":
                self.engaged = True
                self.last_step = time.monotonic()
            elif c == b"I":
                self.engaged = False
            elif c == b"X":
                self.hold("serve's watchdog asked")
            elif c == b"Q":
                return False
        self.buf = b[i:]
        return True

    def run(self) -> int:
        while True:
            timeout = None
            if self.engaged:
                timeout = max(0.0, self.last_step + self.stall_s - time.monotonic())
            try:
                ready, _, _ = select.select([self.pipe], [], [], timeout)
            except InterruptedError:
                continue
            if not ready:
                if self.engaged:
                    self.hold(f"no control step from serve for {self.stall_s:g} s while engaged (stalled?)")
                continue
            try:
                data = os.read(self.pipe, 65536)
            except OSError:
                data = b""
            if not data:  # serve is gone
                if self.engaged:
                    self.hold("serve exited while engaged")
                return 0
            self.buf += data
            if not self._parse():
                return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="offboard-guardian")
    ap.add_argument("--link-fd", type=int, required=True)
    ap.add_argument("--pipe-fd", type=int, required=True)
    ap.add_argument("--back-fd", type=int)
    ap.add_argument("--stall-s", type=float, default=0.4)
    ap.add_argument("--hold-s", type=float, default=0.5)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    a = ap.parse_args(argv)
    return _Guardian(a.link_fd, a.pipe_fd, a.stall_s, a.hold_s, a.rate_hz, a.back_fd).run()


if __name__ == "__main__":
    sys.exit(main())
