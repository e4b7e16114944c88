"""Clocks and pacing (DESIGN principle 2).

Everything that runs in lockstep reads a ``SimClock``: the control loop,
timeouts, heartbeat watchdogs and failsafes. Wall time only decides *when* the
next simulated step is allowed to run (``Pacer``), never *what* it computes, so
a run at ×10 is bit-identical to one at ×1 or as fast as possible.
"""

from __future__ import annotations

import math
import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float: ...


class SimClock:
    """Simulation time, advanced only by the lockstep loop.

    Time is kept as an integer count of microseconds so that adding 4 ms a
    million times gives exactly 4000 s (float accumulation would drift).
    """

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s) or start_s < 0:
            raise ValueError(f"start time must be a finite, non-negative number, got {start_s}")
        self._t_us = round(start_s * 1e6)

    def now_s(self) -> float:
        return self._t_us * 1e-6

    def now_us(self) -> int:
        return self._t_us

    def advance_us(self, dt_us: int) -> None:
        if dt_us < 0:
            raise ValueError("a simulation clock cannot go backwards")
        self._t_us += dt_us


class RealClock:
    """Monotonic wall time in seconds since construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self._t0


class Pacer:
    """Maps simulated time to the wall time at which it may be reached.

    ``speed`` is simulated seconds per wall second; ``None`` means as fast as
    possible. The pacer never changes the simulation, only how long to wait.
    """

    def __init__(self, speed: float | None, wall: Clock | None = None) -> None:
        if speed is not None and (not math.isfinite(speed) or speed <= 0):
            raise ValueError(f"speed factor must be a positive number, got {speed}")
        self.speed = speed
        self._wall = wall if wall is not None else RealClock()
        self._wall0_s: float | None = None
        self._sim0_s = 0.0

    @property
    def wall(self) -> Clock:
        return self._wall

    def start(self, sim_t_s: float) -> None:
        self._wall0_s = self._wall.now_s()
        self._sim0_s = sim_t_s

    def wait_s(self, sim_t_s: float) -> float:
        """Wall seconds to wait before simulated time ``sim_t_s`` may be computed."""
        if self.speed is None:
            return 0.0
        if self._wall0_s is None:
            self.start(sim_t_s)
        assert self._wall0_s is not None
        due = self._wall0_s + (sim_t_s - self._sim0_s) / self.speed
        return max(0.0, due - self._wall.now_s())

    def lag_s(self, sim_t_s: float) -> float:
        """How far behind schedule the simulation is (wall seconds, ≥ 0)."""
        if self.speed is None or self._wall0_s is None:
            return 0.0
        due = self._wall0_s + (sim_t_s - self._sim0_s) / self.speed
        return max(0.0, self._wall.now_s() - due)
