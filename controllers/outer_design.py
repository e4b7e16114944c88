"""The default outer loops (position and altitude) closed around the designed cascade, checked.

Design time only (scipy, through ``controllers.design``). It sits apart from
``controllers.design`` because it needs the outer loops' gain formulas and drag model from
``controllers.position``, and ``controllers.position`` itself asks ``controllers.design`` for
the attitude gain its bandwidths are fractions of: one module holding both would import in a
circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.airframe import Airframe
from controllers.design import (
    CascadeSpec,
    DesignError,
    _cascade_matrices,
    _discrete_loop_figures,
    design_cascade,
    step_metrics,
)
from controllers.position import (
    OuterLoopSpec,
    default_altitude_gains,
    default_horizontal_gains,
    drag_feedforward_coefficients,
)

# ========================== the default outer loops, checked ==========================
#
# ``controllers.position.OuterLoopSpec`` states the outer loops relative to the attitude
# loop (ω_n,xy = 0.4 K, ω_n,z = 2/3 K, ζ 0.85 / 0.8, integral pole 0.15 ω_n, observer at
# 1.5 K); the run time computes the gains from it in closed form so start-up needs no scipy.
# Here the same gains are closed around the linear cascade as designed (the attitude loop's
# discrete model above for the horizontal axis, the motor lag for the vertical one, the
# observer with its clamp inactive) and checked: dominant damping, the position step, the
# error a steady disturbance step leaves on its way, and the loads of the design wind.


@dataclass(frozen=True)
class OuterAxisDesign:
    """One outer axis on the linear cascade and what it achieves there."""

    natural_freq_rad_s: float
    kp_1_s2: float
    ki_1_s3: float
    kd_1_s: float
    observer_bandwidth_rad_s: float
    poles_s: tuple[complex, ...]
    dominant_damping: float
    """Least damping of the closed-loop poles slower than twice the attitude loop's gain K
    (the outer pair, the attitude loop's pair it drags down, the observer's)."""
    step_overshoot_pct: float
    step_settling_5pct_s: float
    disturbance_peak_m_per_m_s2: float
    """Largest position error after a 1 m/s² disturbance step, observer on."""
    disturbance_peak_no_observer_m_per_m_s2: float


@dataclass(frozen=True)
class OuterLoopDesign:
    horizontal: OuterAxisDesign
    altitude: OuterAxisDesign
    attitude_gain_1_s: float
    design_wind_load_m_s2: tuple[float, float]
    """(horizontal, vertical) acceleration the design wind's drag asks of the loops at hover
    in the linear drag model (rotor H-force + inflow drag + body drag at the wind speed)."""
    integral_authority_m_s2: tuple[float, float]
    """(horizontal, vertical) the integrators may carry: ki · integral_max."""
    observer_authority_m_s2: tuple[float, float]


def _outer_axis(
    kp: float,
    ki: float,
    kd: float,
    observer_rad_s: float,
    ts_s: float,
    inner_a: np.ndarray,
    inner_b: np.ndarray,
    inner_gain: float,
    band_rad_s: float,
    natural_freq_rad_s: float,
) -> OuterAxisDesign:
    """Close x'' = inner_gain · y + d around ``inner`` (z' = A z + B u, y = z[0]) with the
    PID (forward-Euler integral, as ``_AxisPID``) and the observer, at ``ts_s``."""
    n_in = inner_a.shape[0]
    # state: x, v, integral, v_hat, d_hat, inner...
    n = 5 + n_in
    l1, l2 = 2.0 * observer_rad_s, observer_rad_s**2

    def step(z: np.ndarray, r: float, d: float, observer_on: bool) -> np.ndarray:
        x, v, integ, vh, dh = z[:5]
        inner = z[5:]
        e = r - x
        u_acc = kp * e + ki * integ - kd * v - (dh if observer_on else 0.0)
        applied = inner_gain * inner[0]
        out = np.empty(n)
        out[0] = x + ts_s * v
        out[1] = v + ts_s * (applied + d)
        out[2] = integ + ts_s * e
        out[3] = vh + ts_s * (applied + dh + l1 * (v - vh))
        out[4] = dh + ts_s * l2 * (v - vh)
        out[5:] = inner_a @ inner + inner_b * (u_acc / inner_gain)
        return out

    def matrices(observer_on: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.column_stack([step(col, 0.0, 0.0, observer_on) for col in np.eye(n)])
        b_r = step(np.zeros(n), 1.0, 0.0, observer_on)
        b_d = step(np.zeros(n), 0.0, 1.0, observer_on)
        return a, b_r, b_d

    a, b_r, b_d = matrices(True)
    poles, damping, _ = _discrete_loop_figures(a, b_r, 0, ts_s, band_rad_s)
    k_steps = int(30.0 / ts_s)  # the integral pole is slow: 3 s would not see it settle
    z = np.zeros(n)
    y = np.empty(k_steps)
    for k in range(k_steps):
        z = a @ z + b_r
        y[k] = z[0]
    st = step_metrics(np.arange(1, k_steps + 1) * ts_s, y, 1.0)

    def peak(a_m: np.ndarray, b_m: np.ndarray) -> float:
        z = np.zeros(n)
        worst = 0.0
        for _ in range(int(20.0 / ts_s)):
            z = a_m @ z + b_m
            worst = max(worst, abs(float(z[0])))
        return worst

    a0, _, b_d0 = matrices(False)
    return OuterAxisDesign(
        natural_freq_rad_s=natural_freq_rad_s,
        kp_1_s2=kp,
        ki_1_s3=ki,
        kd_1_s=kd,
        observer_bandwidth_rad_s=observer_rad_s,
        poles_s=poles,
        dominant_damping=damping,
        step_overshoot_pct=st.overshoot_pct,
        step_settling_5pct_s=st.settling_5pct_s,
        disturbance_peak_m_per_m_s2=peak(a, b_d),
        disturbance_peak_no_observer_m_per_m_s2=peak(a0, b_d0),
    )


def design_wind_load_m_s2(airframe: Airframe, wind_m_s: float) -> tuple[float, float]:
    """(horizontal, vertical) drag acceleration of a steady ``wind_m_s`` on the hovering
    airframe, linear drag model: level it is all horizontal; tilted into the wind by θ the
    inflow drag along body z adds sin θ of it vertically, so θ is solved by fixed point."""
    lin, quad = drag_feedforward_coefficients(airframe)
    g = airframe.gravity_m_s2
    theta = 0.0
    horiz = vert = 0.0
    for _ in range(50):
        # Air velocity in the tilted body: along the rotor plane and along body z.
        u_plane = wind_m_s * math.cos(theta)
        u_axis = wind_m_s * math.sin(theta)
        f_plane = (lin[0] + quad[0] * wind_m_s) * u_plane
        f_axis = (lin[2] + quad[2] * wind_m_s) * u_axis
        horiz = f_plane * math.cos(theta) + f_axis * math.sin(theta)
        vert = f_axis * math.cos(theta) - f_plane * math.sin(theta)
        theta = math.atan2(horiz, g + vert)
    return horiz, vert


def design_outer_loops(
    airframe: Airframe, spec: OuterLoopSpec | None = None, check: bool = True
) -> OuterLoopDesign:
    """The default outer loops of ``airframe`` (``OuterLoopSpec``), checked on the cascade.

    Raises ``DesignError`` when the closed loop misses damping 0.7 on either axis (``check``
    off: the figures of a spec that does, for comparison)."""
    spec = OuterLoopSpec() if spec is None else spec
    if not isinstance(spec, OuterLoopSpec):
        raise DesignError(f"spec must be an OuterLoopSpec, got {type(spec).__name__}")
    cascade_spec = CascadeSpec()
    roll = design_cascade(airframe, cascade_spec)[0]
    k_att = roll.attitude_gain_1_s
    gh = default_horizontal_gains(k_att, spec, airframe)
    ga = default_altitude_gains(airframe, k_att, spec)
    ts, g = cascade_spec.ts_s, airframe.gravity_m_s2
    gains = (roll.kp, roll.ki, roll.kd, cascade_spec.d_filter_tau_s, roll.setpoint_weight)
    att_a, att_b = _cascade_matrices(roll.theta, airframe.motor_tau_s, ts, gains, k_att)
    # Vertical: the thrust reaches the vehicle through the motor lag, exactly discretised.
    tau = max(airframe.motor_tau_s, 1e-6)
    lag = math.exp(-ts / tau)
    hor = _outer_axis(
        gh.kp_1_s2, gh.ki_1_s3, gh.kd_1_s, gh.observer_bandwidth_rad_s, ts,
        att_a, att_b, g, 2.0 * k_att, spec.horizontal_bandwidth_fraction * k_att,
    )  # fmt: skip
    alt = _outer_axis(
        ga.kp_1_s2, ga.ki_1_s3, ga.kd_1_s, ga.observer_bandwidth_rad_s, ts,
        np.array([[lag]]), np.array([1.0 - lag]), 1.0, 2.0 * k_att,
        spec.altitude_bandwidth_fraction * k_att,
    )  # fmt: skip
    for name, d in (("horizontal", hor), ("altitude", alt)):
        if check and d.dominant_damping < 0.7:
            raise DesignError(
                f"{name} loop: dominant damping {d.dominant_damping:.2f} < 0.7 at "
                f"ω_n = {d.natural_freq_rad_s:.2f} rad/s; lower its bandwidth fraction"
            )
    return OuterLoopDesign(
        horizontal=hor,
        altitude=alt,
        attitude_gain_1_s=k_att,
        design_wind_load_m_s2=design_wind_load_m_s2(airframe, spec.design_wind_m_s),
        integral_authority_m_s2=(
            gh.ki_1_s3 * gh.integral_max_m_s,
            ga.ki_1_s3 * ga.integral_max_m_s,
        ),
        observer_authority_m_s2=(gh.observer_max_m_s2, ga.observer_max_m_s2),
    )
