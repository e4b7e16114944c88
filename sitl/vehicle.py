"""The SITL vehicle: plant, autopilot, flight stack and MAVLink side in lockstep.

``SitlVehicle`` is sans-I/O: ``receive`` takes a datagram and returns the
replies, ``step`` advances one 4 ms control tick on the ``SimClock``, and
``outgoing`` returns the periodic telemetry due. ``run`` in ``sitl.runner``
wires it to the UDP transport and a pacer. Because every timeout reads the
simulation clock, a mission flown at ×10 meets the same deadlines as at ×1.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from controllers.airframe import DEFAULT_AIRFRAME, Airframe
from controllers.attitude import AttitudePGains
from controllers.rate import RateGains, rate_output_limits_n, tangent_rate_gains
from controllers.setpoints import VehicleEstimate
from controllers.stack import AttitudeLaw, FlightStack, RateLaw, StackConfig
from sitl.autopilot import Autopilot, AuxTelemetry
from sitl.clock import SimClock
from sitl.environment import Environment, Wind
from sitl.estimation import frame as fr
from sitl.estimation.ekf import EstimatorStatus, NavigationFilter
from sitl.estimation.navigator import SensorEstimator, ekf_config_for
from sitl.geo import LocalTangentPlane
from sitl.mavlink.router import MavlinkVehicle
from sitl.mavlink.signing import MavlinkSigning
from sitl.mavlink.telemetry import Baro, EstimatorReport, GpsRaw, Imu, SimTruth
from sitl.params import ParamDef, ParamStore, param_table, refuse_unsupported
from sitl.params_design import rate_structure
from sitl.plant import I_BATT, BatteryConfig, Plant
from sitl.sensors import SensorConfig, SensorSuite
from sitl.sim import Rates, Simulation, truth_estimate
from sitl.vehicle_api import CommandResult, GeoPoint, Outcome

log = logging.getLogger(__name__)

# PX4 SITL's default home (the Gazebo/SIH world near Zurich).
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)

_RATE_LAWS = {0: RateLaw.IVA_PI, 1: RateLaw.PID}
_ATT_LAWS = {0: AttitudeLaw.P_RATE, 1: AttitudeLaw.PD, 2: AttitudeLaw.MPC}

T = TypeVar("T")
Triple = tuple[float, float, float]


class ConfigError(ValueError):
    """A start-up setting the vehicle refuses (bad parameter, bad home)."""


@dataclass(frozen=True)
class VehicleConfig:
    instance: int = 0
    home: GeoPoint = DEFAULT_HOME
    seed: int = 0
    params: Mapping[str, float] = field(default_factory=dict)
    airframe: Airframe = DEFAULT_AIRFRAME

    @property
    def sysid(self) -> int:
        return self.instance + 1


# --- typed snapshots of the parameters, one per component ------------------------------
# Each is rebuilt from the store when any parameter changes and applied only when it
# differs, so no component dispatches on names and no hot path reads the store.


def _triple(p: ParamStore, *names: str) -> Triple:
    a, b, c = names
    return (float(p.get(a)), float(p.get(b)), float(p.get(c)))


@dataclass(frozen=True, slots=True)
class _LawChoice:
    rate_law: RateLaw
    attitude_law: AttitudeLaw

    @classmethod
    def of(cls, p: ParamStore) -> _LawChoice:
        return cls(_RATE_LAWS[int(p.get("SIM_RATE_CTRL"))], _ATT_LAWS[int(p.get("SIM_ATT_CTRL"))])


@dataclass(frozen=True, slots=True)
class _RateLoopParams:
    """MC_*RATE_P/I/D: per-motor newtons per rad/s, as the IVA-PI law defines them."""

    kp: Triple
    ki: Triple
    kd: Triple

    @classmethod
    def of(cls, p: ParamStore) -> _RateLoopParams:
        return cls(
            _triple(p, "MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
            _triple(p, "MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"),
            _triple(p, "MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D"),
        )

    def iva_gains(self, airframe: Airframe) -> RateGains:
        # The setpoint weights and the D filter are the design's structure, not gains.
        weight, d_filter_tau_s = rate_structure(airframe)
        return RateGains(
            kp=self.kp,
            ki=self.ki,
            kd=self.kd,
            u_max=rate_output_limits_n(airframe),
            setpoint_weight=weight,
            d_filter_tau_s=d_filter_tau_s,
        )


@dataclass(frozen=True, slots=True)
class _AttitudeParams:
    k_1_s: Triple
    rate_max_rad_s: Triple

    def gains(self) -> AttitudePGains:
        return AttitudePGains(k_1_s=self.k_1_s, rate_max_rad_s=self.rate_max_rad_s)

    @classmethod
    def of(cls, p: ParamStore) -> _AttitudeParams:
        rmax = _triple(p, "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
        return cls(
            _triple(p, "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"),
            (math.radians(rmax[0]), math.radians(rmax[1]), math.radians(rmax[2])),
        )


@dataclass(frozen=True, slots=True)
class _PositionParams:
    z_k: Triple  # (kp, ki, kd)
    xy_k: Triple
    tilt_max_rad: float

    @classmethod
    def of(cls, p: ParamStore) -> _PositionParams:
        return cls(
            _triple(p, "SIM_Z_KP", "SIM_Z_KI", "SIM_Z_KD"),
            _triple(p, "SIM_XY_KP", "SIM_XY_KI", "SIM_XY_KD"),
            math.radians(float(p.get("MPC_TILTMAX_AIR"))),
        )


@dataclass(frozen=True, slots=True)
class _EnvironmentParams:
    wind_ned_m_s: Triple
    turbulence_std_m_s: float
    torque_frd_nm: Triple

    @classmethod
    def of(cls, p: ParamStore) -> _EnvironmentParams:
        return cls(
            _triple(p, "SIM_WIND_N", "SIM_WIND_E", "SIM_WIND_D"),
            float(p.get("SIM_WIND_TURB")),
            _triple(p, "SIM_DIST_TX", "SIM_DIST_TY", "SIM_DIST_TZ"),
        )


@dataclass(frozen=True, slots=True)
class _MotorParams:
    failed_motor: int  # 0 none, 1..4
    thrust_efficiency: float

    @classmethod
    def of(cls, p: ParamStore) -> _MotorParams:
        return cls(int(p.get("SIM_MOTOR_FAIL")), float(p.get("SIM_MOTOR_EFF")))

    def health(self) -> np.ndarray:
        h = np.ones(4)
        if 1 <= self.failed_motor <= 4:
            h[self.failed_motor - 1] = self.thrust_efficiency
        return h


@dataclass(frozen=True, slots=True)
class _AuxParams:
    battery_floor_soc: float
    gps_blocked: bool

    @classmethod
    def of(cls, p: ParamStore) -> _AuxParams:
        return cls(float(p.get("SIM_BAT_MIN_PCT")) / 100.0, int(p.get("SIM_GPS_BLOCK")) == 1)


def _follow(store: ParamStore, build: Callable[[ParamStore], T], apply: Callable[[T], None]) -> T:
    """Apply ``build(store)`` now and again whenever a change makes it differ."""
    current = [build(store)]
    apply(current[0])

    def on_change(s: ParamStore, _names: frozenset[str]) -> None:
        new = build(s)
        if new != current[0]:
            current[0] = new
            apply(new)

    store.subscribe(on_change)
    return current[0]


def _refuse_at_run_time(d: ParamDef, value: float | int) -> str:
    if d.reboot_required:
        return f"{d.name} is read at start-up only: restart with --param {d.name}={value:g}"
    return ""


def _refuse_unusable(d: ParamDef, value: float | int) -> str:
    # In PX4's range but not a pack the battery model can simulate (PX4: -1 = unknown).
    if d.name == "BAT1_CAPACITY" and value <= 0:
        return f"BAT1_CAPACITY {value:g}: the simulated pack needs a positive capacity"
    return ""


EST_TRUTH = 0
EST_FILTER = 1

# MAVLink FAILURE_UNIT / FAILURE_TYPE values.
_U_GYRO, _U_ACCEL, _U_MAG, _U_BARO, _U_GPS, _U_MOTOR = 0, 1, 2, 3, 4, 101
_F_OK, _F_OFF, _F_STUCK, _F_GARBAGE, _F_WRONG = 0, 1, 2, 3, 4
_FAILURES: dict[int, frozenset[int]] = {
    _U_GYRO: frozenset({_F_OK, _F_OFF}),
    _U_ACCEL: frozenset({_F_OK, _F_OFF}),
    _U_MAG: frozenset({_F_OK, _F_OFF, _F_STUCK, _F_WRONG}),
    _U_BARO: frozenset({_F_OK, _F_OFF, _F_STUCK}),
    _U_GPS: frozenset({_F_OK, _F_OFF, _F_STUCK, _F_GARBAGE, _F_WRONG}),
    _U_MOTOR: frozenset({_F_OK, _F_OFF}),
}
# What "wrong" means for a unit that has no natural wrong value: a GPS position jump (a
# glitch the innovation gate must reject) and a magnetic interference offset.
GPS_WRONG_OFFSET_NED_M = (20.0, 0.0, 0.0)
MAG_WRONG_OFFSET_FRD_GAUSS = (0.3, 0.0, 0.0)
# How often the filter's health is re-read for the autopilot (arming, position loss):
# PX4's commander polls estimator_status at about this rate.
_NAV_STATUS_PERIOD_S = 0.1


class _NavInLoop:
    """Sensors + filter every tick; the flight stack gets the filter's estimate or the truth.

    Both sources run whatever ``SIM_EST`` says, so sensor telemetry, ESTIMATOR_STATUS and
    the arming checks see the same modelled sensors; only what the controllers fly on
    changes.
    """

    def __init__(self, plant: Plant, nav: SensorEstimator, fly_on_filter: bool) -> None:
        self.plant = plant
        self.nav = nav
        self.fly_on_filter = fly_on_filter
        self.state = np.zeros(18)
        self.specific_force_frd = np.array([0.0, 0.0, -9.81])
        self._status: EstimatorStatus | None = None
        self._status_t_s = -math.inf
        self.had_position = False

    def estimate(self, t_s: float, state: np.ndarray, force_ned_n: np.ndarray) -> VehicleEstimate:
        est = self.nav.estimate(t_s, state, force_ned_n)
        self.state = state
        self.specific_force_frd = self.nav.last_specific_force_frd
        if self.fly_on_filter:
            return est
        return truth_estimate(self.plant, t_s, state)

    def status(self, t_s: float) -> EstimatorStatus:
        if self._status is None or t_s - self._status_t_s >= _NAV_STATUS_PERIOD_S:
            self._status = self.nav.filter.status()
            self._status_t_s = t_s
        return self._status


class _SensorTelemetry:
    """``sitl.mavlink.telemetry.SensorView`` over the sensor frame, the filter and the truth.

    Flying on the truth (``SIM_EST=0``) the vehicle is the idealised one, perfect sensors
    included: the sensor messages keep reading the true state, as before the sensors were
    modelled. ESTIMATOR_STATUS reports the filter running alongside in both modes.
    """

    def __init__(
        self,
        loop: _NavInLoop,
        ltp: LocalTangentPlane,
        home_alt_m: float,
        true_state: Callable[[], np.ndarray],
    ) -> None:
        self.loop = loop
        self.true_state = true_state
        self.ltp = ltp
        self.home_alt_m = home_alt_m

    def _frame(self) -> np.ndarray:
        return self.loop.nav.sensors.last_frame

    def imu(self) -> Imu | None:
        if not self.loop.fly_on_filter:
            return None
        f = self._frame()
        g, a, m = f[fr.F_GYRO : fr.F_GYRO + 3], f[fr.F_ACCEL : fr.F_ACCEL + 3], f[fr.F_MAG :]
        return Imu(
            (float(a[0]), float(a[1]), float(a[2])),
            (float(g[0]), float(g[1]), float(g[2])),
            (float(m[0]), float(m[1]), float(m[2])),
            float(f[fr.F_BARO_TEMP_C]),
        )

    def baro(self) -> Baro | None:
        if not self.loop.fly_on_filter:
            return None
        f = self._frame()
        return Baro(
            float(f[fr.F_BARO_PA]), float(f[fr.F_BARO_TEMP_C]), self.home_alt_m + f[fr.F_BARO_ALT]
        )

    def gps(self) -> GpsRaw | None:
        if not self.loop.fly_on_filter:
            return None
        f = self._frame()
        fix = int(f[fr.F_GPS_FIX])
        p = f[fr.F_GPS_POS : fr.F_GPS_POS + 3]
        geo = self.ltp.to_geo(p) if fix >= 2 else self.ltp.to_geo((0.0, 0.0, 0.0))
        v = f[fr.F_GPS_VEL : fr.F_GPS_VEL + 3]
        return GpsRaw(
            fix, geo.lat_deg, geo.lon_deg, geo.alt_amsl_m,
            (float(v[0]), float(v[1]), float(v[2])),
            float(f[fr.F_GPS_HDOP]), float(f[fr.F_GPS_VDOP]), int(f[fr.F_GPS_NSAT]),
        )  # fmt: skip

    def estimator(self) -> EstimatorReport:
        st = self.loop.nav.filter.status()
        return EstimatorReport(
            st.flags,
            st.vel_test_ratio,
            st.pos_horiz_test_ratio,
            st.pos_vert_test_ratio,
            st.mag_test_ratio,
            st.pos_horiz_accuracy_m,
            st.pos_vert_accuracy_m,
        )

    def truth(self) -> SimTruth:
        x = self.true_state()
        q, v, w = x[6:10], x[3:6], x[10:13]
        a = self.loop.specific_force_frd
        geo = self.ltp.to_geo(x[0:3])
        return SimTruth(
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            (float(a[0]), float(a[1]), float(a[2])),
            (float(w[0]), float(w[1]), float(w[2])),
            geo.lat_deg, geo.lon_deg, geo.alt_amsl_m,
            (float(v[0]), float(v[1]), float(v[2])),
        )  # fmt: skip

    def odometry_covariance(self) -> tuple[list[float], list[float]] | None:
        if not self.loop.fly_on_filter:
            return None  # the pose is the truth: no covariance to give
        # MAVLink's upper-right triangle of the 6x6 (x y z roll pitch yaw; vx vy vz p q r).
        # The filter's attitude error is in the body frame; for small tilts it stands for
        # roll/pitch/yaw closely enough for a ground station's ellipse.
        P = self.loop.nav.filter.covariance()
        pose = _upper_triangle(P, (0, 1, 2, 6, 7, 8))
        vel = _upper_triangle(P, (3, 4, 5, 12, 13, 14))
        return pose, vel


def _upper_triangle(P: np.ndarray, idx: tuple[int, ...]) -> list[float]:
    return [float(P[idx[i], idx[j]]) for i in range(6) for j in range(i, 6)]


class SitlVehicle:
    def __init__(
        self,
        config: VehicleConfig | None = None,
        clock: SimClock | None = None,
        signing: MavlinkSigning | None = None,
    ) -> None:
        self.config = cfg = config or VehicleConfig()
        self.clock = clock or SimClock()
        self.airframe = cfg.airframe
        self.params = ParamStore(
            param_table(self.airframe),
            validators=(refuse_unsupported, _refuse_unusable),
            enforce_choices=True,
        )
        for name, value in cfg.params.items():
            res = self.params.set(name, value)
            if not res.ok:
                raise ConfigError(f"parameter {res.reason}")
        # Booted: what is read only at start-up is settled.
        self.params.add_validator(_refuse_at_run_time)
        self.rng = np.random.default_rng(cfg.seed)
        p = self.params
        fixed_v = float(p.get("SIM_BAT_FIXED_V"))
        self.plant = Plant(
            self.airframe,
            BatteryConfig(
                capacity_ah=float(p.get("BAT1_CAPACITY")) / 1000.0,
                cells=int(p.get("BAT1_N_CELLS")),
                fixed_voltage_v=fixed_v if fixed_v > 0 else None,
            ),
            ground_down_m=0.0,
        )
        rate = _RateLoopParams.of(p).iva_gains(self.airframe)
        laws = _LawChoice.of(p)
        self.stack = FlightStack(
            self.airframe,
            StackConfig(rate_law=laws.rate_law, attitude_law=laws.attitude_law),
            rate_gains=rate,
            pid_gains=tangent_rate_gains(self.airframe, rate),
            attitude_p_gains=_AttitudeParams.of(p).gains(),
        )
        try:
            self.autopilot = Autopilot(cfg.home, dict(p.as_dict()))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self.environment = Environment(_ConstantTorque(np.zeros(3)), wind=None)
        state0 = self.plant.initial_state(pos_ned_m=(0.0, 0.0, 0.0))
        # Sensors draw from their own stream, so the wind's draws (self.rng) stay as they were.
        sensor_rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(2)[1])
        sensors = SensorConfig(noise_scale=float(p.get("SIM_NOISE_SCALE")), home=cfg.home)
        nav = SensorEstimator(
            self.plant,
            SensorSuite(sensors, sensor_rng),
            NavigationFilter(ekf_config_for(sensors, height_datum_at_init=True)),
        )
        self.estimate_source = int(p.get("SIM_EST"))
        self.nav_loop = _NavInLoop(self.plant, nav, self.estimate_source == EST_FILTER)
        self.sim = Simulation(
            self.plant,
            self._control,
            state0,
            environment=self.environment,
            rates=Rates(),
            clock=self.clock,
            estimate_source=self.nav_loop,
        )
        self._aux_params = _AuxParams.of(p)
        self._injected: dict[int, int] = {}
        _follow(p, _LawChoice.of, self._apply_laws)
        _follow(p, _RateLoopParams.of, self._apply_rate_gains)
        _follow(p, _AttitudeParams.of, self._apply_attitude_gains)
        _follow(p, _PositionParams.of, self._apply_position_gains)
        _follow(p, _EnvironmentParams.of, self._apply_environment)
        _follow(p, _MotorParams.of, self._apply_motors)
        _follow(p, _AuxParams.of, self._apply_aux)
        self.mavlink = MavlinkVehicle(
            self.autopilot,
            sysid=cfg.sysid,
            params=self.params,
            clock_fn=self.clock.now_s,
            signing=signing,
        )
        self._last_est: VehicleEstimate | None = None
        self._stack_idle = False
        self._idle_cmd = np.full(4, self.airframe.theta_c_unit)
        self._idle_cmd.flags.writeable = False
        self.mavlink.command.failure_injector = self.inject_failure
        self.mavlink.telemetry.sensors = _SensorTelemetry(
            self.nav_loop, LocalTangentPlane(cfg.home), cfg.home.alt_amsl_m, lambda: self.sim.state
        )

    # --- parameters -> components ------------------------------------------------------
    def _apply_laws(self, laws: _LawChoice) -> None:
        cfg = self.stack.config
        if (cfg.rate_law, cfg.attitude_law) != (laws.rate_law, laws.attitude_law):
            self.stack.set_config(
                dataclasses.replace(cfg, rate_law=laws.rate_law, attitude_law=laws.attitude_law)
            )

    def _apply_rate_gains(self, rate: _RateLoopParams) -> None:
        # Both laws read the same MC_* gains, each in its own units, so whichever flies
        # (or is switched to later) flies the values the parameters show.
        iva = rate.iva_gains(self.airframe)
        self.stack.iva_rate.set_gains(iva)
        self.stack.pid_rate.set_gains(tangent_rate_gains(self.airframe, iva))

    def _apply_attitude_gains(self, att: _AttitudeParams) -> None:
        self.stack.attitude_p.set_gains(att.gains())

    def _apply_position_gains(self, pos: _PositionParams) -> None:
        alt, hor = self.stack.position.altitude, self.stack.position.horizontal
        kz, kxy = pos.z_k, pos.xy_k
        alt.set_gains(dataclasses.replace(alt.gains, kp_1_s2=kz[0], ki_1_s3=kz[1], kd_1_s=kz[2]))
        hor.set_gains(
            dataclasses.replace(
                hor.gains,
                kp_1_s2=kxy[0],
                ki_1_s3=kxy[1],
                kd_1_s=kxy[2],
                tilt_max_rad=pos.tilt_max_rad,
            )
        )
        hor.limit_total_tilt = True  # MPC_TILTMAX_AIR bounds the tilt, not each angle

    def _apply_environment(self, env: _EnvironmentParams) -> None:
        wind = Wind(env.wind_ned_m_s, turbulence_std_m_s=env.turbulence_std_m_s, rng=self.rng)
        self.environment = Environment(_ConstantTorque(np.array(env.torque_frd_nm)), wind=wind)
        self.sim.environment = self.environment

    def _apply_motors(self, motors: _MotorParams) -> None:
        self.sim.motor_health = motors.health()

    def _apply_aux(self, aux: _AuxParams) -> None:
        self._aux_params = aux
        self._apply_sensor_faults()

    def _apply_sensor_faults(self) -> None:
        faults = self.nav_loop.nav.sensors.faults
        injected = self._injected
        faults.gps_off = self._aux_params.gps_blocked or injected.get(_U_GPS) == _F_OFF
        faults.gps_stuck = injected.get(_U_GPS) == _F_STUCK
        faults.gps_degraded = injected.get(_U_GPS) == _F_GARBAGE
        faults.gps_glitch_ned_m = GPS_WRONG_OFFSET_NED_M if injected.get(_U_GPS) == _F_WRONG else (
            0.0, 0.0, 0.0)  # fmt: skip
        faults.baro_off = injected.get(_U_BARO) == _F_OFF
        faults.baro_stuck = injected.get(_U_BARO) == _F_STUCK
        faults.mag_off = injected.get(_U_MAG) == _F_OFF
        faults.mag_stuck = injected.get(_U_MAG) == _F_STUCK
        faults.mag_interference_frd_gauss = (
            MAG_WRONG_OFFSET_FRD_GAUSS if injected.get(_U_MAG) == _F_WRONG else (0.0, 0.0, 0.0)
        )
        faults.imu_off = injected.get(_U_GYRO) == _F_OFF or injected.get(_U_ACCEL) == _F_OFF

    def inject_failure(self, unit: int, failure_type: int, instance: int) -> CommandResult:
        """MAV_CMD_INJECT_FAILURE (already allowed by SYS_FAILURE_EN): the units and types
        PX4's simulation supports, on the simulated sensors and motors."""
        supported = _FAILURES.get(unit)
        if supported is None:
            return CommandResult(Outcome.UNSUPPORTED, f"failure unit {unit} is not simulated")
        if failure_type not in supported:
            return CommandResult(
                Outcome.UNSUPPORTED,
                f"failure type {failure_type} of unit {unit} is not simulated",
            )
        if unit == _U_MOTOR:
            if not 0 <= instance <= 4:
                return CommandResult.denied(f"motor instance {instance}: use 1..4 (0 = all)")
            health = np.array(self.sim.motor_health)
            if instance == 0:
                health[:] = 1.0 if failure_type == _F_OK else 0.0
            else:
                health[instance - 1] = 1.0 if failure_type == _F_OK else 0.0
            self.sim.motor_health = health
        else:
            if instance not in (0, 1):
                return CommandResult.denied(f"sensor instance {instance}: one is simulated")
            if failure_type == _F_OK:
                self._injected.pop(unit, None)
            else:
                self._injected[unit] = failure_type
            self._apply_sensor_faults()
        log.info("failure injected: unit %d type %d instance %d", unit, failure_type, instance)
        return CommandResult.accepted()

    @property
    def nav(self) -> SensorEstimator:
        """The sensors and the filter in the loop (``sitl.estimation.navigator``)."""
        return self.nav_loop.nav

    @property
    def motor_health(self) -> np.ndarray:
        return self.sim.motor_health

    # --- one control tick ----------------------------------------------------------
    def _aux(self, state: np.ndarray) -> AuxTelemetry:
        plant = self.plant
        soc = plant.battery_soc(state)
        min_soc = self._aux_params.battery_floor_soc
        if soc < min_soc:
            # PX4's SIM_BAT_MIN_PCT: the simulated pack refills to its floor.
            cap = plant.battery.capacity_ah
            state[I_BATT] = (1.0 - min_soc) * cap
            soc = min_soc
        gps_blocked = self._aux_params.gps_blocked
        af = self.airframe
        cmd = self.sim.last_cmd_unit
        motor_01 = np.clip((cmd - af.theta_c_unit) / af.u_range_unit, 0.0, 1.0)
        loop = self.nav_loop
        if not loop.fly_on_filter:
            return AuxTelemetry(
                battery_v=plant.battery_voltage_v(state),
                battery_remaining_pct=100.0 * soc,
                battery_current_a=plant.battery_current_a(state),
                gps_fix_type=0 if gps_blocked else 3,
                gps_satellites=0 if gps_blocked else 12,
                motor_cmd_01=motor_01,
                accel_frd_m_s2=plant.specific_force_frd(state),
                thrust_cmd_01=float(self.stack.last_thrust_01),
            )
        frame = loop.nav.sensors.last_frame
        nav = loop.status(self.clock.now_s())
        reason = nav.not_ready_reason
        pos_valid = nav.horizontal_position_valid and nav.vertical_position_valid
        # Until the filter first has a position there is no position to lose: the arming
        # check (reason) holds the vehicle on the ground, and no "GPS lost" is announced.
        loop.had_position = loop.had_position or pos_valid
        return AuxTelemetry(
            battery_v=plant.battery_voltage_v(state),
            battery_remaining_pct=100.0 * soc,
            battery_current_a=plant.battery_current_a(state),
            gps_fix_type=int(frame[fr.F_GPS_FIX]),
            gps_satellites=int(frame[fr.F_GPS_NSAT]),
            motor_cmd_01=motor_01,
            accel_frd_m_s2=frame[fr.F_ACCEL : fr.F_ACCEL + 3].copy(),
            thrust_cmd_01=float(self.stack.last_thrust_01),
            nav_position_valid=pos_valid or not loop.had_position,
            nav_not_ready=reason or "",
            nav_attitude_ready=nav.attitude_valid and nav.initialised,
        )

    def _control(self, t_s: float, est: VehicleEstimate) -> np.ndarray:
        aux = self._aux(self.sim.state)
        self._last_est = est
        sp = self.autopilot.tick(t_s, est, aux)
        if sp is None:
            # Disarmed: the stack is reset once on the first idle tick and again before
            # it next flies; nothing changes it in between, so not every tick.
            if not self._stack_idle:
                self.stack.reset()
                self._stack_idle = True
            return self._idle_cmd
        if self._stack_idle:
            self.stack.reset()
            self._stack_idle = False
        try:
            return self.stack.update(est, sp)
        except ValueError as exc:
            # A setpoint the stack cannot use must not stop the vehicle: hold the
            # last command for this tick and say why once in the log.
            log.debug("flight stack rejected %r: %s", sp, exc)
            return self.sim.last_cmd_unit

    def step(self, link_t_s: float | None = None) -> None:
        """One control tick; ``link_t_s`` is the link clock's time (``sitl.clock``)."""
        if link_t_s is not None:
            self.autopilot.link_time(link_t_s)
        self.sim.tick()

    @property
    def t_s(self) -> float:
        return self.clock.now_s()

    @property
    def state(self) -> np.ndarray:
        return self.sim.state

    # --- MAVLink -----------------------------------------------------------------------
    def receive(
        self, datagram: bytes, peer: Hashable, link_t_s: float | None = None
    ) -> list[tuple[bytes, Hashable]]:
        """A datagram that arrived at ``link_t_s`` on the link clock (None: the sim clock)."""
        if link_t_s is not None:
            self.autopilot.link_time(link_t_s)
        return self.mavlink.receive(datagram, peer, self.clock.now_s(), link_t_s)

    def outgoing(self, link_t_s: float | None = None) -> list[tuple[bytes, Hashable]]:
        return self.mavlink.tick(self.clock.now_s(), link_t_s)


class _ConstantTorque:
    def __init__(self, torque_frd_nm: np.ndarray) -> None:
        self.torque = torque_frd_nm
        self.zero = np.zeros(3)

    def wrench(self, t_s: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.zero, self.torque


__all__ = ["DEFAULT_HOME", "ConfigError", "SitlVehicle", "VehicleConfig", "truth_estimate"]
