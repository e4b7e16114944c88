"""The flight logger: which topic to write when, one ULog per flight (sans-I/O).

``FlightLogger.update`` takes the vehicle's status snapshot of each control tick; from
arming to disarming (PX4's ``SDLOG_MODE`` 0) it writes the topics of ``sitl.ulog.topics``
when they fall due, the parameters at the start and every later change, and each
STATUSTEXT as a logged string. Timestamps are simulation-clock microseconds, so a flight
logged at x10 is byte for byte the one logged at x1. The logger never opens a file: a
``LogSink`` hands it a binary file object when a flight starts and takes it back at the
end.

Per tick the logger compares a few fields (arming, mode, landed state) and returns
unless a topic is due; values are packed straight from the snapshot with precompiled
structs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import BinaryIO, Protocol

from sitl.geo import geo_to_ned
from sitl.params import ParamDef, ParamType
from sitl.ulog import topics as tp
from sitl.ulog.writer import ULogWriter
from sitl.vehicle_api import FlightMode, GeoPoint, LandedState, VehicleStatus

log = logging.getLogger(__name__)

NAN = math.nan
INF = math.inf
G_M_S2 = 9.80665
SYNC_INTERVAL_US = 1_000_000
PARAM_POLL_US = 200_000
# Texts sent this long before arming (the arming message itself, a take-off notice)
# belong to the flight and are written at its start.
PRE_ARM_TEXT_US = 1_000_000
MAX_PENDING_TEXTS = 16
# A simulated receiver as good as the one telemetry reports (HDOP 0.8, VDOP 1.2).
GPS_EPH_M, GPS_EPV_M = 0.4, 0.6
GPS_HDOP, GPS_VDOP = 0.8, 1.2
PWM_MIN_US, PWM_MAX_US = 1000.0, 2000.0

# estimator_status bits (PX4 msg/EstimatorStatus.msg).
CS_TILT_ALIGN, CS_YAW_ALIGN, CS_GNSS_POS, CS_IN_AIR, CS_BARO_HGT, CS_GNSS_VEL = 0, 1, 2, 7, 9, 44
GPS_CHECK_FAIL_GPS_FIX, GPS_CHECK_FAIL_MIN_SAT_COUNT = 0, 1
MIN_SATELLITES = 6
_SOLUTION_NO_GPS = 0b100101  # attitude, vertical velocity, vertical position
_SOLUTION_GPS = 0b1000111111  # + horizontal velocity and position, absolute position possible

BATTERY_WARNING_NONE, BATTERY_WARNING_LOW, BATTERY_WARNING_CRITICAL = 0, 1, 2
BATTERY_WARNING_EMERGENCY = 3


@dataclass(frozen=True, slots=True)
class ControlSample:
    """The flight stack's last outputs; None where that stage did not run."""

    q_d_wxyz: tuple[float, float, float, float] | None
    yaw_rate_sp_rad_s: float
    rates_sp_frd_rad_s: tuple[float, float, float] | None
    thrust_01: float


NO_CONTROL = ControlSample(None, 0.0, None, 0.0)


@dataclass(frozen=True, slots=True)
class LogInfo:
    """What the log says of the system, fixed for a run."""

    sysid: int
    compid: int
    local_origin: GeoPoint  # the geodetic point at NED (0, 0, 0)
    # UTC at simulation time 0, in µs; None when unknown (GPS time is then logged as 0).
    utc_at_sim_zero_us: int | None
    ver_sw: str  # the software's own version string
    ver_sw_release: int  # PX4-style 0xAABBCCTT of the PX4 release the vehicle behaves as
    sys_toolchain: str = ""
    sys_toolchain_ver: str = ""
    boot_lines: tuple[str, ...] = ()


class ParamSource(Protocol):
    """The parameter store as the logger reads it (``sitl.params.ParamStore`` fits)."""

    def __iter__(self) -> Iterator[ParamDef]: ...

    def as_dict(self) -> dict[str, float | int]: ...


class LogSink(Protocol):
    """Where logs go: a file object per flight, returned when the flight ends."""

    def open_log(self, start_utc_us: int | None) -> BinaryIO: ...

    def close_log(self, f: BinaryIO) -> None: ...


def _ulog_param_type(d: ParamDef) -> str:
    return "int32_t" if d.type is ParamType.INT32 else "float"


def _rotate(q: list[float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """v rotated by the unit quaternion q (w, x, y, z): body FRD -> NED."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def _status_key(s: VehicleStatus) -> tuple:
    """What vehicle_status shows of a snapshot: a change is published at once."""
    return (s.armed, s.mode, s.failsafe, s.prearm_ok)


def _yaw(q: list[float] | tuple[float, ...]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class _Sub:
    """One subscription: its packer, schedule and the content it last wrote."""

    __slots__ = ("build", "interval_us", "key", "msg_id", "name", "next_us", "pack")

    def __init__(self, topic: tp.Topic, msg_id: int, build: Callable[..., tuple | None]) -> None:
        self.name = topic.name
        self.msg_id = msg_id
        self.pack = topic.format.struct.pack
        self.build = build
        self.interval_us = topic.interval_us
        self.next_us = 0
        self.key: object = None


class FlightLogger:
    """Writes one ULog per flight (arming to disarming) into files a ``LogSink`` provides."""

    def __init__(
        self,
        info: LogInfo,
        params: ParamSource,
        sink: LogSink,
        control: Callable[[], ControlSample] | None = None,
        topics: Iterable[tp.Topic] = tp.TOPICS,
    ) -> None:
        self.info = info
        self._params = params
        self._sink = sink
        self._control = control or (lambda: NO_CONTROL)
        self._topics = tuple(topics)
        self._defs = {d.name: d for d in params}
        self._builders: Mapping[str, Callable[..., tuple | None]] = {
            "sensor_combined": self._sensor_combined,
            "vehicle_attitude": self._vehicle_attitude,
            "vehicle_angular_velocity": self._vehicle_angular_velocity,
            "vehicle_local_position": self._vehicle_local_position,
            "vehicle_global_position": self._vehicle_global_position,
            "vehicle_gps_position": self._vehicle_gps_position,
            "vehicle_attitude_setpoint": self._vehicle_attitude_setpoint,
            "vehicle_rates_setpoint": self._vehicle_rates_setpoint,
            "vehicle_local_position_setpoint": self._vehicle_local_position_setpoint,
            "trajectory_setpoint": self._trajectory_setpoint,
            "actuator_outputs": self._actuator_outputs,
            "actuator_motors": self._actuator_motors,
            "battery_status": self._battery_status,
            "estimator_status": self._estimator_status,
            "vehicle_status": self._vehicle_status,
            "vehicle_land_detected": self._vehicle_land_detected,
            "home_position": self._home_position,
        }
        unknown = [t.name for t in self._topics if t.name not in self._builders]
        if unknown:
            raise ValueError(f"no builder for topics {unknown}")
        self._writer: ULogWriter | None = None
        self._file: BinaryIO | None = None
        self._subs: list[_Sub] = []
        self._every_tick: list[_Sub] = []
        self._scheduled: list[_Sub] = []
        self._status_sub: _Sub | None = None
        self._land_sub: _Sub | None = None
        self._next_due_us = 0
        self._next_sync_us = 0
        self._next_param_us = 0
        self._param_values: dict[str, float | int] = {}
        self._pending_texts: list[tuple[int, int, str]] = []
        self._t_us = 0
        self._last_t_us = -1
        # Flight state the snapshot does not carry, observed tick by tick.
        self._armed = False
        self._armed_time_us = 0
        self._takeoff_time_us = 0
        self._mode: FlightMode | None = None
        self._mode_since_us = 0
        self._landed: LandedState | None = None
        self._prev_rate: list[float] | None = None
        self._prev_rate_us = 0
        self._prev_tick_us = 0
        self._home_updates = 0
        self._log_start_us = -1
        self._home_key: tuple[float, float, float] | None = None
        self._control_cache: ControlSample | None = None
        self._skip_flight = False  # a log that failed is not restarted before disarming
        self.flights_logged = 0
        self.error = ""

    # -- public ------------------------------------------------------------------------

    @property
    def active(self) -> bool:
        return self._writer is not None

    @property
    def bytes_written(self) -> int:
        return self._writer.bytes_written if self._writer is not None else 0

    def wants(self, t_us: int, armed: bool, mode: FlightMode, landed: LandedState) -> bool:
        """Whether ``update`` needs this tick's snapshot: always while a flight is logged
        or when arming, mode or landed state changed; otherwise the tick is only noted, so
        the first sample after arming carries the true interval since the tick before."""
        if (
            self._writer is not None
            or armed != self._armed
            or mode is not self._mode
            or landed is not self._landed
        ):
            return True
        if t_us > self._last_t_us:
            self._t_us = self._prev_tick_us = t_us
        return False

    def update(self, s: VehicleStatus) -> None:
        """One control tick's snapshot: start, continue or end the flight's log."""
        t_us = round(s.t_s * 1e6)
        if t_us <= self._last_t_us:
            return  # a second snapshot of the same tick adds nothing
        self._last_t_us = t_us
        self._t_us = t_us
        armed = s.armed
        if armed != self._armed:
            self._armed = armed
            if armed:
                self._armed_time_us = t_us
                self._takeoff_time_us = 0
        if s.mode is not self._mode:
            self._mode = s.mode
            self._mode_since_us = t_us
        if s.landed_state is not self._landed:
            self._landed = s.landed_state
            if s.landed_state is LandedState.IN_AIR and not self._takeoff_time_us and armed:
                self._takeoff_time_us = t_us
        if self._writer is None:
            if not armed:
                self._skip_flight = False
            elif not self._skip_flight:
                self._start(s, t_us)
            self._prev_tick_us = t_us
            return
        try:
            if not armed:
                self._write_all(s, t_us, (tp.VEHICLE_STATUS.name, tp.VEHICLE_LAND_DETECTED.name))
                self._stop()
            else:
                self._tick(s, t_us)
        except OSError as exc:
            self._fail(exc)
        self._prev_tick_us = t_us

    def text(self, severity: int, text: str, t_us: int | None = None) -> None:
        """A STATUSTEXT the vehicle sent: an 'L' message while a flight is logged."""
        t = self._t_us if t_us is None else t_us
        level = min(max(int(severity), 0), 7)
        if self._writer is None:
            self._pending_texts.append((t, level, text))
            del self._pending_texts[:-MAX_PENDING_TEXTS]
            return
        try:
            self._writer.write_logging(level, max(t, 0), text)
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        """The vehicle stops: end the flight's log as it stands."""
        if self._writer is not None:
            try:
                self._stop()
            except OSError as exc:
                self._fail(exc)

    def flush(self) -> None:
        """Make everything written so far readable from the file (a log being listed)."""
        if self._writer is not None:
            try:
                self._writer.flush()
            except OSError as exc:
                self._fail(exc)

    # -- start / stop ------------------------------------------------------------------

    def _start(self, s: VehicleStatus, t_us: int) -> None:
        info = self.info
        utc = None if info.utc_at_sim_zero_us is None else info.utc_at_sim_zero_us + t_us
        try:
            f = self._sink.open_log(utc)
        except OSError as exc:
            self.error = f"cannot open a log file: {exc}"
            log.warning("flight log: %s", self.error)
            self._skip_flight = True
            return
        self._file = f
        try:
            w = ULogWriter(f, t_us)
            self._writer = w
            self._definitions(w)
            self._subs = []
            for topic in self._topics:
                w.add_format(topic.format)
            self._write_parameters(w)
            for topic in self._topics:
                self._subs.append(_Sub(topic, w.add_logged(topic.name), self._builders[topic.name]))
            by_name = {sub.name: sub for sub in self._subs}
            self._every_tick = [sub for sub in self._subs if sub.interval_us == 0]
            self._scheduled = [sub for sub in self._subs if sub.interval_us > 0]
            self._status_sub = by_name.get(tp.VEHICLE_STATUS.name)
            self._land_sub = by_name.get(tp.VEHICLE_LAND_DETECTED.name)
            for when, level, text in self._pending_texts:
                if t_us - when <= PRE_ARM_TEXT_US:
                    w.write_logging(level, t_us, text)
            self._pending_texts.clear()
            self._prev_rate = None
            self._control_cache = None
            self._log_start_us = t_us
            self._write_all(s, t_us, None)
            self._next_sync_us = t_us + SYNC_INTERVAL_US
            self._next_param_us = t_us + PARAM_POLL_US
        except OSError as exc:
            self._fail(exc)

    def _definitions(self, w: ULogWriter) -> None:
        info = self.info
        # As PX4's logger writes them (write_version), with this vehicle's values.
        w.add_info("sys_name", "PX4")
        w.add_info("ver_hw", "PX4_SITL")
        w.add_info("ver_sw", info.ver_sw)
        w.add_info_value("uint32_t", "ver_sw_release", info.ver_sw_release)
        w.add_info("sys_os_name", "Linux")
        if info.sys_toolchain:
            w.add_info("sys_toolchain", info.sys_toolchain)
        if info.sys_toolchain_ver:
            w.add_info("sys_toolchain_ver", info.sys_toolchain_ver)
        # PX4 prints the board's UID as 32-bit words in hex; this vehicle's is the same
        # 64-bit UID AUTOPILOT_VERSION reports ("QSIM" and the system id), zero-padded.
        w.add_info("sys_uuid", f"{0x5153494D:08X}{0:08X}{info.sysid:08X}")
        w.add_info_value("int32_t", "time_ref_utc", 0)  # SDLOG_UTC_OFFSET 0, in seconds
        for i, line in enumerate(info.boot_lines):
            w.add_info_multiple("boot_console_output", line + "\n", continued=i > 0)

    def _write_parameters(self, w: ULogWriter) -> None:
        values = self._params.as_dict()
        for name, value in values.items():
            d = self._defs.get(name)
            if d is not None:
                w.add_parameter(name, _ulog_param_type(d), value)
        self._param_values = values

    def _stop(self) -> None:
        w, f = self._writer, self._file
        self._writer = None
        self._file = None
        self._subs = self._every_tick = self._scheduled = []
        self._status_sub = self._land_sub = None
        if w is not None:
            w.write_sync()
            self.flights_logged += 1
            try:
                w.flush()
            finally:
                if f is not None:
                    self._sink.close_log(f)
        elif f is not None:
            self._sink.close_log(f)

    def _fail(self, exc: OSError) -> None:
        self.error = f"flight log stopped: {exc}"
        log.warning("%s", self.error)
        self._skip_flight = True
        if self._writer is not None:
            try:
                self._writer.flush()  # keep what can still be kept
            except OSError:
                log.debug("flushing the failed log raised too", exc_info=True)
        f = self._file
        self._writer = None
        self._file = None
        self._subs = self._every_tick = self._scheduled = []
        self._status_sub = self._land_sub = None
        if f is not None:
            try:
                self._sink.close_log(f)
            except OSError:
                log.debug("closing the failed log raised too", exc_info=True)

    # -- scheduling --------------------------------------------------------------------

    def _tick(self, s: VehicleStatus, t_us: int) -> None:
        w = self._writer
        assert w is not None
        self._control_cache = None
        for sub in self._every_tick:
            values = sub.build(s, t_us)
            if values is not None:
                w.write_data(sub.msg_id, sub.pack(*values))
        # vehicle_status and vehicle_land_detected are published on change: log them now.
        st, ld = self._status_sub, self._land_sub
        if st is not None and _status_key(s) != st.key:
            st.next_us = self._next_due_us = t_us
        if ld is not None and s.landed_state is not ld.key:
            ld.next_us = self._next_due_us = t_us
        if t_us >= self._next_param_us:
            self._next_param_us = t_us + PARAM_POLL_US
            self._log_param_changes(w)
        if t_us >= self._next_due_us:
            next_due = t_us + 10_000_000
            for sub in self._scheduled:
                if t_us >= sub.next_us:
                    self._emit(w, sub, s, t_us)
                    sub.next_us += sub.interval_us
                    if sub.next_us <= t_us:
                        sub.next_us = t_us + sub.interval_us  # fell behind: no catch-up burst
                if sub.next_us < next_due:
                    next_due = sub.next_us
            self._next_due_us = next_due
        if t_us >= self._next_sync_us:
            self._next_sync_us += SYNC_INTERVAL_US
            w.write_sync()
            # A crash of the process loses at most a second of the flight.
            w.flush()

    def _write_all(self, s: VehicleStatus, t_us: int, names: tuple[str, ...] | None) -> None:
        """Write topics now, whatever their schedule (the first and last samples)."""
        w = self._writer
        assert w is not None
        self._control_cache = None
        for sub in self._subs:
            if names is None or sub.name in names:
                self._emit(w, sub, s, t_us)
                sub.next_us = t_us + sub.interval_us
        self._next_due_us = min((sub.next_us for sub in self._scheduled), default=t_us)

    def _emit(self, w: ULogWriter, sub: _Sub, s: VehicleStatus, t_us: int) -> None:
        values = sub.build(s, t_us)
        if sub is self._status_sub:
            sub.key = _status_key(s)
        elif sub is self._land_sub:
            sub.key = s.landed_state
        if values is not None:
            w.write_data(sub.msg_id, sub.pack(*values))

    def _log_param_changes(self, w: ULogWriter) -> None:
        values = self._params.as_dict()
        if values == self._param_values:
            return
        for name, value in values.items():
            if self._param_values.get(name) != value:
                d = self._defs.get(name)
                if d is not None:
                    w.add_parameter(name, _ulog_param_type(d), value)
        self._param_values = values

    def _ctl(self) -> ControlSample:
        c = self._control_cache
        if c is None:
            c = self._control_cache = self._control()
        return c

    # -- topic builders: values in the order of the topic's fields ---------------------

    def _gps_ok(self, s: VehicleStatus) -> bool:
        return s.gps_fix_type >= 3

    def _sensor_combined(self, s: VehicleStatus, t: int) -> tuple:
        g = s.rate_frd_rad_s.tolist()
        a = s.accel_frd_m_s2.tolist()
        dt = t - self._prev_tick_us if 0 < t - self._prev_tick_us < 1_000_000 else 0
        return (t, g[0], g[1], g[2], dt, 0, a[0], a[1], a[2], dt, 0, 0, 0, 0)

    def _vehicle_attitude(self, s: VehicleStatus, t: int) -> tuple:
        q = s.q_wxyz.tolist()
        return (t, t, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, 0.0, 0)

    def _vehicle_angular_velocity(self, s: VehicleStatus, t: int) -> tuple:
        r = s.rate_frd_rad_s.tolist()
        prev, prev_t = self._prev_rate, self._prev_rate_us
        if prev is not None and t > prev_t:
            k = 1e6 / (t - prev_t)
            d = ((r[0] - prev[0]) * k, (r[1] - prev[1]) * k, (r[2] - prev[2]) * k)
        else:
            d = (0.0, 0.0, 0.0)
        self._prev_rate, self._prev_rate_us = r, t
        return (t, t, r[0], r[1], r[2], d[0], d[1], d[2])

    def _vehicle_local_position(self, s: VehicleStatus, t: int) -> tuple:
        x, y, z = s.pos_ned_m.tolist()
        vx, vy, vz = s.vel_ned_m_s.tolist()
        q = s.q_wxyz.tolist()
        f = s.accel_frd_m_s2.tolist()
        ax, ay, az = _rotate(q, (f[0], f[1], f[2]))
        gps = self._gps_ok(s)
        o = self.info.local_origin
        # The simulated ground is flat at the local origin's height (NED z = 0).
        return (
            t, t, gps, True, gps, True, x, y, z, vx, vy, vz, vz, ax, ay, az + G_M_S2, _yaw(q),
            True, True, True, 0, o.lat_deg, o.lon_deg, o.alt_amsl_m, True, max(0.0, -z),
            GPS_EPH_M, GPS_EPV_M, 0.1, 0.1, not gps, INF, INF, 0.0, INF,
        )  # fmt: skip

    def _vehicle_global_position(self, s: VehicleStatus, t: int) -> tuple:
        p = s.position
        gps = self._gps_ok(s)
        o = self.info.local_origin
        return (t, t, p.lat_deg, p.lon_deg, p.alt_amsl_m, p.alt_amsl_m, gps, True, GPS_EPH_M,
                GPS_EPV_M, o.alt_amsl_m, True, not gps)  # fmt: skip

    def _vehicle_gps_position(self, s: VehicleStatus, t: int) -> tuple:
        fix = s.gps_fix_type
        has_fix = fix >= 2
        p = s.position
        vn, ve, vd = s.vel_ned_m_s.tolist()
        utc0 = self.info.utc_at_sim_zero_us
        utc = utc0 + t if utc0 is not None and has_fix else 0
        lat, lon, alt = (p.lat_deg, p.lon_deg, p.alt_amsl_m) if has_fix else (0.0, 0.0, 0.0)
        return (
            t, t, 0, lat, lon, alt, alt, 0.3, 0.1, fix, GPS_EPH_M, GPS_EPV_M, GPS_HDOP, GPS_VDOP,
            math.hypot(vn, ve), vn, ve, vd, math.atan2(ve, vn), has_fix, 0, utc,
            s.gps_satellites, NAN, NAN,
        )  # fmt: skip

    def _vehicle_attitude_setpoint(self, s: VehicleStatus, t: int) -> tuple | None:
        c = self._ctl()
        q = c.q_d_wxyz
        if q is None:
            return None  # the attitude stage did not run (rate modes): PX4 publishes none
        return (t, c.yaw_rate_sp_rad_s, q[0], q[1], q[2], q[3], 0.0, 0.0, -c.thrust_01, False,
                False)  # fmt: skip

    def _vehicle_rates_setpoint(self, s: VehicleStatus, t: int) -> tuple | None:
        c = self._ctl()
        r = c.rates_sp_frd_rad_s
        if r is None:
            return None
        return (t, r[0], r[1], r[2], 0.0, 0.0, -c.thrust_01, False)

    def _setpoint_yaw_thrust(self) -> tuple[float, tuple[float, float, float]]:
        c = self._ctl()
        q = c.q_d_wxyz
        if q is None:
            return NAN, (NAN, NAN, NAN)
        return _yaw(q), _rotate(list(q), (0.0, 0.0, -c.thrust_01))

    def _vehicle_local_position_setpoint(self, s: VehicleStatus, t: int) -> tuple | None:
        sp = s.setpoint_pos_ned_m
        if sp is None:
            return None
        x, y, z = sp.tolist()
        yaw, th = self._setpoint_yaw_thrust()
        return (t, x, y, z, yaw, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, th[0], th[1],
                th[2])  # fmt: skip

    def _trajectory_setpoint(self, s: VehicleStatus, t: int) -> tuple | None:
        sp = s.setpoint_pos_ned_m
        if sp is None:
            return None
        x, y, z = sp.tolist()
        yaw, _ = self._setpoint_yaw_thrust()
        return (t, x, y, z, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, yaw, NAN)

    def _actuator_outputs(self, s: VehicleStatus, t: int) -> tuple:
        m = s.motor_cmd_01.tolist()[:16]
        out = [PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * v for v in m] + [0.0] * (16 - len(m))
        return (t, len(m), *out)

    def _actuator_motors(self, s: VehicleStatus, t: int) -> tuple:
        m = s.motor_cmd_01.tolist()[:12]
        return (t, t, 0, *m, *([NAN] * (12 - len(m))))

    def _battery_status(self, s: VehicleStatus, t: int) -> tuple:
        p = self._param_values
        capacity = float(p.get("BAT1_CAPACITY", 0.0))
        frac = s.battery_remaining_pct / 100.0 if math.isfinite(s.battery_remaining_pct) else -1.0
        warning = BATTERY_WARNING_NONE
        if frac >= 0.0:
            if frac <= float(p.get("BAT_EMERGEN_THR", -1.0)):
                warning = BATTERY_WARNING_EMERGENCY
            elif frac <= float(p.get("BAT_CRIT_THR", -1.0)):
                warning = BATTERY_WARNING_CRITICAL
            elif frac <= float(p.get("BAT_LOW_THR", -1.0)):
                warning = BATTERY_WARNING_LOW
        discharged = (1.0 - frac) * capacity if frac >= 0.0 and capacity > 0 else -1.0
        return (
            t, True, s.battery_v, s.battery_current_a, s.battery_current_a, discharged, frac,
            1.0, NAN, NAN, int(p.get("BAT1_N_CELLS", 0)), 0, 0,
            int(min(max(capacity, 0.0), 65535.0)), 1, warning,
        )  # fmt: skip

    def _estimator_status(self, s: VehicleStatus, t: int) -> tuple:
        gps = self._gps_ok(s)
        flags = (1 << CS_TILT_ALIGN) | (1 << CS_YAW_ALIGN) | (1 << CS_BARO_HGT)
        if gps:
            flags |= (1 << CS_GNSS_POS) | (1 << CS_GNSS_VEL)
        if s.landed_state is not LandedState.ON_GROUND:
            flags |= 1 << CS_IN_AIR
        gps_fail = 0
        if s.gps_fix_type < 3:
            gps_fail |= 1 << GPS_CHECK_FAIL_GPS_FIX
        if s.gps_satellites < MIN_SATELLITES:
            gps_fail |= 1 << GPS_CHECK_FAIL_MIN_SAT_COUNT
        return (t, t, gps_fail, flags, 0, GPS_EPH_M, GPS_EPV_M,
                _SOLUTION_GPS if gps else _SOLUTION_NO_GPS)  # fmt: skip

    def _vehicle_status(self, s: VehicleStatus, t: int) -> tuple:
        state = tp.nav_state(s.mode)
        info = self.info
        return (
            t, self._armed_time_us if s.armed else 0, self._takeoff_time_us if s.armed else 0,
            tp.ARMING_STATE_ARMED if s.armed else tp.ARMING_STATE_DISARMED, self._mode_since_us,
            state, state, 0, tp.VEHICLE_TYPE_ROTARY_WING, bool(s.failsafe), False,
            tp.MAV_TYPE_QUADROTOR, info.sysid, info.compid, s.prearm_ok,
        )  # fmt: skip

    def _vehicle_land_detected(self, s: VehicleStatus, t: int) -> tuple:
        landed = s.landed_state is LandedState.ON_GROUND
        return (t, False, landed, landed, landed, False, landed and not s.armed)

    def _home_position(self, s: VehicleStatus, t: int) -> tuple | None:
        h = s.home
        if h is None:
            return None
        key = (h.lat_deg, h.lon_deg, h.alt_amsl_m)
        if key == self._home_key and t != self._log_start_us:
            return None  # published on change only; the first sample opens every log
        if key != self._home_key:
            self._home_key = key
            self._home_updates += 1
        x, y, z = geo_to_ned(h, self.info.local_origin).tolist()
        return (t, h.lat_deg, h.lon_deg, h.alt_amsl_m, x, y, z, 0.0, 0.0, NAN, True, True, True,
                False, self._home_updates)  # fmt: skip
