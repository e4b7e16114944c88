"""Plain data exchanged between the autopilot (modes) and the flight stack.

These are the only types the flight stack consumes, so a MAVLink offboard
message, a virtual stick and a scripted trajectory all arrive the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class VehicleEstimate:
    """What the flight stack knows of the vehicle (NED world, FRD body)."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    q_wxyz: np.ndarray
    rate_frd_rad_s: np.ndarray
    battery_v: float = 12.0


@dataclass(slots=True)
class RateSetpoint:
    """Paper 000's operator interface: thrust r0 and body-rate references r1..r3.

    ``thrust_01`` is the collective thrust as a fraction of maximum (0..1), the
    same scale as MAVLink SET_ATTITUDE_TARGET.thrust.
    """

    thrust_01: float
    rate_frd_rad_s: np.ndarray


@dataclass(slots=True)
class AttitudeSetpoint:
    q_wxyz: np.ndarray
    thrust_01: float
    yaw_rate_rad_s: float | None = None


@dataclass(slots=True)
class TrajectorySetpoint:
    """Position (NaN components are not controlled) with optional feed-forward.

    When a component of ``pos_ned_m`` is NaN, the matching velocity component is
    tracked instead; acceleration is always feed-forward only.
    """

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray | None = None
    acc_ned_m_s2: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    # ALTCTL-style flight: roll and pitch commanded directly (rad, FRD), the
    # horizontal position and velocity then ignored; vertical still tracked.
    tilt_rp_rad: tuple[float, float] | None = None


Setpoint = RateSetpoint | AttitudeSetpoint | TrajectorySetpoint
