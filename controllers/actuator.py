"""Paper 000's actuator map f_A (eq. 4) and its inverse L_IVA (eq. 6).

f_A(u; θ, θc) = θ·(u − θc)² gives per-motor thrust (θ = θa) or reaction torque
(θ = θb) from the PPM command u, which the ESC clamps to [θc, θc + u_range].

Slip resolved (docs/rate-control.md, S1): eq. 6 prints L_IVA(u_s) = sqrt(1/θ̃a)·u_s + θc,
which is not the inverse of eq. 4 (its units are unit·N/√N, and L_IVA∘f_AF would be
quadratic, not the identity claimed by eq. 7). The true inverse, used here, is
u = sqrt(max(u_s, 0)/θ̃a) + θc with u_s the desired per-motor force in N. A negative
force request is unreachable (rotors do not reverse), hence the max(·, 0).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.airframe import Airframe


def f_a(u_unit: float, theta: float, theta_c_unit: float) -> float:
    """Eq. 4: θ·(u − θc)², zero below the dead-band (u < θc produces nothing)."""
    du = u_unit - theta_c_unit
    return theta * du * du if du > 0.0 else 0.0


def l_iva(force_n: float, theta_a_tilde: float, theta_c_unit: float) -> float:
    """Eq. 6 as the true inverse of eq. 4a: the PPM command that yields ``force_n``."""
    if theta_a_tilde <= 0.0 or not math.isfinite(theta_a_tilde):
        raise ValueError(f"θ̃a must be a positive finite number, got {theta_a_tilde!r}")
    return math.sqrt(force_n / theta_a_tilde) + theta_c_unit if force_n > 0.0 else theta_c_unit


class InverseActuator:
    """L_IVA for four motors with the PPM clamp, optionally adapted to battery voltage.

    ``voltage_compensation=False`` reproduces paper 000 (θ̃a fixed at the nominal
    voltage). With ``True``, θ̃a(u_z) follows the airframe's voltage law, so a
    sagging battery no longer reduces the loop gain.
    """

    __slots__ = ("_af", "_theta_c", "_u_hi", "voltage_compensation")

    def __init__(self, airframe: Airframe, voltage_compensation: bool = False) -> None:
        self._af = airframe
        self._theta_c = airframe.theta_c_unit
        self._u_hi = airframe.u_max_unit
        self.voltage_compensation = voltage_compensation

    def theta_a_tilde(self, battery_v: float) -> float:
        if not self.voltage_compensation:
            return self._af.theta_a_n_per_unit2
        if not (battery_v > 0.0 and math.isfinite(battery_v)):
            raise ValueError(
                f"battery voltage must be positive and finite for voltage compensation, "
                f"got {battery_v!r} V"
            )
        return self._af.theta_a(battery_v)

    def theta_b_tilde(self, battery_v: float) -> float:
        kappa = self._af.theta_b_nm_per_unit2 / self._af.theta_a_n_per_unit2
        return kappa * self.theta_a_tilde(battery_v)

    def command(self, forces_n: list[float], battery_v: float) -> np.ndarray:
        """Per-motor forces [N] → clamped PPM commands, shape (4,)."""
        inv_theta = 1.0 / self.theta_a_tilde(battery_v)
        tc = self._theta_c
        hi = self._u_hi
        out = [tc, tc, tc, tc]
        for i in range(4):
            f = forces_n[i]
            if f > 0.0:
                u = math.sqrt(f * inv_theta) + tc
                out[i] = u if u < hi else hi
        return np.array(out)

    def forces(self, ppm_unit: np.ndarray | list[float], battery_v: float) -> np.ndarray:
        """Thrust the model believes four PPM commands produce [N], shape (4,)."""
        th = self.theta_a_tilde(battery_v)
        return np.array([f_a(float(u), th, self._theta_c) for u in ppm_unit])
