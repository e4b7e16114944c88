"""Rate-loop gain design from a specification (design time only; run time takes numbers).

Model (paper 000 eq. 12-14): after L_I and an exact L_IVA each axis is an integrator,
ω̇ = θ·u_r with θ1 = 2l/I_x, θ1' = 2l/I_y and θ2 = 4κ/I_z (κ = θ̃b/θ̃a). The classical
baseline sees the same integrator scaled by the hover tangent dF/du = 2θa(u_op − θc).
Optionally the ESC+motor lag 1/(τs + 1) (paper 001 eq. 47) is appended.

A PI u_r = kp·(b·r − y) + ki/s·(r − y) closes the loop to (eq. 18-19 with b)

    Y/R = θ(b·kp·s + ki) / (s² + θ·kp·s + θ·ki),

and matching M_ref(s) = s² + 2ζΩs + Ω² gives kp = 2ζΩ/θ, ki = Ω²/θ (paper 000 §5.1).
With b = 1 (the paper) the zero at −ki/kp = −Ω/(2ζ) adds overshoot; for ζ = 1 the choice
b = 1/2 puts the zero on the double pole −Ω and the response becomes first order,
y = 1 − e^{−Ωt}, whose 5 % settling time is −ln(0.05)/Ω ≈ 3/Ω, the paper's own rule.

Discretisation is by emulation (scipy.signal.cont2discrete): the PI by Tustin
('bilinear'), the plant by zero-order hold, at Ts; overshoot and settling come from the
discrete closed-loop step response.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
import scipy.signal

from controllers.airframe import Airframe
from controllers.attitude import AttitudePGains
from controllers.rate import U_MAX_FRACTION, RateGains, hover_tangent_slope_n_per_unit

PlantModel = Literal["iva", "tangent"]
AXIS_NAMES = ("x (roll rate, paper r1)", "y (pitch rate, paper r2)", "z (yaw rate, paper r3)")


class DesignError(ValueError):
    """A specification or gain set that no design here can meet or accept."""


@dataclass(frozen=True)
class StepMetrics:
    overshoot_pct: float
    settling_5pct_s: float
    final_value: float


def step_metrics(
    t_s: np.ndarray, y: np.ndarray, final_value: float | None = None, band: float = 0.05
) -> StepMetrics:
    """Percent overshoot and settling time (last exit from ±band·|y_f|) of a step response.

    The exit instant is linearly interpolated between samples; a response still
    outside the band at the last sample has settling time ``inf``.
    """
    t = np.asarray(t_s, dtype=float)
    yy = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != yy.shape or t.size < 2:
        raise ValueError("t_s and y must be 1-D arrays of equal length ≥ 2")
    yf = float(yy[-1]) if final_value is None else float(final_value)
    if yf == 0.0 or not math.isfinite(yf):
        raise ValueError(f"final value must be finite and non-zero, got {yf}")
    if not 0.0 < band < 1.0:
        raise ValueError(f"band must be in (0, 1), got {band}")
    overshoot = max(0.0, (float(np.max(yy * np.sign(yf))) - abs(yf)) / abs(yf) * 100.0)
    err = np.abs(yy - yf) - band * abs(yf)
    outside = np.nonzero(err > 0.0)[0]
    if outside.size == 0:
        settling = float(t[0])
    elif outside[-1] == t.size - 1:
        settling = math.inf
    else:
        k = int(outside[-1])
        e0, e1 = float(err[k]), float(err[k + 1])
        frac = e0 / (e0 - e1) if e0 != e1 else 1.0
        settling = float(t[k] + frac * (t[k + 1] - t[k]))
    return StepMetrics(overshoot, settling, yf)


@dataclass(frozen=True)
class RateDesign:
    """A PI rate design on the linear model and what it achieves there."""

    axis: int
    plant: PlantModel
    theta: float
    """Plant gain θ: rad/s² per unit of u_r (N per motor for "iva", PPM for "tangent")."""
    zeta: float
    omega_rad_s: float
    setpoint_weight: float
    ts_s: float
    kp: float
    ki: float
    kp_discrete: float
    """Parallel-form gains of the Tustin PI, C(z) = Kp + Ki·Ts/2·(z+1)/(z−1)."""
    ki_discrete: float
    pi_num_z: tuple[float, float]
    """Tustin PI as (b0·z + b1)/(z − 1)."""
    poles_s: tuple[complex, ...]
    zero_s: float | None
    poles_z: tuple[complex, ...]
    """Closed-loop poles of Tustin PI + ZOH plant (no motor lag)."""
    poles_z_tustin: tuple[complex, ...]
    """Tustin images (1 + sTs/2)/(1 − sTs/2) of ``poles_s``, for comparison."""
    overshoot_pct: float
    settling_5pct_s: float
    motor_tau_s: float
    overshoot_pct_with_lag: float
    """With the motor lag 1/(τs + 1) in the loop; ``inf`` if it destabilises the loop."""
    settling_5pct_s_with_lag: float

    @property
    def ki_over_kp(self) -> float:
        return self.ki / self.kp

    def meets(self, settling_s: float, overshoot_pct: float, with_lag: bool = True) -> bool:
        ok = self.overshoot_pct <= overshoot_pct and self.settling_5pct_s <= settling_s
        if with_lag:
            ok = (
                ok
                and self.overshoot_pct_with_lag <= overshoot_pct
                and self.settling_5pct_s_with_lag <= settling_s
            )
        return ok


def _check_pos(name: str, v: float) -> None:
    if not (math.isfinite(v) and v > 0.0):
        raise DesignError(f"{name} must be a positive finite number, got {v!r}")


def _check_axis(axis: int) -> None:
    if axis not in (0, 1, 2):
        raise DesignError(f"axis must be 0 (ω_x), 1 (ω_y) or 2 (ω_z), got {axis!r}")


def plant_gain(airframe: Airframe, axis: int, plant: PlantModel = "iva") -> float:
    """θ of ω̇ = θ·u_r on the decoupled linear model (eq. 12-14)."""
    _check_axis(axis)
    kappa = airframe.theta_b_nm_per_unit2 / airframe.theta_a_n_per_unit2
    ix, iy, iz = airframe.inertia_kg_m2
    theta = (
        2.0 * airframe.arm_length_m / ix,
        2.0 * airframe.arm_length_m / iy,
        4.0 * kappa / iz,
    )[axis]
    if plant == "iva":
        return theta
    if plant == "tangent":
        return theta * hover_tangent_slope_n_per_unit(airframe)
    raise DesignError(f"plant must be 'iva' or 'tangent', got {plant!r}")


def _sample(
    num: list[float], den: list[float], ts_s: float, method: str
) -> tuple[np.ndarray, np.ndarray]:
    """scipy.signal.cont2discrete of a SISO transfer function, leading zeros stripped."""
    result = scipy.signal.cont2discrete((num, den), ts_s, method=method)
    num_z, den_z = result[0], result[1]  # type: ignore[index]
    return np.trim_zeros(np.atleast_1d(np.squeeze(num_z)), "f"), np.asarray(den_z, dtype=float)


def _closed_loop_z(
    theta: float, kp: float, ki: float, b: float, ts_s: float, tau_s: float
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Discrete Y/R of Tustin PI (P on b·r − y) around the ZOH-sampled plant."""
    plant_den = [1.0, 0.0] if tau_s <= 0.0 else [tau_s, 1.0, 0.0]
    pn, pd = _sample([theta], plant_den, ts_s, "zoh")
    cn, cd = _sample([kp, ki], [1.0, 0.0], ts_s, "bilinear")
    fn, fd = _sample([b * kp, ki], [1.0, 0.0], ts_s, "bilinear")
    # Both Tustin PIs share the integrator pole z = 1; normalise to (c0 z + c1)/(z − 1).
    cn, fn = cn / cd[0], fn / fd[0]
    if not np.allclose(cd / cd[0], [1.0, -1.0]) or not np.allclose(fd / fd[0], [1.0, -1.0]):
        raise DesignError("internal: Tustin PI denominator is not z − 1")
    cn = np.pad(cn, (2 - cn.size, 0))
    fn = np.pad(fn, (2 - fn.size, 0))
    num = np.polymul(fn, pn)
    den = np.polyadd(np.polymul([1.0, -1.0], pd), np.polymul(cn, pn))
    return num, den, (float(cn[0]), float(cn[1]))


def _step_of(num: np.ndarray, den: np.ndarray, ts_s: float) -> StepMetrics:
    poles = np.roots(den)
    rmax = float(np.max(np.abs(poles)))
    if rmax >= 1.0:
        raise DesignError(f"closed loop is unstable on the sampled model (|z|max = {rmax:.4f})")
    slowest_s = -ts_s / math.log(rmax) if rmax > 0.0 else ts_s
    n = int(min(max(20.0 * slowest_s, 3.0) / ts_s, 200_000))
    b = np.concatenate([np.zeros(den.size - num.size), num])
    y = scipy.signal.lfilter(b, den, np.ones(n))
    dc = float(np.polyval(num, 1.0) / np.polyval(den, 1.0))
    return step_metrics(np.arange(n) * ts_s, np.asarray(y), dc)


def design_pi_rate(
    airframe: Airframe,
    zeta: float,
    omega_rad_s: float,
    axis: int,
    ts_s: float = 0.004,
    *,
    setpoint_weight: float = 1.0,
    plant: PlantModel = "iva",
    motor_tau_s: float | None = None,
) -> RateDesign:
    """Paper 000 §5.1 pole placement: match s² + θkp·s + θki to s² + 2ζΩs + Ω².

    ``motor_tau_s`` (default: the airframe's) only affects the "with lag" figures.
    """
    _check_pos("zeta", zeta)
    _check_pos("omega_rad_s", omega_rad_s)
    _check_pos("ts_s", ts_s)
    _check_axis(axis)
    if not (math.isfinite(setpoint_weight) and 0.0 <= setpoint_weight <= 1.0):
        raise DesignError(f"setpoint_weight b must be in [0, 1], got {setpoint_weight!r}")
    tau = airframe.motor_tau_s if motor_tau_s is None else motor_tau_s
    if not (math.isfinite(tau) and tau >= 0.0):
        raise DesignError(f"motor_tau_s must be ≥ 0 s, got {tau!r}")
    if omega_rad_s * ts_s >= 0.5:
        raise DesignError(
            f"Ω·Ts = {omega_rad_s * ts_s:.3f} ≥ 0.5: Ω = {omega_rad_s} rad/s is too fast to "
            f"emulate at Ts = {ts_s} s; lower Ω or the sample time"
        )
    theta = plant_gain(airframe, axis, plant)
    kp = 2.0 * zeta * omega_rad_s / theta
    ki = omega_rad_s**2 / theta
    poles_s = tuple(complex(p) for p in np.roots([1.0, theta * kp, theta * ki]))
    zero_s = -ki / (setpoint_weight * kp) if setpoint_weight > 0.0 else None
    num, den, pi_num = _closed_loop_z(theta, kp, ki, setpoint_weight, ts_s, 0.0)
    m = _step_of(num, den, ts_s)
    if tau > 0.0:
        num_l, den_l, _ = _closed_loop_z(theta, kp, ki, setpoint_weight, ts_s, tau)
        try:
            m_lag = _step_of(num_l, den_l, ts_s)
        except DesignError:
            # The lag figures are diagnostics: a loop the motor lag destabilises
            # (continuous limit 2ζΩ > τΩ²) reports infinite overshoot and settling.
            m_lag = StepMetrics(math.inf, math.inf, math.nan)
    else:
        m_lag = m
    half = ts_s / 2.0
    return RateDesign(
        axis=axis,
        plant=plant,
        theta=theta,
        zeta=zeta,
        omega_rad_s=omega_rad_s,
        setpoint_weight=setpoint_weight,
        ts_s=ts_s,
        kp=kp,
        ki=ki,
        kp_discrete=(pi_num[0] - pi_num[1]) / 2.0,
        ki_discrete=(pi_num[0] + pi_num[1]) / ts_s,
        pi_num_z=pi_num,
        poles_s=poles_s,
        zero_s=zero_s,
        poles_z=tuple(complex(p) for p in np.roots(den)),
        poles_z_tustin=tuple(complex((1 + p * half) / (1 - p * half)) for p in poles_s),
        overshoot_pct=m.overshoot_pct,
        settling_5pct_s=m.settling_5pct_s,
        motor_tau_s=tau,
        overshoot_pct_with_lag=m_lag.overshoot_pct,
        settling_5pct_s_with_lag=m_lag.settling_5pct_s,
    )


def second_order_from_spec(settling_s: float, overshoot_pct: float) -> tuple[float, float]:
    """(ζ, Ω) of the textbook rules: P.O. = 100·exp(−ζπ/√(1−ζ²)), T_s5% = 3/(ζΩ).

    A "negligible" overshoot (≤ 0) gives ζ = 1, as paper 000 §5.1 selects.
    """
    _check_pos("settling_s", settling_s)
    if not (math.isfinite(overshoot_pct) and overshoot_pct < 100.0):
        raise DesignError(f"overshoot_pct must be finite and < 100, got {overshoot_pct!r}")
    if overshoot_pct <= 0.0:
        zeta = 1.0
    else:
        ln_po = math.log(overshoot_pct / 100.0)
        zeta = -ln_po / math.sqrt(math.pi**2 + ln_po**2)
    return zeta, 3.0 / (zeta * settling_s)


def design_pi_rate_from_spec(
    airframe: Airframe,
    settling_s: float,
    overshoot_pct: float,
    axis: int,
    ts_s: float = 0.004,
    *,
    plant: PlantModel = "iva",
) -> RateDesign:
    """Paper 000's procedure: spec → (ζ, Ω) by second-order rules → pole placement, b = 1.

    It ignores the closed-loop zero, so the result need not meet the spec it came from.
    """
    zeta, omega = second_order_from_spec(settling_s, overshoot_pct)
    return design_pi_rate(airframe, zeta, omega, axis, ts_s, plant=plant)


def paper_design(airframe: Airframe, axis: int, ts_s: float = 0.004) -> RateDesign:
    """Paper 000 Table 1 'CTG/DTG' structure on this airframe: ζ = 1, Ω = 3 rad/s, b = 1."""
    return design_pi_rate(airframe, 1.0, 3.0, axis, ts_s)


# Paper 000 Table 1, per axis (roll, pitch, yaw): (K_p, K_i) of the design stage (CTG, equal
# to DTG) and of the gains tuned on the plant (DTGT), in the paper's own units.
PAPER000_TABLE1_CTG = ((23.8, 35.6), (23.8, 35.6), (24.1, 36.1))
PAPER000_TABLE1_DTGT = ((10.9, 0.526), (10.9, 0.526), (11.6, 0.53))


def paper_tuned_gains(airframe: Airframe, axis: int, ts_s: float = 0.004) -> tuple[float, float]:
    """Paper 000's tuned gains (Table 1 DTGT) on this airframe: (K_p, K_i), parallel form.

    The paper's gains are in units its text does not give (its CTG column is ~170× this
    project's ζ = 1, Ω = 3 design for roll and ~1,190× for yaw, on its own airframe), so
    the tuning is carried over as what it did to the design: K_p and K_i of
    :func:`paper_design` scaled by DTGT/CTG of the same axis (K_p ×0.46, K_i ×0.015). On
    the ``paper000`` airframe that is the paper's tuned controller; elsewhere it is the
    same tuning step applied to that airframe's design.
    """
    d = paper_design(airframe, axis, ts_s)
    (kp_ctg, ki_ctg), (kp_t, ki_t) = PAPER000_TABLE1_CTG[axis], PAPER000_TABLE1_DTGT[axis]
    return d.kp * kp_t / kp_ctg, d.ki * ki_t / ki_ctg


def design_rate_controller_meeting_spec(
    airframe: Airframe,
    settling_s: float = 1.0,
    overshoot_pct: float = 2.0,
    ts_s: float = 0.004,
    *,
    axis: int = 0,
    plant: PlantModel = "iva",
    settling_margin: float = 0.8,
    include_motor_lag: bool = True,
) -> RateDesign:
    """Smallest-bandwidth setpoint-weighted PI meeting the spec on the linear model.

    ζ = 1 and b = 1/2 (zero on the double pole, first-order reference response); Ω is
    raised from −ln(0.05)/(margin·T_s) in 2 % steps until the discrete response, and
    with ``include_motor_lag`` also the one with the airframe's motor lag, settles
    within ``settling_margin·settling_s`` with at most ``overshoot_pct``. Keeping Ω as
    low as the spec allows keeps the dominant poles below 1/τ of the motors.
    """
    _check_pos("settling_s", settling_s)
    if not (math.isfinite(overshoot_pct) and overshoot_pct >= 0.0):
        raise DesignError(f"overshoot_pct must be a finite number ≥ 0, got {overshoot_pct!r}")
    if not (math.isfinite(settling_margin) and 0.0 < settling_margin <= 1.0):
        raise DesignError(f"settling_margin must be in (0, 1], got {settling_margin!r}")
    _check_axis(axis)
    target_s = settling_margin * settling_s
    omega = -math.log(0.05) / target_s
    omega_limit = 0.5 / ts_s
    if airframe.motor_tau_s > 0.0 and include_motor_lag:
        omega_limit = min(omega_limit, 1.0 / airframe.motor_tau_s)
    last: RateDesign | None = None
    while omega < omega_limit:
        d = design_pi_rate(airframe, 1.0, omega, axis, ts_s, setpoint_weight=0.5, plant=plant)
        if d.meets(target_s, overshoot_pct, with_lag=include_motor_lag):
            return d
        last = d
        omega *= 1.02
    detail = (
        ""
        if last is None
        else f" (at Ω = {last.omega_rad_s:.1f} rad/s: {last.settling_5pct_s_with_lag:.3f} s, "
        f"{last.overshoot_pct_with_lag:.2f} %)"
    )
    raise DesignError(
        f"spec unreachable: settling ≤ {settling_s} s with overshoot ≤ {overshoot_pct} % needs "
        f"Ω above {omega_limit:.1f} rad/s (limit from Ts and motor lag){detail}; relax the spec"
    )


_U_MAX_FRACTION = U_MAX_FRACTION


def _gains_from(designs: list[RateDesign], u_max: tuple[float, float, float]) -> RateGains:
    return RateGains(
        kp=(designs[0].kp, designs[1].kp, designs[2].kp),
        ki=(designs[0].ki, designs[1].ki, designs[2].ki),
        u_max=u_max,
        setpoint_weight=(
            designs[0].setpoint_weight,
            designs[1].setpoint_weight,
            designs[2].setpoint_weight,
        ),
        ts_s=designs[0].ts_s,
    )


def _u_max(airframe: Airframe, per_unit: float = 1.0) -> tuple[float, float, float]:
    f_motor = airframe.max_thrust_n() / 4.0
    return (
        _U_MAX_FRACTION[0] * f_motor / per_unit,
        _U_MAX_FRACTION[1] * f_motor / per_unit,
        _U_MAX_FRACTION[2] * f_motor / per_unit,
    )


# A design is a pure function of a frozen airframe: many stacks (scenarios, sweeps)
# pay for it once.
@functools.lru_cache(maxsize=32)
def spec_rate_gains(airframe: Airframe, ts_s: float = 0.004) -> RateGains:
    """Paper 000's structure meeting its spec: PI, ζ = 1, b = 1/2, T_s5% ≤ 1 s, P.O. ≤ 2 %.

    The rate loop the papers' experiments fly (``paper1-*``, ``paper2-*``).
    """
    designs = [design_rate_controller_meeting_spec(airframe, ts_s=ts_s, axis=a) for a in range(3)]
    return _gains_from(designs, _u_max(airframe))


@functools.lru_cache(maxsize=32)
def spec_pid_gains(airframe: Airframe, ts_s: float = 0.004) -> RateGains:
    """Classical-PID gains (PPM units) on the hover tangent, same spec and saturation.

    kd = 0: on an integrator plant a derivative only rescales the loop gain.
    """
    designs = [
        design_rate_controller_meeting_spec(airframe, ts_s=ts_s, axis=a, plant="tangent")
        for a in range(3)
    ]
    return _gains_from(designs, _u_max(airframe, hover_tangent_slope_n_per_unit(airframe)))


# ===================== the default cascade: rate PID and attitude P =====================
#
# Per axis the inner loop is ω̇ = θ·f with the motor lag ḟ = (u − f)/τ, the rate law a PID
# with D on the measurement through a filter 1/(T_f s + 1) and P on b·r − ω. Its closed
# loop is fourth order,
#     τT_f s⁴ + (τ + T_f) s³ + (1 + θ(k_p T_f + k_d)) s² + θ(k_p + k_i T_f) s + θ k_i,
# whose s³ coefficient no gain reaches: the pole sum is −(1/τ + 1/T_f). Three gains place
# the rest: a damped pair (ω_r, ζ_r), an integral pole at ω_r, the fourth pole where the
# sum puts it. b = k_i/(k_p ω_r) puts the reference zero on the integral pole. The
# attitude-P gain K then closes θ̇ = ω around that loop; K = ω_r/separation keeps the
# bandwidths apart and is lowered until the attitude loop's dominant damping reaches
# the specification. Both are checked on the exact discrete loop (ZOH plant, Tustin
# integral and filter at Ts, as controllers.pid runs them).


@dataclass(frozen=True)
class CascadeSpec:
    """The default cascade's specification, per axis (roll, pitch, yaw)."""

    rate_bandwidth_rad_s: tuple[float, float, float] = (18.0, 18.0, 8.0)
    rate_damping: float = 0.75
    separation: float = 4.0
    """Rate-loop bandwidth over attitude-loop gain (at least 3-5)."""
    min_damping: float = 0.7
    """Least damping of the attitude loop's dominant poles."""
    d_filter_tau_s: float = 0.01
    ts_s: float = 0.004

    def __post_init__(self) -> None:
        if len(self.rate_bandwidth_rad_s) != 3 or min(self.rate_bandwidth_rad_s) <= 0:
            raise DesignError(f"rate_bandwidth_rad_s needs 3 positive values, got {self}")
        if not 0.0 < self.rate_damping <= 1.5 or not 0.0 < self.min_damping < 1.0:
            raise DesignError("damping specifications must lie in (0, 1.5] and (0, 1)")
        if not self.separation >= 1.0:
            raise DesignError(f"separation must be >= 1, got {self.separation}")
        _check_pos("d_filter_tau_s", self.d_filter_tau_s)
        _check_pos("ts_s", self.ts_s)


@dataclass(frozen=True)
class LoopDesign:
    """One axis of the designed cascade and what the exact discrete loop achieves."""

    axis: int
    theta: float
    kp: float
    ki: float
    kd: float
    setpoint_weight: float
    attitude_gain_1_s: float
    rate_poles_s: tuple[complex, ...]
    rate_damping: float
    rate_overshoot_pct: float
    rate_settling_5pct_s: float
    attitude_poles_s: tuple[complex, ...]
    attitude_damping: float
    attitude_overshoot_pct: float
    attitude_settling_5pct_s: float


def _cascade_matrices(
    theta: float,
    tau_s: float,
    ts_s: float,
    gains: tuple[float, float, float, float, float],
    attitude_gain: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete closed loop z_{k+1} = A z_k + B r_k of the cascade (linear, unsaturated).

    z = [angle, rate, applied force, integrator, last error, filtered D, last −rate];
    r is the attitude reference (``attitude_gain`` given) or the rate reference.
    """
    kp, ki, kd, tf, b = gains
    tau = max(tau_s, 1e-6)
    m = np.zeros((4, 4))
    m[0, 1] = 1.0
    m[1, 2] = theta
    m[2, 2] = -1.0 / tau
    m[2, 3] = 1.0 / tau
    e = scipy.linalg.expm(m * ts_s)
    ad, bd = e[:3, :3], e[:3, 3]
    den = 2.0 * tf + ts_s
    a_d, c_d = (2.0 * tf - ts_s) / den, 2.0 * kd / den

    def update(z: np.ndarray, r: float) -> np.ndarray:
        ang, rate, f, integ, g_prev, d, x_prev = z
        ref = attitude_gain * (r - ang) if attitude_gain is not None else r
        err = ref - rate
        d_new = a_d * d + c_d * (-rate - x_prev)
        i_new = integ + 0.5 * ki * ts_s * (err + g_prev)
        u = kp * (b * ref - rate) + i_new + d_new
        plant = ad @ np.array([ang, rate, f]) + bd * u
        return np.array([plant[0], plant[1], plant[2], i_new, err, d_new, -rate])

    a = np.column_stack([update(col, 0.0) for col in np.eye(7)])
    return a, update(np.zeros(7), 1.0)


def _discrete_loop_figures(
    a: np.ndarray, b: np.ndarray, out: int, ts_s: float, band_rad_s: float
) -> tuple[tuple[complex, ...], float, StepMetrics]:
    """Poles (s-plane), least damping of the poles slower than ``band_rad_s``, step metrics."""
    zs = np.linalg.eigvals(a)
    if np.max(np.abs(zs)) >= 1.0:
        raise DesignError(f"cascade is unstable on the sampled model (|z|max = {np.abs(zs).max()})")
    s_poles = tuple(complex(np.log(complex(z)) / ts_s) for z in zs if abs(z) > 1e-9)
    dominant = [p for p in s_poles if abs(p) <= band_rad_s and abs(p) > 1e-9]
    damping = min((-p.real / abs(p) for p in dominant), default=1.0)
    n = int(3.0 / ts_s)
    z = np.zeros(a.shape[0])
    y = np.empty(n)
    for k in range(n):
        z = a @ z + b
        y[k] = z[out]
    return s_poles, damping, step_metrics(np.arange(1, n + 1) * ts_s, y, 1.0)


def design_cascade_axis(
    airframe: Airframe, axis: int, spec: CascadeSpec = CascadeSpec(), plant: PlantModel = "iva"
) -> LoopDesign:
    """Rate PID and attitude P of one axis meeting ``spec`` (see the comment above)."""
    _check_axis(axis)
    theta = plant_gain(airframe, axis, plant)
    tau, tf, ts = airframe.motor_tau_s, spec.d_filter_tau_s, spec.ts_s
    w, zeta = spec.rate_bandwidth_rad_s[axis], spec.rate_damping
    if tau <= 0.0:
        raise DesignError("the cascade design needs a motor lag τ > 0 (the airframe's is 0)")
    pole_sum = 1.0 / tau + 1.0 / tf
    p4 = pole_sum - 2.0 * zeta * w - w
    if p4 <= w:
        raise DesignError(
            f"rate bandwidth {w} rad/s out of reach: with τ = {tau} s and T_f = {tf} s the "
            f"fourth pole would sit at {p4:.1f} rad/s, not beyond the loop's"
        )
    c = np.polymul(np.polymul([1.0, w], [1.0, p4]), [1.0, 2.0 * zeta * w, w * w])
    lead = tau * tf
    ki = lead * c[4] / theta
    kp = lead * c[3] / theta - ki * tf
    kd = (lead * c[2] - 1.0) / theta - kp * tf
    if kd < -1e-9 * kp or kp <= 0.0:
        raise DesignError(f"rate bandwidth {w} rad/s needs negative gains; raise it")
    kd = max(kd, 0.0)  # round-off where the placement needs no derivative
    b = min(1.0, ki / (kp * w))
    gains = (kp, ki, kd, tf, b)
    a_r, b_r = _cascade_matrices(theta, tau, ts, gains, None)
    # Without the attitude loop the angle only integrates the rate: leave it out.
    r_poles, r_damp, r_step = _discrete_loop_figures(a_r[1:, 1:], b_r[1:], 0, ts, 2.5 * w)
    k = w / spec.separation
    while True:
        a_a, b_a = _cascade_matrices(theta, tau, ts, gains, k)
        a_poles, a_damp, a_step = _discrete_loop_figures(a_a, b_a, 0, ts, w)
        if a_damp >= spec.min_damping or k < 0.05 * w:
            break
        k *= 0.97
    if a_damp < spec.min_damping:
        raise DesignError(f"no attitude gain reaches damping {spec.min_damping} on axis {axis}")
    return LoopDesign(
        axis=axis,
        theta=theta,
        kp=kp,
        ki=ki,
        kd=kd,
        setpoint_weight=b,
        attitude_gain_1_s=k,
        rate_poles_s=r_poles,
        rate_damping=r_damp,
        rate_overshoot_pct=r_step.overshoot_pct,
        rate_settling_5pct_s=r_step.settling_5pct_s,
        attitude_poles_s=a_poles,
        attitude_damping=a_damp,
        attitude_overshoot_pct=a_step.overshoot_pct,
        attitude_settling_5pct_s=a_step.settling_5pct_s,
    )


@functools.lru_cache(maxsize=32)
def design_cascade(
    airframe: Airframe, spec: CascadeSpec = CascadeSpec(), plant: PlantModel = "iva"
) -> tuple[LoopDesign, LoopDesign, LoopDesign]:
    d = tuple(design_cascade_axis(airframe, a, spec, plant) for a in range(3))
    return d  # type: ignore[return-value]


def _cascade_gains(designs: tuple[LoopDesign, ...], u_max, spec: CascadeSpec) -> RateGains:
    return RateGains(
        kp=(designs[0].kp, designs[1].kp, designs[2].kp),
        ki=(designs[0].ki, designs[1].ki, designs[2].ki),
        kd=(designs[0].kd, designs[1].kd, designs[2].kd),
        u_max=u_max,
        setpoint_weight=tuple(d.setpoint_weight for d in designs),  # type: ignore[arg-type]
        ts_s=spec.ts_s,
        d_filter_tau_s=spec.d_filter_tau_s,
    )


@functools.lru_cache(maxsize=32)
def default_rate_gains(airframe: Airframe, ts_s: float = 0.004) -> RateGains:
    """The default IVA rate PID, designed with the attitude loop (:func:`design_cascade`)."""
    spec = CascadeSpec(ts_s=ts_s)
    return _cascade_gains(design_cascade(airframe, spec), _u_max(airframe), spec)


@functools.lru_cache(maxsize=32)
def default_pid_gains(airframe: Airframe, ts_s: float = 0.004) -> RateGains:
    """The classical rate PID (PPM units): the same design on the hover tangent, i.e. the
    IVA gains over the tangent slope, so both laws are one loop at hover."""
    spec = CascadeSpec(ts_s=ts_s)
    slope = hover_tangent_slope_n_per_unit(airframe)
    return _cascade_gains(design_cascade(airframe, spec, "tangent"), _u_max(airframe, slope), spec)


def default_attitude_p_gains(airframe: Airframe) -> AttitudePGains:
    """Attitude-P gains of the default cascade, K = ω_r/separation or lower for damping."""
    d = design_cascade(airframe)
    return AttitudePGains(
        k_1_s=(d[0].attitude_gain_1_s, d[1].attitude_gain_1_s, d[2].attitude_gain_1_s)
    )
