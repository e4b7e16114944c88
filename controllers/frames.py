"""Rotations and frame conversions, the one place where they are defined.

Conventions: world NED, body FRD, quaternions q_wxyz (Hamilton, w first) that
rotate body vectors into the world, Euler angles ZYX (yaw ψ, pitch θ, roll φ).
viser's +Z-up world is ENU-like (x east, y north, z up): ``ned_to_enu`` converts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Vec3 = Sequence[float] | np.ndarray
Quat = Sequence[float] | np.ndarray


def quat_normalize(q: Quat) -> np.ndarray:
    a = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(a))
    if not math.isfinite(n) or n == 0.0:
        raise ValueError("quaternion has zero or non-finite norm")
    return a / n


def quat_multiply(a: Quat, b: Quat) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: Quat) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quat_to_rotmat(q: Quat) -> np.ndarray:
    """Rotation matrix R (body → world) of a unit quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler(q: Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad, ZYX; pitch is clamped at ±90° (gimbal lock)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def ned_to_enu(v_ned: Vec3) -> np.ndarray:
    """NED vector to ENU (viser's +Z-up world): (n, e, d) → (e, n, −d)."""
    return np.array([v_ned[1], v_ned[0], -v_ned[2]], dtype=float)


def enu_to_ned(v_enu: Vec3) -> np.ndarray:
    return np.array([v_enu[1], v_enu[0], -v_enu[2]], dtype=float)


# Rotation taking NED world vectors to ENU: x_enu = _NED_TO_ENU @ x_ned.
_Q_NED_TO_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
# Body FRD to body FLU (x forward, y left, z up) is a π rotation about x.
_Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def quat_frd_ned_to_flu_enu(q_wxyz: Quat) -> np.ndarray:
    """Attitude of an FRD body in NED → attitude of the same body as FLU in ENU."""
    return quat_multiply(quat_multiply(_Q_NED_TO_ENU, q_wxyz), _Q_FLU_TO_FRD)
