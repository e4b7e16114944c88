"""The parameter table, defined once as data, and the one store of the values.

The table feeds the PARAM microservice (MAVLink names, types, indices), every
component of the vehicle (through typed snapshots they build on change), the
ground station (``parameters.json``, PX4's component-metadata format: range,
unit, descriptions, enum values). Names follow PX4 where PX4 has the parameter,
with PX4's type, range and unit, so PX4 ground stations and MAVSDK
(``MIS_TAKEOFF_ALT``, ``set_param_int("COM_DL_LOSS_T", 5)``) work unchanged;
simulator knobs are prefixed ``SIM_``. A default is the value the vehicle flies
with: the designed gains come from ``sitl.params_designed``, generated offline
from the controller design (``python -m sitl.params_design``) so no start-up pays for
scipy; a test recomputes the design and compares.

Where PX4 has a parameter this vehicle's structure cannot honour, the entry
says so (``unsupported``) and a vehicle store refuses any value but the default.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from controllers.airframe import DEFAULT_AIRFRAME, Airframe
from mavcommon.params import ParamType, to_float32
from sitl.params_designed import DESIGNED_DEFAULTS

PARAM_ID_MAX_LEN = 16
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_FLOAT32_MAX = 3.4028234663852886e38


def json_type_name(kind: ParamType) -> str:
    """The type's name in PX4's parameters.json."""
    return "Int32" if kind is ParamType.INT32 else "Float"


_f32 = to_float32


def _type_limits(kind: ParamType) -> tuple[float, float]:
    if kind is ParamType.INT32:
        return float(_INT32_MIN), float(_INT32_MAX)
    return -_FLOAT32_MAX, _FLOAT32_MAX


@dataclass(frozen=True, slots=True, kw_only=True)
class ParamDef:
    """One parameter. A ``min``/``max`` left out is the type's own limit (PX4 leaves
    many open); ``bounded_below``/``bounded_above`` say whether it was given."""

    name: str
    type: ParamType
    default: float
    short_desc: str
    group: str
    min: float = -math.inf
    max: float = math.inf
    unit: str = ""
    long_desc: str = ""
    values: tuple[tuple[int, str], ...] = ()
    """Enum choices (value, meaning); any other value is refused."""
    reboot_required: bool = False
    """Read once when the vehicle starts (``sitl run --param``); refused while it runs."""
    decimal_places: int | None = None
    unsupported: str = ""
    """Non-empty: PX4 has this parameter but this vehicle cannot honour it; why, for the user."""

    def __post_init__(self) -> None:
        if not self.name or len(self.name) > PARAM_ID_MAX_LEN or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1..16 ASCII characters")
        if isinstance(self.values, Mapping):
            object.__setattr__(self, "values", tuple(sorted(self.values.items())))
        type_lo, type_hi = _type_limits(self.type)
        # Left open (PX4 leaves many bounds open): the type's own limit.
        if self.min == -math.inf:
            object.__setattr__(self, "min", type_lo)
        if self.max == math.inf:
            object.__setattr__(self, "max", type_hi)
        lo, hi = self.lower, self.upper
        if not (lo <= self.default <= hi):
            raise ValueError(f"{self.name}: default {self.default} outside [{lo}, {hi}]")
        if self.type is ParamType.INT32:
            if not all(float(v).is_integer() for v in (self.default, self.min, self.max)):
                raise ValueError(f"{self.name}: INT32 default/min/max must be integers")
        elif self.values:
            raise ValueError(f"{self.name}: enum values need an INT32 parameter")
        if self.values and int(self.default) not in dict(self.values):
            raise ValueError(f"{self.name}: default {self.default} is not one of its values")

    @property
    def description(self) -> str:
        return self.short_desc

    @property
    def lower(self) -> float:
        return float(self.min)

    @property
    def upper(self) -> float:
        return float(self.max)

    @property
    def bounded_below(self) -> bool:
        return self.lower > _type_limits(self.type)[0]

    @property
    def bounded_above(self) -> bool:
        return self.upper < _type_limits(self.type)[1]

    def coerce(self, value: float) -> float | int:
        return int(value) if self.type is ParamType.INT32 else float(value)


class ParamError(ValueError):
    """Unknown parameter name or index."""


class SetError(enum.Enum):
    """Why a write was refused (the PARAM service maps it to MAV_PARAM_ERROR)."""

    NONE = "none"
    UNKNOWN = "unknown"
    INVALID = "invalid"  # not a number, not finite, wrong type, out of range, not a choice
    REFUSED = "refused"  # valid, but this vehicle cannot honour it (a validator said why)


@dataclass(frozen=True, slots=True)
class SetResult:
    ok: bool
    reason: str
    value: float | int  # the stored value after the call (unchanged when refused)
    error: SetError = SetError.NONE


Subscriber = Callable[["ParamStore", frozenset[str]], None]
"""Called after every accepted write, with the store and the names written."""
Validator = Callable[[ParamDef, "float | int"], str]
"""Returns why a valid value must still be refused, or "" to accept it."""


_R = ParamType.REAL32
_I = ParamType.INT32


def _real(name: str, default: float, short: str, group: str, **kw: Any) -> ParamDef:
    return ParamDef(name=name, type=_R, default=default, short_desc=short, group=group, **kw)


def _int(name: str, default: int, short: str, group: str, **kw: Any) -> ParamDef:
    return ParamDef(name=name, type=_I, default=default, short_desc=short, group=group, **kw)


def _enabled(name: str, default: int, short: str, group: str, **kw: Any) -> ParamDef:
    return _int(name, default, short, group, min=0, max=1,
                values={0: "Disabled", 1: "Enabled"}, **kw)  # fmt: skip


_RATE = "Multicopter Rate Control"
_ATT = "Multicopter Attitude Control"
_POS = "Multicopter Position Control"
_MISSION = "Mission"
_RTL = "Return Mode"
_COMMANDER = "Commander"
_BATTERY = "Battery Calibration"
_LAND = "Land Detector"
_SIM_CTRL = "Simulator controllers"
_SIM_ENV = "Simulator environment"
_SIM_FAIL = "Simulator failures"
_SIM_BAT = "Simulator battery"
_CASCADE = "Paper 001 cascade"

_PX4_CASCADE = (
    "the position loop here is paper 001's PID on the position error (SIM_XY_K*, SIM_Z_K*), "
    "not PX4's P position + PID velocity cascade; the same linear loop is "
    "KP = VEL_P*P + VEL_I, KI = VEL_I*P, KD = VEL_P"
)
_PX4_CASCADE_D = (
    "the position loop here is paper 001's PID on the position error (SIM_XY_K*, SIM_Z_K*); "
    "PX4's derivative of the velocity error needs an acceleration term it does not have"
)


def _rate_gains(axis: str) -> list[ParamDef]:
    ax = axis.lower()
    p_name, i_name, d_name = f"MC_{axis}RATE_P", f"MC_{axis}RATE_I", f"MC_{axis}RATE_D"
    title = axis.title()
    laws = (
        "In per-motor newtons per rad/s of rate error for paper 000's IVA-PI law; the classical "
        "PID (SIM_RATE_CTRL=1) divides it by its hover-tangent slope dF/du, so both laws close "
        "the same loop at hover. Default: the cascade design (controllers.design: rate PID "
        "placed with the motor lag and the D filter, attitude P a quarter of its bandwidth). "
        "PX4's bounds are for its normalized output and do not apply to newtons."
    )
    return [
        _real(p_name, DESIGNED_DEFAULTS[p_name], f"{title} rate P gain",
              _RATE, min=0.0, max=5.0, decimal_places=4,
              long_desc=f"Control output for a {ax} rate error of 1 rad/s. {laws}"),
        _real(i_name, DESIGNED_DEFAULTS[i_name], f"{title} rate I gain",
              _RATE, min=0.0, max=20.0, decimal_places=4,
              long_desc=f"Control output per rad of integrated {ax} rate error. {laws}"),
        _real(d_name, DESIGNED_DEFAULTS[d_name], f"{title} rate D gain",
              _RATE, min=0.0, max=1.0, decimal_places=4,
              long_desc=f"Control output per rad/s^2 of {ax} rate derivative (on the "
              f"measurement, filtered). {laws}"),
    ]  # fmt: skip


def _cascade_gains(axis: str, what: str, eq: str) -> list[ParamDef]:
    design = (
        "Default: placed at (s^2 + 2*zeta*w*s + w^2)(s + p) on the double integrator "
        "(controllers.position)."
    )
    return [
        _real(f"SIM_{axis}_KP", DESIGNED_DEFAULTS[f"SIM_{axis}_KP"], f"{what} PID: P", _CASCADE,
              min=0.0, max=50.0 if axis == "Z" else 20.0, unit="1/s^2", decimal_places=4,
              long_desc=f"Commanded acceleration per metre of position error{eq}. {design}"),
        _real(f"SIM_{axis}_KI", DESIGNED_DEFAULTS[f"SIM_{axis}_KI"], f"{what} PID: I", _CASCADE,
              min=0.0, max=50.0 if axis == "Z" else 20.0, unit="1/s^3", decimal_places=4,
              long_desc=f"Commanded acceleration per metre-second of integrated position error. "
              f"{design}"),
        _real(f"SIM_{axis}_KD", DESIGNED_DEFAULTS[f"SIM_{axis}_KD"], f"{what} PID: D", _CASCADE,
              min=0.0, max=50.0 if axis == "Z" else 20.0, unit="1/s", decimal_places=4,
              long_desc=f"Commanded acceleration per m/s of velocity error. {design}"),
    ]  # fmt: skip


_ACTIONS_DLL = {0: "Disabled", 1: "Hold mode", 2: "Return mode", 3: "Land mode",
                5: "Terminate", 6: "Disarm"}  # fmt: skip
_ACTIONS_RCL = {1: "Hold mode", 2: "Return mode", 3: "Land mode", 5: "Terminate", 6: "Disarm"}

PARAM_TABLE: tuple[ParamDef, ...] = (
    # Controller stack selection (simulator): which of the papers' controllers fly.
    _int(
        "SIM_RATE_CTRL",
        0,
        "Rate controller",
        _SIM_CTRL,
        min=0,
        max=1,
        values={0: "IVA-PI (paper 000)", 1: "classical PID"},
        long_desc="Which rate law flies. Both read the MC_*RATE_* gains, each in its own "
        "units; switching starts the engaged loops from rest.",
    ),
    _int(
        "SIM_ATT_CTRL",
        0,
        "Attitude controller",
        _SIM_CTRL,
        min=0,
        max=2,
        values={
            0: "attitude P into the rate loop",
            1: "PD torque (paper 001)",
            2: "MPC torque (paper 001)",
        },
        long_desc="Which attitude law flies. Only 0 uses the rate loop and the MC_*_P, "
        "MC_*RATE_* parameters; 1 and 2 command body torque through paper 001's mixer and "
        "carry their own designed gains.",
    ),
    *_rate_gains("ROLL"),
    *_rate_gains("PITCH"),
    *_rate_gains("YAW"),
    _real(
        "MC_ROLLRATE_MAX",
        220.0,
        "Max roll rate",
        _ATT,
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Limit of the roll rate the attitude P law asks for.",
    ),
    _real(
        "MC_PITCHRATE_MAX",
        220.0,
        "Max pitch rate",
        _ATT,
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Limit of the pitch rate the attitude P law asks for.",
    ),
    _real(
        "MC_YAWRATE_MAX",
        200.0,
        "Max yaw rate",
        _ATT,
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Limit of the yaw rate the attitude P law asks for.",
    ),
    _real(
        "MC_ROLL_P",
        DESIGNED_DEFAULTS["MC_ROLL_P"],
        "Roll P gain",
        _ATT,
        min=0.0,
        max=12.0,
        decimal_places=2,
        long_desc="Desired roll rate in rad/s per rad of roll error (SIM_ATT_CTRL=0). "
        "Default: the cascade design (a quarter of the rate loop's bandwidth, lowered until "
        "the attitude loop's damping is 0.7); PX4 ships 4.",
    ),
    _real(
        "MC_PITCH_P",
        DESIGNED_DEFAULTS["MC_PITCH_P"],
        "Pitch P gain",
        _ATT,
        min=0.0,
        max=12.0,
        decimal_places=2,
        long_desc="Desired pitch rate in rad/s per rad of pitch error (SIM_ATT_CTRL=0). "
        "Default: the cascade design; PX4 ships 4.",
    ),
    _real(
        "MC_YAW_P",
        DESIGNED_DEFAULTS["MC_YAW_P"],
        "Yaw P gain",
        _ATT,
        min=0.0,
        max=5.0,
        decimal_places=2,
        long_desc="Desired yaw rate in rad/s per rad of yaw error (SIM_ATT_CTRL=0). "
        "Default: the cascade design; PX4 ships 2.8.",
    ),
    # PX4's position-loop gains: a structure this vehicle does not fly.
    _real(
        "MPC_XY_P",
        0.95,
        "Proportional gain for horizontal position error",
        _POS,
        min=0.0,
        max=2.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_Z_P",
        1.0,
        "Proportional gain for vertical position error",
        _POS,
        min=0.1,
        max=1.5,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_XY_VEL_P_ACC",
        1.8,
        "Proportional gain for horizontal velocity error",
        _POS,
        min=1.2,
        max=5.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_XY_VEL_I_ACC",
        0.4,
        "Integral gain for horizontal velocity error",
        _POS,
        min=0.0,
        max=60.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_XY_VEL_D_ACC",
        0.2,
        "Differential gain for horizontal velocity error",
        _POS,
        min=0.1,
        max=2.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE_D,
    ),
    _real(
        "MPC_Z_VEL_P_ACC",
        4.0,
        "Proportional gain for vertical velocity error",
        _POS,
        min=2.0,
        max=15.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_Z_VEL_I_ACC",
        2.0,
        "Integral gain for vertical velocity error",
        _POS,
        min=0.2,
        max=3.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE,
    ),
    _real(
        "MPC_Z_VEL_D_ACC",
        0.0,
        "Differential gain for vertical velocity error",
        _POS,
        min=0.0,
        max=2.0,
        decimal_places=2,
        unsupported=_PX4_CASCADE_D,
    ),
    _real(
        "MPC_THR_HOVER",
        0.5,
        "Vertical thrust required to hover",
        _POS,
        min=0.1,
        max=0.8,
        unit="norm",
        decimal_places=2,
        long_desc="Thrust a centred throttle stick gives in Stabilized mode, and the "
        "reference of the land detector's low-thrust test (LNDMC_LOW_T_THR). Not estimated "
        "in flight as PX4 does; the position loop computes its thrust from the airframe.",
    ),
    _real(
        "MPC_XY_CRUISE",
        5.0,
        "Default horizontal velocity in autonomous modes",
        _POS,
        min=3.0,
        max=20.0,
        unit="m/s",
        decimal_places=0,
        long_desc="Missions, Return and Goto, unless an item says otherwise.",
    ),
    _real(
        "MPC_XY_VEL_MAX",
        12.0,
        "Maximum horizontal velocity",
        _POS,
        min=0.0,
        max=20.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "MPC_Z_VEL_MAX_UP",
        3.0,
        "Maximum ascent velocity",
        _POS,
        min=0.5,
        max=8.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "MPC_Z_VEL_MAX_DN",
        1.5,
        "Maximum descent velocity",
        _POS,
        min=0.5,
        max=4.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "MPC_TKO_SPEED",
        1.5,
        "Takeoff climb rate",
        _POS,
        min=1.0,
        max=5.0,
        unit="m/s",
        decimal_places=2,
    ),
    _real(
        "MPC_LAND_SPEED", 0.7, "Landing descend rate", _POS, min=0.6, unit="m/s", decimal_places=1
    ),
    _real(
        "MPC_TILTMAX_AIR",
        30.0,
        "Maximum tilt angle in air",
        _POS,
        min=20.0,
        max=89.0,
        unit="deg",
        decimal_places=0,
        long_desc="Largest tilt the position loop commands, in every position-controlled "
        "mode (it also caps the tilt a manual mode asks for); the attitude loop's "
        "overshoot comes on top. Project default 30 (paper 001's tilt bound); PX4 ships 45.",
    ),
    _real(
        "MIS_TAKEOFF_ALT",
        2.5,
        "Default take-off altitude",
        _MISSION,
        min=0.0,
        max=80.0,
        unit="m",
        decimal_places=1,
        long_desc="Relative altitude a take-off climbs to if not otherwise specified "
        "(MAVSDK set_takeoff_altitude).",
    ),
    _real(
        "NAV_ACC_RAD",
        2.0,
        "Acceptance Radius",
        _MISSION,
        min=0.05,
        max=200.0,
        unit="m",
        decimal_places=1,
        long_desc="Default horizontal acceptance radius of a waypoint. "
        "Project default; PX4 ships 10.",
    ),
    _real(
        "RTL_RETURN_ALT",
        30.0,
        "Return mode return altitude",
        _RTL,
        min=0.0,
        unit="m",
        decimal_places=1,
        long_desc="Return climbs to this height above home unless already higher "
        "(MAVSDK set_return_to_launch_altitude). Project default; PX4 ships 60.",
    ),
    _real(
        "RTL_DESCEND_ALT",
        10.0,
        "Return mode loiter altitude",
        _RTL,
        min=0.0,
        unit="m",
        decimal_places=1,
        long_desc="After returning, the vehicle descends to this height above home and "
        "waits RTL_LAND_DELAY before it lands. Project default; PX4 ships 30.",
    ),
    _real(
        "RTL_LAND_DELAY",
        0.0,
        "Return mode delay",
        _RTL,
        min=-1.0,
        unit="s",
        decimal_places=1,
        long_desc="Time over home at RTL_DESCEND_ALT before landing; -1 loiters there.",
    ),
    _real(
        "MC_ORBIT_RAD_MAX",
        1000.0,
        "Maximum radius of orbit",
        _POS,
        min=1.0,
        max=10000.0,
        unit="m",
        decimal_places=3,
        long_desc='A DO_ORBIT with a larger radius is refused ("Orbit radius limit exceeded").',
    ),
    _int(
        "MC_ORBIT_YAW_MOD",
        0,
        "Orbit mode yaw behaviour",
        _POS,
        min=0,
        max=4,
        values={
            0: "Front to circle center",
            1: "Hold initial heading",
            2: "Uncontrolled",
            3: "Front tangent to circle",
            4: "RC controlled",
        },
        long_desc="Yaw behaviour of an orbit whose DO_ORBIT leaves param3 NaN.",
    ),
    _int(
        "GF_ACTION",
        2,
        "Geofence violation action",
        "Geofence",
        min=0,
        max=5,
        values={
            0: "None",
            1: "Warning",
            2: "Hold mode",
            3: "Return mode",
            4: "Terminate",
            5: "Land mode",
        },
        long_desc="What a breach of the uploaded fence, GF_MAX_HOR_DIST or GF_MAX_VER_DIST "
        "does in the air; Terminate stops the motors.",
    ),
    _real(
        "GF_MAX_HOR_DIST",
        0.0,
        "Max horizontal distance from home",
        "Geofence",
        min=0.0,
        max=10000.0,
        unit="m",
        decimal_places=1,
        long_desc="0: no limit.",
    ),
    _real(
        "GF_MAX_VER_DIST",
        0.0,
        "Max vertical distance from home",
        "Geofence",
        min=0.0,
        max=10000.0,
        unit="m",
        decimal_places=1,
        long_desc="Height above home; 0: no limit.",
    ),
    _real(
        "FLW_TGT_HT",
        8.0,
        "Follow target height",
        "Follow target",
        min=8.0,
        unit="m",
        decimal_places=1,
        long_desc="Height above home the vehicle follows at (FLW_TGT_ALT_M 0).",
    ),
    _real(
        "FLW_TGT_DST",
        8.0,
        "Distance to follow target from",
        "Follow target",
        min=1.0,
        unit="m",
        decimal_places=1,
        long_desc="Horizontal distance kept from the target.",
    ),
    _real(
        "FLW_TGT_FA",
        180.0,
        "Follow Angle setting in degrees",
        "Follow target",
        min=-180.0,
        max=180.0,
        unit="",
        decimal_places=1,
        long_desc="Where round the target the vehicle stays, from the target's course: "
        "0 in front, 90 right, 180 behind, -90 left.",
    ),
    _int(
        "FLW_TGT_ALT_M",
        0,
        "Altitude control mode",
        "Follow target",
        min=0,
        max=2,
        values={0: "2D tracking", 1: "2D + terrain", 2: "3D tracking"},
        long_desc="0 and 1 fly at FLW_TGT_HT above home (flat terrain), 2 at "
        "FLW_TGT_HT above the target.",
    ),
    _real(
        "FLW_TGT_MAX_VEL",
        5.0,
        "Maximum tangential velocity setting for generating the follow orbit trajectory",
        "Follow target",
        min=0.0,
        max=20.0,
        unit="",
        decimal_places=1,
        long_desc="Speed at which the vehicle moves round the target when the target turns.",
    ),
    _real(
        "FLW_TGT_RS",
        0.1,
        "Responsiveness to target movement in Target Estimator",
        "Follow target",
        min=0.0,
        max=1.0,
        decimal_places=2,
        long_desc="0 follows the reported position at once, near 1 smooths it strongly.",
    ),
    _real(
        "COM_DISARM_LAND",
        2.0,
        "Time-out for auto disarm after landing",
        _COMMANDER,
        unit="s",
        decimal_places=1,
        long_desc="Zero or negative: no auto-disarm.",
    ),
    _real(
        "COM_DISARM_PRFLT",
        10.0,
        "Time-out for auto disarm if not taking off",
        _COMMANDER,
        unit="s",
        decimal_places=1,
        long_desc="Zero or negative: no auto-disarm.",
    ),
    _int(
        "COM_DL_LOSS_T",
        10,
        "GCS connection loss time threshold",
        _COMMANDER,
        min=5,
        max=300,
        unit="s",
        long_desc="Seconds without a ground-station heartbeat before NAV_DLL_ACT.",
    ),
    _int(
        "NAV_DLL_ACT",
        2,
        "Set GCS connection loss failsafe mode",
        _COMMANDER,
        min=0,
        max=6,
        values=_ACTIONS_DLL,
        long_desc="Project default 2 (return); PX4 ships 0.",
    ),
    _real(
        "COM_OF_LOSS_T",
        1.0,
        "Offboard connection loss timeout",
        _COMMANDER,
        min=0.0,
        max=60.0,
        unit="s",
        decimal_places=2,
    ),
    _int(
        "COM_OBL_RC_ACT",
        5,
        "Set offboard loss failsafe mode",
        _COMMANDER,
        min=0,
        max=7,
        values={
            0: "Position mode",
            1: "Altitude mode",
            2: "Stabilized",
            3: "Return mode",
            4: "Land mode",
            5: "Hold mode",
            6: "Terminate",
            7: "Disarm",
        },
        long_desc="0-2 only with live sticks, otherwise hold. Project default 5; PX4 ships 0.",
    ),
    _real(
        "COM_OF_STREAM_T",
        0.0,
        "Offboard stream age needed to enter Offboard",
        _COMMANDER,
        min=0.0,
        max=10.0,
        unit="s",
        decimal_places=1,
        long_desc="Project parameter (not in PX4): how long setpoints must have streamed at "
        ">= 2 Hz before OFFBOARD is accepted; 0 needs one setpoint within the last 0.5 s.",
    ),
    _real(
        "COM_RC_LOSS_T",
        0.5,
        "Manual control loss timeout",
        _COMMANDER,
        min=0.0,
        max=35.0,
        unit="s",
        decimal_places=1,
    ),
    _int(
        "NAV_RCL_ACT",
        1,
        "Set manual control loss failsafe mode",
        _COMMANDER,
        min=1,
        max=6,
        values=_ACTIONS_RCL,
        long_desc="Project default 1 (hold); PX4 ships 2.",
    ),
    _int(
        "COM_LOW_BAT_ACT",
        3,
        "Battery failsafe mode",
        _COMMANDER,
        min=0,
        max=3,
        values={
            0: "Warning",
            2: "Land mode",
            3: "Return at critical level, land at emergency level",
        },
        long_desc="Project default 3; PX4 ships 0.",
    ),
    _real(
        "BAT_LOW_THR",
        0.15,
        "Low threshold",
        _BATTERY,
        min=0.12,
        max=0.5,
        unit="norm",
        decimal_places=2,
        long_desc="Remaining fraction reported as low. Read live (PX4: at "
        "boot); the upper bound is 0.5 here (PX4 0.4) so a test pack reaches it quickly.",
    ),
    _real(
        "BAT_CRIT_THR",
        0.07,
        "Critical threshold",
        _BATTERY,
        min=0.05,
        max=0.5,
        unit="norm",
        decimal_places=2,
        long_desc="Remaining fraction reported as critical (COM_LOW_BAT_ACT)."
        " Read live; upper bound 0.5 here (PX4 0.1).",
    ),
    _real(
        "BAT_EMERGEN_THR",
        0.05,
        "Emergency threshold",
        _BATTERY,
        min=0.03,
        max=0.5,
        unit="norm",
        decimal_places=2,
        long_desc="Remaining fraction reported as emergency. "
        "Read live; upper bound 0.5 here (PX4 0.07).",
    ),
    _real(
        "BAT1_CAPACITY",
        5000.0,
        "Battery 1 capacity",
        _BATTERY,
        min=-1.0,
        max=100000.0,
        unit="mAh",
        decimal_places=0,
        reboot_required=True,
        long_desc="Capacity of the simulated pack. Project default; PX4 ships -1 (unknown), "
        "which the simulated pack cannot be.",
    ),
    _int(
        "BAT1_N_CELLS",
        3,
        "Number of cells for battery 1",
        _BATTERY,
        min=1,
        max=16,
        values={n: f"{n}S Battery" for n in range(1, 17)},
        reboot_required=True,
    ),
    _real(
        "SIM_BAT_FIXED_V",
        0.0,
        "Fixed battery voltage",
        _SIM_BAT,
        min=0.0,
        max=60.0,
        unit="V",
        decimal_places=2,
        reboot_required=True,
        long_desc="Hold the simulated pack at this voltage (0 = the discharge model).",
    ),
    _real(
        "SIM_BAT_MIN_PCT",
        50.0,
        "Simulator Battery minimal percentage",
        _SIM_BAT,
        min=0.0,
        max=100.0,
        unit="%",
        decimal_places=1,
        long_desc="The simulated pack never drains below this charge.",
    ),
    _real(
        "SIM_WIND_N",
        0.0,
        "Mean wind, north",
        _SIM_ENV,
        min=-30.0,
        max=30.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "SIM_WIND_E",
        0.0,
        "Mean wind, east",
        _SIM_ENV,
        min=-30.0,
        max=30.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "SIM_WIND_D",
        0.0,
        "Mean wind, down",
        _SIM_ENV,
        min=-10.0,
        max=10.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "SIM_WIND_TURB",
        0.0,
        "Turbulence intensity",
        _SIM_ENV,
        min=0.0,
        max=10.0,
        unit="m/s",
        decimal_places=1,
        long_desc="Standard deviation of the gusts.",
    ),
    _real(
        "SIM_DIST_TX",
        0.0,
        "Disturbance torque, body x",
        _SIM_ENV,
        min=-1.0,
        max=1.0,
        unit="N m",
        decimal_places=3,
    ),
    _real(
        "SIM_DIST_TY",
        0.0,
        "Disturbance torque, body y",
        _SIM_ENV,
        min=-1.0,
        max=1.0,
        unit="N m",
        decimal_places=3,
    ),
    _real(
        "SIM_DIST_TZ",
        0.0,
        "Disturbance torque, body z",
        _SIM_ENV,
        min=-1.0,
        max=1.0,
        unit="N m",
        decimal_places=3,
    ),
    _int(
        "SIM_MOTOR_FAIL",
        0,
        "Failed motor",
        _SIM_FAIL,
        min=0,
        max=4,
        values={0: "none", 1: "motor 1", 2: "motor 2", 3: "motor 3", 4: "motor 4"},
    ),
    _real(
        "SIM_MOTOR_EFF",
        0.0,
        "Thrust efficiency of the failed motor",
        _SIM_FAIL,
        min=0.0,
        max=1.0,
        unit="norm",
        decimal_places=2,
        long_desc="Fraction of its commanded thrust the failed motor delivers (0 = dead, "
        "0.5 = half thrust).",
    ),
    _enabled("SIM_GPS_BLOCK", 0, "Block GPS", _SIM_FAIL, long_desc="1 = GPS outage (no fix)."),
    _real(
        "SIM_NOISE_SCALE",
        1.0,
        "Sensor noise multiplier",
        "Simulator sensors",
        min=0.0,
        max=10.0,
        decimal_places=2,
        reboot_required=True,
        long_desc="Scales every noise and bias level of the simulated IMU, barometer, "
        "magnetometer and GPS (0 = exact sensors). The filter's noise levels follow it.",
    ),
    _int(
        "SIM_EST",
        1,
        "State the flight stack flies on",
        "Simulator sensors",
        min=0,
        max=1,
        values={0: "truth", 1: "navigation filter"},
        reboot_required=True,
        long_desc="0: the true state (ArduPilot's perfect AHRS); 1: the error-state EKF on "
        "the simulated sensors (docs/estimation.md), as PX4 and ArduPilot SITL fly on their "
        "EKF. The filter runs in both cases, so ESTIMATOR_STATUS always reports it.",
    ),
    _enabled(
        "SYS_FAILURE_EN",
        0,
        "Enable failure injection",
        "Simulator failures",
        long_desc="PX4's switch for MAV_CMD_INJECT_FAILURE: while 0 the command is refused.",
    ),
    # Autopilot behaviour (PX4 names; values are PX4's unless noted).
    _real(
        "MIS_DIST_1WP",
        900.0,
        "Maximal horizontal distance from Home to first waypoint",
        _MISSION,
        min=0.0,
        max=10000.0,
        unit="m",
        decimal_places=1,
        long_desc="A mission whose first waypoint is farther is refused.",
    ),
    _int(
        "COM_ARM_WO_GPS",
        0,
        "Arming without GNSS configuration",
        _COMMANDER,
        min=0,
        max=2,
        values={0: "Deny arming", 1: "Allow arming (with warning)", 2: "Allow arming (no warning)"},
        long_desc="Non-zero allows arming without GPS in MANUAL/STABILIZED/ACRO/ALTCTL. "
        "Project default 0; PX4 ships 1.",
    ),
    _real(
        "MPC_ACC_HOR",
        3.0,
        "Acceleration for autonomous and for manual modes",
        _POS,
        min=2.0,
        max=15.0,
        unit="m/s^2",
        decimal_places=1,
    ),
    _real(
        "MPC_ACC_UP_MAX",
        4.0,
        "Maximum upwards acceleration in climb rate controlled modes",
        _POS,
        min=2.0,
        max=15.0,
        unit="m/s^2",
        decimal_places=1,
    ),
    _real(
        "MPC_ACC_DOWN_MAX",
        3.0,
        "Maximum downwards acceleration in climb rate controlled modes",
        _POS,
        min=2.0,
        max=15.0,
        unit="m/s^2",
        decimal_places=1,
    ),
    _real(
        "MPC_LAND_CRWL",
        0.3,
        "Land crawl descend rate",
        _POS,
        min=0.1,
        unit="m/s",
        decimal_places=1,
        long_desc="Used below MPC_LAND_ALT3.",
    ),
    _real(
        "MPC_LAND_ALT1",
        10.0,
        "Altitude for 1. step of slow landing (descend)",
        _POS,
        min=0.0,
        max=122.0,
        unit="m",
        decimal_places=1,
    ),
    _real(
        "MPC_LAND_ALT2",
        5.0,
        "Altitude for 2. step of slow landing (landing)",
        _POS,
        min=0.0,
        max=122.0,
        unit="m",
        decimal_places=1,
    ),
    _real(
        "MPC_LAND_ALT3",
        1.0,
        "Altitude for 3. step of slow landing",
        _POS,
        min=0.0,
        max=122.0,
        unit="m",
        decimal_places=1,
    ),
    _real(
        "MPC_MAN_TILT_MAX",
        35.0,
        "Maximal tilt angle in Stabilized or Altitude mode",
        _POS,
        min=1.0,
        max=70.0,
        unit="deg",
        decimal_places=0,
    ),
    _real(
        "MPC_MAN_Y_MAX",
        150.0,
        "Max manual yaw rate",
        _POS,
        min=0.0,
        max=400.0,
        unit="deg/s",
        decimal_places=0,
    ),
    _real(
        "MPC_THR_MAX",
        1.0,
        "Maximum collective thrust in climb rate controlled modes",
        _POS,
        min=0.0,
        max=1.0,
        unit="norm",
        decimal_places=2,
    ),
    _real(
        "MPC_HOLD_DZ",
        0.1,
        "Deadzone of sticks where position hold is enabled",
        _POS,
        min=0.0,
        max=1.0,
        decimal_places=2,
    ),
    _real(
        "MPC_VEL_MANUAL",
        10.0,
        "Maximum horizontal velocity setpoint in Position mode",
        _POS,
        min=3.0,
        max=20.0,
        unit="m/s",
        decimal_places=1,
    ),
    _real(
        "MPC_HOLD_MAX_XY",
        0.8,
        "Max horizontal velocity for position hold",
        _POS,
        min=0.0,
        max=3.0,
        unit="m/s",
        decimal_places=2,
    ),
    _real(
        "MC_ACRO_R_MAX",
        220.0,
        "Acro mode maximum roll rate",
        "Multicopter Acro Mode",
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Full stick gives this rate. Project default; PX4 ships 100.",
    ),
    _real(
        "MC_ACRO_P_MAX",
        220.0,
        "Acro mode maximum pitch rate",
        "Multicopter Acro Mode",
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Full stick gives this rate. Project default; PX4 ships 100.",
    ),
    _real(
        "MC_ACRO_Y_MAX",
        200.0,
        "Acro mode maximum yaw rate",
        "Multicopter Acro Mode",
        min=0.0,
        max=1800.0,
        unit="deg/s",
        decimal_places=1,
        long_desc="Full stick gives this rate. Project default; PX4 ships 100.",
    ),
    _real(
        "NAV_MC_ALT_RAD",
        0.8,
        "MC Altitude Acceptance Radius",
        _MISSION,
        min=0.05,
        max=200.0,
        unit="m",
        decimal_places=1,
    ),
    _real(
        "LNDMC_TRIG_TIME",
        1.0,
        "Land detector trigger time",
        _LAND,
        min=0.1,
        max=10.0,
        unit="s",
        decimal_places=1,
        long_desc="How long the landed conditions must hold (a former PX4 parameter).",
    ),
    _real(
        "LNDMC_Z_VEL_MAX",
        0.5,
        "Multicopter vertical velocity threshold",
        _LAND,
        min=0.0,
        unit="m/s",
        decimal_places=2,
        long_desc="Largest vertical speed counted as landed. Project default; PX4 ships 0.25.",
    ),
    _real(
        "LNDMC_LOW_T_THR",
        0.3,
        "Low throttle detection threshold",
        _LAND,
        min=0.1,
        max=0.9,
        unit="norm",
        decimal_places=2,
        long_desc="Thrust below this fraction of MPC_THR_HOVER counts as low (a former PX4 "
        "parameter).",
    ),
    _real(
        "LNDMC_GND_ALT",
        0.15,
        "Height counted as on the ground",
        _LAND,
        min=0.0,
        max=5.0,
        unit="m",
        decimal_places=2,
        long_desc="Project parameter: height above the known ground below which the vehicle "
        "counts as touching it.",
    ),
    # Paper 001's outer loops (eq. 28-32): PID gains on the position error.
    *_cascade_gains("XY", "Horizontal position", " (eq. 31, per axis north and east)"),
    *_cascade_gains("Z", "Altitude", " (eq. 28 K_1p)"),
)


def refuse_unsupported(d: ParamDef, value: float | int) -> str:
    """Validator: a parameter this vehicle cannot honour keeps its default."""
    if d.unsupported and value != d.coerce(d.default):
        return f"{d.name} unsupported: {d.unsupported}"
    return ""


class ParamStore:
    """The current values of a parameter table: the only copy the vehicle has.

    Writes are checked (type, finiteness, range at float32 precision, and for a
    vehicle the enum choices and the validators it registers); every accepted write is
    reported to every subscriber. Iteration and indices follow the table
    order, which is stable across runs (MAVLink ``param_index``).
    """

    def __init__(
        self,
        table: Sequence[ParamDef] = PARAM_TABLE,
        validators: Iterable[Validator] = (),
        *,
        enforce_choices: bool = False,
    ) -> None:
        self._defs: tuple[ParamDef, ...] = tuple(table)
        self._index: dict[str, int] = {}
        for i, d in enumerate(self._defs):
            if d.name in self._index:
                raise ValueError(f"duplicate parameter name {d.name!r} in the table")
            self._index[d.name] = i
        self._values: list[float | int] = [d.coerce(d.default) for d in self._defs]
        self._validators: list[Validator] = list(validators)
        # A vehicle refuses an enum value that is not one of the listed choices (a gap
        # such as NAV_DLL_ACT 4); a bare store keeps to the range, as it always has.
        self._enforce_choices = enforce_choices
        self._subscribers: list[Subscriber] = []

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

    def subscribe(self, callback: Subscriber) -> Callable[[], None]:
        """Call ``callback(store, names)`` after every accepted write of ``names``."""
        self._subscribers.append(callback)
        return lambda: self._subscribers.remove(callback)

    def add_validator(self, validator: Validator) -> None:
        self._validators.append(validator)

    def reset(self) -> None:
        before = self._values
        self._values = [d.coerce(d.default) for d in self._defs]
        changed = frozenset(
            d.name for d, a, b in zip(self._defs, before, self._values, strict=True) if a != b
        )
        self._notify(changed)

    def check(self, name: str, value: object) -> SetResult:
        """What ``set`` would do, without writing."""
        if name not in self._index:
            return SetResult(False, f"unknown parameter {name!r}", math.nan, SetError.UNKNOWN)
        i = self._index[name]
        d = self._defs[i]
        current = self._values[i]

        def invalid(why: str) -> SetResult:
            return SetResult(False, why, current, SetError.INVALID)

        if isinstance(value, bool) or not isinstance(value, int | float):
            return invalid(f"{name}: value must be a number")
        if not math.isfinite(value):
            return invalid(f"{name}: value {value} is not finite")
        if d.type is ParamType.INT32 and not float(value).is_integer():
            return invalid(f"{name} is INT32: {value} is not an integer")
        lo, hi, v = d.lower, d.upper, float(value)
        if d.type is ParamType.REAL32:
            # MAVLink carries REAL32 as float32: compare at that precision, or a GCS
            # writing exactly the documented minimum (0.12 -> 0.11999999) is refused.
            lo, hi, v = _f32(lo), _f32(hi), _f32(v)
        if not (lo <= v <= hi):
            unit = f" {d.unit}" if d.unit else ""
            return invalid(f"{name}: {value:g} outside [{d.lower:g}, {d.upper:g}]{unit}")
        if self._enforce_choices and d.values and int(value) not in dict(d.values):
            choices = ", ".join(str(k) for k, _ in d.values)
            return invalid(f"{name}: {int(value)} is not one of {choices}")
        new = d.coerce(value)
        for validator in self._validators:
            why = validator(d, new)
            if why:
                return SetResult(False, why, current, SetError.REFUSED)
        return SetResult(True, "", new)

    def set(self, name: str, value: float | int) -> SetResult:
        """Write a value; a refusal leaves the stored value unchanged and says why."""
        result = self.check(name, value)
        if result.ok:
            # Subscribers hear of a rewrite of the same value too (PX4 publishes every
            # accepted set); the vehicle's snapshots ignore what did not change.
            self._values[self._index[name]] = result.value
            self._notify(frozenset((name,)))
        return result

    def _notify(self, changed: frozenset[str]) -> None:
        if changed:
            for callback in tuple(self._subscribers):
                callback(self, changed)


# --- designed defaults ---------------------------------------------------------------


def param_table(airframe: Airframe | None = None) -> tuple[ParamDef, ...]:
    """The table whose defaults are the flown values for ``airframe``.

    The default airframe's designed gains are precomputed (``sitl.params_designed``);
    any other airframe runs the design here, once per airframe (it is cached).
    """
    if airframe is None or airframe == DEFAULT_AIRFRAME:
        return PARAM_TABLE
    from sitl.params_design import design_gain_defaults

    designed = design_gain_defaults(airframe)
    return tuple(
        replace(d, default=designed[d.name]) if d.name in designed else d for d in PARAM_TABLE
    )


# --- parameters.json -----------------------------------------------------------------


def _json_number(d: ParamDef, x: float) -> float | int:
    return int(x) if d.type is ParamType.INT32 else float(x)


def px4_metadata(table: Sequence[ParamDef] = PARAM_TABLE) -> dict[str, Any]:
    """The table as PX4's ``parameters.json`` (COMP_METADATA_TYPE_PARAMETER), as QGC reads it."""
    params: list[dict[str, Any]] = []
    for d in table:
        long_desc = d.long_desc
        if d.unsupported:
            note = f"Not supported by this vehicle: {d.unsupported}. Only the default is accepted."
            long_desc = f"{long_desc} {note}".strip()
        entry: dict[str, Any] = {
            "name": d.name,
            "type": json_type_name(d.type),
            "default": _json_number(d, d.default),
            "shortDesc": d.short_desc,
            "longDesc": long_desc,
            "group": d.group,
            "category": "Standard",
            "rebootRequired": d.reboot_required,
        }
        if d.bounded_below:
            entry["min"] = _json_number(d, d.lower)
        if d.bounded_above:
            entry["max"] = _json_number(d, d.upper)
        if d.unit:
            entry["units"] = d.unit
        if d.decimal_places is not None:
            entry["decimalPlaces"] = d.decimal_places
        if d.values:
            entry["values"] = [{"value": v, "description": text} for v, text in d.values]
        params.append(entry)
    return {"version": 1, "parameters": params}


def px4_metadata_json(table: Sequence[ParamDef] = PARAM_TABLE) -> str:
    return json.dumps(px4_metadata(table), indent=1, sort_keys=True)


def table_from_px4_metadata(doc: Mapping[str, Any]) -> tuple[ParamDef, ...]:
    """Read a ``parameters.json`` back (ranges, units, choices) — its round trip is tested."""
    out: list[ParamDef] = []
    for e in doc["parameters"]:
        kind = ParamType.INT32 if e["type"] == "Int32" else ParamType.REAL32
        out.append(
            ParamDef(
                name=e["name"],
                type=kind,
                default=e.get("default", 0),
                short_desc=e.get("shortDesc", ""),
                long_desc=e.get("longDesc", ""),
                group=e.get("group", ""),
                min=e.get("min", -math.inf),
                max=e.get("max", math.inf),
                unit=e.get("units", ""),
                values=tuple((int(v["value"]), str(v["description"])) for v in e.get("values", [])),
                reboot_required=bool(e.get("rebootRequired", False)),
                decimal_places=e.get("decimalPlaces"),
            )
        )
    return tuple(out)


__all__ = [
    "PARAM_TABLE",
    "ParamDef",
    "ParamError",
    "ParamStore",
    "ParamType",
    "SetError",
    "SetResult",
    "Subscriber",
    "Validator",
    "json_type_name",
    "param_table",
    "px4_metadata",
    "px4_metadata_json",
    "refuse_unsupported",
    "table_from_px4_metadata",
]
