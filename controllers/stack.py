"""The complete flight stack: one object per vehicle, one call per control tick.

A setpoint of any level enters at its own stage and flows down:

    TrajectorySetpoint ─► position (paper 001 eq. 28-32) ─┐
    AttitudeSetpoint ─────────────────────────────────────┤
                                                          ▼
                          attitude law: P → rate loop | PD torque | MPC torque
    RateSetpoint ─────────────────────────► rate law: IVA-PI (paper 000) | classical PID
                                                          ▼
                                      PPM commands (L_I decoupling, L_IVA)

The attitude law and the rate law are run-time choices (``StackConfig``), so the
same flight can be flown with each. The torque laws (PD, MPC) feed paper 001's
"command conversion": the wrench mixer, then the inverse actuator model.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from controllers.actuator import InverseActuator
from controllers.airframe import Airframe
from controllers.attitude import (
    AttitudeP,
    AttitudePD,
    AttitudePGains,
    AttitudeTarget,
    default_attitude_pd_gains,
)
from controllers.frames import euler_to_quat, quat_to_euler
from controllers.mixer import WrenchMixer
from controllers.position import (
    PositionController,
    default_altitude_gains,
    default_horizontal_gains,
)
from controllers.rate import IvaRateController, PidRateController, RateController, RateGains
from controllers.setpoints import (
    AttitudeSetpoint,
    RateSetpoint,
    Setpoint,
    TrajectorySetpoint,
    VehicleEstimate,
)

if TYPE_CHECKING:
    from controllers.mpc import AttitudeMPC, MPCConfig


class RateLaw(enum.Enum):
    IVA_PI = "iva-pi"  # paper 000: PI + decoupling + inverse actuator model
    PID = "pid"  # paper 000 §5.2.3 baseline: PID on the hover tangent


class AttitudeLaw(enum.Enum):
    P_RATE = "p-rate"  # attitude-P into the rate loop (PX4's structure)
    PD = "pd"  # paper 001 eq. 33-36, torque out
    MPC = "mpc"  # paper 001 eq. 37-46, torque out


@dataclass(frozen=True)
class StackConfig:
    rate_law: RateLaw = RateLaw.IVA_PI
    attitude_law: AttitudeLaw = AttitudeLaw.P_RATE
    exact_tilt: bool = False
    # The vehicle knows its battery voltage: a sagging pack must not remove loop gain.
    voltage_compensation: bool = True
    # With the quaternion attitude law (P_RATE) the position loop's tilt is taken about the
    # yaw setpoint, so the target attitude points the thrust where the loop wants it while
    # the heading turns (PX4's bodyzToAttitude). False: about the measured yaw, paper 001's
    # eq. 32 as its simulation ran it, right for its Euler-angle attitude laws; with a
    # quaternion target it turns the thrust by the yaw error (a 90 deg corner of a mission
    # sent the vehicle 2 m sideways).
    tilt_about_yaw_setpoint: bool = True
    ts_s: float = 0.004

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ts_s) and self.ts_s > 0):
            raise ValueError(f"control period ts_s must be positive, got {self.ts_s}")

    @property
    def name(self) -> str:
        if self.attitude_law is AttitudeLaw.P_RATE:
            return f"p-rate/{self.rate_law.value}"
        return self.attitude_law.value


def _tilt_about_yaw_setpoint(config: StackConfig) -> bool:
    return config.tilt_about_yaw_setpoint and config.attitude_law is AttitudeLaw.P_RATE


class FlightStack:
    """Setpoint + estimate → four PPM commands, for every flight mode."""

    def __init__(
        self,
        airframe: Airframe,
        config: StackConfig | None = None,
        rate_gains: RateGains | None = None,
        pid_gains: RateGains | None = None,
        attitude_p_gains: AttitudePGains | None = None,
        mpc_config: MPCConfig | None = None,
    ) -> None:
        self.airframe = airframe
        self.config = config or StackConfig()
        ts = self.config.ts_s
        if rate_gains is None or pid_gains is None:
            # The design needs scipy; a caller that brings its gains (the vehicle) skips it.
            from controllers.design import default_pid_gains, default_rate_gains

            rate_gains = rate_gains or default_rate_gains(airframe, ts_s=ts)
            pid_gains = pid_gains or default_pid_gains(airframe, ts)
        self.iva_rate = IvaRateController(
            airframe, rate_gains, voltage_compensation=self.config.voltage_compensation
        )
        self.pid_rate = PidRateController(airframe, pid_gains)
        if attitude_p_gains is None:
            from controllers.design import default_attitude_p_gains

            attitude_p_gains = default_attitude_p_gains(airframe)
        self.attitude_p = AttitudeP(attitude_p_gains)
        self.attitude_pd = AttitudePD(default_attitude_pd_gains(airframe))
        self._mpc_config = mpc_config
        self._mpc: AttitudeMPC | None = None
        # The outer loops are designed relative to the attitude loop they wrap (OuterLoopSpec).
        k_att = attitude_p_gains.k_1_s[0]
        self.position = PositionController(
            airframe,
            default_altitude_gains(airframe, k_att),
            default_horizontal_gains(k_att, airframe=airframe),
            exact_tilt=self.config.exact_tilt,
        )
        self.position.tilt_about_yaw_setpoint = _tilt_about_yaw_setpoint(self.config)
        # The tilt/yaw split of the attitude-P is right where the thrust axis of the target
        # is the one the position loop meant, i.e. where it tilts about the yaw setpoint.
        self.attitude_p.tilt_priority = self.config.tilt_about_yaw_setpoint
        self.mixer = WrenchMixer(airframe)
        self.iva = InverseActuator(airframe, self.config.voltage_compensation)
        self._f_max_total_n = airframe.max_thrust_n()
        # What the last tick asked for, for telemetry and logs.
        self.last_rate_sp_frd_rad_s = np.zeros(3)
        self.last_attitude_target: AttitudeTarget | None = None
        self.last_thrust_01 = 0.0
        self.last_ppm = np.full(4, airframe.theta_c_unit)

    # --- configuration --------------------------------------------------------------
    @property
    def rate_controller(self) -> RateController:
        return self.iva_rate if self.config.rate_law is RateLaw.IVA_PI else self.pid_rate

    @property
    def mpc(self) -> AttitudeMPC:
        # Built on first use: the OSQP setup costs ~10 ms and most flights never need it.
        if self._mpc is None:
            from controllers.mpc import AttitudeMPC

            self._mpc = AttitudeMPC(self.airframe, self._mpc_config)
        return self._mpc

    def set_config(self, config: StackConfig) -> None:
        """Switch laws in flight; the newly engaged loops start from rest."""
        if config.ts_s != self.config.ts_s:
            raise ValueError("the control period cannot change in flight")
        if config.voltage_compensation != self.config.voltage_compensation:
            self.iva_rate = IvaRateController(
                self.airframe, self.iva_rate.gains, config.voltage_compensation
            )
            self.iva = InverseActuator(self.airframe, config.voltage_compensation)
        if config.exact_tilt != self.config.exact_tilt:
            self.position.exact_tilt = config.exact_tilt
        self.position.tilt_about_yaw_setpoint = _tilt_about_yaw_setpoint(config)
        self.attitude_p.tilt_priority = config.tilt_about_yaw_setpoint
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.iva_rate.reset()
        self.pid_rate.reset()
        self.attitude_p.reset()
        self.attitude_pd.reset()
        if self._mpc is not None:
            self._mpc.reset()
        self.position.reset()

    # --- the hot call --------------------------------------------------------------
    def update(self, est: VehicleEstimate, sp: Setpoint) -> np.ndarray:
        if isinstance(sp, RateSetpoint):
            return self._rates(est, sp.thrust_01, sp.rate_frd_rad_s)
        if isinstance(sp, AttitudeSetpoint):
            roll, pitch, yaw = quat_to_euler(sp.q_wxyz.tolist())
            thrust_n = sp.thrust_01 * self._f_max_total_n
            yaw_rate = 0.0 if sp.yaw_rate_rad_s is None else sp.yaw_rate_rad_s
            target = AttitudeTarget(roll, pitch, yaw, thrust_n, yaw_rate)
            return self._attitude(est, target, sp.q_wxyz)
        if isinstance(sp, TrajectorySetpoint):
            target = self.position.update(est, sp, self.config.ts_s)
            return self._attitude(est, target, None)
        raise TypeError(f"unknown setpoint type {type(sp).__name__}")

    def _attitude(
        self, est: VehicleEstimate, target: AttitudeTarget, q_target: np.ndarray | None
    ) -> np.ndarray:
        self.last_attitude_target = target
        law = self.config.attitude_law
        thrust_01 = target.thrust_n / self._f_max_total_n
        if law is AttitudeLaw.P_RATE:
            if q_target is None:
                q_target = euler_to_quat(target.roll_rad, target.pitch_rad, target.yaw_rad)
            rates = self.attitude_p.update(est.q_wxyz, q_target, target.yaw_rate_rad_s)
            return self._rates(est, thrust_01, rates)
        if law is AttitudeLaw.PD:
            torque = self.attitude_pd.update(est.q_wxyz, est.rate_frd_rad_s, target)
        else:
            torque = self.mpc.update(est.q_wxyz, est.rate_frd_rad_s, target)
        self.last_thrust_01 = thrust_01
        forces = self.mixer.mix(target.thrust_n, torque)
        ppm = self.iva.command(forces.tolist(), est.battery_v)
        self.last_ppm = ppm
        return ppm

    def _rates(self, est: VehicleEstimate, thrust_01: float, rates) -> np.ndarray:
        self.last_rate_sp_frd_rad_s = np.asarray(rates, dtype=float)
        self.last_thrust_01 = thrust_01
        ppm = self.rate_controller.update(thrust_01, rates, est.rate_frd_rad_s, est.battery_v)
        self.last_ppm = ppm
        return ppm
