"""MAVLink 2 message signing for the emulator's link (both directions).

PX4 v1.15.2 itself has no MAVLink signing (its ``src/modules/mavlink`` has no signing control and no
``MAV_SIGN_CFG`` parameter), so this follows the MAVLink signing specification, as a later PX4 or a signing
router in front of it would:

- every frame sent carries the 13-byte signature block: link id, a 48-bit timestamp in 10 us units since
  2015-01-01 that grows by at least one per frame, and the first 6 bytes of SHA-256(key + frame + link id
  + timestamp);
- a received frame is acted on only when its signature is right and its timestamp is newer than the
  last one of its (link id, system, component) stream (a new stream may be at most one minute behind our
  clock): a replayed frame is refused by its timestamp. Unsigned frames are refused, except
  RADIO_STATUS (which radios inject, unsigned, into a link).

The key: 32 bytes, from 64 hex digits, a passphrase (SHA-256 of it, MAVProxy's convention) or a file
holding either (or the 32 raw bytes). pymavlink does the checking (``MAVLink.signing``); this module sets
it up; :class:`plant_emulator.mavlink_main.FrameEncoder` signs the frames it builds itself.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .mavlink_main import mavlink

__all__ = ["SigningKey", "enable_signing", "signing_counts", "EPOCH_2015"]

EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's origin
UNSIGNED_ACCEPTED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


@dataclass(frozen=True)
class SigningKey:
    key: bytes
    link_id: int = 0

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(self.key)}")
        if not 0 <= int(self.link_id) <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {self.link_id}")

    @staticmethod
    def from_text(text: str, link_id: int = 0) -> SigningKey:
        """64 hex digits, else the SHA-256 of the text as a passphrase."""
        t = text.strip()
        if not t:
            raise ValueError("empty signing key")
        try:
            raw = bytes.fromhex(t)
            if len(raw) == 32:
                return SigningKey(raw, link_id)
        except ValueError:
            pass
        return SigningKey(hashlib.sha256(t.encode()).digest(), link_id)

    @staticmethod
    def from_file(path: str | Path, link_id: int = 0) -> SigningKey:
        """A key file: exactly 32 raw bytes, or text (64 hex digits or a passphrase)."""
        data = Path(path).read_bytes()
        if len(data) == 32:
            return SigningKey(data, link_id)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"{path}: neither 32 raw bytes nor text ({len(data)} bytes)") from e
        return SigningKey.from_text(text, link_id)


def now_timestamp() -> int:
    """The signing clock: 10 us units since 2015-01-01 (wall clock)."""
    return int((time.time() - EPOCH_2015) * 100_000)


def enable_signing(mav: Any, key: SigningKey, sign_outgoing: bool) -> None:
    """Set up a pymavlink ``MAVLink`` object: check incoming signatures (unsigned refused but for
    RADIO_STATUS) and, with ``sign_outgoing``, sign what it packs."""
    s = mav.signing
    s.secret_key = key.key
    s.link_id = int(key.link_id)
    s.timestamp = max(int(s.timestamp), now_timestamp())
    s.sign_outgoing = bool(sign_outgoing)
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ACCEPTED


def signing_counts(mav: Any) -> dict[str, int]:
    """What a receiving ``MAVLink`` object accepted and refused: good signatures, bad ones (wrong
    signature or a timestamp not newer than its stream's: a replay), and unsigned frames refused."""
    s = mav.signing
    return {"good": int(s.goodsig_count), "bad_signature": int(s.badsig_count),
            "unsigned_refused": max(0, int(s.reject_count) - int(s.badsig_count)),
            "unsigned_accepted": int(s.unsigned_count)}
