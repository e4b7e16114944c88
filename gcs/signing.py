"""MAVLink 2 signing on the ground-station side: key file, outgoing signatures, counters.

The GCS signs every frame it sends. A signed frame carries, after the CRC, ``link_id``
(1 byte), a 48-bit timestamp (10 µs units since 2015-01-01 00:00 UTC) and the first
6 bytes of ``SHA-256(key + frame[:-6])``. The vehicle keeps the last timestamp per
stream ``(link_id, sysid, compid)`` and refuses one that does not increase, or a new
stream more than a minute behind its clock, so the timestamp here is
``max(last + 1, wall clock)`` before every frame: increasing, and near wall time
even after hours (pymavlink alone only adds 1 per frame, which falls behind the
vehicle's one-minute window for a new stream after a vehicle restart).

Incoming frames are all accepted, signed or not: telemetry from an unsigned
vehicle (or one with another key) must still show, and signing protects the
vehicle from commands, not the display from data. What arrived is counted
(``SigningStats``) so the page can say when the key does not match.

Self-contained on purpose: the ground station never imports ``sitl/``.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

KEY_BYTES = 32
SIGNATURE_BLOCK_BYTES = 13
MAVLINK_IFLAG_SIGNED = 0x01
# Seconds from the Unix epoch to 2015-01-01 00:00:00 UTC, MAVLink's signing epoch.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
TIMESTAMP_UNITS_PER_S = 100_000  # 10 µs
_TIMESTAMP_MAX = (1 << 48) - 1
_KEY_HINT = 'create one with: python -c "import os; print(os.urandom(32).hex())" > mavlink.key'


class SigningKeyError(ValueError):
    """A signing key file that is missing, unreadable or not 32 bytes."""


def parse_key(data: bytes) -> bytes:
    """The 32-byte secret from a key file's content: 32 raw bytes or 64 hex digits.

    Surrounding whitespace (a trailing newline) is allowed around the hex form only,
    the same rule as the vehicle's ``--signing-key``.
    """
    if len(data) == KEY_BYTES:
        return bytes(data)
    text = data.strip()
    if re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode("ascii"))
    raise SigningKeyError(
        f"signing key must be 32 raw bytes or 64 hex digits, got {len(data)} bytes ({_KEY_HINT})"
    )


def load_key(path: str | Path) -> bytes:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror or exc}") from None
    try:
        return parse_key(data)
    except SigningKeyError as exc:
        raise SigningKeyError(f"{path}: {exc}") from None


def unix_to_timestamp(unix_s: float) -> int:
    """A wall time as a MAVLink signing timestamp (10 µs units since 2015-01-01)."""
    units = int((unix_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S)
    return min(_TIMESTAMP_MAX, max(0, units))


@dataclass(slots=True)
class SigningStats:
    """Frames received from the vehicle, by what their signature block said."""

    good: int = 0  # signed with our key
    unsigned: int = 0
    other_key: int = 0  # signed, but not with our key (or a mangled block)

    def describe(self) -> str:
        """One line for the page: whether the vehicle signs, and with our key."""
        if self.other_key and not self.good:
            return "the vehicle signs with another key: commands will be refused"
        if self.good:
            return "vehicle signs with our key"
        if self.unsigned:
            return "vehicle does not sign"
        return "nothing received yet"


class GcsSigning:
    """The GCS's key, link id and outgoing timestamp for one pymavlink encoder.

    ``now_unix_s`` is the wall clock (signing timestamps are wall time by the
    MAVLink spec); tests pass a fixed or stepped function.
    """

    def __init__(
        self, key: bytes, link_id: int = 0, now_unix_s: Callable[[], float] = time.time
    ) -> None:
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {link_id}")
        self.key = bytes(key)
        self.link_id = link_id
        self._now = now_unix_s
        self._timestamp = 0
        self.stats = SigningStats()

    @classmethod
    def from_file(cls, path: str | Path, link_id: int = 0) -> GcsSigning:
        return cls(load_key(path), link_id)

    def next_timestamp(self) -> int:
        """``max(last + 1, now)``: strictly increasing, never behind the wall clock."""
        self._timestamp = min(
            _TIMESTAMP_MAX, max(self._timestamp + 1, unix_to_timestamp(self._now()))
        )
        return self._timestamp

    def setup(self, mav: Any) -> None:
        """Make a pymavlink ``MAVLink`` encoder sign what it sends and accept all it reads."""
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = self.next_timestamp()
        # pymavlink raises on unsigned or foreign-signed frames once a key is set;
        # the GCS shows them anyway (see the module docstring).
        mav.signing.allow_unsigned_callback = _accept_all

    def stamp(self, mav: Any) -> None:
        """Give ``mav`` the next timestamp; call before each frame it packs."""
        # pymavlink itself adds 1 after each frame; a verified incoming timestamp
        # may also have moved it forward, so never go below what it holds.
        self._timestamp = max(self._timestamp, int(mav.signing.timestamp) - 1)
        mav.signing.timestamp = self.next_timestamp()

    def classify(self, frame: bytes) -> str:
        """Count one received frame: "good", "unsigned" or "other_key"."""
        if len(frame) < 10 or frame[0] != 0xFD or not frame[2] & MAVLINK_IFLAG_SIGNED:
            self.stats.unsigned += 1
            return "unsigned"
        if len(frame) < SIGNATURE_BLOCK_BYTES + 12:
            self.stats.other_key += 1
            return "other_key"
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if hmac.compare_digest(expected, frame[-6:]):
            self.stats.good += 1
            return "good"
        self.stats.other_key += 1
        return "other_key"


def _accept_all(_mav: Any, _msg_id: int) -> bool:
    return True


__all__ = [
    "KEY_BYTES",
    "SIGNING_EPOCH_UNIX_S",
    "GcsSigning",
    "SigningKeyError",
    "SigningStats",
    "load_key",
    "parse_key",
    "unix_to_timestamp",
]
