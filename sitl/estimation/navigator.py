"""Sensors and the filter between the simulator's true state and the flight stack.

``SensorEstimator`` is what ``Simulation(estimate_source=...)`` calls each control tick:
true state → ``SensorSuite`` (packed frame) → ``NavigationFilter`` → ``VehicleEstimate``.
The truth never reaches the estimate except through the sensors; the battery voltage is
the one exception (the pack's voltage sensor is taken as exact).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.setpoints import VehicleEstimate
from sitl.estimation.ekf import EkfConfig, NavigationFilter
from sitl.plant import Plant
from sitl.sensors import SensorConfig, SensorSuite


def ekf_config_for(sensors: SensorConfig, **overrides: object) -> EkfConfig:
    """Filter noise levels matched to a sensor model (what a tuned EKF2 would use).

    Levels are the sensors' own times ``noise_scale``, with floors so that perfect
    sensors (``noise_scale`` = 0) still give a well-conditioned filter.
    """
    k = sensors.noise_scale
    g, a, baro, gp, gv = sensors.gyro, sensors.accel, sensors.baro, sensors.gps_pos, sensors.gps_vel
    vib_g = k * sensors.vibration_gyro_std_rad_s
    vib_a = k * sensors.vibration_accel_std_m_s2
    kwargs: dict[str, object] = {
        "acc_noise_m_s2": max(1e-3, k * float(np.hypot(a.white_std, vib_a))),
        "gyr_noise_rad_s": max(1e-4, k * float(np.hypot(g.white_std, vib_g))),
        "acc_b_noise_m_s2_sqrt_s": max(1e-5, k * a.bias_walk_std_per_sqrt_s),
        "gyr_b_noise_rad_s_sqrt_s": max(1e-6, k * g.bias_walk_std_per_sqrt_s),
        "baro_b_noise_m_sqrt_s": max(1e-4, k * baro.bias_walk_std_per_sqrt_s),
        "gps_p_noise_m": max(1e-2, k * gp.white_std),
        "gps_v_noise_m_s": max(1e-3, k * gv.white_std),
        "baro_noise_m": max(1e-3, k * baro.white_std),
        "mag_noise_gauss": max(1e-4, k * sensors.mag.white_std),
        "gps_gm_std_m": max(1e-3, k * gp.markov_std),
        "gps_gm_tau_s": gp.markov_tau_s,
        "gps_vertical_factor": sensors.gps_vertical_factor,
        "init_acc_bias_m_s2": max(1e-3, k * float(np.hypot(a.turn_on_bias_std, a.constant_bias))),
        "init_gyr_bias_rad_s": max(1e-4, k * float(np.hypot(g.turn_on_bias_std, g.constant_bias))),
        "init_baro_bias_m": max(
            1e-2, k * float(np.hypot(baro.turn_on_bias_std, baro.constant_bias))
        ),
        "magnetic_field": sensors.field,
    }
    kwargs.update(overrides)
    return EkfConfig(**kwargs)  # type: ignore[arg-type]


class SensorEstimator:
    """Sensors + filter as the simulator's estimate source (``sitl.sim.EstimateSource``)."""

    def __init__(
        self,
        plant: Plant,
        sensors: SensorSuite,
        nav_filter: NavigationFilter | None = None,
    ) -> None:
        self.plant = plant
        self.sensors = sensors
        self.filter = nav_filter or NavigationFilter(ekf_config_for(sensors.config))
        self._fixed_v = plant.battery.fixed_voltage_v
        self.last_specific_force_frd = np.array([0.0, 0.0, -9.81])
        self._prev_vel_ned_m_s = np.zeros(3)
        self._prev_t_s: float | None = None
        self._prev_on_ground = True
        self._prev_q_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self._imu_state = np.zeros(18)
        self._g_ned = np.array([0.0, 0.0, plant.airframe.gravity_m_s2])
        ground = plant.ground_down_m
        self._ground_down_m = math.inf if ground is None else ground - 1e-9

    @classmethod
    def from_seed(
        cls, plant: Plant, seed: int, sensors: SensorConfig | None = None, **ekf: object
    ) -> SensorEstimator:
        cfg = sensors or SensorConfig()
        suite = SensorSuite(cfg, np.random.default_rng(seed))
        return cls(plant, suite, NavigationFilter(ekf_config_for(cfg, **ekf)))

    def estimate(self, t_s: float, state: np.ndarray, force_ned_n: np.ndarray) -> VehicleEstimate:
        sf = self.plant.specific_force_frd(state, force_ned_n)
        on_ground = bool(state[2] >= self._ground_down_m)
        if on_ground and not self._prev_on_ground and self._prev_t_s is not None:
            # Touchdown: the ground stopped the vehicle within one step, an impulse the
            # instantaneous specific force never shows. A real accelerometer integrates
            # it, so this sample carries the mean over the tick (Δv/Δt − g), as a
            # delta-velocity IMU would; otherwise the filter keeps the fall velocity.
            dt_s = t_s - self._prev_t_s
            if dt_s > 0:
                a_ned = (state[3:6] - self._prev_vel_ned_m_s) / dt_s - self._g_ned
                sf = _r_body_to_ned(state[6:10]).T @ a_ned
        imu_state = state
        if (on_ground or self._prev_on_ground) and self._prev_t_s is not None:
            # On the ground the plant levels a resting vehicle and stops its rotation
            # within a step: a turn the instantaneous rates never show, which would
            # leave the filter tilted. So these samples carry the mean rate over the
            # tick (the attitude change), as a delta-angle IMU would.
            dt_s = t_s - self._prev_t_s
            if dt_s > 0:
                imu_state = self._imu_state
                imu_state[:] = state
                imu_state[10:13] = _mean_rate_frd(self._prev_q_wxyz, state[6:10], dt_s)
        self._prev_on_ground = on_ground
        self._prev_t_s = t_s
        self._prev_vel_ned_m_s[:] = state[3:6]
        self._prev_q_wxyz[:] = state[6:10]
        self.last_specific_force_frd = sf
        frame = self.sensors.sample_frame(t_s, imu_state, sf)
        self.filter.update_frame(frame)
        v = self._fixed_v if self._fixed_v is not None else self.plant.battery_voltage_v(state)
        return self.filter.estimate(v)


def _mean_rate_frd(q0_wxyz: np.ndarray, q1_wxyz: np.ndarray, dt_s: float) -> np.ndarray:
    """The constant body rate that turns ``q0`` into ``q1`` in ``dt_s``: Log(q0⁻¹ ⊗ q1)/dt."""
    w0, x0, y0, z0 = (float(v) for v in q0_wxyz)
    w1, x1, y1, z1 = (float(v) for v in q1_wxyz)
    w = w0 * w1 + x0 * x1 + y0 * y1 + z0 * z1
    x = w0 * x1 - x0 * w1 - y0 * z1 + z0 * y1
    y = w0 * y1 + x0 * z1 - y0 * w1 - z0 * x1
    z = w0 * z1 - x0 * y1 + y0 * x1 - z0 * w1
    if w < 0.0:  # the shorter way round
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s / dt_s if s > 1e-12 else 2.0 / dt_s
    return np.array([k * x, k * y, k * z])


def _r_body_to_ned(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(v) for v in q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class ConvergedEstimator:
    """A ``SensorEstimator`` whose filter has already converged when the flight starts.

    Scenarios that start in the air (the papers' experiments begin from hover) would
    otherwise fly their first second on a filter still aligning. So before time zero the
    vehicle is taken to have held ``state0`` still, as a real one hovers on its filter
    before an experiment: the sensors and the filter run on that state until the filter
    is ready (at most ``max_preroll_s``), and the scenario's clock continues from there.
    ``force_ned_n`` of the pre-roll is zero: ``state0`` must be an equilibrium
    (``Plant.hover_state``, or resting on the ground).
    """

    def __init__(
        self, nav: SensorEstimator, state0: np.ndarray, dt_s: float, max_preroll_s: float = 10.0
    ) -> None:
        self.nav = nav
        x = np.array(state0, dtype=float)
        zero = np.zeros(3)
        t_s = 0.0
        while t_s < max_preroll_s and not nav.filter.status().ready:
            nav.estimate(t_s, x, zero)
            t_s += dt_s
        if not nav.filter.status().ready:
            raise ValueError(
                f"filter not ready after {max_preroll_s} s on the start state: "
                f"{nav.filter.status().not_ready_reason}"
            )
        self.preroll_s = t_s

    def estimate(self, t_s: float, state: np.ndarray, force_ned_n: np.ndarray) -> VehicleEstimate:
        est = self.nav.estimate(t_s + self.preroll_s, state, force_ned_n)
        est.t_s = t_s
        return est


# A scenario's ``source`` option: the simulator's true state or sensors + filter.
SOURCES = ("truth", "ekf")


def estimate_source_option(
    source: str, plant: Plant, state0: np.ndarray, seed: int, dt_s: float
) -> ConvergedEstimator | None:
    """None for ``truth``; for ``ekf`` the sensors seeded by ``seed`` and a converged filter."""
    if source == "truth":
        return None
    if source == "ekf":
        return ConvergedEstimator(SensorEstimator.from_seed(plant, seed), state0, dt_s)
    raise ValueError(f"option source={source!r}: choose one of {SOURCES}")
