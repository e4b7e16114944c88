"""Outer loops of paper 001's cascade: altitude PID (eq. 28-30) and x-y position
PID with the yaw rotation of eq. 32, in NED.

Mapping from the paper's NWU (z up) to NED (docs/cascade.md):

* altitude: e_d = d_ref − d (down positive), a_down_cmd = a_ff + K_p e_d + K_i ∫e_d
  + K_d (v_ref − v). Eq. 28's F_d = mg + m(...) becomes
  thrust_n = m (g − a_down_cmd) / (cos φ cos θ); the tilt division is an addition to
  the paper (``tilt_compensation``), off gives the paper's law exactly.
* horizontal: from small-angle R(φ, θ, ψ) with thrust along −z_body,
  a_n ≈ −g (θ cos ψ + φ sin ψ), a_e ≈ −g (θ sin ψ − φ cos ψ), whose inverse is
  θ_d = −(a_n cos ψ + a_e sin ψ)/g, φ_d = (−a_n sin ψ + a_e cos ψ)/g: rotate the
  command into the heading frame, forward acceleration needs nose down, rightward
  needs right side down.

All run-time code is float arithmetic; gains come in frozen dataclasses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.airframe import Airframe
from controllers.attitude import AttitudeTarget
from controllers.frames import quat_to_euler
from controllers.setpoints import TrajectorySetpoint, VehicleEstimate


def _check(name: str, value: float, *, positive: bool = False) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if not positive and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value}")


def _sat(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def design_pid_double_integrator(
    natural_freq_rad_s: float, damping: float, integral_pole_rad_s: float
) -> tuple[float, float, float]:
    """(kp, ki, kd) for ẍ = u with u = kp e + ki ∫e + kd ė (ė = −ẋ for a fixed ref).

    Places s³ + kd s² + kp s + ki at (s² + 2ζω s + ω²)(s + p). A small p puts the
    PI zero −ki/kp near −p, so the integral adds little overshoot.
    """
    for name, v in (
        ("natural_freq_rad_s", natural_freq_rad_s),
        ("damping", damping),
        ("integral_pole_rad_s", integral_pole_rad_s),
    ):
        _check(name, v, positive=name != "integral_pole_rad_s")
    w, z, p = natural_freq_rad_s, damping, integral_pole_rad_s
    return w * w + 2.0 * z * w * p, w * w * p, 2.0 * z * w + p


class _AxisPID:
    """Minimal PID local to this module (conditional-integration anti-windup).

    Kept tiny on purpose so it can be swapped for ``controllers.pid`` once that
    lands; the derivative is given (a velocity error), not differentiated.
    """

    __slots__ = ("integral", "integral_max", "kd", "ki", "kp")

    def __init__(self, kp: float, ki: float, kd: float, integral_max: float) -> None:
        self.kp, self.ki, self.kd, self.integral_max = kp, ki, kd, integral_max
        self.integral = 0.0

    def output(self, err: float, err_rate: float) -> float:
        return self.kp * err + self.ki * self.integral + self.kd * err_rate

    def integrate(self, err: float, dt_s: float) -> None:
        self.integral = _sat(self.integral + err * dt_s, self.integral_max)


@dataclass(frozen=True)
class AltitudeGains:
    """Eq. 28-30 in NED. Accelerations per metre etc.; thrust limits in N."""

    kp_1_s2: float
    ki_1_s3: float
    kd_1_s: float
    thrust_min_n: float
    thrust_max_n: float
    err_max_m: float = 1.0  # eq. 29
    integral_max_m_s: float = 2.0  # bounds K_i ∫e (anti-windup)
    tilt_compensation: bool = True
    # The tilt division is capped so a near-flip does not ask for unbounded thrust.
    min_cos_tilt: float = 0.5
    # Disturbance observer on the down axis (see ``observer_step``); 0 = off, the papers.
    observer_bandwidth_rad_s: float = 0.0
    observer_max_m_s2: float = 0.0

    def __post_init__(self) -> None:
        for n in (
            "kp_1_s2",
            "ki_1_s3",
            "kd_1_s",
            "thrust_min_n",
            "observer_bandwidth_rad_s",
            "observer_max_m_s2",
        ):
            _check(n, getattr(self, n))
        for n in ("thrust_max_n", "err_max_m", "integral_max_m_s", "min_cos_tilt"):
            _check(n, getattr(self, n), positive=True)
        if self.thrust_min_n >= self.thrust_max_n:
            raise ValueError(
                f"thrust_min_n ({self.thrust_min_n}) must be < thrust_max_n ({self.thrust_max_n})"
            )
        if self.min_cos_tilt > 1.0:
            raise ValueError(f"min_cos_tilt must be in (0, 1], got {self.min_cos_tilt}")


def paper_altitude_gains(airframe: Airframe) -> AltitudeGains:
    """ω_n = 2 rad/s, ζ = 0.8, integral pole 0.3 rad/s; thrust in [10 %, 90 %] of max;
    the integral clamped at 2 m·s (K_i·∫e ≤ 0.67 m/s²): the papers' experiments."""
    kp, ki, kd = design_pid_double_integrator(2.0, 0.8, 0.3)
    t_max = airframe.max_thrust_n()
    return AltitudeGains(kp, ki, kd, thrust_min_n=0.1 * t_max, thrust_max_n=0.9 * t_max)


# The integrators' share of the command: enough for a 50 % thrust mismatch (pack sag,
# payload, mass error) on the altitude axis, all the tilt the law may ask for (a 10 m/s
# wind needs about a third of it on the default airframe) on the horizontal axes.
ALTITUDE_INTEGRAL_AUTHORITY_G = 0.5
HORIZONTAL_INTEGRAL_AUTHORITY_G = math.tan(math.radians(30.0))


@dataclass(frozen=True)
class OuterLoopSpec:
    """The default outer loops' specification, relative to the attitude loop's gain K
    (its bandwidth: the attitude-P around a rate loop 4× faster closes at about K).

    Each loop is the PID of ``design_pid_double_integrator`` at (ω_n, ζ) with its integral
    pole at ``integral_pole_fraction``·ω_n; ``controllers.outer_design.design_outer_loops``
    checks it on the linear cascade (the attitude loop as designed, the motor lag) and
    reports its poles, damping and disturbance rejection. The observer runs at
    ``observer_bandwidth_fraction``·K: faster than the position loop, no faster than
    the attitude loop can turn its estimate into thrust direction."""

    horizontal_bandwidth_fraction: float = 0.28
    altitude_bandwidth_fraction: float = 0.8
    horizontal_damping: float = 0.85
    altitude_damping: float = 0.8
    integral_pole_fraction: float = 0.15
    observer_bandwidth_fraction: float = 1.5
    # The wind whose steady load the integrators and the observer must be able to carry.
    design_wind_m_s: float = 10.0

    def __post_init__(self) -> None:
        for n in (
            "horizontal_bandwidth_fraction",
            "altitude_bandwidth_fraction",
            "horizontal_damping",
            "altitude_damping",
            "observer_bandwidth_fraction",
            "design_wind_m_s",
        ):
            _check(n, getattr(self, n), positive=True)
        _check("integral_pole_fraction", self.integral_pole_fraction)


def _attitude_gain(airframe: Airframe | None, attitude_gain_1_s: float | None) -> float:
    if attitude_gain_1_s is not None:
        _check("attitude_gain_1_s", attitude_gain_1_s, positive=True)
        return attitude_gain_1_s
    # Design time only (scipy): the run time passes the gain it flies.
    from controllers.airframe import DEFAULT_AIRFRAME
    from controllers.design import default_attitude_p_gains

    return default_attitude_p_gains(airframe or DEFAULT_AIRFRAME).k_1_s[0]


def default_altitude_gains(
    airframe: Airframe,
    attitude_gain_1_s: float | None = None,
    spec: OuterLoopSpec = OuterLoopSpec(),
) -> AltitudeGains:
    """The altitude PID of ``spec`` (ω_n = 3.6 rad/s for the default K = 4.5 s⁻¹), its
    integral allowed to carry half the weight, with the down-axis observer."""
    k_att = _attitude_gain(airframe, attitude_gain_1_s)
    w = spec.altitude_bandwidth_fraction * k_att
    kp, ki, kd = design_pid_double_integrator(
        w, spec.altitude_damping, spec.integral_pole_fraction * w
    )
    t_max = airframe.max_thrust_n()
    g = airframe.gravity_m_s2
    return AltitudeGains(
        kp,
        ki,
        kd,
        thrust_min_n=0.1 * t_max,
        thrust_max_n=0.9 * t_max,
        integral_max_m_s=ALTITUDE_INTEGRAL_AUTHORITY_G * g / ki if ki > 0 else 2.0,
        observer_bandwidth_rad_s=spec.observer_bandwidth_fraction * k_att,
        observer_max_m_s2=ALTITUDE_INTEGRAL_AUTHORITY_G * g,
    )


class AltitudeController:
    """Collective thrust [N, positive up the body −z axis] from the down error."""

    def __init__(self, gains: AltitudeGains, mass_kg: float, gravity_m_s2: float = 9.81) -> None:
        _check("mass_kg", mass_kg, positive=True)
        _check("gravity_m_s2", gravity_m_s2, positive=True)
        self.mass_kg = mass_kg
        self.gravity_m_s2 = gravity_m_s2
        self._pid = _AxisPID(0.0, 0.0, 0.0, 0.0)
        self.set_gains(gains)

    def set_gains(self, gains: AltitudeGains) -> None:
        self.gains = gains
        self._pid.kp, self._pid.ki, self._pid.kd = gains.kp_1_s2, gains.ki_1_s3, gains.kd_1_s
        self._pid.integral_max = gains.integral_max_m_s

    def reset(self) -> None:
        self._pid.integral = 0.0

    def accel_down_cmd(
        self,
        down_m: float,
        vel_down_m_s: float,
        down_ref_m: float,
        vel_down_ref_m_s: float = 0.0,
        acc_down_ff_m_s2: float = 0.0,
    ) -> float:
        """Commanded down acceleration (m/s²) before the thrust conversion."""
        e = 0.0 if math.isnan(down_ref_m) else _sat(down_ref_m - down_m, self.gains.err_max_m)
        return acc_down_ff_m_s2 + self._pid.output(e, vel_down_ref_m_s - vel_down_m_s)

    def update(
        self,
        down_m: float,
        vel_down_m_s: float,
        down_ref_m: float,
        dt_s: float,
        vel_down_ref_m_s: float = 0.0,
        acc_down_ff_m_s2: float = 0.0,
        cos_tilt: float = 1.0,
    ) -> float:
        """Thrust in N. A NaN ``down_ref_m`` tracks ``vel_down_ref_m_s`` only."""
        g = self.gains
        e = 0.0 if math.isnan(down_ref_m) else _sat(down_ref_m - down_m, g.err_max_m)
        a_down = acc_down_ff_m_s2 + self._pid.output(e, vel_down_ref_m_s - vel_down_m_s)
        thrust = self.mass_kg * (self.gravity_m_s2 - a_down)
        if g.tilt_compensation:
            thrust /= max(cos_tilt, g.min_cos_tilt)
        # Conditional integration: freeze the integral while saturated in the
        # direction the error would push it further.
        if thrust > g.thrust_max_n:
            thrust = g.thrust_max_n
            if e < 0.0:  # wants to climb (up = −down) and cannot
                e = 0.0
        elif thrust < g.thrust_min_n:
            thrust = g.thrust_min_n
            if e > 0.0:
                e = 0.0
        self._pid.integrate(e, dt_s)
        return thrust


@dataclass(frozen=True)
class HorizontalGains:
    """Per-axis (north, east) PID of the saturated eq. 31-32 law."""

    kp_1_s2: float
    ki_1_s3: float
    kd_1_s: float
    err_max_m: float = 2.0
    integral_max_m_s: float = 2.0
    tilt_max_rad: float = math.radians(30.0)  # Θ_min/max
    # Freeze the integral while the tilt is saturated in the direction the error
    # pushes (conditional integration); off reproduces the papers' runs.
    saturation_anti_windup: bool = True
    # Disturbance observer on north and east (see ``observer_step``); 0 = off, the papers.
    observer_bandwidth_rad_s: float = 0.0
    observer_max_m_s2: float = 0.0

    def __post_init__(self) -> None:
        for n in ("kp_1_s2", "ki_1_s3", "kd_1_s", "observer_bandwidth_rad_s", "observer_max_m_s2"):
            _check(n, getattr(self, n))
        for n in ("err_max_m", "integral_max_m_s", "tilt_max_rad"):
            _check(n, getattr(self, n), positive=True)
        if self.tilt_max_rad >= math.pi / 2:
            raise ValueError(f"tilt_max_rad must be < π/2, got {self.tilt_max_rad}")


def paper_horizontal_gains() -> HorizontalGains:
    """ω_n = 1.2 rad/s, ζ = 0.85, integral pole 0.2 rad/s: a decade below the attitude
    loop (ω_n ≈ 7 rad/s) so the cascade separation holds; the integral clamped at
    2 m·s (K_i·∫e ≤ 0.58 m/s², a 2-3 m/s wind), no saturation anti-windup: the papers'
    experiments."""
    kp, ki, kd = design_pid_double_integrator(1.2, 0.85, 0.2)
    return HorizontalGains(kp, ki, kd, saturation_anti_windup=False)


def default_horizontal_gains(
    attitude_gain_1_s: float | None = None,
    spec: OuterLoopSpec = OuterLoopSpec(),
    airframe: Airframe | None = None,
) -> HorizontalGains:
    """The horizontal PID of ``spec`` (ω_n = 1.26 rad/s for the default K = 4.5 s⁻¹), its
    integral allowed all the tilt (30°, the tilt a 10 m/s wind needs about three times
    over), frozen while the tilt saturates, with the north/east observer bounded by the
    horizontal acceleration that tilt gives at the largest vertical load."""
    k_att = _attitude_gain(airframe, attitude_gain_1_s)
    w = spec.horizontal_bandwidth_fraction * k_att
    kp, ki, kd = design_pid_double_integrator(
        w, spec.horizontal_damping, spec.integral_pole_fraction * w
    )
    g = 9.81 if airframe is None else airframe.gravity_m_s2
    tilt_max = HorizontalGains.tilt_max_rad
    return HorizontalGains(
        kp,
        ki,
        kd,
        integral_max_m_s=HORIZONTAL_INTEGRAL_AUTHORITY_G * g / ki if ki > 0 else 2.0,
        saturation_anti_windup=True,
        observer_bandwidth_rad_s=spec.observer_bandwidth_fraction * k_att,
        observer_max_m_s2=(1.0 + ALTITUDE_INTEGRAL_AUTHORITY_G) * g * math.tan(tilt_max),
    )


def drag_feedforward_coefficients(
    airframe: Airframe,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(linear [1/s], quadratic [1/m]) drag deceleration per axis (north, east, down) of the
    airframe near hover, level: the four rotors' H-force at the hover rotor speed
    (k_d, k_z · Ω_hover, from ``Aerodynamics``) and the parasitic body drag c / m. Zero
    for an airframe without rotor aerodynamics (the papers' plants), so their stacks
    fly exactly as before. Body x/y coefficients apply to north/east: at small tilt and
    with c_x = c_y, as on a symmetric quad-X, the heading does not matter."""
    aero = airframe.aero
    zero = (0.0, 0.0, 0.0)
    if not aero.enabled or aero.thrust_coef_n_s2_rad2 <= 0.0:
        return zero, zero
    m = airframe.mass_kg
    omega_hover_rad_s = math.sqrt(airframe.weight_n / 4.0 / aero.thrust_coef_n_s2_rad2)
    k_h = 4.0 * aero.rotor_drag_n_s_m_rad * omega_hover_rad_s / m
    k_v = 4.0 * aero.inflow_drag_n_s_m_rad * omega_hover_rad_s / m
    cx, cy, cz = aero.body_drag_n_s2_m2
    return (k_h, k_h, k_v), (cx / m, cy / m, cz / m)


# The outer loops' disturbance observer. The vehicle's velocity obeys
#     v̇ = a_thrust + g e_d + a_drag(v) + d,
# a_thrust the acceleration of the thrust actually applied (the command through the motor
# lag, along the measured body z), a_drag the still-air drag the feedforward models, d all
# else: wind, a mass or thrust-map error. A Luenberger observer on v with both poles at
# −ω_o estimates d, and the loops subtract it from their acceleration command, so a gust is
# met at the observer's bandwidth rather than the position loop's (incremental nonlinear
# dynamic inversion on the outer loop, Smeur, de Croon & Chu, JGCD 2016, does the same with
# a measured acceleration; PX4 leaves the job to its velocity integrator). The estimate is
# clamped so it never asks more than the loops may give (its anti-windup); the PID
# integrators stay for what the observer's model misses. Off (ω_o = 0) in the papers' gains.


def observer_step(
    vh0: float,
    vh1: float,
    vh2: float,
    d0: float,
    d1: float,
    d2: float,
    thrust_applied_n: float,
    thrust_cmd_n: float,
    v0: float,
    v1: float,
    v2: float,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    dt_s: float,
    bw_horizontal_rad_s: float,
    bw_vertical_rad_s: float,
    max_horizontal_m_s2: float,
    max_vertical_m_s2: float,
    mass_kg: float,
    gravity_m_s2: float,
    motor_tau_s: float,
    lin0: float,
    lin1: float,
    lin2: float,
    quad0: float,
    quad1: float,
    quad2: float,
) -> tuple[float, float, float, float, float, float, float]:
    """One observer step on plain floats (the batch engine compiles this same function):
    (velocity estimate, disturbance estimate, thrust applied) after ``dt_s``."""  # fmt: skip
    # The command reaches the rotors through their lag; the estimate must not see the lag
    # as a disturbance.
    k_lag = 1.0 if motor_tau_s <= 0.0 else min(1.0, dt_s / motor_tau_s)
    t_n = thrust_applied_n + k_lag * (thrust_cmd_n - thrust_applied_n)
    f_m = t_n / mass_kg
    zb0 = 2.0 * (qx * qz + qw * qy)
    zb1 = 2.0 * (qy * qz - qw * qx)
    zb2 = qw * qw - qx * qx - qy * qy + qz * qz
    speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    l1h = 2.0 * bw_horizontal_rad_s
    l2h = bw_horizontal_rad_s * bw_horizontal_rad_s
    l1v = 2.0 * bw_vertical_rad_s
    l2v = bw_vertical_rad_s * bw_vertical_rad_s
    e0 = v0 - vh0
    e1 = v1 - vh1
    e2 = v2 - vh2
    a0 = -f_m * zb0 - (lin0 + quad0 * speed) * v0
    a1 = -f_m * zb1 - (lin1 + quad1 * speed) * v1
    a2 = -f_m * zb2 - (lin2 + quad2 * speed) * v2 + gravity_m_s2
    vh0 = vh0 + dt_s * (a0 + d0 + l1h * e0)
    vh1 = vh1 + dt_s * (a1 + d1 + l1h * e1)
    vh2 = vh2 + dt_s * (a2 + d2 + l1v * e2)
    # Clamped (the observer's anti-windup); no helper call so numba compiles this alone.
    d0 = min(max(d0 + dt_s * l2h * e0, -max_horizontal_m_s2), max_horizontal_m_s2)
    d1 = min(max(d1 + dt_s * l2h * e1, -max_horizontal_m_s2), max_horizontal_m_s2)
    d2 = min(max(d2 + dt_s * l2v * e2, -max_vertical_m_s2), max_vertical_m_s2)
    return vh0, vh1, vh2, d0, d1, d2, t_n


def tilt_from_accel(
    acc_north_m_s2: float, acc_east_m_s2: float, yaw_rad: float, gravity_m_s2: float = 9.81
) -> tuple[float, float]:
    """Eq. 32 in NED/FRD (small angle): (roll, pitch) in rad giving (a_n, a_e)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = c * acc_north_m_s2 + s * acc_east_m_s2
    a_right = -s * acc_north_m_s2 + c * acc_east_m_s2
    return a_right / gravity_m_s2, -a_fwd / gravity_m_s2


def tilt_from_accel_with_lift(
    acc_north_m_s2: float, acc_east_m_s2: float, yaw_rad: float, lift_m_s2: float
) -> tuple[float, float]:
    """(roll, pitch) in rad giving (a_n, a_e) when the thrust's vertical part is ``lift_m_s2``
    (gravity plus the steady vertical load the observer carries): each axis by its tangent,
    as the thrust-vector inversion gives it for one axis at a time. Eq. 32's a/g takes a
    20° wind tilt with 3 m/s² of inflow load for 30 % too little acceleration."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = c * acc_north_m_s2 + s * acc_east_m_s2
    a_right = -s * acc_north_m_s2 + c * acc_east_m_s2
    return math.atan2(a_right, lift_m_s2), -math.atan2(a_fwd, lift_m_s2)


def thrust_vector_to_attitude(
    acc_ned_m_s2: Sequence[float], yaw_rad: float, mass_kg: float, gravity_m_s2: float = 9.81
) -> tuple[float, float, float]:
    """Exact inversion: (roll, pitch, thrust_n) whose thrust gives ``acc_ned_m_s2``.

    The body z axis (down) is aligned with −(a − g e_d); the heading is then fixed
    by ``yaw_rad`` (ZYX Euler), as in PX4 ``bodyzToAttitude``.
    """
    fx, fy, fz = (
        float(acc_ned_m_s2[0]),
        float(acc_ned_m_s2[1]),
        float(acc_ned_m_s2[2]) - gravity_m_s2,
    )
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f < 1e-9:
        return 0.0, 0.0, 0.0
    # b3 = −f/|f|, expressed in the yaw-rotated (heading) frame.
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    b3x = -(c * fx + s * fy) / f
    b3y = -(-s * fx + c * fy) / f
    b3z = -fz / f
    # R = Rz(ψ) Ry(θ) Rx(φ) → third column in the heading frame is
    # (cos φ sin θ, −sin φ, cos φ cos θ).
    roll = math.asin(max(-1.0, min(1.0, -b3y)))
    pitch = math.atan2(b3x, b3z)
    return roll, pitch, mass_kg * f


class HorizontalPositionController:
    """North/east PID → desired accelerations → (roll, pitch) via eq. 32."""

    def __init__(
        self, gains: HorizontalGains, gravity_m_s2: float = 9.81, limit_total_tilt: bool = False
    ) -> None:
        _check("gravity_m_s2", gravity_m_s2, positive=True)
        self.gravity_m_s2 = gravity_m_s2
        # False: eq. 32's bound on roll and on pitch separately (the paper; a diagonal
        # command then tilts up to 41° at 30°). True: a bound on the tilt itself, as
        # PX4's MPC_TILTMAX_AIR; ‖(roll, pitch)‖ ≤ bound keeps the true tilt below it.
        self.limit_total_tilt = limit_total_tilt
        self._pid_n = _AxisPID(0.0, 0.0, 0.0, 0.0)
        self._pid_e = _AxisPID(0.0, 0.0, 0.0, 0.0)
        self.set_gains(gains)

    def set_gains(self, gains: HorizontalGains) -> None:
        self.gains = gains
        for pid in (self._pid_n, self._pid_e):
            pid.kp, pid.ki, pid.kd = gains.kp_1_s2, gains.ki_1_s3, gains.kd_1_s
            pid.integral_max = gains.integral_max_m_s

    def reset(self) -> None:
        self._pid_n.integral = 0.0
        self._pid_e.integral = 0.0

    def accel_cmd(
        self,
        pos_ne_m: tuple[float, float],
        vel_ne_m_s: tuple[float, float],
        pos_ref_ne_m: tuple[float, float],
        dt_s: float,
        vel_ref_ne_m_s: tuple[float, float] = (0.0, 0.0),
        acc_ff_ne_m_s2: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[float, float]:
        """Desired (a_n, a_e) in m/s²; a NaN reference component tracks velocity only."""
        emax = self.gains.err_max_m
        out: list[float] = [0.0, 0.0]
        for i, pid in enumerate((self._pid_n, self._pid_e)):
            ref = pos_ref_ne_m[i]
            e = 0.0 if math.isnan(ref) else _sat(ref - pos_ne_m[i], emax)
            out[i] = acc_ff_ne_m_s2[i] + pid.output(e, vel_ref_ne_m_s[i] - vel_ne_m_s[i])
            pid.integrate(e, dt_s)
        return out[0], out[1]

    def update(
        self,
        pos_ne_m: tuple[float, float],
        vel_ne_m_s: tuple[float, float],
        yaw_rad: float,
        pos_ref_ne_m: tuple[float, float],
        dt_s: float,
        vel_ref_ne_m_s: tuple[float, float] = (0.0, 0.0),
        acc_ff_ne_m_s2: tuple[float, float] = (0.0, 0.0),
        lift_m_s2: float | None = None,
    ) -> tuple[float, float]:
        """Desired (roll, pitch) in rad, each saturated to ±tilt_max_rad. ``lift_m_s2``
        given: the tilt by :func:`tilt_from_accel_with_lift` instead of eq. 32."""
        lim = self.gains.tilt_max_rad
        if not self.gains.saturation_anti_windup:
            a_n, a_e = self.accel_cmd(
                pos_ne_m, vel_ne_m_s, pos_ref_ne_m, dt_s, vel_ref_ne_m_s, acc_ff_ne_m_s2
            )
            roll, pitch = tilt_from_accel(a_n, a_e, yaw_rad, self.gravity_m_s2)
            return self.limit_tilt(roll, pitch)
        emax = self.gains.err_max_m
        errs = [0.0, 0.0]
        clipped = [False, False]
        acc = [0.0, 0.0]
        for i, pid in enumerate((self._pid_n, self._pid_e)):
            ref = pos_ref_ne_m[i]
            raw = 0.0 if math.isnan(ref) else ref - pos_ne_m[i]
            errs[i] = _sat(raw, emax)
            clipped[i] = abs(raw) > emax
            acc[i] = acc_ff_ne_m_s2[i] + pid.output(errs[i], vel_ref_ne_m_s[i] - vel_ne_m_s[i])
        if lift_m_s2 is None:
            roll, pitch = tilt_from_accel(acc[0], acc[1], yaw_rad, self.gravity_m_s2)
        else:
            roll, pitch = tilt_from_accel_with_lift(acc[0], acc[1], yaw_rad, lift_m_s2)
        if self.limit_total_tilt:
            saturated = math.hypot(roll, pitch) > lim
        else:
            saturated = abs(roll) > lim or abs(pitch) > lim
        for i, pid in enumerate((self._pid_n, self._pid_e)):
            # Integrate neither while a long move clips the error (the integral would
            # wind up on the way and overshoot) nor while the tilt is saturated and this
            # error pushes it further: the wide limit is for steady loads like wind.
            if not (clipped[i] or (saturated and errs[i] * acc[i] > 0.0)):
                pid.integrate(errs[i], dt_s)
        return self.limit_tilt(roll, pitch)

    def limit_tilt(self, roll_rad: float, pitch_rad: float) -> tuple[float, float]:
        """(roll, pitch) within the tilt bound, keeping their direction when it is total."""
        lim = self.gains.tilt_max_rad
        if self.limit_total_tilt:
            norm = math.hypot(roll_rad, pitch_rad)
            if norm > lim:
                k = lim / norm
                return roll_rad * k, pitch_rad * k
            return roll_rad, pitch_rad
        return _sat(roll_rad, lim), _sat(pitch_rad, lim)


class PositionController:
    """Altitude + horizontal stages together: TrajectorySetpoint → AttitudeTarget.

    ``exact_tilt=False`` (default) is the paper's small-angle law; ``True`` inverts
    the full thrust vector (``thrust_vector_to_attitude``), limiting the tilt by
    shrinking the horizontal acceleration. Eq. 32 uses the measured yaw, as the
    paper's simulation does (its §IV: "instead of ψ_ref, ψ_mes is used").
    """

    def __init__(
        self,
        airframe: Airframe,
        altitude_gains: AltitudeGains | None = None,
        horizontal_gains: HorizontalGains | None = None,
        exact_tilt: bool = False,
    ) -> None:
        self.airframe = airframe
        g = airframe.gravity_m_s2
        # Unless told, the default design (its attitude gain from the rate design: scipy).
        if altitude_gains is None:
            altitude_gains = default_altitude_gains(airframe)
        if horizontal_gains is None:
            horizontal_gains = default_horizontal_gains(airframe=airframe)
        self.altitude = AltitudeController(
            altitude_gains,
            airframe.mass_kg,
            g,
        )
        self.horizontal = HorizontalPositionController(horizontal_gains, g)
        self.exact_tilt = exact_tilt
        # Tilt about the yaw setpoint rather than the measured yaw (``StackConfig``).
        self.tilt_about_yaw_setpoint = False
        self._last_yaw_sp_rad: float | None = None
        self.drag_ff_lin_1_s, self.drag_ff_quad_1_m = drag_feedforward_coefficients(airframe)
        # The observer's own copy of the drag model: what it models it leaves to the
        # feedforward, the rest (wind, model error) it estimates.
        self.observer_drag_lin_1_s, self.observer_drag_quad_1_m = (
            self.drag_ff_lin_1_s,
            self.drag_ff_quad_1_m,
        )
        # Observer memory: velocity estimate, disturbance estimate, the thrust applied.
        self._vel_hat_m_s: list[float] | None = None
        self.disturbance_ned_m_s2 = [0.0, 0.0, 0.0]
        self._thrust_applied_n = airframe.weight_n
        self._thrust_cmd_n = airframe.weight_n

    def reset(self) -> None:
        self.altitude.reset()
        self.horizontal.reset()
        self._last_yaw_sp_rad = None
        self._vel_hat_m_s = None
        self.disturbance_ned_m_s2 = [0.0, 0.0, 0.0]
        self._thrust_applied_n = self.airframe.weight_n
        self._thrust_cmd_n = self.airframe.weight_n

    def _observe(self, vel_ned_m_s: np.ndarray, q_wxyz: np.ndarray, dt_s: float) -> None:
        """One step of the disturbance observer (``observer_step``)."""
        ga, gh = self.altitude.gains, self.horizontal.gains
        v0, v1, v2 = float(vel_ned_m_s[0]), float(vel_ned_m_s[1]), float(vel_ned_m_s[2])
        if self._vel_hat_m_s is None:
            self._vel_hat_m_s = [v0, v1, v2]
        af = self.airframe
        vh, d = self._vel_hat_m_s, self.disturbance_ned_m_s2
        lin, quad = self.observer_drag_lin_1_s, self.observer_drag_quad_1_m
        qw, qx, qy, qz = (float(x) for x in q_wxyz)
        out = observer_step(
            vh[0], vh[1], vh[2], d[0], d[1], d[2], self._thrust_applied_n, self._thrust_cmd_n,
            v0, v1, v2, qw, qx, qy, qz, dt_s, gh.observer_bandwidth_rad_s,
            ga.observer_bandwidth_rad_s, gh.observer_max_m_s2, ga.observer_max_m_s2,
            af.mass_kg, af.gravity_m_s2, af.motor_tau_s,
            lin[0], lin[1], lin[2], quad[0], quad[1], quad[2],
        )  # fmt: skip
        vh[0], vh[1], vh[2], d[0], d[1], d[2], self._thrust_applied_n = out

    def _with_drag(
        self, vel_ref_ned_m_s: tuple[float, ...], acc_ref_ned_m_s2: tuple[float, ...]
    ) -> tuple[float, ...]:
        """The reference acceleration plus the drag the airframe meets flying the reference
        velocity in still air, so the thrust vector carries it (the flat outputs of a
        quadrotor with rotor drag, Faessler, Franchi & Scaramuzza, RA-L 2018). Without it the
        loop only pushes through drag on an error: a 1 m/s circle lags ~0.11 m along track.
        Wind is not known here; the integrators take it, as before."""
        lin, quad = self.drag_ff_lin_1_s, self.drag_ff_quad_1_m
        if lin == (0.0, 0.0, 0.0) and quad == (0.0, 0.0, 0.0):
            return acc_ref_ned_m_s2
        speed = math.sqrt(sum(v * v for v in vel_ref_ned_m_s))
        return tuple(
            a + (lin[i] + quad[i] * speed) * v
            for i, (v, a) in enumerate(zip(vel_ref_ned_m_s, acc_ref_ned_m_s2, strict=True))
        )

    def update(
        self, estimate: VehicleEstimate, setpoint: TrajectorySetpoint, dt_s: float
    ) -> AttitudeTarget:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        p, v = estimate.pos_ned_m, estimate.vel_ned_m_s
        roll_m, pitch_m, yaw_m = quat_to_euler(estimate.q_wxyz.tolist())
        pr = setpoint.pos_ned_m
        vr = (0.0, 0.0, 0.0) if setpoint.vel_ned_m_s is None else setpoint.vel_ned_m_s
        ar = (0.0, 0.0, 0.0) if setpoint.acc_ned_m_s2 is None else setpoint.acc_ned_m_s2
        # A NaN feed-forward component means "not given".
        vr = tuple(0.0 if math.isnan(float(x)) else float(x) for x in vr)
        ar = tuple(0.0 if math.isnan(float(x)) else float(x) for x in ar)
        ar = self._with_drag(vr, ar)
        observe_h = self.horizontal.gains.observer_bandwidth_rad_s > 0.0
        if observe_h or self.altitude.gains.observer_bandwidth_rad_s > 0.0:
            self._observe(v, estimate.q_wxyz, dt_s)
            d = self.disturbance_ned_m_s2
            ar = (ar[0] - d[0], ar[1] - d[1], ar[2] - d[2])
        yaw_rate_ff = 0.0 if setpoint.yaw_rate_rad_s is None else float(setpoint.yaw_rate_rad_s)
        if math.isnan(yaw_rate_ff):
            yaw_rate_ff = 0.0
        yaw_sp = setpoint.yaw_rad
        if yaw_sp is None or math.isnan(yaw_sp):
            # No heading given: hold the last one (first call: the current heading),
            # advanced by the yaw-rate command so the attitude loop does not fight it.
            last = yaw_m if self._last_yaw_sp_rad is None else self._last_yaw_sp_rad
            yaw_sp = (last + yaw_rate_ff * dt_s + math.pi) % (2.0 * math.pi) - math.pi
        self._last_yaw_sp_rad = yaw_sp
        yaw_tilt = yaw_sp if self.tilt_about_yaw_setpoint else yaw_m
        g = self.airframe.gravity_m_s2
        alt = self.altitude
        hor = self.horizontal

        def altitude_thrust(cos_tilt: float) -> float:
            return alt.update(float(p[2]), float(v[2]), float(pr[2]), dt_s, vr[2], ar[2], cos_tilt)

        if setpoint.tilt_rp_rad is not None:
            roll_sp, pitch_sp = setpoint.tilt_rp_rad
            roll_sp, pitch_sp = hor.limit_tilt(float(roll_sp), float(pitch_sp))
            thrust = altitude_thrust(math.cos(roll_sp) * math.cos(pitch_sp))
            self._thrust_cmd_n = thrust
            return AttitudeTarget(roll_sp, pitch_sp, yaw_sp, thrust, yaw_rate_ff)

        pos_ne = (float(p[0]), float(p[1]))
        vel_ne = (float(v[0]), float(v[1]))
        ref_ne = (float(pr[0]), float(pr[1]))
        if not self.exact_tilt:
            lift = None
            if observe_h:
                lift = max(0.5 * g, g + self.disturbance_ned_m_s2[2])
            roll_sp, pitch_sp = hor.update(
                pos_ne, vel_ne, yaw_tilt, ref_ne, dt_s, (vr[0], vr[1]), (ar[0], ar[1]), lift
            )
            thrust = altitude_thrust(math.cos(roll_m) * math.cos(pitch_m))
            self._thrust_cmd_n = thrust
            return AttitudeTarget(roll_sp, pitch_sp, yaw_sp, thrust, yaw_rate_ff)

        a_n, a_e = hor.accel_cmd(pos_ne, vel_ne, ref_ne, dt_s, (vr[0], vr[1]), (ar[0], ar[1]))
        a_d = alt.accel_down_cmd(float(p[2]), float(v[2]), float(pr[2]), vr[2], ar[2])
        lift = max(g - a_d, 0.1 * g)  # keep the thrust pointing up
        a_h = math.hypot(a_n, a_e)
        a_h_max = lift * math.tan(hor.gains.tilt_max_rad)
        if a_h > a_h_max:
            a_n, a_e = a_n * a_h_max / a_h, a_e * a_h_max / a_h
        roll_sp, pitch_sp, _ = thrust_vector_to_attitude(
            (a_n, a_e, g - lift), yaw_tilt, self.airframe.mass_kg, g
        )
        # Vertical thrust bounds and anti-windup come from the altitude stage, fed
        # the tilt the exact law asks for.
        thrust = alt.update(
            float(p[2]),
            float(v[2]),
            float(pr[2]),
            dt_s,
            vr[2],
            ar[2],
            math.cos(roll_sp) * math.cos(pitch_sp),
        )
        self._thrust_cmd_n = thrust
        return AttitudeTarget(roll_sp, pitch_sp, yaw_sp, thrust, yaw_rate_ff)
