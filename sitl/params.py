"""The parameter table, defined once as data, and the store that checks writes.

The same table feeds the PARAM microservice (MAVLink names, types, indices),
the autopilot and controllers (values by name) and ground-station sliders
(min, max, unit, description). Names follow PX4 where PX4 has the parameter,
so PX4 ground stations and MAVSDK (``MIS_TAKEOFF_ALT``, ``RTL_RETURN_ALT``)
work unchanged; simulator-only knobs are prefixed ``SIM_``.

Gain defaults marked ``placeholder`` in their description are PX4's stock
values; the controller design (paper 000 / paper 001 gains) replaces them.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

PARAM_ID_MAX_LEN = 16


class ParamType(enum.IntEnum):
    """MAV_PARAM_TYPE values the table uses."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    type: ParamType
    default: float
    min: float
    max: float
    unit: str
    description: str
    group: str

    def __post_init__(self) -> None:
        if not self.name or len(self.name) > PARAM_ID_MAX_LEN or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        if not (self.min <= self.default <= self.max):
            raise ValueError(
                f"{self.name}: default {self.default} outside [{self.min}, {self.max}]"
            )
        if self.type is ParamType.INT32 and not all(
            float(v).is_integer() for v in (self.default, self.min, self.max)
        ):
            raise ValueError(f"{self.name}: INT32 default/min/max must be integers")


class ParamError(ValueError):
    """Unknown parameter name or index."""


@dataclass(frozen=True, slots=True)
class SetResult:
    ok: bool
    reason: str
    value: float | int  # the stored value after the call (unchanged when refused)


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


_R = ParamType.REAL32
_I = ParamType.INT32


def _rate_gains(axis: str, p: float, i: float, d: float) -> list[ParamDef]:
    group = "Multicopter rate control"
    return [
        ParamDef(
            f"MC_{axis}RATE_P",
            _R,
            p,
            0.0,
            5.0,
            "",
            f"{axis.lower()} rate P gain (placeholder)",
            group,
        ),
        ParamDef(
            f"MC_{axis}RATE_I",
            _R,
            i,
            0.0,
            10.0,
            "",
            f"{axis.lower()} rate I gain (placeholder)",
            group,
        ),
        ParamDef(
            f"MC_{axis}RATE_D",
            _R,
            d,
            0.0,
            1.0,
            "",
            f"{axis.lower()} rate D gain (placeholder)",
            group,
        ),
    ]


PARAM_TABLE: tuple[ParamDef, ...] = (
    # Controller stack selection (simulator): which of the papers' controllers fly.
    ParamDef(
        "SIM_RATE_CTRL",
        _I,
        0,
        0,
        1,
        "",
        "rate controller: 0 = IVA-PI (paper 000), 1 = classical PID",
        "Simulator controllers",
    ),
    ParamDef(
        "SIM_ATT_CTRL",
        _I,
        0,
        0,
        2,
        "",
        "attitude controller: 0 = P to rate loop, 1 = PD torque (paper 001), 2 = MPC (paper 001)",
        "Simulator controllers",
    ),
    *_rate_gains("ROLL", 0.15, 0.2, 0.003),
    *_rate_gains("PITCH", 0.15, 0.2, 0.003),
    *_rate_gains("YAW", 0.2, 0.1, 0.0),
    ParamDef(
        "MC_ROLLRATE_MAX",
        _R,
        220.0,
        0.0,
        1800.0,
        "deg/s",
        "max roll rate setpoint",
        "Multicopter rate control",
    ),
    ParamDef(
        "MC_PITCHRATE_MAX",
        _R,
        220.0,
        0.0,
        1800.0,
        "deg/s",
        "max pitch rate setpoint",
        "Multicopter rate control",
    ),
    ParamDef(
        "MC_YAWRATE_MAX",
        _R,
        200.0,
        0.0,
        1800.0,
        "deg/s",
        "max yaw rate setpoint",
        "Multicopter rate control",
    ),
    ParamDef(
        "MC_ROLL_P",
        _R,
        6.5,
        0.0,
        12.0,
        "1/s",
        "roll attitude P gain (placeholder)",
        "Multicopter attitude control",
    ),
    ParamDef(
        "MC_PITCH_P",
        _R,
        6.5,
        0.0,
        12.0,
        "1/s",
        "pitch attitude P gain (placeholder)",
        "Multicopter attitude control",
    ),
    ParamDef(
        "MC_YAW_P",
        _R,
        2.8,
        0.0,
        5.0,
        "1/s",
        "yaw attitude P gain (placeholder)",
        "Multicopter attitude control",
    ),
    ParamDef(
        "MPC_XY_P",
        _R,
        0.95,
        0.0,
        2.0,
        "1/s",
        "horizontal position P gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_P",
        _R,
        1.0,
        0.0,
        2.0,
        "1/s",
        "vertical position P gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_XY_VEL_P_ACC",
        _R,
        1.8,
        1.2,
        5.0,
        "1/s",
        "horizontal velocity P gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_XY_VEL_I_ACC",
        _R,
        0.4,
        0.0,
        60.0,
        "1/s^2",
        "horizontal velocity I gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_XY_VEL_D_ACC",
        _R,
        0.2,
        0.1,
        2.0,
        "",
        "horizontal velocity D gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_VEL_P_ACC",
        _R,
        4.0,
        2.0,
        15.0,
        "1/s",
        "vertical velocity P gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_VEL_I_ACC",
        _R,
        2.0,
        0.2,
        3.0,
        "1/s^2",
        "vertical velocity I gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_VEL_D_ACC",
        _R,
        0.0,
        0.0,
        2.0,
        "",
        "vertical velocity D gain (placeholder)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_THR_HOVER",
        _R,
        0.5,
        0.1,
        0.8,
        "",
        "hover thrust fraction (placeholder, from the airframe)",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_XY_CRUISE",
        _R,
        5.0,
        3.0,
        20.0,
        "m/s",
        "horizontal cruise speed in missions and RTL",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_XY_VEL_MAX",
        _R,
        12.0,
        0.0,
        20.0,
        "m/s",
        "max horizontal velocity",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_VEL_MAX_UP",
        _R,
        3.0,
        0.5,
        8.0,
        "m/s",
        "max climb rate",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_Z_VEL_MAX_DN",
        _R,
        1.5,
        0.5,
        4.0,
        "m/s",
        "max descent rate",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_TKO_SPEED",
        _R,
        1.5,
        1.0,
        5.0,
        "m/s",
        "takeoff climb rate",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_LAND_SPEED",
        _R,
        0.7,
        0.6,
        4.0,
        "m/s",
        "landing descent rate",
        "Multicopter position control",
    ),
    ParamDef(
        "MPC_TILTMAX_AIR",
        _R,
        45.0,
        20.0,
        89.0,
        "deg",
        "max tilt in position-controlled flight",
        "Multicopter position control",
    ),
    ParamDef(
        "MIS_TAKEOFF_ALT",
        _R,
        2.5,
        0.0,
        80.0,
        "m",
        "takeoff altitude above home (MAVSDK set_takeoff_altitude)",
        "Mission",
    ),
    ParamDef(
        "NAV_ACC_RAD", _R, 2.0, 0.05, 200.0, "m", "default waypoint acceptance radius", "Mission"
    ),
    ParamDef(
        "RTL_RETURN_ALT",
        _R,
        30.0,
        0.0,
        150.0,
        "m",
        "return altitude above home (MAVSDK set_return_to_launch_altitude)",
        "Return mode",
    ),
    ParamDef(
        "RTL_DESCEND_ALT",
        _R,
        10.0,
        2.0,
        100.0,
        "m",
        "altitude above home where the final descent starts",
        "Return mode",
    ),
    ParamDef(
        "RTL_LAND_DELAY",
        _R,
        0.0,
        -1.0,
        300.0,
        "s",
        "hover time over home before landing (-1 = loiter)",
        "Return mode",
    ),
    ParamDef(
        "COM_DISARM_LAND",
        _R,
        2.0,
        -1.0,
        20.0,
        "s",
        "auto-disarm delay after landing (-1 = off)",
        "Commander",
    ),
    ParamDef(
        "COM_DISARM_PRFLT",
        _R,
        10.0,
        -1.0,
        20.0,
        "s",
        "auto-disarm when armed but not taken off (-1 = off)",
        "Commander",
    ),
    ParamDef("COM_DL_LOSS_T", _R, 10.0, 5.0, 300.0, "s", "GCS heartbeat loss timeout", "Failsafe"),
    ParamDef(
        "NAV_DLL_ACT",
        _I,
        2,
        0,
        6,
        "",
        "data link loss action: 0 off, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm",
        "Failsafe",
    ),
    ParamDef(
        "COM_OF_LOSS_T", _R, 1.0, 0.0, 60.0, "s", "offboard setpoint loss timeout", "Failsafe"
    ),
    ParamDef(
        "COM_OBL_RC_ACT",
        _I,
        5,
        0,
        7,
        "",
        "offboard loss action: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold, "
        "6 terminate, 7 disarm",
        "Failsafe",
    ),
    ParamDef(
        "COM_OF_STREAM_T",
        _R,
        0.0,
        0.0,
        10.0,
        "s",
        "offboard setpoint stream age needed to enter OFFBOARD (0: one recent setpoint)",
        "Failsafe",
    ),
    ParamDef(
        "COM_RC_LOSS_T", _R, 0.5, 0.0, 35.0, "s", "manual control (RC) loss timeout", "Failsafe"
    ),
    ParamDef(
        "NAV_RCL_ACT",
        _I,
        1,
        0,
        6,
        "",
        "RC loss action: 0 off, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm",
        "Failsafe",
    ),
    ParamDef(
        "COM_LOW_BAT_ACT",
        _I,
        3,
        0,
        3,
        "",
        "battery failsafe: 0 warn, 2 land at critical, 3 return at critical and land at emergency",
        "Failsafe",
    ),
    ParamDef(
        "BAT_LOW_THR",
        _R,
        0.15,
        0.12,
        0.5,
        "",
        "low battery threshold (fraction remaining)",
        "Battery",
    ),
    ParamDef(
        "BAT_CRIT_THR",
        _R,
        0.07,
        0.05,
        0.5,
        "",
        "critical battery threshold (fraction remaining)",
        "Battery",
    ),
    ParamDef(
        "BAT_EMERGEN_THR",
        _R,
        0.05,
        0.03,
        0.5,
        "",
        "emergency battery threshold (fraction remaining)",
        "Battery",
    ),
    ParamDef("BAT1_CAPACITY", _R, 5000.0, 100.0, 100000.0, "mAh", "battery capacity", "Battery"),
    ParamDef("BAT1_N_CELLS", _I, 3, 1, 14, "", "number of cells in series", "Battery"),
    ParamDef(
        "SIM_BAT_FIXED_V",
        _R,
        0.0,
        0.0,
        60.0,
        "V",
        "hold the battery at this voltage (0 = discharge model)",
        "Simulator battery",
    ),
    ParamDef(
        "SIM_BAT_MIN_PCT",
        _R,
        50.0,
        0.0,
        100.0,
        "%",
        "the simulated battery never drains below this charge",
        "Simulator battery",
    ),
    ParamDef(
        "SIM_WIND_N",
        _R,
        0.0,
        -30.0,
        30.0,
        "m/s",
        "mean wind velocity, north component",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_WIND_E",
        _R,
        0.0,
        -30.0,
        30.0,
        "m/s",
        "mean wind velocity, east component",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_WIND_D",
        _R,
        0.0,
        -10.0,
        10.0,
        "m/s",
        "mean wind velocity, down component",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_WIND_TURB",
        _R,
        0.0,
        0.0,
        10.0,
        "m/s",
        "turbulence intensity (standard deviation of gusts)",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_DIST_TX",
        _R,
        0.0,
        -1.0,
        1.0,
        "N m",
        "constant body-x disturbance torque",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_DIST_TY",
        _R,
        0.0,
        -1.0,
        1.0,
        "N m",
        "constant body-y disturbance torque",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_DIST_TZ",
        _R,
        0.0,
        -1.0,
        1.0,
        "N m",
        "constant body-z disturbance torque",
        "Simulator environment",
    ),
    ParamDef(
        "SIM_MOTOR_FAIL",
        _I,
        0,
        0,
        4,
        "",
        "failed motor: 0 none, 1..4 that motor",
        "Simulator failures",
    ),
    ParamDef(
        "SIM_MOTOR_EFF",
        _R,
        0.0,
        0.0,
        1.0,
        "",
        "thrust efficiency of the failed motor (0 = dead)",
        "Simulator failures",
    ),
    ParamDef("SIM_GPS_BLOCK", _I, 0, 0, 1, "", "1 = GPS outage (no fix)", "Simulator failures"),
    ParamDef(
        "SIM_NOISE_SCALE",
        _R,
        1.0,
        0.0,
        10.0,
        "",
        "sensor noise multiplier (0 = perfect sensors)",
        "Simulator sensors",
    ),
    # Autopilot behaviour (PX4 names; values are PX4's unless noted in docs/autopilot.md).
    ParamDef(
        "MIS_DIST_1WP",
        _R,
        900.0,
        0.0,
        10000.0,
        "m",
        "max distance from home to the first waypoint",
        "Mission",
    ),
    ParamDef(
        "COM_ARM_WO_GPS",
        _I,
        0,
        0,
        2,
        "",
        "arming without GPS: 0 refuse, 1 allow, 2 allow with warning",
        "Commander",
    ),
    ParamDef(
        "MPC_ACC_HOR",
        _R,
        3.0,
        2.0,
        15.0,
        "m/s^2",
        "horizontal acceleration limit of auto modes",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_ACC_UP_MAX",
        _R,
        4.0,
        1.0,
        15.0,
        "m/s^2",
        "upward acceleration limit",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_ACC_DOWN_MAX",
        _R,
        3.0,
        1.0,
        15.0,
        "m/s^2",
        "downward acceleration limit",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_LAND_CRWL",
        _R,
        0.3,
        0.1,
        10.0,
        "m/s",
        "descent speed below MPC_LAND_ALT3",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_LAND_ALT1",
        _R,
        10.0,
        0.0,
        122.0,
        "m",
        "height where the landing slow-down starts",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_LAND_ALT2",
        _R,
        5.0,
        0.0,
        122.0,
        "m",
        "height below which the landing speed is used",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_LAND_ALT3",
        _R,
        1.0,
        0.0,
        122.0,
        "m",
        "height below which the crawl speed is used",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_MAN_TILT_MAX",
        _R,
        35.0,
        0.0,
        90.0,
        "deg",
        "max tilt from the sticks in manual modes",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_MAN_Y_MAX",
        _R,
        150.0,
        0.0,
        400.0,
        "deg/s",
        "max yaw rate from the sticks",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_THR_MAX",
        _R,
        1.0,
        0.0,
        1.0,
        "",
        "max collective thrust fraction",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_HOLD_DZ", _R, 0.1, 0.0, 1.0, "", "stick deadband around centre", "Multicopter position"
    ),
    ParamDef(
        "MPC_VEL_MANUAL",
        _R,
        10.0,
        3.0,
        20.0,
        "m/s",
        "max horizontal speed from the sticks in POSCTL",
        "Multicopter position",
    ),
    ParamDef(
        "MPC_HOLD_MAX_XY",
        _R,
        0.8,
        0.0,
        3.0,
        "m/s",
        "speed below which POSCTL latches the position",
        "Multicopter position",
    ),
    ParamDef(
        "MC_ACRO_R_MAX",
        _R,
        220.0,
        0.0,
        1800.0,
        "deg/s",
        "ACRO full-stick roll rate (project default; PX4 100)",
        "Multicopter rate",
    ),
    ParamDef(
        "MC_ACRO_P_MAX",
        _R,
        220.0,
        0.0,
        1800.0,
        "deg/s",
        "ACRO full-stick pitch rate (project default; PX4 100)",
        "Multicopter rate",
    ),
    ParamDef(
        "MC_ACRO_Y_MAX",
        _R,
        200.0,
        0.0,
        1800.0,
        "deg/s",
        "ACRO full-stick yaw rate (project default; PX4 100)",
        "Multicopter rate",
    ),
    ParamDef(
        "NAV_MC_ALT_RAD",
        _R,
        0.8,
        0.05,
        200.0,
        "m",
        "altitude acceptance radius of mission items",
        "Mission",
    ),
    ParamDef(
        "LNDMC_TRIG_TIME",
        _R,
        1.0,
        0.1,
        10.0,
        "s",
        "land detector: time the landed conditions must hold",
        "Land detector",
    ),
    ParamDef(
        "LNDMC_Z_VEL_MAX",
        _R,
        0.5,
        0.1,
        10.0,
        "m/s",
        "land detector: max vertical speed when landed",
        "Land detector",
    ),
    ParamDef(
        "LNDMC_LOW_T_THR",
        _R,
        0.3,
        0.1,
        0.9,
        "",
        "land detector: thrust fraction counted as low",
        "Land detector",
    ),
    ParamDef(
        "LNDMC_GND_ALT",
        _R,
        0.15,
        0.0,
        5.0,
        "m",
        "land detector: height counted as on the ground (project)",
        "Land detector",
    ),
    # Paper 001's outer loops (eq. 28-32): PID gains on the position error, per axis
    # group. Seeded at start-up from controllers.position's design; PX4's MPC_* names
    # above describe a different (P-PID velocity) structure and are not used by it.
    ParamDef(
        "SIM_XY_KP",
        _R,
        1.848,
        0.0,
        20.0,
        "1/s^2",
        "horizontal position PID: P (acceleration per metre)",
        "Paper 001 cascade",
    ),
    ParamDef(
        "SIM_XY_KI",
        _R,
        0.288,
        0.0,
        20.0,
        "1/s^3",
        "horizontal position PID: I",
        "Paper 001 cascade",
    ),
    ParamDef(
        "SIM_XY_KD",
        _R,
        2.24,
        0.0,
        20.0,
        "1/s",
        "horizontal position PID: D (on the velocity error)",
        "Paper 001 cascade",
    ),
    ParamDef(
        "SIM_Z_KP",
        _R,
        4.96,
        0.0,
        50.0,
        "1/s^2",
        "altitude PID: P (eq. 28 K_1p)",
        "Paper 001 cascade",
    ),
    ParamDef(
        "SIM_Z_KI",
        _R,
        1.2,
        0.0,
        50.0,
        "1/s^3",
        "altitude PID: I (eq. 28 K_1i)",
        "Paper 001 cascade",
    ),
    ParamDef(
        "SIM_Z_KD", _R, 3.5, 0.0, 50.0, "1/s", "altitude PID: D (eq. 28 K_1d)", "Paper 001 cascade"
    ),
)


class ParamStore:
    """Current values of a parameter table, with range and type checks on write.

    Iteration and indices follow the table order, which is stable across runs
    (MAVLink ``param_index``).
    """

    def __init__(self, table: Sequence[ParamDef] = PARAM_TABLE) -> None:
        self._defs: tuple[ParamDef, ...] = tuple(table)
        self._index: dict[str, int] = {}
        for i, d in enumerate(self._defs):
            if d.name in self._index:
                raise ValueError(f"duplicate parameter name {d.name!r} in the table")
            self._index[d.name] = i
        self._values: list[float | int] = [self._coerce_default(d) for d in self._defs]

    @staticmethod
    def _coerce_default(d: ParamDef) -> float | int:
        return int(d.default) if d.type is ParamType.INT32 else float(d.default)

    def __len__(self) -> int:
        return len(self._defs)

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def index_of(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def definition(self, name: str) -> ParamDef:
        return self._defs[self.index_of(name)]

    def by_index(self, index: int) -> ParamDef:
        if not 0 <= index < len(self._defs):
            raise ParamError(f"parameter index {index} outside 0..{len(self._defs) - 1}")
        return self._defs[index]

    def get(self, name: str) -> float | int:
        return self._values[self.index_of(name)]

    def as_dict(self) -> dict[str, float | int]:
        return {d.name: v for d, v in zip(self._defs, self._values, strict=True)}

    def reset(self) -> None:
        self._values = [self._coerce_default(d) for d in self._defs]

    def set(self, name: str, value: float | int) -> SetResult:
        """Write a value; a refusal leaves the stored value unchanged and says why."""
        if name not in self._index:
            return SetResult(False, f"unknown parameter {name!r}", math.nan)
        i = self._index[name]
        d = self._defs[i]
        current = self._values[i]
        if isinstance(value, bool) or not isinstance(value, int | float):
            return SetResult(False, f"{name}: value must be a number", current)
        if not math.isfinite(value):
            return SetResult(False, f"{name}: value {value} is not finite", current)
        if d.type is ParamType.INT32 and not float(value).is_integer():
            return SetResult(False, f"{name} is INT32: {value} is not an integer", current)
        lo, hi, v = float(d.min), float(d.max), float(value)
        if d.type is ParamType.REAL32:
            # MAVLink carries REAL32 as float32: compare at that precision, or a GCS
            # writing exactly the documented minimum (0.12 -> 0.11999999) is refused.
            lo, hi, v = _f32(lo), _f32(hi), _f32(v)
        if not (lo <= v <= hi):
            unit = f" {d.unit}" if d.unit else ""
            return SetResult(
                False, f"{name}: {value:g} outside [{d.min:g}, {d.max:g}]{unit}", current
            )
        new = int(value) if d.type is ParamType.INT32 else float(value)
        self._values[i] = new
        return SetResult(True, "", new)
