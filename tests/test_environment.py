"""Disturbance timing and wind statistics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.environment import PAPER001_HELIX_DISTURBANCES, Environment, TorquePulse, Wind
from sitl.plant import Plant

STATE = Plant(ground_down_m=None).hover_state()


def test_paper001_pulses_start_at_phase_with_duty_and_magnitude() -> None:
    x_pulse, y_pulse = PAPER001_HELIX_DISTURBANCES
    dt = 1e-3
    times = np.arange(0.0, 40.0, dt)
    for pulse, period, duty, phase, mag in (
        (x_pulse, 10.0, 0.05, 8.0, 37e-3),
        (y_pulse, 6.0, 0.10, 5.0, 28e-3),
    ):
        values = np.array([pulse.torque_nm(t) for t in times])
        on = values != 0.0
        assert set(np.unique(values)) <= {0.0, mag}
        first_on = times[np.argmax(on)]
        assert first_on == pytest.approx(phase, abs=dt)
        rises = times[1:][on[1:] & ~on[:-1]]
        assert np.allclose(np.diff(rises), period, atol=1.5 * dt)
        after = (times >= phase) & (times < phase + 3 * period)  # whole periods
        assert on[after].mean() == pytest.approx(duty, abs=0.01)


def test_pulse_torque_is_on_its_axis_only() -> None:
    env = Environment(*PAPER001_HELIX_DISTURBANCES)
    force, torque = env.wrench(8.2, STATE)  # x pulse on, y pulse (5 s + 6 s·k) off
    assert np.array_equal(force, np.zeros(3))
    assert np.array_equal(torque, [37e-3, 0.0, 0.0])
    _, torque = env.wrench(11.3, STATE)  # y pulse on (11 s .. 11.6 s), x off
    assert np.array_equal(torque, [0.0, 28e-3, 0.0])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 100.0))
def test_pulse_is_zero_before_phase_and_periodic_after(t_s: float) -> None:
    pulse = TorquePulse(axis=2, magnitude_nm=0.1, period_s=4.0, duty_cycle=0.25, phase_s=3.0)
    if t_s < 3.0:
        assert pulse.torque_nm(t_s) == 0.0
    else:
        expected = 0.1 if (t_s - 3.0) % 4.0 < 1.0 else 0.0
        assert pulse.torque_nm(t_s) == expected


def test_calm_wind_is_drag_against_motion() -> None:
    wind = Wind(mean_ned_m_s=(2.0, 0.0, 0.0), drag_coefficient_n_s_m=0.3)
    force = wind.force_ned_n(0.0, np.array([0.0, 1.0, 0.0]))
    assert np.allclose(force, [0.6, -0.3, 0.0])
    force, torque = Environment(wind=wind).wrench(1.0, STATE)
    assert np.allclose(force, [0.6, 0.0, 0.0]) and np.array_equal(torque, np.zeros(3))


def _gusts(seed: int, n: int = 2000, dt: float = 0.004) -> np.ndarray:
    wind = Wind((1.0, 0.0, 0.0), 0.8, 0.5, np.random.default_rng(seed))
    return np.array([wind.velocity_ned_m_s(k * dt) for k in range(n)])


def test_wind_is_deterministic_per_seed() -> None:
    assert np.array_equal(_gusts(7), _gusts(7))
    assert not np.allclose(_gusts(7), _gusts(8))


def test_turbulence_has_requested_std_and_correlation() -> None:
    std, tc, dt = 0.8, 0.5, 0.05
    wind = Wind((0.0, 0.0, 0.0), std, tc, np.random.default_rng(1))
    v = np.array([wind.velocity_ned_m_s(k * dt) for k in range(40000)])
    assert np.allclose(v.std(axis=0), std, rtol=0.08)
    assert np.allclose(v.mean(axis=0), 0.0, atol=0.1)
    lag = round(tc / dt)
    corr = np.mean([np.corrcoef(v[:-lag, i], v[lag:, i])[0, 1] for i in range(3)])
    assert corr == pytest.approx(np.exp(-1.0), abs=0.05)


def test_bad_disturbance_parameters_raise() -> None:
    with pytest.raises(ValueError, match="axis"):
        TorquePulse(axis=3, magnitude_nm=1.0, period_s=1.0, duty_cycle=0.5)
    with pytest.raises(ValueError, match="duty_cycle"):
        TorquePulse(axis=0, magnitude_nm=1.0, period_s=1.0, duty_cycle=1.5)
    with pytest.raises(ValueError, match="Generator"):
        Wind(turbulence_std_m_s=1.0)
    wind = Wind()
    wind.velocity_ned_m_s(1.0)
    with pytest.raises(ValueError, match="before"):
        wind.velocity_ned_m_s(0.5)
    with pytest.raises(ValueError, match="disturbance"):
        Environment(object())  # type: ignore[arg-type]
