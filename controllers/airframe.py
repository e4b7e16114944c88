"""Airframe description shared by the plant (sitl) and the controller design.

Defaults are paper 001 Table I (mass, arm, inertia) with paper 000's actuator
map F = θa(u_z)·(u − θc)², M = θb(u_z)·(u − θc)² on the PPM command u. Every
resolved unit slip of the seeds is a field here and is explained in
docs/model.md.

Frames: world NED, body FRD, attitude q_wxyz rotates body vectors into NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

FrameType = Literal["plus", "x"]


@dataclass(frozen=True)
class Airframe:
    mass_kg: float = 1.2
    gravity_m_s2: float = 9.81
    arm_length_m: float = 0.185
    inertia_kg_m2: tuple[float, float, float] = (8.623e-3, 8.631e-3, 1.615e-3)
    frame: FrameType = "plus"
    # Paper 000 §5.1: θ̃a, θ̃b at the nominal voltage. Units: the PPM command is
    # measured in "units" above θc on a 0..u_range scale (docs/model.md, slip S3).
    theta_a_n_per_unit2: float = 7.3e-4
    theta_b_nm_per_unit2: float = 8.7e-5
    theta_c_unit: float = 0.0
    u_range_unit: float = 100.0
    nominal_voltage_v: float = 12.0
    # θa(u_z) = θa·(u_z/U_nom)^k, θb likewise (docs/model.md, voltage law).
    voltage_exponent: float = 2.0
    # Paper 001 eq. 47 first-order ESC+motor lag, applied to the rotor-speed-like
    # quantity (u − θc) so that τ = 0 reproduces paper 000's static map exactly.
    motor_tau_s: float = 0.05
    # Quadratic body drag is absent from both seeds; zero keeps the papers' model.
    linear_drag_n_s_m: float = 0.0
    extra: dict[str, float] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.mass_kg <= 0 or self.arm_length_m <= 0 or min(self.inertia_kg_m2) <= 0:
            raise ValueError("airframe mass, arm length and inertia must be positive")
        if self.theta_a_n_per_unit2 <= 0 or self.theta_b_nm_per_unit2 <= 0:
            raise ValueError("actuator coefficients θa, θb must be positive")
        if self.u_range_unit <= 0:
            raise ValueError("u_range_unit must be positive")
        if self.motor_tau_s < 0:
            raise ValueError("motor_tau_s must be >= 0")
        if self.frame not in ("plus", "x"):
            raise ValueError(f"unknown frame {self.frame!r}; expected 'plus' or 'x'")

    # --- geometry -----------------------------------------------------------------
    def motor_positions_frd_m(self) -> np.ndarray:
        """Rotor hub positions in body FRD, shape (4, 3).

        plus: 1 front, 2 right, 3 back, 4 left (paper 000 eq. 2 numbering).
        x:    PX4 quad-X numbering: 1 front-right, 2 back-left, 3 front-left, 4 back-right.
        """
        arm = self.arm_length_m
        if self.frame == "plus":
            return np.array([[arm, 0, 0], [0, arm, 0], [-arm, 0, 0], [0, -arm, 0]], dtype=float)
        c = arm / math.sqrt(2.0)
        return np.array([[c, c, 0], [-c, -c, 0], [c, -c, 0], [-c, c, 0]], dtype=float)

    def motor_yaw_signs(self) -> np.ndarray:
        """Sign of each rotor's reaction torque about body +z (FRD, down).

        plus follows paper 000 eq. 2c, Σ(−1)^i M_i; x follows PX4 (1, 2 CCW; 3, 4 CW).
        """
        if self.frame == "plus":
            return np.array([-1.0, 1.0, -1.0, 1.0])
        return np.array([1.0, 1.0, -1.0, -1.0])

    def allocation_matrix(self, voltage_v: float | None = None) -> np.ndarray:
        """Map per-motor thrusts [N] to [T_n, τx, τy, τz] (T positive up, τ in FRD).

        The yaw row uses κ = θb/θa, the torque per newton of thrust.
        """
        pos = self.motor_positions_frd_m()
        kappa = self.theta_b_nm_per_unit2 / self.theta_a_n_per_unit2
        # Thrust acts along −z_body: τ = r × (0, 0, −F) = (−r_y F, r_x F, 0).
        return np.vstack([np.ones(4), -pos[:, 1], pos[:, 0], kappa * self.motor_yaw_signs()])

    # --- actuator ------------------------------------------------------------------
    def voltage_factor(self, voltage_v: float) -> float:
        return (voltage_v / self.nominal_voltage_v) ** self.voltage_exponent

    def theta_a(self, voltage_v: float) -> float:
        return self.theta_a_n_per_unit2 * self.voltage_factor(voltage_v)

    def theta_b(self, voltage_v: float) -> float:
        return self.theta_b_nm_per_unit2 * self.voltage_factor(voltage_v)

    @property
    def u_min_unit(self) -> float:
        return self.theta_c_unit

    @property
    def u_max_unit(self) -> float:
        return self.theta_c_unit + self.u_range_unit

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    def hover_command_unit(self, voltage_v: float | None = None) -> float:
        """PPM command that makes four motors carry the weight at ``voltage_v``."""
        v = self.nominal_voltage_v if voltage_v is None else voltage_v
        return self.theta_c_unit + math.sqrt(self.weight_n / 4.0 / self.theta_a(v))

    def max_thrust_n(self, voltage_v: float | None = None) -> float:
        v = self.nominal_voltage_v if voltage_v is None else voltage_v
        return 4.0 * self.theta_a(v) * self.u_range_unit**2


DEFAULT_AIRFRAME = Airframe()
