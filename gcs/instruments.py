"""What the instrument panel shows, computed from the vehicle model alone (no viser).

``read(model)`` gives one ``Instruments``: attitude, heading, altitude and vertical
speed, ground speed, distance and bearing to home, flight time, battery with its
level against the vehicle's ``BAT_LOW_THR`` / ``BAT_CRIT_THR``, GPS, link quality from
MAVLink sequence numbers, and a readiness line as QGroundControl shows it: "Ready to
fly", or the first failing pre-arm check (an unhealthy SYS_STATUS sensor, or the
vehicle's last "Preflight Fail" / "Arming denied" text).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.vehicle_model import VehicleModel
from mavcommon.dialect import mavlink2 as mavlink

# PX4's defaults, used until the vehicle's parameters arrive.
DEFAULT_BAT_LOW_THR = 0.15
DEFAULT_BAT_CRIT_THR = 0.07

# SYS_STATUS sensor bits in the order a pilot should hear about them.
SENSOR_NAMES: tuple[tuple[int, str], ...] = (
    (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, "gyro"),
    (mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL, "accelerometer"),
    (mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, "magnetometer"),
    (mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, "barometer"),
    (mavlink.MAV_SYS_STATUS_AHRS, "attitude estimate"),
    (mavlink.MAV_SYS_STATUS_SENSOR_GPS, "GPS"),
    (mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, "motor outputs"),
    (mavlink.MAV_SYS_STATUS_SENSOR_BATTERY, "battery"),
)
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK
PREFLIGHT_PREFIXES = ("preflight fail", "arming denied", "prearm")


class Level(enum.Enum):
    OK = "ok"
    LOW = "low"
    CRITICAL = "critical"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class Instruments:
    roll_deg: float
    pitch_deg: float
    heading_deg: float  # 0 = north, clockwise
    alt_rel_m: float
    climb_m_s: float  # up positive
    ground_speed_m_s: float
    home_distance_m: float
    home_bearing_deg: float  # from the vehicle to home, 0 = north
    flight_time_s: float
    battery_v: float
    battery_pct: float
    battery_level: Level
    gps_fix: str
    gps_sats: int
    gps_hdop: float
    packets_received: int
    packets_lost: int
    link_quality_pct: float
    ready: bool
    readiness: str
    estimator: str = "–"  # the filter's health, or "–" when the vehicle reports none
    estimator_level: Level = Level.UNKNOWN


def euler_deg(q_wxyz: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (deg) of a body-FRD-to-NED quaternion (ZYX, as PX4 reports)."""
    w, x, y, z = (float(v) for v in q_wxyz)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def _param(model: VehicleModel, name: str, default: float) -> float:
    e = model.params.get(name)
    return default if e is None else float(e.value)


def battery_level(pct: float, low_frac: float, crit_frac: float) -> Level:
    if not math.isfinite(pct):
        return Level.UNKNOWN
    frac = pct / 100.0
    if frac <= crit_frac:
        return Level.CRITICAL
    if frac <= low_frac:
        return Level.LOW
    return Level.OK


def readiness(model: VehicleModel) -> tuple[bool, str]:
    """(ready, line): "Ready to fly", or the first reason the vehicle would refuse to arm."""
    if not model.connected:
        return False, "No vehicle"
    if model.armed:
        return True, "Armed, flying" if model.in_air else "Armed"
    failing = [
        name
        for bit, name in SENSOR_NAMES
        if model.sensors_enabled & bit and not model.sensors_health & bit
    ]
    prearm_known = bool(model.sensors_enabled & PREARM_BIT)
    prearm_ok = bool(model.sensors_health & PREARM_BIT)
    if not model.sys_status_seen:
        return False, "Waiting for the vehicle's status"
    if failing:
        return False, f"Not ready: {failing[0]} unhealthy"
    if prearm_known and not prearm_ok:
        last = _last_preflight_text(model)
        return False, f"Not ready: {last}" if last else "Not ready: pre-arm checks failing"
    return True, "Ready to fly"


def _last_preflight_text(model: VehicleModel) -> str | None:
    for s in reversed(model.statustexts):
        if s.text.lower().startswith(PREFLIGHT_PREFIXES):
            return s.text
    return None


def read(model: VehicleModel) -> Instruments:
    roll, pitch, yaw = euler_deg(model.q_wxyz)
    vel = model.vel_ned_m_s
    pos = model.pos_ned_m
    home = model.home_ned_m
    dist, bearing = math.nan, math.nan
    if home is not None and np.all(np.isfinite(pos)):
        d_n, d_e = float(home[0] - pos[0]), float(home[1] - pos[1])
        dist = math.hypot(d_n, d_e)
        bearing = math.degrees(math.atan2(d_e, d_n)) % 360.0
    alt = model.rel_alt_m
    if not math.isfinite(alt) and np.all(np.isfinite(pos)):
        alt = -float(pos[2] - (home[2] if home is not None else 0.0))
    ready, line = readiness(model)
    low = _param(model, "BAT_LOW_THR", DEFAULT_BAT_LOW_THR)
    crit = _param(model, "BAT_CRIT_THR", DEFAULT_BAT_CRIT_THR)
    return Instruments(
        roll_deg=roll,
        pitch_deg=pitch,
        heading_deg=yaw % 360.0,
        alt_rel_m=alt,
        climb_m_s=-float(vel[2]),
        ground_speed_m_s=float(math.hypot(float(vel[0]), float(vel[1]))),
        home_distance_m=dist,
        home_bearing_deg=bearing,
        flight_time_s=model.flight_time_s,
        battery_v=model.battery_v,
        battery_pct=model.battery_pct,
        battery_level=battery_level(model.battery_pct, low, crit),
        gps_fix=model.gps_fix,
        gps_sats=model.gps_sats,
        gps_hdop=model.gps_hdop,
        packets_received=model.packets_received,
        packets_lost=model.packets_lost,
        link_quality_pct=model.link_quality_pct,
        ready=ready,
        readiness=line,
        **_estimator(model),
    )


def _estimator(model: VehicleModel) -> dict[str, Any]:
    if not model.estimator_seen:
        return {}
    problems = model.estimator_problems
    h, v = model.estimator_accuracy_m
    text = f"OK · ±{h:.1f} m / ±{v:.1f} m" if not problems else ", ".join(problems)
    err = model.est_error_ned_m
    if np.all(np.isfinite(err)):
        text += f" · {float(np.linalg.norm(err)):.2f} m off truth"
    return {"estimator": text, "estimator_level": Level.CRITICAL if problems else Level.OK}
