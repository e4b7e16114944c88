"""Sensor error models: exact truth without noise, requested statistics with it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.plant import BatteryConfig, Plant
from sitl.sensors import GPS_FIX_3D, GPS_FIX_NONE, NoiseSpec, SensorConfig, SensorSuite

PLANT = Plant(battery=BatteryConfig(fixed_voltage_v=12.0), ground_down_m=None)


def _state() -> np.ndarray:
    return PLANT.initial_state(
        pos_ned_m=(3.0, -4.0, -12.5),
        vel_ned_m_s=(0.5, 0.25, -1.0),
        q_wxyz=(math.cos(0.2), math.sin(0.2), 0.0, 0.0),
        rate_frd_rad_s=(0.1, -0.2, 0.3),
        motor_w_unit=(60.0, 61.0, 62.0, 63.0),
    )


def test_noiseless_config_returns_truth_exactly() -> None:
    suite = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0))
    x = _state()
    f_frd = PLANT.specific_force_frd(x)
    for k in range(30):
        r = suite.sample(k * 4e-3, x, f_frd)
        assert np.array_equal(r.gyro_frd_rad_s, x[10:13])
        assert np.array_equal(r.accel_frd_m_s2, f_frd)
        assert r.baro_alt_m == 12.5
        assert np.array_equal(r.gps_pos_ned_m, x[0:3])
        assert np.array_equal(r.gps_vel_ned_m_s, x[3:6])
        assert r.gps_fix_type == GPS_FIX_3D and not r.gps_lost


def test_accelerometer_truth_is_specific_force() -> None:
    hover = PLANT.hover_state()
    f_frd = PLANT.specific_force_frd(hover)
    # Hovering level: thrust balances gravity, so the accelerometer reads −g on z.
    assert np.allclose(f_frd, [0.0, 0.0, -PLANT.airframe.gravity_m_s2], atol=1e-9)
    fall = PLANT.initial_state(pos_ned_m=(0, 0, -10))
    assert np.allclose(PLANT.specific_force_frd(fall), 0.0, atol=1e-12)


def test_white_noise_std_and_constant_bias() -> None:
    cfg = SensorConfig.noiseless(
        gyro=NoiseSpec(white_std=0.01, constant_bias=(0.002, -0.001, 0.0)),
        baro=NoiseSpec(white_std=0.5),
    )
    suite = SensorSuite(cfg, np.random.default_rng(42))
    x = _state()
    f_frd = np.zeros(3)
    samples = [suite.sample(k * 4e-3, x, f_frd) for k in range(6000)]
    gyro_err = np.array([s.gyro_frd_rad_s for s in samples]) - x[10:13]
    assert np.allclose(gyro_err.std(axis=0), 0.01, rtol=0.05)
    assert np.allclose(gyro_err.mean(axis=0), [0.002, -0.001, 0.0], atol=4e-4)
    baro_err = np.array([s.baro_alt_m for s in samples]) - 12.5
    assert baro_err.std() == pytest.approx(0.5, rel=0.05)


def test_bias_random_walk_grows_with_square_root_of_time() -> None:
    walk, dt = 0.02, 0.004
    cfg = SensorConfig.noiseless(accel=NoiseSpec(bias_walk_std_per_sqrt_s=walk))
    suite = SensorSuite(cfg, np.random.default_rng(5))
    x = _state()
    err = np.array([suite.sample(k * dt, x, np.zeros(3)).accel_frd_m_s2 for k in range(5000)])
    increments = np.diff(err, axis=0)
    assert np.allclose(increments.std(axis=0), walk * math.sqrt(dt), rtol=0.05)


def test_seeded_determinism() -> None:
    x = _state()

    def readings(seed: int) -> np.ndarray:
        suite = SensorSuite(SensorConfig(), np.random.default_rng(seed))
        rows = []
        for k in range(100):
            r = suite.sample(k * 4e-3, x, np.zeros(3))
            rows.append(np.concatenate([r.gyro_frd_rad_s, r.accel_frd_m_s2, r.gps_pos_ned_m]))
        return np.array(rows)

    assert np.array_equal(readings(3), readings(3))
    assert not np.allclose(readings(3), readings(4))


def test_gps_is_10_hz_and_reports_outages() -> None:
    cfg = SensorConfig.noiseless(gps_outages_s=((1.0, 1.5),))
    suite = SensorSuite(cfg, np.random.default_rng(0))
    x = _state()
    fresh_times, lost_times = [], []
    for k in range(500):  # 2 s at 250 Hz
        t = k * 4e-3
        r = suite.sample(t, x, np.zeros(3))
        if r.gps_fresh:
            fresh_times.append(t)
        if r.gps_lost:
            lost_times.append(t)
            assert r.gps_fix_type == GPS_FIX_NONE and r.gps_satellites == 0
    assert np.allclose(np.diff(fresh_times)[:9], 0.1, atol=4.1e-3)
    assert len(fresh_times) == 20 - 5
    assert min(lost_times) == pytest.approx(1.0, abs=4e-3)
    assert max(lost_times) == pytest.approx(1.5, abs=4.1e-3)


def test_bad_sensor_config_raises() -> None:
    with pytest.raises(ValueError, match="gps_rate_hz"):
        SensorConfig(gps_rate_hz=0.0)
    with pytest.raises(ValueError, match="outage"):
        SensorConfig(gps_outages_s=((2.0, 1.0),))
    with pytest.raises(ValueError, match="white_std"):
        NoiseSpec(white_std=-1.0)
    with pytest.raises(ValueError, match="Generator"):
        SensorSuite(SensorConfig(), 42)  # type: ignore[arg-type]
    suite = SensorSuite(SensorConfig(), np.random.default_rng(0))
    suite.sample(1.0, _state(), np.zeros(3))
    with pytest.raises(ValueError, match="before"):
        suite.sample(0.5, _state(), np.zeros(3))
