"""The vehicle as the ground station knows it, built from telemetry alone.

Pure: ``handle(msg, t_s)`` folds one decoded message in and ``tick(t_s)``
ages the connection; no sockets, no viser. Times are the GCS clock (s).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.vehicle_clock import VehicleClock
from mavcommon import units
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.modes import MAIN_SUB_BY_LABEL, Px4Mode, describe_custom_mode
from mavcommon.params import ParamType, decode_param, encode_param
from mavcommon.params import same_param_value as same_param_value  # for gcs.commands
from mavcommon.severity import Severity

HEARTBEAT_TIMEOUT_S = 3.0
# Touching down faster than this is a crash, not a landing (PX4 lands at 0.7 m/s).
CRASH_SPEED_M_S = 3.0
IMPACT_WINDOW_S = 3.0  # the land detector takes a while to say ON_GROUND
STATUSTEXT_KEEP = 200
# WGS-84 equatorial radius: estimate-minus-truth is a few metres, so a local flat earth
# at the truth's latitude is exact to well under a millimetre.
EARTH_RADIUS_M = 6378137.0
# ESTIMATOR_STATUS_FLAGS a navigation solution needs, and the two that condemn it.
ESTIMATOR_NEEDED = {
    1: "attitude",
    2: "horizontal velocity",
    4: "vertical velocity",
    16: "horizontal position",
    32: "vertical position",
}
ESTIMATOR_FAULTS = {1024: "GPS glitch", 2048: "accelerometer error"}

# Modes a pilot may select from the mode list (the vehicle enters the rest itself).
SELECTABLE_MODES = tuple(
    m.label
    for m in (
        Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ACRO, Px4Mode.ALTCTL, Px4Mode.POSCTL,
        Px4Mode.OFFBOARD, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_MISSION, Px4Mode.AUTO_RTL,
        Px4Mode.AUTO_LAND, Px4Mode.AUTO_TAKEOFF,
    )
)  # fmt: skip

LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
GPS_FIX = {0: "NO_GPS", 1: "NO_FIX", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK_FLOAT", 6: "RTK_FIXED"}

# Names gcs.view and gcs.commands still import from here; the definitions are mavcommon's.
SEVERITY_WARNING = Severity.WARNING
PARAM_TYPE_INT32 = ParamType.INT32
PARAM_TYPE_REAL32 = ParamType.REAL32
param_to_wire = encode_param


def encode_px4_mode(name: str) -> tuple[int, int]:
    """(main, sub) of a mode named as ground stations print it (``AUTO.LOITER``)."""
    try:
        return MAIN_SUB_BY_LABEL[name]
    except KeyError:
        labels = ", ".join(MAIN_SUB_BY_LABEL)
        raise ValueError(f"unknown PX4 mode {name!r}; choose one of {labels}") from None


class TimeSeries:
    """Fixed-capacity ring buffer of (t, values) kept for a time window."""

    def __init__(self, n_values: int, window_s: float = 60.0, capacity: int = 6000) -> None:
        self.window_s = window_s
        self._t: deque[float] = deque(maxlen=capacity)
        self._v: deque[tuple[float, ...]] = deque(maxlen=capacity)
        self.n_values = n_values

    def append(self, t_s: float, values: tuple[float, ...]) -> None:
        if len(values) != self.n_values:
            raise ValueError(f"expected {self.n_values} values, got {len(values)}")
        self._t.append(t_s)
        self._v.append(values)
        while self._t and self._t[0] < t_s - self.window_s:
            self._t.popleft()
            self._v.popleft()

    def __len__(self) -> int:
        return len(self._t)

    def arrays(self, last_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(t, values[n, k]) for the last ``last_s`` seconds (all kept data if None)."""
        t = np.fromiter(self._t, float, len(self._t))
        v = np.array(self._v, dtype=float).reshape(len(t), self.n_values)
        if last_s is not None and len(t):
            keep = t >= t[-1] - last_s
            t, v = t[keep], v[keep]
        return t, v


@dataclass
class StatusText:
    t_s: float
    severity: int
    text: str

    @property
    def severity_name(self) -> str:
        return Severity(self.severity).name if 0 <= self.severity <= Severity.DEBUG else "?"


@dataclass
class ParamEntry:
    name: str
    value: float | int
    param_type: int
    index: int
    t_s: float


@dataclass
class VehicleModel:
    """Everything known about one vehicle. ``sysid=None`` locks onto the first autopilot."""

    link_description: str = "link"
    sysid: int | None = None
    plot_window_s: float = 60.0
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S

    connected: bool = False
    ever_connected: bool = False
    last_heartbeat_s: float = -math.inf
    autopilot: int = 0
    vehicle_type: int = 0
    armed: bool = False
    mode: str = "UNKNOWN"
    custom_mode: int = 0
    system_status: int = 0
    landed_state: str = "UNDEFINED"
    battery_v: float = math.nan
    battery_pct: float = math.nan
    gps_fix: str = "NO_GPS"
    gps_sats: int = 0
    gps_hdop: float = math.nan
    # SYS_STATUS sensor bitmasks (MAV_SYS_STATUS_SENSOR): present, enabled, healthy.
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    sys_status_seen: bool = False
    first_seen_s: float | None = None  # the vehicle's first message: the log's T+0
    crash_speed_m_s: float | None = None  # the descent speed of the last crash, if any
    _descent: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=200))
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    rel_alt_m: float = math.nan
    q_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    rate_frd_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    motor_cmd_01: np.ndarray = field(default_factory=lambda: np.zeros(4))
    home_lat_deg: float = math.nan
    home_lon_deg: float = math.nan
    home_alt_amsl_m: float = math.nan
    home_ned_m: np.ndarray | None = None
    mission_seq: int = -1
    mission_total: int = 0
    mission_state: int = 0
    mission_reached_seq: int = -1
    armed_since_s: float | None = None
    flight_time_s: float = 0.0
    # What the GCS is currently asking for (filled by the command sources).
    setpoint_pos_ned_m: np.ndarray | None = None
    setpoint_rate_frd_rad_s: np.ndarray | None = None
    active_source: str = "none"

    statustexts: deque[StatusText] = field(default_factory=lambda: deque(maxlen=STATUSTEXT_KEEP))
    params: dict[str, ParamEntry] = field(default_factory=dict)
    param_count: int = 0
    msg_counts: dict[str, int] = field(default_factory=dict)
    # Link quality from MAVLink sequence numbers, per sending component of the vehicle.
    packets_received: int = 0
    packets_lost: int = 0
    _last_seq: dict[int, int] = field(default_factory=dict)
    # The autopilot's boot clock (its telemetry's time_boot_ms), which offboard
    # trajectories are paced by.
    vehicle_clock: VehicleClock = field(default_factory=VehicleClock)
    # The navigation filter's own report (ESTIMATOR_STATUS) and, from a simulator, the
    # truth it estimates (SIM_STATE): the truth in the local frame is the estimate minus
    # estimate-minus-truth, taken between the two geodetic positions.
    estimator_seen: bool = False
    estimator_flags: int = 0
    estimator_ratios: dict[str, float] = field(default_factory=dict)
    estimator_accuracy_m: tuple[float, float] = (math.nan, math.nan)  # horizontal, vertical
    truth_pos_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    truth_q_wxyz: np.ndarray | None = None
    est_error_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    _global_t_s: float = math.nan

    def __post_init__(self) -> None:
        w = self.plot_window_s
        self.series_rates = TimeSeries(6, w)  # p q r measured, p q r setpoint
        self.series_attitude = TimeSeries(3, w)  # roll pitch yaw (rad)
        self.series_position = TimeSeries(6, w)  # n e d measured, n e d reference
        self.series_motors = TimeSeries(4, w)
        self.series_battery = TimeSeries(2, w)  # V, %
        self.series_est_error = TimeSeries(4, w)  # |Δ|, Δn, Δe, Δd: estimate − truth (m)

    # -- state -----------------------------------------------------------------------

    @property
    def connection_text(self) -> str:
        if self.connected:
            return f"connected to system {self.sysid}"
        if self.ever_connected:
            return f"vehicle {self.sysid} lost (no heartbeat for {self.heartbeat_timeout_s:.0f} s)"
        return f"waiting for vehicle on {self.link_description}"

    def tick(self, t_s: float) -> None:
        if self.connected and t_s - self.last_heartbeat_s > self.heartbeat_timeout_s:
            self.connected = False
        if self.armed_since_s is not None:
            self.flight_time_s = t_s - self.armed_since_s

    def new_statustexts(self, since_s: float) -> list[StatusText]:
        return [s for s in self.statustexts if s.t_s > since_s]

    # -- messages --------------------------------------------------------------------

    def handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            if self.sysid is None and msg.get_srcComponent() == 1:
                self.sysid = src
        if self.sysid is None or src != self.sysid:
            return
        self.msg_counts[kind] = self.msg_counts.get(kind, 0) + 1
        if self.first_seen_s is None:
            self.first_seen_s = t_s
        self._count_seq(msg.get_srcComponent(), msg.get_seq())
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
            self.vehicle_clock.observe(boot_ms / 1000.0, t_s)
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(msg, t_s)

    def _count_seq(self, compid: int, seq: int) -> None:
        self.packets_received += 1
        last = self._last_seq.get(compid)
        self._last_seq[compid] = seq
        if last is None:
            return
        gap = (seq - last - 1) % 256
        # A jump of more than half the counter is a reordered or repeated frame, not a
        # loss of 128+ frames in a row (which the heartbeat timeout reports instead).
        if gap < 128:
            self.packets_lost += gap

    @property
    def link_quality_pct(self) -> float:
        """Received / (received + lost) from sequence numbers; NaN before any packet."""
        total = self.packets_received + self.packets_lost
        return math.nan if total == 0 else 100.0 * self.packets_received / total

    def _on_heartbeat(self, m: Any, t_s: float) -> None:
        if m.get_srcComponent() != 1:
            return
        self.connected = True
        self.ever_connected = True
        self.last_heartbeat_s = t_s
        self.autopilot = m.autopilot
        self.vehicle_type = m.type
        self.system_status = m.system_status
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed and not self.armed:
            self.armed_since_s = t_s
            self.flight_time_s = 0.0
        elif not armed:
            self.armed_since_s = None
        self.armed = armed
        if m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.custom_mode = m.custom_mode
            self.mode = describe_custom_mode(m.custom_mode)

    def _on_sys_status(self, m: Any, t_s: float) -> None:
        self.sys_status_seen = True
        self.sensors_present = int(m.onboard_control_sensors_present)
        self.sensors_enabled = int(m.onboard_control_sensors_enabled)
        self.sensors_health = int(m.onboard_control_sensors_health)
        if m.voltage_battery != units.UINT16_MAX and math.isnan(self.battery_v):
            self.battery_v = units.mv_to_v(m.voltage_battery)
        if m.battery_remaining >= 0 and math.isnan(self.battery_pct):
            self.battery_pct = float(m.battery_remaining)

    def _on_battery_status(self, m: Any, t_s: float) -> None:
        cells = []
        for v in m.voltages:
            if v == units.UINT16_MAX:
                break
            cells.append(v)
        if cells:
            self.battery_v = units.mv_to_v(sum(cells))
        self.battery_pct = float(m.battery_remaining) if m.battery_remaining >= 0 else math.nan
        self.series_battery.append(t_s, (self.battery_v, self.battery_pct))

    def _on_gps_raw_int(self, m: Any, t_s: float) -> None:
        self.gps_fix = GPS_FIX.get(m.fix_type, str(m.fix_type))
        self.gps_sats = m.satellites_visible if m.satellites_visible != 255 else 0
        self.gps_hdop = m.eph / 100.0 if m.eph != units.UINT16_MAX else math.nan

    def _on_extended_sys_state(self, m: Any, t_s: float) -> None:
        if m.landed_state != 0:  # UNDEFINED keeps the previous value, as MAVSDK
            new = LANDED_STATES.get(m.landed_state, str(m.landed_state))
            if new == "ON_GROUND" and self.landed_state in ("IN_AIR", "LANDING"):
                self._check_impact(t_s)
            self.landed_state = new

    def _check_impact(self, t_s: float) -> None:
        """A touch-down after a fast descent is reported as the crash it is."""
        recent = [vz for t, vz in self._descent if t >= t_s - IMPACT_WINDOW_S]
        peak = max(recent, default=0.0)
        if peak > CRASH_SPEED_M_S:
            self.crash_speed_m_s = peak
            text = f"Crash: hit the ground at {peak:.1f} m/s (seen by the ground station)"
            self.statustexts.append(StatusText(t_s, int(Severity.CRITICAL), text))

    def _on_local_position_ned(self, m: Any, t_s: float) -> None:
        self.pos_ned_m = np.array([m.x, m.y, m.z])
        self.vel_ned_m_s = np.array([m.vx, m.vy, m.vz])
        self._descent.append((t_s, float(m.vz)))
        ref = self.setpoint_pos_ned_m
        r = ref if ref is not None else np.full(3, np.nan)
        self.series_position.append(t_s, (m.x, m.y, m.z, float(r[0]), float(r[1]), float(r[2])))

    def _on_global_position_int(self, m: Any, t_s: float) -> None:
        self.lat_deg = units.e7_to_deg(m.lat)
        self.lon_deg = units.e7_to_deg(m.lon)
        self.alt_amsl_m = units.mm_to_m(m.alt)
        self.rel_alt_m = units.mm_to_m(m.relative_alt)
        self._global_t_s = t_s

    def _on_sim_state(self, m: Any, t_s: float) -> None:
        lat, lon, alt = float(m.lat), float(m.lon), float(m.alt)
        lat_int = getattr(m, "lat_int", 0) or 0
        if lat_int:  # the degE7 integers carry more digits than the float32 degrees
            lat, lon = units.e7_to_deg(lat_int), units.e7_to_deg(m.lon_int)
        self.truth_q_wxyz = np.array([m.q1, m.q2, m.q3, m.q4], dtype=float)
        if not (math.isfinite(self.lat_deg) and np.all(np.isfinite(self.pos_ned_m))):
            return
        # The estimate was received a moment before (its own stream): carried forward on
        # its velocity to this instant, so a fast vehicle's stream phase is not an error.
        age_s = t_s - self._global_t_s if math.isfinite(self._global_t_s) else 0.0
        ahead = np.nan_to_num(self.vel_ned_m_s) * min(max(age_s, 0.0), 0.2)
        rad = math.pi / 180.0
        err = np.array(
            [
                (self.lat_deg - lat) * rad * EARTH_RADIUS_M + ahead[0],
                (self.lon_deg - lon) * rad * EARTH_RADIUS_M * math.cos(lat * rad) + ahead[1],
                -(self.alt_amsl_m - alt) + ahead[2],
            ]
        )
        self.est_error_ned_m = err
        self.truth_pos_ned_m = self.pos_ned_m + ahead - err
        e = err.tolist()
        self.series_est_error.append(t_s, (float(np.linalg.norm(err)), e[0], e[1], e[2]))

    def _on_estimator_status(self, m: Any, t_s: float) -> None:
        self.estimator_seen = True
        self.estimator_flags = int(m.flags)
        self.estimator_ratios = {
            "vel": float(m.vel_ratio),
            "pos": float(m.pos_horiz_ratio),
            "hgt": float(m.pos_vert_ratio),
            "mag": float(m.mag_ratio),
        }
        self.estimator_accuracy_m = (float(m.pos_horiz_accuracy), float(m.pos_vert_accuracy))

    @property
    def estimator_problems(self) -> list[str]:
        """What the filter says is wrong: solutions missing, faults raised, innovations
        failing their gate (a test ratio above 1, as PX4's EKF2 rejects them)."""
        if not self.estimator_seen:
            return []
        flags = self.estimator_flags
        out = [f"no {name}" for bit, name in ESTIMATOR_NEEDED.items() if not flags & bit]
        out += [name for bit, name in ESTIMATOR_FAULTS.items() if flags & bit]
        out += [f"{k} test ratio {v:.1f}" for k, v in self.estimator_ratios.items() if v > 1.0]
        return out

    def _on_attitude_quaternion(self, m: Any, t_s: float) -> None:
        self.q_wxyz = np.array([m.q1, m.q2, m.q3, m.q4])
        self.rate_frd_rad_s = np.array([m.rollspeed, m.pitchspeed, m.yawspeed])
        sp = self.setpoint_rate_frd_rad_s
        s = sp if sp is not None else np.full(3, np.nan)
        self.series_rates.append(
            t_s, (m.rollspeed, m.pitchspeed, m.yawspeed, float(s[0]), float(s[1]), float(s[2]))
        )

    def _on_attitude(self, m: Any, t_s: float) -> None:
        self.series_attitude.append(t_s, (m.roll, m.pitch, m.yaw))

    def _on_actuator_output_status(self, m: Any, t_s: float) -> None:
        n = max(1, min(int(m.active), len(m.actuator)))
        self.motor_cmd_01 = np.array(m.actuator[:n], dtype=float)
        if n >= 4:
            self.series_motors.append(t_s, tuple(float(x) for x in m.actuator[:4]))

    def _on_home_position(self, m: Any, t_s: float) -> None:
        self.home_lat_deg = units.e7_to_deg(m.latitude)
        self.home_lon_deg = units.e7_to_deg(m.longitude)
        self.home_alt_amsl_m = units.mm_to_m(m.altitude)
        self.home_ned_m = np.array([m.x, m.y, m.z])

    def _on_mission_current(self, m: Any, t_s: float) -> None:
        self.mission_seq = m.seq
        self.mission_total = getattr(m, "total", 0) or 0
        self.mission_state = getattr(m, "mission_state", 0) or 0

    def _on_mission_item_reached(self, m: Any, t_s: float) -> None:
        self.mission_reached_seq = m.seq

    def _on_statustext(self, m: Any, t_s: float) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        self.statustexts.append(StatusText(t_s, int(m.severity), text.rstrip("\x00")))

    def _on_param_value(self, m: Any, t_s: float) -> None:
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode()
        name = name.rstrip("\x00")
        value = decode_param(m.param_type, m.param_value)
        self.params[name] = ParamEntry(name, value, m.param_type, m.param_index, t_s)
        self.param_count = m.param_count

    @property
    def has_home(self) -> bool:
        return not math.isnan(self.home_lat_deg)

    @property
    def in_air(self) -> bool:
        return self.landed_state in ("IN_AIR", "TAKEOFF", "LANDING")
