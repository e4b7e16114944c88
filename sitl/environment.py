"""External disturbances and wind, kept apart from the plant (DESIGN principle 3).

An ``Environment`` sums the wrenches of its disturbances and its wind. The
simulator evaluates ``Environment.wrench`` once per control tick (4 ms) and
holds the result over the plant's substeps. Randomness only comes from the
``numpy.random.Generator`` handed to ``Wind``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sitl.plant import I_VEL

Wrench = tuple[np.ndarray, np.ndarray]


class Disturbance(Protocol):
    def wrench(self, t_s: float, state: np.ndarray) -> Wrench:
        """(force_ned_n (3,), torque_frd_nm (3,)) acting at time ``t_s``."""
        ...


@dataclass(frozen=True)
class TorquePulse:
    """Periodic rectangular torque about one body axis (paper 001 §IV.B).

    The first pulse starts at ``t = phase_s`` (a Simulink pulse generator's phase
    delay); from then on a pulse of ``duty_cycle·period_s`` starts every
    ``period_s``. Before ``phase_s`` the torque is zero.
    """

    axis: int
    magnitude_nm: float
    period_s: float
    duty_cycle: float
    phase_s: float = 0.0

    def __post_init__(self) -> None:
        if self.axis not in (0, 1, 2):
            raise ValueError(
                f"axis must be 0 (x, roll), 1 (y, pitch) or 2 (z, yaw), got {self.axis}"
            )
        if not (math.isfinite(self.magnitude_nm) and math.isfinite(self.phase_s)):
            raise ValueError("magnitude_nm and phase_s must be finite")
        if not self.period_s > 0:
            raise ValueError(f"period_s must be > 0, got {self.period_s}")
        if not 0.0 <= self.duty_cycle <= 1.0:
            raise ValueError(f"duty_cycle must be in [0, 1], got {self.duty_cycle}")

    def torque_nm(self, t_s: float) -> float:
        if t_s < self.phase_s:
            return 0.0
        into_period_s = math.fmod(t_s - self.phase_s, self.period_s)
        return self.magnitude_nm if into_period_s < self.duty_cycle * self.period_s else 0.0

    def wrench(self, t_s: float, state: np.ndarray) -> Wrench:
        torque = np.zeros(3)
        torque[self.axis] = self.torque_nm(t_s)
        return np.zeros(3), torque


PAPER001_HELIX_DISTURBANCES: tuple[TorquePulse, ...] = (
    TorquePulse(axis=0, magnitude_nm=37e-3, period_s=10.0, duty_cycle=0.05, phase_s=8.0),
    TorquePulse(axis=1, magnitude_nm=28e-3, period_s=6.0, duty_cycle=0.10, phase_s=5.0),
)
"""Paper 001 §IV.B: x 37e-3 N·m, 10 s, 5 %, phase 8 s; y 28e-3 N·m, 6 s, 10 %, phase 5 s."""


class Wind:
    """Mean wind plus Ornstein-Uhlenbeck turbulence, and the drag it exerts.

    Turbulence per NED axis is a stationary OU process with standard deviation
    ``turbulence_std_m_s`` and correlation time ``correlation_time_s``, advanced
    with its exact discretisation, so its statistics do not depend on the query
    interval. Force = ``drag_coefficient_n_s_m``·(v_wind − v_vehicle), a linear
    body-drag law (docs/model.md). Querying at the same time again returns the
    same sample; time must not go backwards.
    """

    def __init__(
        self,
        mean_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
        turbulence_std_m_s: float = 0.0,
        correlation_time_s: float = 2.0,
        rng: np.random.Generator | None = None,
        drag_coefficient_n_s_m: float = 0.3,
    ) -> None:
        mean = np.asarray(mean_ned_m_s, dtype=float).reshape(-1)
        if mean.shape != (3,) or not np.all(np.isfinite(mean)):
            raise ValueError(f"mean_ned_m_s must be 3 finite numbers, got {mean_ned_m_s!r}")
        if not turbulence_std_m_s >= 0:
            raise ValueError(f"turbulence_std_m_s must be >= 0, got {turbulence_std_m_s}")
        if not correlation_time_s > 0:
            raise ValueError(f"correlation_time_s must be > 0, got {correlation_time_s}")
        if not drag_coefficient_n_s_m >= 0:
            raise ValueError(f"drag_coefficient_n_s_m must be >= 0, got {drag_coefficient_n_s_m}")
        if turbulence_std_m_s > 0 and rng is None:
            raise ValueError(
                "turbulent wind needs a seeded numpy.random.Generator: "
                "pass rng=np.random.default_rng(seed)"
            )
        self.mean_ned_m_s = mean
        self.turbulence_std_m_s = float(turbulence_std_m_s)
        self.correlation_time_s = float(correlation_time_s)
        self.drag_coefficient_n_s_m = float(drag_coefficient_n_s_m)
        self._rng = rng
        self._gust_ned_m_s = np.zeros(3)
        if self.turbulence_std_m_s > 0 and rng is not None:
            # Start in the stationary distribution, not at zero.
            self._gust_ned_m_s = self.turbulence_std_m_s * rng.standard_normal(3)
        self._t_s: float | None = None

    def velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        if self._t_s is None:
            self._t_s = t_s
        elif t_s < self._t_s:
            raise ValueError(f"wind queried at t={t_s} s, before the last query t={self._t_s} s")
        elif t_s > self._t_s:
            if self.turbulence_std_m_s > 0 and self._rng is not None:
                decay = math.exp(-(t_s - self._t_s) / self.correlation_time_s)
                kick = self.turbulence_std_m_s * math.sqrt(1.0 - decay * decay)
                self._gust_ned_m_s = decay * self._gust_ned_m_s + kick * self._rng.standard_normal(
                    3
                )
            self._t_s = t_s
        return self.mean_ned_m_s + self._gust_ned_m_s

    def force_ned_n(self, t_s: float, vel_ned_m_s: np.ndarray) -> np.ndarray:
        relative = self.velocity_ned_m_s(t_s) - np.asarray(vel_ned_m_s, dtype=float)
        return self.drag_coefficient_n_s_m * relative

    def wrench(self, t_s: float, state: np.ndarray) -> Wrench:
        return self.force_ned_n(t_s, state[I_VEL]), np.zeros(3)


class Environment:
    """Everything outside the airframe: a sum of disturbances and an optional wind."""

    def __init__(self, *disturbances: Disturbance, wind: Wind | None = None) -> None:
        for d in disturbances:
            if not callable(getattr(d, "wrench", None)):
                raise ValueError(f"{d!r} is not a disturbance: it has no wrench(t_s, state) method")
        self.disturbances: tuple[Disturbance, ...] = tuple(disturbances)
        self.wind = wind

    def wrench(self, t_s: float, state: np.ndarray) -> Wrench:
        """(force_ned_n (3,), torque_frd_nm (3,)) to hold over the next control tick."""
        force = np.zeros(3)
        torque = np.zeros(3)
        for d in self.disturbances:
            f, t = d.wrench(t_s, state)
            force += f
            torque += t
        if self.wind is not None:
            f, t = self.wind.wrench(t_s, state)
            force += f
            torque += t
        return force, torque
