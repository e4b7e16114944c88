"""Attitude MPC (paper 001 eq. 37-46): matrices built independently, closed loop on
the linear model, constraints, and the clip-versus-QP question."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.airframe import Airframe
from controllers.mpc import (
    AttitudeMPC,
    MPCConfig,
    MPCConfigError,
    MPCSolver,
    attitude_model,
    default_mpc_config,
)

AF = Airframe()
TS = 0.004
TMAX = default_mpc_config(AF).torque_max_nm
assert TMAX is not None
# Tight enough that a large step's first move hits it.
TMAX_SMALL = (0.05, 0.05, 0.02)


def _augmented_rollout(
    a_m: np.ndarray,
    b_m: np.ndarray,
    c_m: np.ndarray,
    x_bar: np.ndarray,
    du_seq: list[np.ndarray],
    np_h: int,
) -> np.ndarray:
    """Y of eq. 42 by stepping the plant itself in increments (no H, Θ used)."""
    n = a_m.shape[0]
    dx, y = x_bar[:n].copy(), x_bar[n:].copy()
    out = []
    for k in range(np_h):
        du = du_seq[k] if k < len(du_seq) else np.zeros(b_m.shape[1])
        dx_next = a_m @ dx + b_m @ du  # δx(k+1) = A_m δx(k) + B_m δu(k)
        y = y + c_m @ dx_next  # y(k+1) = y(k) + C_m δx(k+1)
        dx = dx_next
        out.append(y.copy())
    return np.concatenate(out)


@pytest.mark.parametrize("lag", [True, False])
def test_prediction_matrices_match_rollout(lag: bool) -> None:
    cfg = MPCConfig(np_horizon=10, nc_horizon=2, include_motor_lag=lag, solver="unconstrained")
    mpc = AttitudeMPC(AF, cfg)
    a_m, b_m, c_m = attitude_model(AF.inertia_kg_m2, AF.motor_tau_s, TS, lag)
    rng = np.random.default_rng(7)
    n = a_m.shape[0]
    for _ in range(5):
        x_bar = rng.normal(size=n + 3)
        du = [rng.normal(size=3), rng.normal(size=3)]
        y_roll = _augmented_rollout(a_m, b_m, c_m, x_bar, du, 10)
        y_mat = mpc.h @ x_bar + mpc.theta @ np.concatenate(du)
        np.testing.assert_allclose(y_mat, y_roll, rtol=1e-10, atol=1e-12)


def test_unconstrained_move_equals_eq45_built_independently() -> None:
    lam = 1e-4
    cfg = MPCConfig(input_weight=(lam, lam, lam), solver="unconstrained")
    mpc = AttitudeMPC(AF, cfg)
    a_m, b_m, c_m = attitude_model(AF.inertia_kg_m2, AF.motor_tau_s, TS, True)
    n, np_h, nc = 9, 10, 2
    # Columns of H and Θ from rollouts of unit states / unit increments.
    h = np.column_stack([_augmented_rollout(a_m, b_m, c_m, e, [], np_h) for e in np.eye(n + 3)])
    theta = np.column_stack(
        [
            _augmented_rollout(
                a_m, b_m, c_m, np.zeros(n + 3), [e[:3], e[3:]] if nc == 2 else [e], np_h
            )
            for e in np.eye(3 * nc)
        ]
    )
    r_bar = np.tile(np.eye(3), (np_h, 1))
    angles, rates, ref = (
        np.array([0.05, -0.1, 0.3]),
        np.array([0.2, 0.1, -0.4]),
        np.array([0.2, 0.1, -0.2]),
    )
    # First call: δx_m = 0, u(k−1) = 0, y = angles.
    x_bar = np.concatenate([np.zeros(n), angles])
    d_u = np.linalg.solve(
        theta.T @ theta + lam * np.eye(3 * nc), theta.T @ r_bar @ ref - theta.T @ h @ x_bar
    )
    u = mpc.update_euler(angles, rates, ref)
    np.testing.assert_allclose(u, d_u[:3], rtol=1e-8)
    # Second call with a state change: δx_m = x_m(k) − x_m(k−1), torque state from the lag.
    lag_a = math.exp(-TS / AF.motor_tau_s)
    tau_est = (1 - lag_a) * np.asarray(u)
    angles2, rates2 = angles + 0.01, rates - 0.05
    dx = np.concatenate([angles2 - angles, rates2 - rates, tau_est])
    x_bar2 = np.concatenate([dx, angles2])
    d_u2 = np.linalg.solve(
        theta.T @ theta + lam * np.eye(3 * nc), theta.T @ r_bar @ ref - theta.T @ h @ x_bar2
    )
    u2 = mpc.update_euler(angles2, rates2, ref)
    np.testing.assert_allclose(np.asarray(u2) - np.asarray(u), d_u2[:3], rtol=1e-8, atol=1e-12)


def _closed_loop(
    mpc: AttitudeMPC,
    ref: np.ndarray,
    t_end_s: float,
    dist_nm: np.ndarray | None = None,
    tau_m_s: float = AF.motor_tau_s,
    j_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH plant (possibly mismatched) driven by the MPC, with an input disturbance."""
    a_p, b_p, _ = attitude_model(tuple(j * j_scale for j in AF.inertia_kg_m2), tau_m_s, TS, True)
    x = np.zeros(9)
    ys, us = [], []
    d = np.zeros(3) if dist_nm is None else dist_nm
    for _ in range(int(t_end_s / TS)):
        u = np.asarray(mpc.update_euler(x[:3], x[3:6], ref))
        x = a_p @ x + b_p @ (u + d)
        ys.append(x[:3].copy())
        us.append(u)
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("paper", [True, False])
def test_closed_loop_step_has_zero_steady_state_error(paper: bool) -> None:
    # paper: eq. 45 verbatim, N_p = 10, N_c = 2, λ = 1e-4; else the tuned OSQP default.
    cfg = (
        MPCConfig(input_weight=(1e-4, 1e-4, 1e-4), solver="unconstrained")
        if paper
        else default_mpc_config(AF)
    )
    mpc = AttitudeMPC(AF, cfg)
    ref = np.radians([10.0, -10.0, 30.0])
    # A constant torque disturbance the model does not know: the incremental form
    # must still remove the offset.
    ys, _ = _closed_loop(mpc, ref, 3.0, dist_nm=np.array([0.02, -0.02, 0.01]))
    np.testing.assert_allclose(ys[-1], ref, atol=1e-4)
    assert np.all(ys.max(axis=0) * np.sign(ref) <= 1.3 * np.abs(ref))


def test_default_mpc_is_fast_well_damped_and_robust() -> None:
    ref = np.radians([10.0, 10.0, 10.0])
    for tau_m, j_scale in ((AF.motor_tau_s, 1.0), (0.07, 1.3), (0.035, 0.8)):
        mpc = AttitudeMPC(AF, default_mpc_config(AF))
        ys, _ = _closed_loop(mpc, ref, 2.0, tau_m_s=tau_m, j_scale=j_scale)
        assert np.all(ys.max(axis=0) <= 1.05 * ref)
        outside = np.nonzero(np.any(np.abs(ys - ref) > 0.02 * ref, axis=1))[0]
        assert (outside[-1] + 1) * TS < 0.6


def test_osqp_respects_input_and_rate_bounds_under_large_step() -> None:
    cfg = default_mpc_config(AF)
    mpc = AttitudeMPC(AF, cfg)
    assert cfg.torque_max_nm is not None and cfg.torque_rate_max_nm_s is not None
    ys, us = _closed_loop(mpc, np.radians([60.0, -60.0, 170.0]), 3.0)
    tol = 1e-5
    assert np.all(np.abs(us) <= np.array(cfg.torque_max_nm) + tol)
    du = np.diff(np.vstack([np.zeros(3), us]), axis=0)
    assert np.all(np.abs(du) <= np.array(cfg.torque_rate_max_nm_s) * TS + tol)
    assert np.any(np.abs(du) >= np.array(cfg.torque_rate_max_nm_s) * TS - 1e-6)  # bound bites
    assert mpc.qp_failures == 0
    np.testing.assert_allclose(ys[-1], np.radians([60.0, -60.0, 170.0]), atol=1e-3)


def test_paper_horizon_with_torque_bounds_is_not_stable() -> None:
    """Documented finding: N_p = 10 (40 ms) with the airframe torque bound diverges."""
    cfg = MPCConfig(torque_max_nm=TMAX, input_weight=(1e-4, 1e-4, 1e-4), solver="osqp")
    ys, _ = _closed_loop(AttitudeMPC(AF, cfg), np.radians([10.0, 10.0, 10.0]), 2.0)
    assert np.abs(ys).max() > 1.0


def _one_move(
    solver: MPCSolver, nc: int, angles: np.ndarray, rates: np.ndarray, ref: np.ndarray
) -> np.ndarray:
    cfg = MPCConfig(
        np_horizon=100,
        nc_horizon=nc,
        input_weight=(1e-3, 1e-3, 1e-3),
        torque_max_nm=TMAX_SMALL,
        solver=solver,
    )  # type: ignore[arg-type]
    mpc = AttitudeMPC(AF, cfg)
    return np.asarray(mpc.update_euler(angles, rates, ref))


def test_clip_equals_qp_when_nothing_binds_and_for_nc_1() -> None:
    small = (np.zeros(3), np.zeros(3), np.radians([0.05, -0.05, 0.05]))
    np.testing.assert_allclose(
        _one_move("clip", 2, *small), _one_move("osqp", 2, *small), atol=1e-6
    )
    # N_c = 1 and decoupled axes: each axis is a 1-D convex quadratic, whose box-
    # constrained minimum is the clipped unconstrained minimum.
    big = (np.zeros(3), np.zeros(3), np.radians([40.0, -40.0, 90.0]))
    u_clip, u_qp = _one_move("clip", 1, *big), _one_move("osqp", 1, *big)
    assert np.any(np.isclose(np.abs(u_qp), TMAX_SMALL, rtol=1e-4))
    np.testing.assert_allclose(u_clip, u_qp, atol=1e-5)


def test_clip_differs_from_qp_for_nc_2_with_input_bounds() -> None:
    # Both are always feasible, but the QP re-plans the first move knowing the
    # second is bounded too; clipping the unconstrained first move cannot see that.
    # Search seeded random flight states until a difference shows (bounded loop).
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(60):
        state = (rng.normal(0, 0.3, 3), rng.normal(0, 2.0, 3), rng.normal(0, 0.3, 3))
        u_clip, u_qp = _one_move("clip", 2, *state), _one_move("osqp", 2, *state)
        assert np.all(np.abs(u_qp) <= np.array(TMAX_SMALL) + 1e-6)
        assert np.all(np.abs(u_clip) <= np.array(TMAX_SMALL) + 1e-12)
        worst = max(worst, float(np.abs(u_clip - u_qp).max()))
        if worst > 1e-3:
            break
    assert worst > 1e-3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"np_horizon": 0}, "np_horizon"),
        ({"np_horizon": 5, "nc_horizon": 6}, "nc_horizon"),
        ({"nc_horizon": 0}, "nc_horizon"),
        ({"input_weight": (0.0, 1.0, 1.0)}, "input_weight"),
        ({"input_weight": (math.nan, 1.0, 1.0)}, "input_weight"),
        ({"output_weight": (-1.0, 1.0, 1.0)}, "output_weight"),
        ({"torque_max_nm": (1.0, 1.0)}, "torque_max_nm"),
        ({"ts_s": 0.0}, "ts_s"),
        ({"solver": "cvx"}, "solver"),
    ],
)
def test_bad_config_rejected(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(MPCConfigError, match=match):
        MPCConfig(**kwargs)  # type: ignore[arg-type]
    assert issubclass(MPCConfigError, ValueError)


@pytest.mark.parametrize("solver", ["unconstrained", "osqp"])
def test_reference_preview_removes_the_lag_on_a_yaw_ramp(solver: str) -> None:
    # A heading turning at 0.5 rad/s: with eq. 44's constant reference the MPC trails it
    # by a steady lag; with the rate as preview it tracks it.
    yaw_rate = 0.5
    lags = {}
    for preview in (False, True):
        base = default_mpc_config(AF, solver=solver)  # type: ignore[arg-type]
        cfg = MPCConfig(**{**base.__dict__, "reference_preview": preview})
        mpc = AttitudeMPC(AF, cfg)
        x = np.zeros(9)
        a_p, b_p, _ = attitude_model(AF.inertia_kg_m2, AF.motor_tau_s, TS, True)
        errs = []
        for k in range(int(3.0 / TS)):
            ref_yaw = yaw_rate * k * TS
            u = np.asarray(
                mpc.update_euler(x[:3], x[3:6], (0.0, 0.0, ref_yaw), (0.0, 0.0, yaw_rate))
            )
            x = a_p @ x + b_p @ u
            errs.append(ref_yaw - x[2])
        lags[preview] = float(np.mean(np.abs(errs[-100:])))
    assert lags[False] > 0.01  # the paper's formulation really lags
    assert lags[True] < 0.2 * lags[False]
