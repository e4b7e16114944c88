"""Rotor downwash between the vehicles of a swarm: a vehicle under another loses thrust.

Pure: positions in, forces out; no clock, no sockets. The swarm loop evaluates it once
per control tick for all members and holds each vehicle's force over the tick as an
external disturbance, as ``Environment`` holds wind.

The wake of a hovering vehicle is modelled from momentum theory as a round turbulent
jet, in the spirit of the empirical model in gym-pybullet-drones (a Gaussian in the
horizontal offset whose width grows with the vertical separation):

- thrust T = m g over the rotor discs A = n pi R^2 gives the induced velocity
  v_h = sqrt(T / (2 rho A)); the fully contracted far wake moves at 2 v_h through A / 2;
- below, the jet spreads linearly, half-width b(dz) = R_w + s dz (s ~ 0.1 for a
  turbulent round jet, R_w the contracted wake radius), with the Gaussian profile
  u(r) = u_c exp(-(r / b)^2); conserving the wake's momentum flux T gives
  u_c = sqrt(2 T / (rho pi b^2)), capped at the far-wake speed 2 v_h;
- a rotor that meets air descending at u is, to it, climbing at u: at a fixed rotor speed
  its thrust falls. We take the smooth momentum-theory-shaped loss
  dT = T u / (u + 2 v_h): none without inflow, a third when the inflow matches the far
  wake, never all of it.

The loss acts as a downward (NED +z) force on the lower vehicle; the vehicle's own
controller then adds throttle, as a real one does. Only air from above counts: a vehicle
at the same height or below another feels nothing from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.airframe import Airframe

GRAVITY_M_S2 = 9.80665
JET_SPREAD = 0.1  # half-width growth per metre of a turbulent round jet


@dataclass(frozen=True)
class DownwashModel:
    """The wake of identical vehicles hovering at thrust ``mass_kg`` times g."""

    mass_kg: float
    prop_radius_m: float
    rotors: int = 4
    air_density_kg_m3: float = 1.225
    spread: float = JET_SPREAD

    def __post_init__(self) -> None:
        for name in ("mass_kg", "prop_radius_m", "air_density_kg_m3", "spread"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"downwash {name} must be finite and > 0, got {value!r}")
        if self.rotors < 1:
            raise ValueError(f"downwash needs at least one rotor, got {self.rotors}")

    @classmethod
    def for_airframe(cls, airframe: Airframe) -> DownwashModel:
        return cls(
            mass_kg=airframe.mass_kg,
            prop_radius_m=airframe.aero.prop_radius_m,
            air_density_kg_m3=airframe.battery.air_density_kg_m3,
        )

    @property
    def thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    @property
    def disc_area_m2(self) -> float:
        return self.rotors * math.pi * self.prop_radius_m**2

    @property
    def induced_m_s(self) -> float:
        """Hover induced velocity v_h at the discs."""
        return math.sqrt(self.thrust_n / (2.0 * self.air_density_kg_m3 * self.disc_area_m2))

    @property
    def wake_radius_m(self) -> float:
        """Radius of the contracted far wake: half the disc area, as one equivalent disc."""
        return math.sqrt(self.disc_area_m2 / 2.0 / math.pi)

    def wake_speed_m_s(self, below_m: np.ndarray, aside_m: np.ndarray) -> np.ndarray:
        """Downward air speed ``below_m`` under a hovering vehicle and ``aside_m`` off its
        axis (zero at or above its height)."""
        below = np.asarray(below_m, dtype=float)
        aside = np.asarray(aside_m, dtype=float)
        b = self.wake_radius_m + self.spread * np.maximum(below, 0.0)
        u_c = np.minimum(
            np.sqrt(2.0 * self.thrust_n / (self.air_density_kg_m3 * math.pi * b**2)),
            2.0 * self.induced_m_s,
        )
        u = u_c * np.exp(-((aside / b) ** 2))
        return np.where(below > 0.0, u, 0.0)

    def thrust_loss_n(self, inflow_m_s: np.ndarray) -> np.ndarray:
        u = np.maximum(np.asarray(inflow_m_s, dtype=float), 0.0)
        return self.thrust_n * u / (u + 2.0 * self.induced_m_s)

    def forces_ned_n(self, pos_ned_m: np.ndarray) -> np.ndarray:
        """Downwash force (NED, N) on each of the vehicles at ``pos_ned_m`` (n, 3) from all
        the others. Wakes add as inflow speeds before the loss is taken."""
        p = np.asarray(pos_ned_m, dtype=float)
        n = len(p)
        out = np.zeros((n, 3))
        if n < 2:
            return out
        # below[i, j] > 0 when j is above i (NED: a smaller down coordinate).
        below = p[:, None, 2] - p[None, :, 2]
        aside = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        np.fill_diagonal(below, 0.0)
        u = self.wake_speed_m_s(below, aside)
        out[:, 2] = self.thrust_loss_n(u.sum(axis=1))
        return out


__all__ = ["DownwashModel"]
