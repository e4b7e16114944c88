"""The default flight stack as compiled scalar kernels over packed per-vehicle arrays.

Position (paper 001 eq. 28-32, ``controllers.position``) → attitude-P
(``controllers.attitude.AttitudeP``) → IVA-PI rate loop (paper 000,
``controllers.rate.IvaRateController``): the stack ``controllers.stack.FlightStack``
flies with its default ``StackConfig`` on a ``TrajectorySetpoint``. Every expression is
the one of the Python controllers, in the same order, so a vehicle of the batch and a
single ``FlightStack`` compute the same numbers (IEEE double, no fastmath).

Gains are read from a built ``FlightStack`` (its design is the airframe's own) into one
float row per vehicle (``pack_stack``); the controllers' memory (integrators, filter
states, the held heading) is another row (``CTRL_STATE_SIZE``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from controllers.attitude import reduced_attitude_split
from controllers.mixer import decoupling_matrices
from controllers.position import observer_step
from controllers.stack import AttitudeLaw, FlightStack, RateLaw
from sitl.plant import NO_REFCOUNT

# --- packed gains (one row per vehicle) -------------------------------------------
# Rate PID of axis a: 10 values at _C_PID + 10·a.
_C_PID = 0
_PID_KP = 0
_PID_B = 1
_PID_KI_HALF_TS = 2
_PID_A_D = 3
_PID_C_D = 4
_PID_HI = 5
_PID_LO = 6
_PID_E_MAX = 7
_PID_DMEAS = 8
_PID_AW = 9
_C_G = 30  # 12 values: L_I's G, row-major (motor, axis)
_C_H = 42  # 4 values: L_I's H
_C_F_MAX_MOTOR = 46
_C_F_MAX_TOTAL = 47
_C_THETA_C = 48
_C_U_MAX = 49
_C_THETA_A = 50
_C_V_NOM = 51
_C_V_EXP = 52
_C_VOLT_COMP = 53
_C_ATT_K = 54  # 3 values
_C_RATE_MAX = 57  # 3 values
_C_ALT_KP = 60
_C_ALT_KI = 61
_C_ALT_KD = 62
_C_ALT_T_MIN = 63
_C_ALT_T_MAX = 64
_C_ALT_E_MAX = 65
_C_ALT_I_MAX = 66
_C_ALT_TILT_COMP = 67
_C_ALT_MIN_COS = 68
_C_ALT_MASS = 69
_C_ALT_G = 70
_C_HOR_KP = 71
_C_HOR_KI = 72
_C_HOR_KD = 73
_C_HOR_E_MAX = 74
_C_HOR_I_MAX = 75
_C_HOR_TILT_MAX = 76
_C_HOR_SAT_AW = 77
_C_HOR_TOTAL_TILT = 78
_C_HOR_G = 79
_C_POS_G = 80
_C_TS = 81
# The outer loops' disturbance observer (controllers.position.observer_step).
_C_OBS_BW_H = 82
_C_OBS_BW_V = 83
_C_OBS_MAX_H = 84
_C_OBS_MAX_V = 85
_C_MOTOR_TAU = 86
_C_DRAG_LIN = 87  # 3: north, east, down
_C_DRAG_QUAD = 90  # 3
_C_WEIGHT = 93
CTRL_PARAMS_SIZE = 94

# --- controller memory (one row per vehicle) ---------------------------------------
_S_I = 0  # 3: rate PID integrators
_S_D = 3  # 3: rate PID derivative filter states
_S_G_PREV = 6  # 3: last integrator inputs
_S_X_PREV = 9  # 3: last derivative inputs
_S_HAS_X_PREV = 12  # 3: 1 once the derivative has a history
_S_ALT_I = 15
_S_HOR_I = 16  # 2: north, east
_S_YAW_SP = 18
_S_HAS_YAW_SP = 19
_S_OBS_VH = 20  # 3: velocity estimate
_S_OBS_D = 23  # 3: disturbance estimate
_S_OBS_T_APPLIED = 26
_S_OBS_T_CMD = 27
_S_OBS_INIT = 28  # 1 once the observer has started
CTRL_STATE_SIZE = 29


class BatchStackError(ValueError):
    """A flight stack the batch engine does not compile."""


def pack_stack(stack: FlightStack) -> np.ndarray:
    """The gains of ``stack`` as one row; refuses a configuration it cannot fly."""
    cfg = stack.config
    if cfg.rate_law is not RateLaw.IVA_PI or cfg.attitude_law is not AttitudeLaw.P_RATE:
        raise BatchStackError(
            f"the batch engine flies the default stack (p-rate/iva-pi), not {cfg.name}"
        )
    if cfg.exact_tilt:
        raise BatchStackError("the batch engine flies the small-angle position law only")
    if not stack.position.tilt_about_yaw_setpoint or not stack.attitude_p.tilt_priority:
        raise BatchStackError("the batch engine tilts about the yaw setpoint only")
    af = stack.airframe
    c = np.zeros(CTRL_PARAMS_SIZE)
    for a, g in enumerate(stack.iva_rate.gains.axis_gains):
        base = _C_PID + 10 * a
        c[base + _PID_KP] = g.kp
        c[base + _PID_B] = g.setpoint_weight
        # The same expressions as controllers.pid.Pid._load.
        c[base + _PID_KI_HALF_TS] = 0.5 * g.ki * g.ts_s
        if g.kd > 0.0:
            den = 2.0 * g.d_filter_tau_s + g.ts_s
            c[base + _PID_A_D] = (2.0 * g.d_filter_tau_s - g.ts_s) / den
            c[base + _PID_C_D] = 2.0 * g.kd / den
        c[base + _PID_HI] = g.u_max
        c[base + _PID_LO] = g.lower_limit
        c[base + _PID_E_MAX] = g.e_max
        c[base + _PID_DMEAS] = 1.0 if g.derivative_on_measurement else 0.0
        c[base + _PID_AW] = 1.0 if g.anti_windup else 0.0
    g_mat, h_mat = decoupling_matrices(af)
    c[_C_G : _C_G + 12] = g_mat.reshape(-1)
    c[_C_H : _C_H + 4] = h_mat[:, 0]
    c[_C_F_MAX_MOTOR] = af.max_thrust_n() / 4.0
    c[_C_F_MAX_TOTAL] = af.max_thrust_n()
    c[_C_THETA_C] = af.theta_c_unit
    c[_C_U_MAX] = af.u_max_unit
    c[_C_THETA_A] = af.theta_a_n_per_unit2
    c[_C_V_NOM] = af.nominal_voltage_v
    c[_C_V_EXP] = af.voltage_exponent
    c[_C_VOLT_COMP] = 1.0 if cfg.voltage_compensation else 0.0
    ag = stack.attitude_p.gains
    c[_C_ATT_K : _C_ATT_K + 3] = ag.k_1_s
    c[_C_RATE_MAX : _C_RATE_MAX + 3] = ag.rate_max_rad_s
    alt = stack.position.altitude
    ga = alt.gains
    c[_C_ALT_KP] = ga.kp_1_s2
    c[_C_ALT_KI] = ga.ki_1_s3
    c[_C_ALT_KD] = ga.kd_1_s
    c[_C_ALT_T_MIN] = ga.thrust_min_n
    c[_C_ALT_T_MAX] = ga.thrust_max_n
    c[_C_ALT_E_MAX] = ga.err_max_m
    c[_C_ALT_I_MAX] = ga.integral_max_m_s
    c[_C_ALT_TILT_COMP] = 1.0 if ga.tilt_compensation else 0.0
    c[_C_ALT_MIN_COS] = ga.min_cos_tilt
    c[_C_ALT_MASS] = alt.mass_kg
    c[_C_ALT_G] = alt.gravity_m_s2
    hor = stack.position.horizontal
    gh = hor.gains
    c[_C_HOR_KP] = gh.kp_1_s2
    c[_C_HOR_KI] = gh.ki_1_s3
    c[_C_HOR_KD] = gh.kd_1_s
    c[_C_HOR_E_MAX] = gh.err_max_m
    c[_C_HOR_I_MAX] = gh.integral_max_m_s
    c[_C_HOR_TILT_MAX] = gh.tilt_max_rad
    c[_C_HOR_SAT_AW] = 1.0 if gh.saturation_anti_windup else 0.0
    c[_C_HOR_TOTAL_TILT] = 1.0 if hor.limit_total_tilt else 0.0
    c[_C_HOR_G] = hor.gravity_m_s2
    c[_C_POS_G] = af.gravity_m_s2
    c[_C_TS] = cfg.ts_s
    pc = stack.position
    c[_C_OBS_BW_H] = gh.observer_bandwidth_rad_s
    c[_C_OBS_BW_V] = ga.observer_bandwidth_rad_s
    c[_C_OBS_MAX_H] = gh.observer_max_m_s2
    c[_C_OBS_MAX_V] = ga.observer_max_m_s2
    c[_C_MOTOR_TAU] = af.motor_tau_s
    c[_C_DRAG_LIN : _C_DRAG_LIN + 3] = pc.observer_drag_lin_1_s
    c[_C_DRAG_QUAD : _C_DRAG_QUAD + 3] = pc.observer_drag_quad_1_m
    c[_C_WEIGHT] = af.weight_n
    return c


def initial_ctrl_state() -> np.ndarray:
    """Controller memory of a freshly reset stack."""
    return np.zeros(CTRL_STATE_SIZE)


@numba.njit(cache=True, **NO_REFCOUNT, inline="always")
def _sat(x, lim):  # pragma: no cover - jitted
    return lim if x > lim else (-lim if x < -lim else x)


# The outer loops' observer and the attitude-P's tilt/yaw split are compiled from the
# controllers' own source, so the batch and the single vehicle cannot drift apart.
_observer_step = numba.njit(cache=True, **NO_REFCOUNT, inline="always")(observer_step)
_reduced_attitude_split = numba.njit(cache=True, **NO_REFCOUNT, inline="always")(
    reduced_attitude_split
)


@numba.njit(cache=True, **NO_REFCOUNT, inline="always")
def _pid_update(c, s, axis, ref, meas):  # pragma: no cover - jitted
    """``controllers.pid.Pid.update`` on packed gains ``c`` and memory ``s``."""
    base = _C_PID + 10 * axis
    e = ref - meas
    em = c[base + _PID_E_MAX]
    if e > em:
        e = em
    elif e < -em:
        e = -em
    b = c[base + _PID_B]
    kp = c[base + _PID_KP]
    p = kp * (b * ref - meas) if b != 1.0 else kp * e
    d = 0.0
    c_d = c[base + _PID_C_D]
    if c_d != 0.0:
        x = -meas if c[base + _PID_DMEAS] > 0.5 else e
        xp = s[_S_X_PREV + axis] if s[_S_HAS_X_PREV + axis] > 0.5 else x
        d = c[base + _PID_A_D] * s[_S_D + axis] + c_d * (x - xp)
        s[_S_X_PREV + axis] = x
        s[_S_HAS_X_PREV + axis] = 1.0
        s[_S_D + axis] = d
    i_old = s[_S_I + axis]
    i_new = i_old + c[base + _PID_KI_HALF_TS] * (e + s[_S_G_PREV + axis])
    u = p + i_new + d
    hi = c[base + _PID_HI]
    lo = c[base + _PID_LO]
    use_aw = c[base + _PID_AW] > 0.5
    if use_aw and u >= hi and e > 0.0:
        i_lim = hi - p - d
        if i_lim > i_old:
            s[_S_I + axis] = i_lim
        u = p + s[_S_I + axis] + d
        s[_S_G_PREV + axis] = 0.0
    elif use_aw and u <= lo and e < 0.0:
        i_lim = lo - p - d
        if i_lim < i_old:
            s[_S_I + axis] = i_lim
        u = p + s[_S_I + axis] + d
        s[_S_G_PREV + axis] = 0.0
    else:
        s[_S_I + axis] = i_new
        s[_S_G_PREV + axis] = e
    if u > hi:
        return hi
    if u < lo:
        return lo
    return u


@numba.njit(cache=True, **NO_REFCOUNT)
def stack_update(c, s, pos, vel, q, rate, battery_v, sp, out):  # pragma: no cover - jitted
    """One control tick of the default stack: PPM commands of four motors into ``out``.

    ``pos``, ``vel``, ``q`` (wxyz), ``rate`` are the estimate; ``sp`` is the setpoint row
    (north, east, down in m, yaw in rad; NaN position components are not controlled,
    a NaN yaw holds the heading).
    """
    dt = c[_C_TS]
    qw = q[0]
    qx = q[1]
    qy = q[2]
    qz = q[3]
    # controllers.frames.quat_to_euler
    roll_m = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    sn = max(-1.0, min(1.0, 2 * (qw * qy - qz * qx)))
    pitch_m = math.asin(sn)
    yaw_m = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    # --- disturbance observer (PositionController._observe) -------------------------
    if s[_S_OBS_INIT] < 0.5:
        s[_S_OBS_VH] = vel[0]
        s[_S_OBS_VH + 1] = vel[1]
        s[_S_OBS_VH + 2] = vel[2]
        s[_S_OBS_T_APPLIED] = c[_C_WEIGHT]
        s[_S_OBS_T_CMD] = c[_C_WEIGHT]
        s[_S_OBS_INIT] = 1.0
    observe_h = c[_C_OBS_BW_H] > 0.0
    if observe_h or c[_C_OBS_BW_V] > 0.0:
        o = _observer_step(
            s[_S_OBS_VH], s[_S_OBS_VH + 1], s[_S_OBS_VH + 2],
            s[_S_OBS_D], s[_S_OBS_D + 1], s[_S_OBS_D + 2],
            s[_S_OBS_T_APPLIED], s[_S_OBS_T_CMD], vel[0], vel[1], vel[2], qw, qx, qy, qz, dt,
            c[_C_OBS_BW_H], c[_C_OBS_BW_V], c[_C_OBS_MAX_H], c[_C_OBS_MAX_V],
            c[_C_ALT_MASS], c[_C_POS_G], c[_C_MOTOR_TAU],
            c[_C_DRAG_LIN], c[_C_DRAG_LIN + 1], c[_C_DRAG_LIN + 2],
            c[_C_DRAG_QUAD], c[_C_DRAG_QUAD + 1], c[_C_DRAG_QUAD + 2],
        )  # fmt: skip
        s[_S_OBS_VH] = o[0]
        s[_S_OBS_VH + 1] = o[1]
        s[_S_OBS_VH + 2] = o[2]
        s[_S_OBS_D] = o[3]
        s[_S_OBS_D + 1] = o[4]
        s[_S_OBS_D + 2] = o[5]
        s[_S_OBS_T_APPLIED] = o[6]
        ff0 = 0.0 - o[3]
        ff1 = 0.0 - o[4]
        ff2 = 0.0 - o[5]
    else:
        ff0 = 0.0
        ff1 = 0.0
        ff2 = 0.0
    yaw_rate_ff = 0.0
    yaw_sp = sp[3]
    if math.isnan(yaw_sp):
        last = s[_S_YAW_SP] if s[_S_HAS_YAW_SP] > 0.5 else yaw_m
        yaw_sp = (last + yaw_rate_ff * dt + math.pi) % (2.0 * math.pi) - math.pi
    s[_S_YAW_SP] = yaw_sp
    s[_S_HAS_YAW_SP] = 1.0

    # --- horizontal (HorizontalPositionController.update, no feed-forward) ---------
    kp = c[_C_HOR_KP]
    ki = c[_C_HOR_KI]
    kd = c[_C_HOR_KD]
    emax = c[_C_HOR_E_MAX]
    imax = c[_C_HOR_I_MAX]
    lim = c[_C_HOR_TILT_MAX]
    g_h = c[_C_HOR_G]
    total_tilt = c[_C_HOR_TOTAL_TILT] > 0.5
    acc0 = 0.0
    acc1 = 0.0
    if c[_C_HOR_SAT_AW] > 0.5:
        ref0 = sp[0]
        raw0 = 0.0 if math.isnan(ref0) else ref0 - pos[0]
        err0 = _sat(raw0, emax)
        clip0 = abs(raw0) > emax
        acc0 = ff0 + (kp * err0 + ki * s[_S_HOR_I] + kd * (0.0 - vel[0]))
        ref1 = sp[1]
        raw1 = 0.0 if math.isnan(ref1) else ref1 - pos[1]
        err1 = _sat(raw1, emax)
        clip1 = abs(raw1) > emax
        acc1 = ff1 + (kp * err1 + ki * s[_S_HOR_I + 1] + kd * (0.0 - vel[1]))
    else:
        ref0 = sp[0]
        err0 = 0.0 if math.isnan(ref0) else _sat(ref0 - pos[0], emax)
        acc0 = ff0 + (kp * err0 + ki * s[_S_HOR_I] + kd * (0.0 - vel[0]))
        s[_S_HOR_I] = _sat(s[_S_HOR_I] + err0 * dt, imax)
        ref1 = sp[1]
        err1 = 0.0 if math.isnan(ref1) else _sat(ref1 - pos[1], emax)
        acc1 = ff1 + (kp * err1 + ki * s[_S_HOR_I + 1] + kd * (0.0 - vel[1]))
        s[_S_HOR_I + 1] = _sat(s[_S_HOR_I + 1] + err1 * dt, imax)
        clip0 = False
        clip1 = False
    # tilt_from_accel (eq. 32), about the yaw setpoint as the default stack's
    # quaternion attitude law wants (StackConfig.tilt_about_yaw_setpoint)
    cy = math.cos(yaw_sp)
    sy = math.sin(yaw_sp)
    a_fwd = cy * acc0 + sy * acc1
    a_right = -sy * acc0 + cy * acc1
    if observe_h and c[_C_HOR_SAT_AW] > 0.5:
        # tilt_from_accel_with_lift: the observer's vertical load in the thrust's lift
        lift = max(0.5 * c[_C_POS_G], c[_C_POS_G] + s[_S_OBS_D + 2])
        roll_sp = math.atan2(a_right, lift)
        pitch_sp = -math.atan2(a_fwd, lift)
    else:
        roll_sp = a_right / g_h
        pitch_sp = -a_fwd / g_h
    if c[_C_HOR_SAT_AW] > 0.5:
        if total_tilt:
            saturated = math.hypot(roll_sp, pitch_sp) > lim
        else:
            saturated = abs(roll_sp) > lim or abs(pitch_sp) > lim
        if not (clip0 or (saturated and err0 * acc0 > 0.0)):
            s[_S_HOR_I] = _sat(s[_S_HOR_I] + err0 * dt, imax)
        if not (clip1 or (saturated and err1 * acc1 > 0.0)):
            s[_S_HOR_I + 1] = _sat(s[_S_HOR_I + 1] + err1 * dt, imax)
    if total_tilt:
        norm = math.hypot(roll_sp, pitch_sp)
        if norm > lim:
            k = lim / norm
            roll_sp = roll_sp * k
            pitch_sp = pitch_sp * k
    else:
        roll_sp = _sat(roll_sp, lim)
        pitch_sp = _sat(pitch_sp, lim)

    # --- altitude (AltitudeController.update) -------------------------------------
    cos_tilt = math.cos(roll_m) * math.cos(pitch_m)
    ref_d = sp[2]
    e = 0.0 if math.isnan(ref_d) else _sat(ref_d - pos[2], c[_C_ALT_E_MAX])
    a_down = ff2 + (c[_C_ALT_KP] * e + c[_C_ALT_KI] * s[_S_ALT_I] + c[_C_ALT_KD] * (0.0 - vel[2]))
    thrust_n = c[_C_ALT_MASS] * (c[_C_ALT_G] - a_down)
    if c[_C_ALT_TILT_COMP] > 0.5:
        thrust_n /= max(cos_tilt, c[_C_ALT_MIN_COS])
    if thrust_n > c[_C_ALT_T_MAX]:
        thrust_n = c[_C_ALT_T_MAX]
        if e < 0.0:
            e = 0.0
    elif thrust_n < c[_C_ALT_T_MIN]:
        thrust_n = c[_C_ALT_T_MIN]
        if e > 0.0:
            e = 0.0
    s[_S_ALT_I] = _sat(s[_S_ALT_I] + e * dt, c[_C_ALT_I_MAX])
    s[_S_OBS_T_CMD] = thrust_n

    # --- attitude-P (FlightStack._attitude, AttitudeP.update) ---------------------
    thrust_01 = thrust_n / c[_C_F_MAX_TOTAL]
    cr = math.cos(roll_sp / 2)
    sr = math.sin(roll_sp / 2)
    cp = math.cos(pitch_sp / 2)
    spp = math.sin(pitch_sp / 2)
    cyy = math.cos(yaw_sp / 2)
    syy = math.sin(yaw_sp / 2)
    bw = cr * cp * cyy + sr * spp * syy
    bx = sr * cp * cyy - cr * spp * syy
    by = cr * spp * cyy + sr * cp * syy
    bz = cr * cp * syy - sr * spp * cyy
    tx, ty, yw, yz = _reduced_attitude_split(qw, qx, qy, qz, bw, bx, by, bz)
    sgn = 2.0 if yw >= 0.0 else -2.0
    k0 = c[_C_ATT_K]
    k1 = c[_C_ATT_K + 1]
    k2 = c[_C_ATT_K + 2]
    r0 = _sat(k0 * 2.0 * tx, c[_C_RATE_MAX])
    r1 = _sat(k1 * 2.0 * ty, c[_C_RATE_MAX + 1])
    r2 = _sat(k2 * sgn * yz + yaw_rate_ff, c[_C_RATE_MAX + 2])

    # --- IVA-PI rate loop (IvaRateController.update) ------------------------------
    t01 = 0.0 if thrust_01 < 0.0 else (1.0 if thrust_01 > 1.0 else thrust_01)
    u_r0 = t01 * c[_C_F_MAX_MOTOR]
    u_r1 = _pid_update(c, s, 0, r0, rate[0])
    u_r2 = _pid_update(c, s, 1, r1, rate[1])
    u_r3 = _pid_update(c, s, 2, r2, rate[2])
    if c[_C_VOLT_COMP] > 0.5:
        theta = c[_C_THETA_A] * (battery_v / c[_C_V_NOM]) ** c[_C_V_EXP]
    else:
        theta = c[_C_THETA_A]
    inv_theta = 1.0 / theta
    tc = c[_C_THETA_C]
    hi = c[_C_U_MAX]
    for i in range(4):
        f = (
            c[_C_G + 3 * i] * u_r1
            + c[_C_G + 3 * i + 1] * u_r2
            + c[_C_G + 3 * i + 2] * u_r3
            + c[_C_H + i] * u_r0
        )
        out[i] = tc
        if f > 0.0:
            u = math.sqrt(f * inv_theta) + tc
            out[i] = u if u < hi else hi
