"""Telemetry streams per link, SET/GET_MESSAGE_INTERVAL / REQUEST_MESSAGE, PING and TIMESYNC.

Default rates follow PX4 SITL (``src/modules/mavlink/mavlink_main.cpp``,
``configure_streams_to_default``): the GCS link is PX4's "normal" stream set with
the SITL start script's 50 Hz overrides (``ROMFS/px4fmu_common/init.d-posix/
px4-rc.mavlink``); the API link is PX4's "onboard" set. Each link has its own
table, so SET_MESSAGE_INTERVAL from MAVSDK on the API link leaves the ground
station's rates alone, as in PX4. Only the messages this vehicle can fill are
in the tables (see docs/mavlink.md for the full comparison with PX4's lists).

Every value comes from the ``VehicleStatus`` snapshot through the *source*
functions below (one per physical quantity: barometer, IMU, wind, relative
altitude ...), so when the sensors and estimator start feeding the snapshot
each message changes its source in one place.

Cost: ``tick`` returns at once unless a stream is due (one comparison against
the earliest due time of all links) or home moved; a message is built once per
tick however many links it goes to.
"""

from __future__ import annotations

import functools
import heapq
import json
import logging
import math
import struct
import subprocess
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Protocol

import numpy as np

from controllers.frames import quat_to_euler
from mavcommon import units
from mavcommon.dialect import mavlink2 as mav
from sitl.mavlink.heartbeat import heartbeat_message
from sitl.mavlink.wire import Msg, Outgoing
from sitl.vehicle_api import AutopilotPort, FlightMode, VehicleStatus

log = logging.getLogger(__name__)

ID_HEARTBEAT = 0
ID_SYS_STATUS = 1
ID_SYSTEM_TIME = 2
ID_GPS_RAW_INT = 24
ID_SCALED_IMU = 26
ID_RAW_IMU = 27
ID_SCALED_PRESSURE = 29
ID_ATTITUDE = 30
ID_ATTITUDE_QUATERNION = 31
ID_LOCAL_POSITION_NED = 32
ID_GLOBAL_POSITION_INT = 33
ID_SERVO_OUTPUT_RAW = 36
ID_MISSION_CURRENT = 42
ID_VFR_HUD = 74
ID_POSITION_TARGET_LOCAL_NED = 85
ID_SIM_STATE = 108
ID_HIGHRES_IMU = 105
ID_ALTITUDE = 141
ID_ESTIMATOR_STATUS = 230
ID_BATTERY_STATUS = 147
ID_AUTOPILOT_VERSION = 148
ID_WIND_COV = 231
ID_HOME_POSITION = 242
ID_EXTENDED_SYS_STATE = 245
ID_PROTOCOL_VERSION = 300
ID_ODOMETRY = 331
ID_ORBIT_EXECUTION_STATUS = 360
ID_ACTUATOR_OUTPUT_STATUS = 375

PROFILE_NORMAL = "normal"
PROFILE_ONBOARD = "onboard"

# PX4 v1.15 rates. Where PX4 says "unlimited" (one message per sensor update) the
# simulated sensor's rate is used: GPS_RAW_INT at the receiver's 5 Hz.
DEFAULT_RATES_HZ: dict[str, dict[int, float]] = {
    PROFILE_NORMAL: {
        ID_SYS_STATUS: 1.0,
        ID_EXTENDED_SYS_STATE: 1.0,
        ID_GPS_RAW_INT: 1.0,
        ID_BATTERY_STATUS: 0.5,
        ID_HOME_POSITION: 0.5,
        ID_MISSION_CURRENT: 1.0,  # PX4's mission manager, not a stream
        ID_VFR_HUD: 4.0,
        ID_ALTITUDE: 1.0,
        ID_SCALED_PRESSURE: 1.0,
        ID_WIND_COV: 0.5,
        ID_ATTITUDE: 50.0,  # 15 in mavlink_main, 50 in the SITL start script
        ID_ATTITUDE_QUATERNION: 50.0,  # 10, SITL 50
        ID_LOCAL_POSITION_NED: 50.0,  # 1, SITL 50
        ID_GLOBAL_POSITION_INT: 50.0,  # 5, SITL 50
        ID_POSITION_TARGET_LOCAL_NED: 50.0,  # 1.5, SITL 50
        ID_SERVO_OUTPUT_RAW: 50.0,  # 1, SITL 50
        ID_ACTUATOR_OUTPUT_STATUS: 10.0,  # not a PX4 default: the ground station's motor view
        ID_ORBIT_EXECUTION_STATUS: 2.0,  # sent only while orbiting
        ID_ESTIMATOR_STATUS: 0.5,
    },
    PROFILE_ONBOARD: {
        ID_SYS_STATUS: 5.0,
        ID_EXTENDED_SYS_STATE: 5.0,
        ID_GPS_RAW_INT: 5.0,
        ID_BATTERY_STATUS: 0.5,
        ID_HOME_POSITION: 0.5,
        ID_MISSION_CURRENT: 1.0,
        ID_VFR_HUD: 10.0,
        ID_ALTITUDE: 10.0,
        ID_SCALED_PRESSURE: 1.0,
        ID_SYSTEM_TIME: 1.0,
        ID_WIND_COV: 10.0,
        ID_ATTITUDE: 100.0,
        ID_ATTITUDE_QUATERNION: 50.0,
        ID_LOCAL_POSITION_NED: 30.0,
        ID_GLOBAL_POSITION_INT: 50.0,
        ID_ODOMETRY: 30.0,
        ID_HIGHRES_IMU: 50.0,
        ID_POSITION_TARGET_LOCAL_NED: 10.0,
        ID_SERVO_OUTPUT_RAW: 10.0,
        ID_ACTUATOR_OUTPUT_STATUS: 10.0,
        ID_ORBIT_EXECUTION_STATUS: 2.0,
        ID_ESTIMATOR_STATUS: 1.0,
    },
}

# Sent on request only: SET_MESSAGE_INTERVAL refuses them with a reason.
REQUEST_ONLY = {
    ID_HEARTBEAT: "HEARTBEAT is sent at a fixed 1 Hz (and on every arm or mode change)",
    ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION is sent on request only",
    ID_PROTOCOL_VERSION: "PROTOCOL_VERSION is sent on request only",
}

# Messages that exist only during an activity (PX4 publishes them only then).
WHILE_ACTIVE = frozenset({ID_ORBIT_EXECUTION_STATUS})

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR).
SENSOR_GYRO = 0x1
SENSOR_ACCEL = 0x2
SENSOR_MAG = 0x4
SENSOR_BARO = 0x8
SENSOR_GPS = 0x20
SENSOR_MOTOR_OUTPUTS = 0x8000
SENSOR_AHRS = 0x200000
SENSOR_BATTERY = 0x2000000
SENSOR_PREARM_CHECK = 0x10000000
_IMU_SENSORS = SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_AHRS
_PRESENT = _IMU_SENSORS | SENSOR_GPS | SENSOR_MOTOR_OUTPUTS | SENSOR_BATTERY | SENSOR_PREARM_CHECK

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

# The PX4 release whose MAVLink behaviour this vehicle reproduces; ground stations
# gate features on it. Encoded as PX4 does: major, minor, patch, type bytes.
PX4_COMPAT_VERSION = (1, 15, 0)
FIRMWARE_VERSION_TYPE_OFFICIAL = 255

# Earth magnetic field in NED (gauss), roughly mid-latitude Europe.
_G_M_S2 = 9.80665
# PX4's multicopter output defaults (PWM_MAIN_DISn / MINn / MAXn), for SERVO_OUTPUT_RAW.
PWM_DISARMED_US = 900
PWM_MIN_US = 1000
PWM_MAX_US = 2000
# POSITION_TARGET_LOCAL_NED type_mask: position only (velocity, acceleration, yaw, yaw rate
# ignored), since the snapshot carries the position setpoint alone.
_POSITION_ONLY_MASK = 0b1101_1111_1000
_UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20  # MAVLink: NaN first element = unknown


def encode_sw_version(major: int, minor: int, patch: int, fw_type: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | fw_type


# -- the standard atmosphere ----------------------------------------------------------

ISA_P0_PA = 101_325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
_ISA_EXP = 5.255_877  # g M / (R L)


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure at a geopotential altitude (troposphere, below 11 km)."""
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_amsl_m / ISA_T0_K) ** _ISA_EXP


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of ``isa_pressure_pa``: what a barometer set to 1013.25 hPa reads."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / _ISA_EXP))


def isa_temperature_c(alt_amsl_m: float) -> float:
    # In Celsius from the standard's 15 °C: through kelvin (288.15 − … − 273.15) the sum
    # loses the last bit, and a reading on a 0.005 °C boundary rounds the other way.
    return ISA_T0_K - 273.15 - ISA_LAPSE_K_M * alt_amsl_m


# -- sources: the one place each quantity is read from the snapshot --------------------
# Today the snapshot is the true state; when sensors and an estimator feed it, only these
# functions change.


@dataclass(frozen=True, slots=True)
class Baro:
    pressure_pa: float
    temperature_c: float
    alt_amsl_m: float  # the altitude the pressure stands for (ISA, 1013.25 hPa)


def baro_source(s: VehicleStatus) -> Baro:
    alt = s.position.alt_amsl_m
    return Baro(isa_pressure_pa(alt), isa_temperature_c(alt), alt)


@dataclass(frozen=True, slots=True)
class Imu:
    accel_frd_m_s2: tuple[float, float, float]  # specific force, (0, 0, -g) at rest
    gyro_frd_rad_s: tuple[float, float, float]
    mag_frd_gauss: tuple[float, float, float]
    temperature_c: float


_Rows = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
_IDENTITY_ROWS: _Rows = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _body_to_ned_rows(s: VehicleStatus) -> _Rows:
    """The body-to-NED rotation of the snapshot's (normalised) attitude, as plain
    floats: a 3x3 product in Python costs a fifth of numpy's on arrays this small."""
    w, x, y, z = s.q_wxyz.tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n == 0.0:
        return _IDENTITY_ROWS
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _ned_to_body(
    r: _Rows, v: tuple[float, float, float] | list[float]
) -> tuple[float, float, float]:
    """R^T v for the body-to-NED rotation R."""
    a, b, c = v
    return (
        r[0][0] * a + r[1][0] * b + r[2][0] * c,
        r[0][1] * a + r[1][1] * b + r[2][1] * c,
        r[0][2] * a + r[1][2] * b + r[2][2] * c,
    )


_MAG_NED_GAUSS = (0.21, 0.015, 0.43)


def imu_source(s: VehicleStatus, rows: _Rows | None = None) -> Imu:
    mag = _ned_to_body(rows if rows is not None else _body_to_ned_rows(s), _MAG_NED_GAUSS)
    a, g = s.accel_frd_m_s2.tolist(), s.rate_frd_rad_s.tolist()
    return Imu(
        (a[0], a[1], a[2]), (g[0], g[1], g[2]), (mag[0], mag[1], mag[2]),
        isa_temperature_c(s.position.alt_amsl_m),
    )  # fmt: skip


@dataclass(frozen=True, slots=True)
class GpsRaw:
    """The receiver's last message, as GPS_RAW_INT carries it."""

    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: tuple[float, float, float]
    hdop: float
    vdop: float
    satellites: int


@dataclass(frozen=True, slots=True)
class EstimatorReport:
    """ESTIMATOR_STATUS's fields (flags: ESTIMATOR_STATUS_FLAGS)."""

    flags: int
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float
    pos_horiz_accuracy_m: float
    pos_vert_accuracy_m: float


@dataclass(frozen=True, slots=True)
class SimTruth:
    """The simulator's true state, for SIM_STATE."""

    q_wxyz: tuple[float, float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: tuple[float, float, float]


class SensorView(Protocol):
    """What the simulated sensors and the filter show telemetry (``sitl.vehicle``).

    Without one (a test's fake autopilot), or where a method returns None (a vehicle
    flying on perfect sensors), the message falls back to the snapshot.
    """

    def imu(self) -> Imu | None: ...
    def baro(self) -> Baro | None: ...
    def gps(self) -> GpsRaw | None: ...
    def estimator(self) -> EstimatorReport: ...
    def truth(self) -> SimTruth: ...
    def odometry_covariance(self) -> tuple[list[float], list[float]] | None: ...


# All valid, nothing measured: what a vehicle flying on the true state reports.
_TRUTH_ESTIMATOR = EstimatorReport(0x33F, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def relative_alt_m(s: VehicleStatus) -> float:
    """Height above home (PX4: -(z - home.z)); above the local origin while home is unknown."""
    if s.home is not None:
        return s.position.alt_amsl_m - s.home.alt_amsl_m
    return -float(s.pos_ned_m[2])


def yaw_rad(s: VehicleStatus) -> float:
    return quat_to_euler(s.q_wxyz.tolist())[2]


def wind_source(s: VehicleStatus) -> np.ndarray | None:
    """Wind (NED, m/s) as the estimator would report it; None: no estimate (PX4 on a
    multicopter without drag fusion sends no WIND_COV either)."""
    return s.wind_ned_m_s


def distance_to_ground_m(s: VehicleStatus) -> float:
    """A rangefinder's reading; the vehicle has none, so NaN, as PX4 without one."""
    return math.nan


# -- PROTOCOL_VERSION, which pymavlink's common dialect lacks ---------------------------


class MAVLink_protocol_version_message(mav.MAVLink_message):
    """PROTOCOL_VERSION (300) of common.xml; pymavlink generates no class for it."""

    id = ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    # Mutable like pymavlink's own generated classes, whose base declares them so.
    fieldnames: list[str] = [  # noqa: RUF012
        "version", "min_version", "max_version", "spec_version_hash", "library_version_hash",
    ]  # fmt: skip
    ordered_fieldnames: list[str] = fieldnames
    fieldtypes: list[str] = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]  # noqa: RUF012
    orders: list[int] = [0, 1, 2, 3, 4]  # noqa: RUF012
    lengths: list[int] = [1, 1, 1, 8, 8]  # noqa: RUF012
    array_lengths: list[int] = [0, 0, 0, 8, 8]  # noqa: RUF012
    crc_extra = 217  # from the XML definition, as pymavlink's generator computes it
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        version: int,
        min_version: int,
        max_version: int,
        spec_version_hash: list[int],
        library_version_hash: list[int],
    ) -> None:
        mav.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = spec_version_hash
        self.library_version_hash = library_version_hash

    def pack(self, mav: mav.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.version, self.min_version, self.max_version,
            *self.spec_version_hash, *self.library_version_hash,
        )  # fmt: skip
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)

    @classmethod
    def decode(cls, payload: bytes) -> MAVLink_protocol_version_message:
        """From a frame's payload (MAVLink 2 trims trailing zeros)."""
        v = cls.unpacker.unpack(payload.ljust(cls.unpacker.size, b"\x00"))
        return cls(v[0], v[1], v[2], list(v[3:11]), list(v[11:19]))


# -- the build's git hash, for AUTOPILOT_VERSION.flight_custom_version -----------------

_REPO_ROOT = Path(__file__).resolve().parents[2]
# When neither the package metadata nor git knows the commit.
FALLBACK_GIT_HASH = "0" * 40


def _is_hex_hash(text: str) -> bool:
    return len(text) >= 16 and all(c in "0123456789abcdef" for c in text)


@functools.cache
def source_git_hash() -> str:
    """The commit this code was built from: ``git rev-parse HEAD`` when it runs from a
    checkout (the code that runs is the checkout's, whatever an installer recorded), else
    the installer's record (a VCS install), else ``FALLBACK_GIT_HASH``. Once per process."""
    if (_REPO_ROOT / ".git").exists():
        try:
            out = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=_REPO_ROOT, capture_output=True,
                text=True, timeout=5.0, check=True,
            ).stdout.strip().lower()  # fmt: skip
            if _is_hex_hash(out):
                return out
        except (OSError, subprocess.SubprocessError):
            log.debug("git rev-parse failed; flight_custom_version falls back", exc_info=True)
    try:
        direct = metadata.distribution("quadsim").read_text("direct_url.json")
        commit = json.loads(direct or "{}").get("vcs_info", {}).get("commit_id", "")
        if _is_hex_hash(commit.lower()):
            return commit.lower()
    except (metadata.PackageNotFoundError, ValueError, AttributeError):
        pass
    return FALLBACK_GIT_HASH


def flight_custom_version(git_hash: str) -> list[int]:
    """PX4's encoding: the first 16 hex digits as a uint64, stored little-endian (so
    MAVSDK's ``flight_sw_git_hash`` and QGroundControl, reading it back to front, show
    the hash prefix)."""
    return list(bytes.fromhex(git_hash[:16])[::-1])


# -- streams ---------------------------------------------------------------------------


@dataclass(slots=True)
class _Stream:
    interval_s: float
    next_s: float


# (due time, table order, push count, msgid, stream): the earliest due stream on top;
# the order keeps the table's order among streams due at once, and the count makes two
# entries of one stream never compare their streams.
_Due = tuple[float, int, int, int, _Stream]


@dataclass(slots=True)
class _LinkStreams:
    profile: str
    streams: dict[int, _Stream] = field(default_factory=dict)
    home_sent: object = None  # the home (GeoPoint) this link last got a HOME_POSITION of
    next_due_s: float = -math.inf
    # Every stream's next due time; an entry whose stream was replaced, stopped or sent
    # early is stale and skipped when it comes up.
    due: list[_Due] = field(default_factory=list)
    order: dict[int, int] = field(default_factory=dict)
    pushes: int = 0

    def entry(self, msgid: int, stream: _Stream) -> _Due:
        self.pushes += 1
        order = self.order.setdefault(msgid, len(self.order))
        return (stream.next_s, order, self.pushes, msgid, stream)

    def schedule(self, msgid: int, stream: _Stream) -> None:
        heapq.heappush(self.due, self.entry(msgid, stream))


Builder = Callable[[VehicleStatus, float], Msg | None]


def message_name(msgid: int) -> str:
    if msgid == ID_PROTOCOL_VERSION:
        return "PROTOCOL_VERSION"
    cls = mav.mavlink_map.get(msgid)
    return cls.msgname if cls is not None else f"message {msgid}"


class TelemetryService:
    def __init__(self, autopilot: AutopilotPort, sysid: int, compid: int = 1) -> None:
        self._autopilot = autopilot
        self._sysid = sysid
        self._compid = compid
        self._links: dict[Hashable, _LinkStreams] = {}
        self._next_due_s = math.inf
        self._home_seen: object = None
        # Unix time of simulation time 0, for SYSTEM_TIME; None until the runner knows it.
        self.unix_epoch_us: int | None = None
        self._custom_version = flight_custom_version(source_git_hash())
        # Quantities several messages of one snapshot share, computed once per snapshot.
        self._derived_of: VehicleStatus | None = None
        self._euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._rows: _Rows | None = None
        # Set by the vehicle: sensor messages from the sensor models, ESTIMATOR_STATUS
        # from the filter, SIM_STATE from the truth (the snapshot is the flown estimate).
        self.sensors: SensorView | None = None
        self._builders: dict[int, Builder] = {
            ID_HEARTBEAT: lambda s, t: heartbeat_message(s),
            ID_SYS_STATUS: self._sys_status,
            ID_SYSTEM_TIME: self._system_time,
            ID_GPS_RAW_INT: self._gps_raw_int,
            ID_SCALED_IMU: self._scaled_imu,
            ID_RAW_IMU: self._raw_imu,
            ID_SCALED_PRESSURE: self._scaled_pressure,
            ID_ATTITUDE: self._attitude,
            ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            ID_LOCAL_POSITION_NED: self._local_position_ned,
            ID_GLOBAL_POSITION_INT: self._global_position_int,
            ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            ID_MISSION_CURRENT: self._mission_current,
            ID_VFR_HUD: self._vfr_hud,
            ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            ID_HIGHRES_IMU: self._highres_imu,
            ID_ALTITUDE: self._altitude,
            ID_BATTERY_STATUS: self._battery_status,
            ID_AUTOPILOT_VERSION: self._autopilot_version,
            ID_WIND_COV: self._wind_cov,
            ID_HOME_POSITION: self._home_position,
            ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            ID_PROTOCOL_VERSION: self._protocol_version,
            ID_ODOMETRY: self._odometry,
            ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            ID_ORBIT_EXECUTION_STATUS: self._orbit_execution_status,
            ID_ESTIMATOR_STATUS: self._estimator_status,
            ID_SIM_STATE: self._sim_state,
        }

    # -- links and rates -------------------------------------------------------------

    def add_link(self, link: Hashable, profile: str, t_s: float) -> None:
        if profile not in DEFAULT_RATES_HZ:
            raise ValueError(f"unknown stream profile {profile!r}; use {list(DEFAULT_RATES_HZ)}")
        streams = {msgid: _Stream(1.0 / hz, t_s) for msgid, hz in DEFAULT_RATES_HZ[profile].items()}
        ls = self._links[link] = _LinkStreams(profile, streams, next_due_s=t_s)
        for msgid, stream in streams.items():
            ls.schedule(msgid, stream)
        self._next_due_s = min(self._next_due_s, t_s)

    def remove_link(self, link: Hashable) -> None:
        self._links.pop(link, None)

    @property
    def producible(self) -> frozenset[int]:
        """Every message id this vehicle can send at any time (streamed or on request).

        Messages of an activity (ORBIT_EXECUTION_STATUS while orbiting) are streamed and
        requestable while it runs, and answered TEMPORARILY_REJECTED otherwise.
        """
        return frozenset(self._builders) - WHILE_ACTIVE

    def supports(self, msgid: int) -> bool:
        return msgid in self._builders

    def interval_s(self, link: Hashable, msgid: int) -> float | None:
        """Current interval of a stream on a link (None = not streamed)."""
        ls = self._links.get(link)
        stream = ls.streams.get(msgid) if ls else None
        return stream.interval_s if stream else None

    def message_interval_us(self, link: Hashable, msgid: int) -> int:
        """GET_MESSAGE_INTERVAL's answer: the interval, -1 if not streamed on this link,
        0 if the vehicle cannot produce the message (MESSAGE_INTERVAL semantics)."""
        if msgid not in self._builders:
            return 0
        interval = self.interval_s(link, msgid)
        return -1 if interval is None else round(interval * 1e6)

    def set_interval(self, link: Hashable, msgid: int, interval_us: float, t_s: float) -> str:
        """SET_MESSAGE_INTERVAL semantics; returns '' or the reason for a refusal."""
        if not math.isfinite(interval_us):
            return "message interval must be a number"
        if msgid in REQUEST_ONLY:
            return REQUEST_ONLY[msgid]
        if msgid not in self._builders:
            return f"{message_name(msgid)} ({msgid}) is not produced by this vehicle"
        ls = self._links.get(link)
        if ls is None:
            return "unknown link"
        if interval_us == -1:
            ls.streams.pop(msgid, None)
        elif interval_us == 0:
            hz = DEFAULT_RATES_HZ[ls.profile].get(msgid)
            if hz is None:
                ls.streams.pop(msgid, None)
            else:
                ls.streams[msgid] = _Stream(1.0 / hz, t_s)
                ls.schedule(msgid, ls.streams[msgid])
        elif interval_us > 0:
            # Below 1 ms the stream is bounded by the tick rate anyway.
            ls.streams[msgid] = _Stream(max(interval_us, 1000.0) * 1e-6, t_s)
            ls.schedule(msgid, ls.streams[msgid])
        else:
            return f"message interval {interval_us:g} us is negative (use -1 to stop)"
        ls.next_due_s = min(ls.next_due_s, t_s)
        self._next_due_s = min(self._next_due_s, t_s)
        return ""

    def build(self, msgid: int, t_s: float, status: VehicleStatus | None = None) -> Msg | None:
        """One message by id, as REQUEST_MESSAGE sends it (None if not available)."""
        builder = self._builders.get(msgid)
        if builder is None:
            return None
        return builder(status if status is not None else self._autopilot.status(), t_s)

    # -- service interface -----------------------------------------------------------

    def handle(self, msg: Msg, t_s: float, link: Hashable) -> list[Outgoing]:
        kind = msg.get_type()
        if kind == "PING":
            # A ping request has target 0/0; replies (targeted at us) are not answered.
            if msg.target_system == 0 and msg.target_component == 0:
                return [
                    Outgoing(
                        mav.MAVLink_ping_message(
                            msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                        ),
                        link,
                    )
                ]
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            return [Outgoing(mav.MAVLink_timesync_message(units.s_to_ns(t_s), msg.ts1), link)]
        return []

    def due(self, t_s: float) -> bool:
        """Whether a stream falls due now (a moved home shows in the next snapshot given)."""
        return t_s >= self._next_due_s

    def tick(self, t_s: float, status: VehicleStatus | None = None) -> list[Outgoing]:
        if t_s < self._next_due_s and (status is None or status.home == self._home_seen):
            return []
        status = status if status is not None else self._autopilot.status()
        home = status.home
        self._home_seen = home
        out: list[Outgoing] = []
        cache: dict[int, Msg | None] = {}
        next_due = math.inf
        for link, ls in self._links.items():
            home_due = home is not None and home != ls.home_sent
            if t_s >= ls.next_due_s or home_due:
                self._tick_link(link, ls, t_s, status, home_due, cache, out)
            if ls.next_due_s < next_due:
                next_due = ls.next_due_s
        self._next_due_s = next_due
        return out

    def _tick_link(self, link: Hashable, ls: _LinkStreams, t_s: float, status: VehicleStatus,
                   home_due: bool, cache: dict[int, Msg | None],
                   out: list[Outgoing]) -> None:  # fmt: skip
        streams, due = ls.streams, ls.due
        if home_due:
            # A new or moved home goes out at once, not at the next 0.5 Hz slot.
            stream = streams.get(ID_HOME_POSITION)
            if stream is not None and stream.next_s > t_s:
                self._send_due(link, ls, ID_HOME_POSITION, stream, t_s, status, cache, out)
        # Only the streams due now are touched: at 50-100 Hz on a 250 Hz tick, one to
        # three of a link's ~20.
        while due and due[0][0] <= t_s:
            next_s, _order, _count, msgid, stream = due[0]
            if streams.get(msgid) is not stream or stream.next_s != next_s:
                heapq.heappop(due)  # stale: replaced, stopped or already sent
                continue
            self._send_due(link, ls, msgid, stream, t_s, status, cache, out)
        ls.next_due_s = due[0][0] if due else math.inf

    def _send_due(self, link: Hashable, ls: _LinkStreams, msgid: int, stream: _Stream,
                  t_s: float, status: VehicleStatus, cache: dict[int, Msg | None],
                  out: list[Outgoing]) -> None:  # fmt: skip
        next_s = stream.next_s + stream.interval_s
        if next_s <= t_s:
            next_s = t_s + stream.interval_s
        stream.next_s = next_s
        due = ls.due
        entry = ls.entry(msgid, stream)
        if due and due[0][4] is stream:
            heapq.heapreplace(due, entry)
        else:
            heapq.heappush(due, entry)  # the old entry is stale now
        if msgid in cache:
            msg = cache[msgid]
        else:
            msg = cache[msgid] = self._builders[msgid](status, t_s)
        if msg is not None:
            out.append(Outgoing(msg, link))
            if msgid == ID_HOME_POSITION:
                ls.home_sent = status.home

    # -- message builders ------------------------------------------------------------

    def _sys_status(self, s: VehicleStatus, t_s: float) -> Msg:
        health = SENSOR_MOTOR_OUTPUTS | SENSOR_BATTERY
        if s.sensors_healthy:
            health |= _IMU_SENSORS
        if s.gps_fix_type >= mav.GPS_FIX_TYPE_3D_FIX:
            health |= SENSOR_GPS
        if s.prearm_ok and not s.armed:
            health |= SENSOR_PREARM_CHECK
        voltage_mv = (
            int(min(max(s.battery_v, 0.0) * 1000.0, 65534)) if math.isfinite(s.battery_v) else 65535
        )
        current_ca = units.a_to_ca_i16(s.battery_current_a)
        remaining = (
            int(min(max(s.battery_remaining_pct, 0.0), 100.0))
            if math.isfinite(s.battery_remaining_pct)
            else -1
        )
        return mav.MAVLink_sys_status_message(
            _PRESENT, _PRESENT, health, 0, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )

    def _system_time(self, s: VehicleStatus, t_s: float) -> Msg:
        # 0 = unknown (MAVLink), until the runner says what wall time simulation zero was.
        unix_us = 0 if self.unix_epoch_us is None else self.unix_epoch_us + units.s_to_us(t_s)
        return mav.MAVLink_system_time_message(unix_us, units.s_to_ms_u32(t_s))

    def _gps_raw_int(self, s: VehicleStatus, t_s: float) -> Msg:
        gps = self.sensors.gps() if self.sensors is not None else None
        if gps is not None:
            return self._gps_raw_from_receiver(gps, t_s)
        p = s.position
        has_fix = s.gps_fix_type >= mav.GPS_FIX_TYPE_2D_FIX
        speed = float(np.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1]))
        cog = math.atan2(s.vel_ned_m_s[1], s.vel_ned_m_s[0]) if speed > 0.1 else math.nan
        return mav.MAVLink_gps_raw_int_message(
            units.s_to_us(t_s),
            s.gps_fix_type,
            units.deg_to_e7(p.lat_deg) if has_fix else 0,
            units.deg_to_e7(p.lon_deg) if has_fix else 0,
            units.m_to_mm(p.alt_amsl_m) if has_fix else 0,
            80 if has_fix else units.UINT16_MAX,  # HDOP x100 of a good simulated receiver
            120 if has_fix else units.UINT16_MAX,
            min(int(speed * 100.0), units.UINT16_MAX - 1),
            units.rad_to_cdeg_heading(cog),
            s.gps_satellites,
        )

    @staticmethod
    def _gps_raw_from_receiver(g: GpsRaw, t_s: float) -> Msg:
        has_fix = g.fix_type >= mav.GPS_FIX_TYPE_2D_FIX
        vn, ve, _ = g.vel_ned_m_s
        speed = math.hypot(vn, ve)
        cog = math.atan2(ve, vn) if speed > 0.1 else math.nan

        def dop(v: float) -> int:
            ok = has_fix and math.isfinite(v)
            return min(round(v * 100.0), units.UINT16_MAX - 1) if ok else units.UINT16_MAX

        return mav.MAVLink_gps_raw_int_message(
            units.s_to_us(t_s),
            g.fix_type,
            units.deg_to_e7(g.lat_deg) if has_fix else 0,
            units.deg_to_e7(g.lon_deg) if has_fix else 0,
            units.m_to_mm(g.alt_amsl_m) if has_fix else 0,
            dop(g.hdop),
            dop(g.vdop),
            min(int(speed * 100.0), units.UINT16_MAX - 1) if has_fix else units.UINT16_MAX,
            units.rad_to_cdeg_heading(cog) if has_fix else units.UINT16_MAX,
            g.satellites,
        )

    def _derive(self, s: VehicleStatus) -> None:
        if s is not self._derived_of:
            self._derived_of = s
            self._euler = quat_to_euler(s.q_wxyz.tolist())
            self._rows = None

    def _euler_of(self, s: VehicleStatus) -> tuple[float, float, float]:
        self._derive(s)
        return self._euler

    def _rows_of(self, s: VehicleStatus) -> _Rows:
        self._derive(s)
        if self._rows is None:
            self._rows = _body_to_ned_rows(s)
        return self._rows

    def _imu_of(self, s: VehicleStatus) -> Imu:
        imu = self.sensors.imu() if self.sensors is not None else None
        return imu if imu is not None else imu_source(s, self._rows_of(s))

    def _baro_of(self, s: VehicleStatus) -> Baro:
        baro = self.sensors.baro() if self.sensors is not None else None
        return baro if baro is not None else baro_source(s)

    @staticmethod
    def _imu_ints(imu: Imu) -> tuple[list[int], list[int], list[int], int]:
        """mG, mrad/s, mgauss and cdegC, clamped to int16 as PX4's SCALED_IMU."""

        def i16(v: float) -> int:
            return int(max(units.INT16_MIN, min(units.INT16_MAX, v))) if math.isfinite(v) else 0

        acc = [i16(a / _G_M_S2 * 1000.0) for a in imu.accel_frd_m_s2]
        gyro = [i16(g * 1000.0) for g in imu.gyro_frd_rad_s]
        mag = [i16(m * 1000.0) for m in imu.mag_frd_gauss]
        temp = i16(round(imu.temperature_c * 100.0)) or 1  # PX4: 0 would read "no sensor"
        return acc, gyro, mag, temp

    def _scaled_imu(self, s: VehicleStatus, t_s: float) -> Msg:
        a, g, m, temp = self._imu_ints(self._imu_of(s))
        return mav.MAVLink_scaled_imu_message(
            units.s_to_ms_u32(t_s), a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2], temp
        )

    def _raw_imu(self, s: VehicleStatus, t_s: float) -> Msg:
        # A raw sensor with SCALED_IMU's scaling (1 mG, 1 mrad/s, 1 mgauss per count).
        a, g, m, temp = self._imu_ints(self._imu_of(s))
        return mav.MAVLink_raw_imu_message(
            units.s_to_us(t_s), a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2], 0, temp
        )

    def _scaled_pressure(self, s: VehicleStatus, t_s: float) -> Msg:
        baro = self._baro_of(s)
        # No airspeed sensor: differential pressure 0, as PX4 without one.
        return mav.MAVLink_scaled_pressure_message(
            units.s_to_ms_u32(t_s), baro.pressure_pa * 0.01, 0.0,
            round(baro.temperature_c * 100.0), 0,
        )  # fmt: skip

    def _attitude(self, s: VehicleStatus, t_s: float) -> Msg:
        roll, pitch, yaw = self._euler_of(s)
        p, q, r = s.rate_frd_rad_s.tolist()
        return mav.MAVLink_attitude_message(units.s_to_ms_u32(t_s), roll, pitch, yaw, p, q, r)

    def _attitude_quaternion(self, s: VehicleStatus, t_s: float) -> Msg:
        w, x, y, z = s.q_wxyz.tolist()
        p, q, r = s.rate_frd_rad_s.tolist()
        return mav.MAVLink_attitude_quaternion_message(
            units.s_to_ms_u32(t_s), w, x, y, z, p, q, r, (0.0, 0.0, 0.0, 0.0)
        )

    def _local_position_ned(self, s: VehicleStatus, t_s: float) -> Msg:
        x, y, z = s.pos_ned_m.tolist()
        vx, vy, vz = s.vel_ned_m_s.tolist()
        return mav.MAVLink_local_position_ned_message(units.s_to_ms_u32(t_s), x, y, z, vx, vy, vz)

    def _global_position_int(self, s: VehicleStatus, t_s: float) -> Msg:
        p = s.position
        vn, ve, vd = s.vel_ned_m_s.tolist()
        cm_s = units.m_s_to_cm_s_i16
        vx, vy, vz = cm_s(vn), cm_s(ve), cm_s(vd)
        return mav.MAVLink_global_position_int_message(
            units.s_to_ms_u32(t_s),
            units.deg_to_e7(p.lat_deg),
            units.deg_to_e7(p.lon_deg),
            units.m_to_mm(p.alt_amsl_m),
            units.m_to_mm(relative_alt_m(s)),
            vx,
            vy,
            vz,
            units.rad_to_cdeg_heading(self._euler_of(s)[2]),
        )

    def _servo_output_raw(self, s: VehicleStatus, t_s: float) -> Msg:
        pwm = [0] * 16
        for i, cmd in enumerate(s.motor_cmd_01[:16].tolist()):
            c = cmd if math.isfinite(cmd) else 0.0
            pwm[i] = (
                round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * min(max(c, 0.0), 1.0))
                if s.armed
                else PWM_DISARMED_US
            )
        # time_usec is a uint32 in this message: it wraps after 71 minutes, as on the wire.
        return mav.MAVLink_servo_output_raw_message(units.s_to_us(t_s) & 0xFFFFFFFF, 0, *pwm)

    def _mission_current(self, s: VehicleStatus, t_s: float) -> Msg:
        in_mission = 1 if s.mode is FlightMode.AUTO_MISSION else 0
        return mav.MAVLink_mission_current_message(
            s.mission_current_seq, s.mission_count, s.mission_state, in_mission
        )

    def _vfr_hud(self, s: VehicleStatus, t_s: float) -> Msg:
        vn, ve, vd = s.vel_ned_m_s.tolist()
        speed = math.hypot(vn, ve)
        heading_deg = round(math.degrees(self._euler_of(s)[2])) % 360
        cmds = s.motor_cmd_01.tolist()
        throttle = sum(cmds) / len(cmds) if cmds else 0.0
        return mav.MAVLink_vfr_hud_message(
            speed,
            speed,
            heading_deg,
            int(min(max(throttle, 0.0), 1.0) * 100.0),
            s.position.alt_amsl_m,
            -vd,
        )

    def _position_target_local_ned(self, s: VehicleStatus, t_s: float) -> Msg | None:
        sp = s.setpoint_pos_ned_m
        if sp is None:
            return None  # PX4 sends it only while a setpoint is published
        x, y, z = (float(v) for v in sp)  # a setpoint may arrive as any sequence
        return mav.MAVLink_position_target_local_ned_message(
            units.s_to_ms_u32(t_s), mav.MAV_FRAME_LOCAL_NED, _POSITION_ONLY_MASK,
            x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        )  # fmt: skip

    def _highres_imu(self, s: VehicleStatus, t_s: float) -> Msg:
        imu, baro = self._imu_of(s), self._baro_of(s)
        return mav.MAVLink_highres_imu_message(
            units.s_to_us(t_s), *imu.accel_frd_m_s2, *imu.gyro_frd_rad_s, *imu.mag_frd_gauss,
            baro.pressure_pa * 0.01, 0.0, baro.alt_amsl_m, imu.temperature_c, 0x1FFF,
        )  # fmt: skip

    def _altitude(self, s: VehicleStatus, t_s: float) -> Msg:
        # Filled as PX4's ALTITUDE stream: monotonic = barometric altitude, amsl / local /
        # relative from the local position and home; terrain and bottom clearance need a
        # distance to the ground.
        dist_bottom = distance_to_ground_m(s)
        local = -float(s.pos_ned_m[2])
        return mav.MAVLink_altitude_message(
            units.s_to_us(t_s),
            baro_source(s).alt_amsl_m,
            s.position.alt_amsl_m,
            local,
            relative_alt_m(s),
            local - dist_bottom,
            dist_bottom,
        )

    def _odometry(self, s: VehicleStatus, t_s: float) -> Msg:
        # PX4 sends velocity in the body frame (child_frame_id BODY_FRD).
        v_body = _ned_to_body(self._rows_of(s), s.vel_ned_m_s.tolist())
        x, y, z = s.pos_ned_m.tolist()
        p, q, r = s.rate_frd_rad_s.tolist()
        cov = self.sensors.odometry_covariance() if self.sensors is not None else None
        pose_cov, vel_cov = cov if cov is not None else (_UNKNOWN_COVARIANCE, _UNKNOWN_COVARIANCE)
        return mav.MAVLink_odometry_message(
            units.s_to_us(t_s), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, x, y, z,
            s.q_wxyz.tolist(), v_body[0], v_body[1], v_body[2],
            p, q, r, pose_cov, vel_cov, 0, mav.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            100,  # quality: 100 = best (this is the autopilot's own, valid, state)
        )  # fmt: skip

    def _estimator_status(self, s: VehicleStatus, t_s: float) -> Msg:
        e = self.sensors.estimator() if self.sensors is not None else _TRUTH_ESTIMATOR
        # No airspeed or range sensor: their ratios are 0, as PX4 sends without them.
        return mav.MAVLink_estimator_status_message(
            units.s_to_us(t_s), e.flags, e.vel_ratio, e.pos_horiz_ratio, e.pos_vert_ratio,
            e.mag_ratio, 0.0, 0.0, e.pos_horiz_accuracy_m, e.pos_vert_accuracy_m,
        )  # fmt: skip

    def _sim_state(self, s: VehicleStatus, t_s: float) -> Msg:
        if self.sensors is not None:
            tr = self.sensors.truth()
        else:
            w, x, y, z = s.q_wxyz.tolist()
            a, g, v = s.accel_frd_m_s2.tolist(), s.rate_frd_rad_s.tolist(), s.vel_ned_m_s.tolist()
            p = s.position
            tr = SimTruth((w, x, y, z), (a[0], a[1], a[2]), (g[0], g[1], g[2]),
                          p.lat_deg, p.lon_deg, p.alt_amsl_m, (v[0], v[1], v[2]))  # fmt: skip
        roll, pitch, yaw = quat_to_euler(list(tr.q_wxyz))
        lat_e7, lon_e7 = units.deg_to_e7(tr.lat_deg), units.deg_to_e7(tr.lon_deg)
        # ArduPilot's SITL: lat/lon in degrees as floats plus the degE7 integers.
        return mav.MAVLink_sim_state_message(
            *tr.q_wxyz, roll, pitch, yaw, *tr.accel_frd_m_s2, *tr.gyro_frd_rad_s,
            tr.lat_deg, tr.lon_deg, tr.alt_amsl_m, 0.0, 0.0, *tr.vel_ned_m_s, lat_e7, lon_e7,
        )  # fmt: skip

    def _battery_status(self, s: VehicleStatus, t_s: float) -> Msg:
        volts = [units.UINT16_MAX] * 10
        if math.isfinite(s.battery_v):
            # The pack voltage in cell 0: MAVSDK sums cells up to the first UINT16_MAX.
            volts[0] = int(min(max(s.battery_v, 0.0) * 1000.0, 65534))
        current_ca = units.a_to_ca_i16(s.battery_current_a)
        remaining = (
            int(min(max(s.battery_remaining_pct, 0.0), 100.0))
            if math.isfinite(s.battery_remaining_pct)
            else -1
        )
        return mav.MAVLink_battery_status_message(
            0,
            mav.MAV_BATTERY_FUNCTION_ALL,
            mav.MAV_BATTERY_TYPE_LIPO,
            units.INT16_MAX,  # temperature unknown
            volts,
            current_ca,
            -1,
            -1,
            remaining,
        )

    def _autopilot_version(self, s: VehicleStatus, t_s: float) -> Msg:
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES,
            encode_sw_version(*PX4_COMPAT_VERSION, FIRMWARE_VERSION_TYPE_OFFICIAL),
            0,
            0,
            0,
            self._custom_version,
            [0] * 8,
            [0] * 8,
            0,
            0,
            # A stable per-vehicle uid: ground stations key stored settings on it.
            0x5153_494D_0000_0000 | self._sysid,
        )

    def _protocol_version(self, s: VehicleStatus, t_s: float) -> Msg:
        # MAVLink 2 (200), able to speak 1 (100); the definition hashes are not known.
        return MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)

    def _wind_cov(self, s: VehicleStatus, t_s: float) -> Msg | None:
        wind = wind_source(s)
        if wind is None:
            return None
        return mav.MAVLink_wind_cov_message(
            units.s_to_us(t_s), float(wind[0]), float(wind[1]), float(wind[2]),
            0.0, 0.0, s.position.alt_amsl_m, 0.0, 0.0,
        )  # fmt: skip

    def _home_position(self, s: VehicleStatus, t_s: float) -> Msg | None:
        if s.home is None:
            return None
        h = s.home
        return mav.MAVLink_home_position_message(
            units.deg_to_e7(h.lat_deg),
            units.deg_to_e7(h.lon_deg),
            units.m_to_mm(h.alt_amsl_m),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            units.s_to_us(t_s),
        )

    def _extended_sys_state(self, s: VehicleStatus, t_s: float) -> Msg:
        return mav.MAVLink_extended_sys_state_message(
            mav.MAV_VTOL_STATE_UNDEFINED, int(s.landed_state)
        )

    def _actuator_output_status(self, s: VehicleStatus, t_s: float) -> Msg:
        cmds = s.motor_cmd_01[:32].tolist()
        active = len(cmds)
        return mav.MAVLink_actuator_output_status_message(
            units.s_to_us(t_s), active, cmds + [0.0] * (32 - active)
        )

    def _orbit_execution_status(self, s: VehicleStatus, t_s: float) -> Msg | None:
        o = s.orbit
        if o is None:
            return None  # PX4 publishes it only while its orbit task runs
        return mav.MAVLink_orbit_execution_status_message(
            units.s_to_us(t_s), o.radius_m, mav.MAV_FRAME_GLOBAL,
            units.deg_to_e7(o.center.lat_deg), units.deg_to_e7(o.center.lon_deg),
            o.center.alt_amsl_m,
        )  # fmt: skip
