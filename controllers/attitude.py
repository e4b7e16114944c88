"""Attitude stage of paper 001's cascade: PD on the Euler error (eq. 33-36) and a
PX4-style attitude-P that feeds a body-rate loop.

Frames: world NED, body FRD, q_wxyz body → NED, Euler ZYX (roll φ, pitch θ, yaw ψ).
Paper 001 states the inner loop in NWU/FLU; roll keeps its sign under the x-axis
flip while pitch and yaw change sign with the y and z axes, and the PD law is
sign-symmetric, so eq. 33-36 hold unchanged in FRD (docs/cascade.md).

Design time (``design_attitude_pd``, ``default_attitude_pd_gains``) produces plain
numbers; ``AttitudePD.update`` and ``AttitudeP.update`` use only float arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.airframe import Airframe
from controllers.frames import quat_to_euler, wrap_pi

Vec3f = tuple[float, float, float]
Floats = Sequence[float] | np.ndarray


@dataclass(slots=True)
class AttitudeTarget:
    """Output of the position stage, input of the attitude stage."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    yaw_rate_rad_s: float = 0.0


def _check_vec3(name: str, value: Sequence[float], *, positive: bool) -> Vec3f:
    if len(value) != 3:
        raise ValueError(f"{name} must have 3 components (roll, pitch, yaw), got {len(value)}")
    out = (float(value[0]), float(value[1]), float(value[2]))
    for v in out:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {out}")
        if positive and v <= 0.0:
            raise ValueError(f"{name} must be > 0 on every axis, got {out}")
        if not positive and v < 0.0:
            raise ValueError(f"{name} must be >= 0 on every axis, got {out}")
    return out


def torque_limits_frd_nm(airframe: Airframe, voltage_v: float | None = None) -> Vec3f:
    """Largest body torque per axis that leaves the collective thrust at hover.

    Each motor may move by ±δ about its hover thrust, δ = min(hover, max − hover),
    in the direction of its allocation-matrix entry, so the torque is δ·Σ|B_ji|.
    """
    v = airframe.nominal_voltage_v if voltage_v is None else voltage_v
    motor_max_n = airframe.max_thrust_n(v) / 4.0
    hover_n = airframe.weight_n / 4.0
    delta_n = min(hover_n, motor_max_n - hover_n)
    if delta_n <= 0.0:
        raise ValueError(
            f"airframe cannot hover at {v} V: max thrust {4 * motor_max_n:.2f} N "
            f"< weight {airframe.weight_n:.2f} N"
        )
    alloc = airframe.allocation_matrix(v)
    t = delta_n * np.abs(alloc[1:, :]).sum(axis=1)
    return float(t[0]), float(t[1]), float(t[2])


@dataclass(frozen=True)
class AttitudePDGains:
    """Gains of eq. 34-36, per axis (roll, pitch, yaw), FRD."""

    kp_nm_rad: Vec3f
    kd_nm_s_rad: Vec3f
    # eq. 35 error saturation and eq. 36 torque saturation.
    err_max_rad: Vec3f = (0.6, 0.6, 1.0)
    torque_max_nm: Vec3f = (1.0, 1.0, 0.5)

    def __post_init__(self) -> None:
        _check_vec3("kp_nm_rad", self.kp_nm_rad, positive=False)
        _check_vec3("kd_nm_s_rad", self.kd_nm_s_rad, positive=False)
        _check_vec3("err_max_rad", self.err_max_rad, positive=True)
        _check_vec3("torque_max_nm", self.torque_max_nm, positive=True)


def design_attitude_pd(
    inertia_kg_m2: float, motor_tau_s: float, natural_freq_rad_s: float, damping: float
) -> tuple[float, float, float]:
    """(kp, kd, real_pole) placing J s²(τm s + 1) + kd s + kp = 0 at a damped pair.

    With the motor lag the loop is third order and the pole sum is fixed at −1/τm,
    so the third (real) pole is p = 1/τm − 2ζω_n; it must be negative-real (p > 0)
    for the design to exist. Without lag (τm = 0) p is infinite and the loop is
    the plain second order J s² + kd s + kp.
    """
    for name, val in (
        ("inertia_kg_m2", inertia_kg_m2),
        ("natural_freq_rad_s", natural_freq_rad_s),
        ("damping", damping),
    ):
        if not (math.isfinite(val) and val > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {val}")
    if not (math.isfinite(motor_tau_s) and motor_tau_s >= 0.0):
        raise ValueError(f"motor_tau_s must be finite and >= 0, got {motor_tau_s}")
    w, z, j = natural_freq_rad_s, damping, inertia_kg_m2
    if motor_tau_s == 0.0:
        return j * w * w, 2.0 * z * w * j, math.inf
    p = 1.0 / motor_tau_s - 2.0 * z * w
    if p <= 0.0:
        raise ValueError(
            f"ω_n={w} rad/s, ζ={z} is out of reach with a {motor_tau_s * 1e3:.0f} ms motor "
            f"lag: need 2ζω_n < 1/τm = {1.0 / motor_tau_s:.1f} rad/s"
        )
    kp = motor_tau_s * j * w * w * p
    kd = motor_tau_s * j * (w * w + 2.0 * z * w * p)
    return kp, kd, p


def default_attitude_pd_gains(
    airframe: Airframe,
    natural_freq_rad_s: float | None = None,
    damping: float = 0.9,
    torque_fraction: float = 0.8,
) -> AttitudePDGains:
    """PD gains from eq. 26 (J ω̇ = τ) plus the first-order motor lag.

    By default ω_n is chosen so the real pole equals ω_n (ω_n = 1/(τm(1 + 2ζ)),
    7.1 rad/s for τm = 50 ms, ζ = 0.9): pushing the pair faster drags the real pole
    slower and the step gets slower, not faster. Torque limits are
    ``torque_fraction`` of :func:`torque_limits_frd_nm`, leaving headroom for thrust.
    """
    if not (0.0 < torque_fraction <= 1.0):
        raise ValueError(f"torque_fraction must be in (0, 1], got {torque_fraction}")
    tau = airframe.motor_tau_s
    if natural_freq_rad_s is None:
        natural_freq_rad_s = 10.0 if tau == 0.0 else 1.0 / (tau * (1.0 + 2.0 * damping))
    kp: list[float] = []
    kd: list[float] = []
    for j in airframe.inertia_kg_m2:
        p_gain, d_gain, _ = design_attitude_pd(j, tau, natural_freq_rad_s, damping)
        kp.append(p_gain)
        kd.append(d_gain)
    lim = torque_limits_frd_nm(airframe)
    return AttitudePDGains(
        kp_nm_rad=(kp[0], kp[1], kp[2]),
        kd_nm_s_rad=(kd[0], kd[1], kd[2]),
        torque_max_nm=(
            torque_fraction * lim[0],
            torque_fraction * lim[1],
            torque_fraction * lim[2],
        ),
    )


def _sat(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


class AttitudePD:
    """Paper 001 eq. 33-36: τ_d = sat(K_p·sat(e_Θ) + K_d·ė_Θ) in FRD, N·m.

    ė_Θ = ω_ref − ω from the measured body rates (small-angle: Euler rates ≈ body
    rates), ω_ref = (0, 0, yaw-rate feed-forward). The yaw error is wrapped to
    [−π, π) so a target across ±180° takes the short way round.
    """

    def __init__(self, gains: AttitudePDGains) -> None:
        self.set_gains(gains)

    def set_gains(self, gains: AttitudePDGains) -> None:
        self.gains = gains
        self._kp = gains.kp_nm_rad
        self._kd = gains.kd_nm_s_rad
        self._emax = gains.err_max_rad
        self._tmax = gains.torque_max_nm

    def reset(self) -> None:
        """Stateless (the derivative comes from measured rates); kept for the protocol."""

    def update_euler(
        self,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        rate_frd_rad_s: Floats,
        target: AttitudeTarget,
    ) -> Vec3f:
        kp, kd, emax, tmax = self._kp, self._kd, self._emax, self._tmax
        e0 = _sat(target.roll_rad - roll_rad, emax[0])
        e1 = _sat(target.pitch_rad - pitch_rad, emax[1])
        e2 = _sat(wrap_pi(target.yaw_rad - yaw_rad), emax[2])
        t0 = _sat(kp[0] * e0 - kd[0] * float(rate_frd_rad_s[0]), tmax[0])
        t1 = _sat(kp[1] * e1 - kd[1] * float(rate_frd_rad_s[1]), tmax[1])
        t2 = _sat(kp[2] * e2 + kd[2] * (target.yaw_rate_rad_s - float(rate_frd_rad_s[2])), tmax[2])
        return t0, t1, t2

    def update(self, q_wxyz: Floats, rate_frd_rad_s: Floats, target: AttitudeTarget) -> Vec3f:
        """Desired body torque (τx, τy, τz) FRD in N·m."""
        r, p, y = quat_to_euler(q_wxyz.tolist() if isinstance(q_wxyz, np.ndarray) else q_wxyz)
        return self.update_euler(r, p, y, rate_frd_rad_s, target)


@dataclass(frozen=True)
class AttitudePGains:
    """Attitude-P into a rate loop (PX4 ``AttitudeControl``): ω_d = K·e_q, limited."""

    k_1_s: Vec3f = (6.5, 6.5, 2.8)
    rate_max_rad_s: Vec3f = (math.radians(220.0), math.radians(220.0), math.radians(200.0))

    def __post_init__(self) -> None:
        _check_vec3("k_1_s", self.k_1_s, positive=False)
        _check_vec3("rate_max_rad_s", self.rate_max_rad_s, positive=True)


def reduced_attitude_split(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    """Split the rotation from ``a`` to ``b`` (both body → NED) into a tilt and a yaw.

    Returns (tilt_x, tilt_y, yaw_w, yaw_z): the tilt is the shortest rotation taking a's
    body z axis onto b's, as a body-frame quaternion whose vector part (tilt_x, tilt_y, 0)
    lies in a's body x-y plane; the yaw is the remaining rotation about b's body z axis,
    (yaw_w, 0, 0, yaw_z). Rates about body x-y then move the thrust axis along the great
    circle to its target, and the yaw rate about body z does not move it at all.
    """
    # Body z axes in NED: the third columns of the rotation matrices.
    zax, zay, zaz = (
        2.0 * (ax * az + aw * ay),
        2.0 * (ay * az - aw * ax),
        aw * aw - ax * ax - ay * ay + az * az,
    )
    zbx, zby, zbz = (
        2.0 * (bx * bz + bw * by),
        2.0 * (by * bz - bw * bx),
        bw * bw - bx * bx - by * by + bz * bz,
    )
    dot = zax * zbx + zay * zby + zaz * zbz
    if dot < -0.999999:
        # Thrust axes opposite: no unique shortest tilt; take the whole rotation as tilt.
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = aw * bx - ax * bw - ay * bz + az * by
        ey = aw * by + ax * bz - ay * bw - az * bx
        s = 1.0 if ew >= 0.0 else -1.0
        return s * ex, s * ey, 1.0, 0.0
    # Shortest rotation z_a → z_b in NED: (1 + z_a·z_b, z_a × z_b), normalised.
    rw = 1.0 + dot
    rx = zay * zbz - zaz * zby
    ry = zaz * zbx - zax * zbz
    rz = zax * zby - zay * zbx
    n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    rw, rx, ry, rz = rw / n, rx / n, ry / n, rz / n
    # The same rotation in a's body frame: conj(a) ⊗ r ⊗ a; its w is rw.
    tw = aw * rw + ax * rx + ay * ry + az * rz
    tx = aw * rx - ax * rw - ay * rz + az * ry
    ty = aw * ry + ax * rz - ay * rw - az * rx
    tz = aw * rz - ax * ry + ay * rx - az * rw
    vx = tw * ax + tx * aw + ty * az - tz * ay
    vy = tw * ay - tx * az + ty * aw + tz * ax
    # The reduced target c = r ⊗ a; the yaw is conj(c) ⊗ b.
    cw = rw * aw - rx * ax - ry * ay - rz * az
    cx = rw * ax + rx * aw + ry * az - rz * ay
    cy = rw * ay - rx * az + ry * aw + rz * ax
    cz = rw * az + rx * ay - ry * ax + rz * aw
    yw = cw * bw + cx * bx + cy * by + cz * bz
    yz = cw * bz - cx * by + cy * bx - cz * bw
    return vx, vy, yw, yz


class AttitudeP:
    """Desired body rates from the attitude error, for a body-rate controller.

    The error is split into a tilt (the shortest rotation of the thrust axis onto the
    target's) and a yaw about the thrust axis, each commanded with its own gain, as PX4's
    ``AttitudeControl`` prioritises roll and pitch over yaw. A single quaternion error
    q⁻¹ ⊗ q_d with a yaw gain below the tilt gains moves the thrust axis off the great
    circle while the heading turns: a 20° tilt flown with a 180° heading change reached
    45°. 2·sign(w)·vec(q) ≈ the rotation vector, the sign picking the short way round.
    For a pure tilt or a pure yaw error this is the plain quaternion law. Yaw-rate
    feed-forward is added about body z (exact for level flight, the usual PX4
    approximation).
    """

    def __init__(self, gains: AttitudePGains | None = None, tilt_priority: bool = True) -> None:
        self.set_gains(AttitudePGains() if gains is None else gains)
        # False: the single quaternion error, for a position loop that tilts about the
        # measured yaw (paper 001's eq. 32 as its simulation ran it): there the target's
        # thrust axis is not the one the loop meant while a heading error lasts, and moving
        # straight to it lost the papers' P→IVA-PI with one motor at 70 %.
        self.tilt_priority = tilt_priority

    def set_gains(self, gains: AttitudePGains) -> None:
        self.gains = gains

    def reset(self) -> None:
        """Stateless; kept for the controller protocol."""

    def update(
        self,
        q_wxyz: Floats,
        q_target_wxyz: Floats,
        yaw_rate_ff_rad_s: float = 0.0,
    ) -> Vec3f:
        """Desired body rates (p, q, r) FRD in rad/s."""
        aw, ax, ay, az = q_wxyz.tolist() if isinstance(q_wxyz, np.ndarray) else q_wxyz
        bw, bx, by, bz = (
            q_target_wxyz.tolist() if isinstance(q_target_wxyz, np.ndarray) else q_target_wxyz
        )
        k, lim = self.gains.k_1_s, self.gains.rate_max_rad_s
        if not self.tilt_priority:
            # conj(a) ⊗ b
            ew = aw * bw + ax * bx + ay * by + az * bz
            ex = aw * bx - ax * bw - ay * bz + az * by
            ey = aw * by + ax * bz - ay * bw - az * bx
            ez = aw * bz - ax * by + ay * bx - az * bw
            s = 2.0 if ew >= 0.0 else -2.0
            return (
                _sat(k[0] * s * ex, lim[0]),
                _sat(k[1] * s * ey, lim[1]),
                _sat(k[2] * s * ez + yaw_rate_ff_rad_s, lim[2]),
            )
        tx, ty, yw, yz = reduced_attitude_split(aw, ax, ay, az, bw, bx, by, bz)
        s = 2.0 if yw >= 0.0 else -2.0
        return (
            _sat(k[0] * 2.0 * tx, lim[0]),
            _sat(k[1] * 2.0 * ty, lim[1]),
            _sat(k[2] * s * yz + yaw_rate_ff_rad_s, lim[2]),
        )
