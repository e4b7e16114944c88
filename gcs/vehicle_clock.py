"""The vehicle's clock as the ground station sees it, from the ``time_boot_ms`` of its
telemetry.

A trajectory streamed as position + velocity + acceleration only makes sense on the clock
the vehicle flies by: a simulator run faster (or slower, under load) than real time flies
its velocity feedforward in its own seconds, so a reference paced by the ground station's
clock would move at a different speed than it claims and the vehicle would track it off
by the difference (worse with a drag feedforward, which grows with the claimed speed).
Pure: samples in, an estimate out; no sockets and no clock of its own.
"""

from __future__ import annotations

import math
from collections import deque

# The rate is taken over this much of our time, so a simulator whose pace changes under
# load is followed within a few seconds while receive jitter (ms) averages out.
RATE_WINDOW_S = 3.0
MIN_RATE_SPAN_S = 0.5
# Extrapolate at most this far past the last sample: a silent link freezes the estimate
# (a vehicle that says nothing is not known to advance).
MAX_EXTRAPOLATION_S = 0.5
# A boot time this far behind the last one is a reboot: start again.
REBOOT_STEP_S = 1.0
RATE_BOUNDS = (0.01, 1000.0)


class VehicleClock:
    """``observe(boot_s, local_s)`` per message; ``now_s(local_s)`` is the vehicle's boot time
    at our ``local_s``, or None until its boot time has been seen to advance (a stuck
    ``time_boot_ms`` = 0, as some simple senders emit, is no clock)."""

    def __init__(self) -> None:
        self._clear()

    def _clear(self) -> None:
        self._samples: deque[tuple[float, float]] = deque()  # (local_s, boot_s), spaced
        self._last: tuple[float, float] | None = None
        self._first_boot_s: float | None = None
        self._advanced = False
        self._rate = 1.0
        self._last_out_s = -math.inf

    def observe(self, boot_s: float, local_s: float) -> None:
        if not (math.isfinite(boot_s) and math.isfinite(local_s)):
            return
        if self._last is not None and boot_s < self._last[1] - REBOOT_STEP_S:
            self._clear()
        if self._last is not None and boot_s < self._last[1]:
            return  # reordered frame
        if self._first_boot_s is None:
            self._first_boot_s = boot_s
        elif boot_s > self._first_boot_s:
            self._advanced = True
        self._last = (local_s, boot_s)
        if not self._samples or local_s - self._samples[-1][0] >= 0.1:
            self._samples.append((local_s, boot_s))
        while len(self._samples) > 2 and local_s - self._samples[0][0] > RATE_WINDOW_S:
            self._samples.popleft()
        first_local, first_boot = self._samples[0]
        span_s = local_s - first_local
        if span_s >= MIN_RATE_SPAN_S and boot_s > first_boot:
            lo, hi = RATE_BOUNDS
            self._rate = min(hi, max(lo, (boot_s - first_boot) / span_s))

    @property
    def running(self) -> bool:
        return self._advanced

    @property
    def rate(self) -> float:
        """Vehicle seconds per local second (1 until measured)."""
        return self._rate

    def now_s(self, local_s: float) -> float | None:
        if not self._advanced or self._last is None:
            return None
        last_local, last_boot = self._last
        ahead_s = min(MAX_EXTRAPOLATION_S, max(0.0, local_s - last_local))
        out = last_boot + ahead_s * self._rate
        # Never backwards: a late sample after an extrapolation must not step time back.
        out = max(out, self._last_out_s)
        self._last_out_s = out
        return out
