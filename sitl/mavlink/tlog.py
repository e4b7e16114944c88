"""A .tlog writer for the vehicle side (``sitl run --log FILE``).

Format (the one every MAVLink tool reads): records back to back, each an
8-byte big-endian microsecond timestamp since the Unix epoch followed by one raw
MAVLink frame. The low 2 bits of the timestamp carry a link id, as MAVProxy
does: 0 for frames received, 3 for frames sent.

Timestamps are the start wall time plus *simulated* time, so a log written at
×10 replays at the vehicle's own pace and two runs of one seed line up.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

LINK_RX = 0
LINK_TX = 3
FLUSH_INTERVAL_S = 0.1
_HDR = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: str | Path, start_epoch_s: float | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO = self.path.open("ab")
        self._epoch_us = int((time.time() if start_epoch_s is None else start_epoch_s) * 1e6)
        self._last_flush = time.monotonic()
        self.frames_written = 0

    def write(self, frame: bytes, sim_t_s: float, link_id: int) -> None:
        usec = (self._epoch_us + int(sim_t_s * 1e6)) & ~3 | (link_id & 3)
        self._f.write(_HDR.pack(usec) + frame)
        self.frames_written += 1
        now = time.monotonic()
        # A crash loses at most one flush interval of frames.
        if now - self._last_flush >= FLUSH_INTERVAL_S:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
