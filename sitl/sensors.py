"""Simulated sensors: gyro, accelerometer, barometer, GPS.

Every channel is truth + constant bias + random-walk bias + white noise, with
all randomness drawn from the ``numpy.random.Generator`` passed in. A config
with every noise term zero returns truth exactly (``SensorConfig.noiseless()``).
The random walk advances with the time elapsed since the previous sample, so
its statistics do not depend on the sampling rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.plant import I_POS, I_RATE, I_VEL


@dataclass(frozen=True)
class NoiseSpec:
    """One channel's error model, in the unit of the channel.

    ``constant_bias`` is one number for every axis or a per-axis tuple;
    ``bias_walk_std_per_sqrt_s`` is the random-walk rate (unit/√s).
    """

    white_std: float = 0.0
    constant_bias: float | tuple[float, ...] = 0.0
    bias_walk_std_per_sqrt_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.white_std >= 0 and self.bias_walk_std_per_sqrt_s >= 0):
            raise ValueError("white_std and bias_walk_std_per_sqrt_s must be >= 0")
        bias = np.atleast_1d(np.asarray(self.constant_bias, dtype=float))
        if not np.all(np.isfinite(bias)):
            raise ValueError(f"constant_bias must be finite, got {self.constant_bias!r}")

    def bias_vector(self, size: int) -> np.ndarray:
        bias = np.atleast_1d(np.asarray(self.constant_bias, dtype=float))
        if bias.size == 1:
            return np.full(size, float(bias[0]))
        if bias.shape != (size,):
            raise ValueError(f"constant_bias needs 1 or {size} values, got {bias.size}")
        return bias.copy()


ZERO_NOISE = NoiseSpec()


@dataclass(frozen=True)
class SensorConfig:
    """Error models and GPS behaviour. Defaults are a typical small-drone IMU/GPS.

    ``gps_outages_s`` lists (start, end) windows in which the receiver has no fix.
    """

    gyro: NoiseSpec = NoiseSpec(3e-3, 0.0, 1e-4)  # rad/s
    accel: NoiseSpec = NoiseSpec(5e-2, 0.0, 1e-3)  # m/s²
    baro: NoiseSpec = NoiseSpec(5e-2, 0.0, 5e-3)  # m
    gps_pos: NoiseSpec = NoiseSpec(0.3, 0.0, 2e-2)  # m
    gps_vel: NoiseSpec = NoiseSpec(5e-2, 0.0, 0.0)  # m/s
    gps_rate_hz: float = 10.0
    gps_satellites: int = 12
    gps_outages_s: tuple[tuple[float, float], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not self.gps_rate_hz > 0:
            raise ValueError(f"gps_rate_hz must be > 0, got {self.gps_rate_hz}")
        if self.gps_satellites < 0:
            raise ValueError(f"gps_satellites must be >= 0, got {self.gps_satellites}")
        for window in self.gps_outages_s:
            if len(window) != 2 or not window[0] < window[1]:
                raise ValueError(f"gps outage {window!r} must be (start_s, end_s) with start < end")

    @classmethod
    def noiseless(cls, **overrides: object) -> SensorConfig:
        """Every channel exact: readings equal the truth."""
        kwargs: dict[str, object] = {
            "gyro": ZERO_NOISE,
            "accel": ZERO_NOISE,
            "baro": ZERO_NOISE,
            "gps_pos": ZERO_NOISE,
            "gps_vel": ZERO_NOISE,
        }
        kwargs.update(overrides)
        return cls(**kwargs)  # type: ignore[arg-type]


# MAVLink GPS_FIX_TYPE values.
GPS_FIX_NONE = 0
GPS_FIX_3D = 3


@dataclass(slots=True)
class SensorReadings:
    t_s: float
    gyro_frd_rad_s: np.ndarray
    accel_frd_m_s2: np.ndarray  # specific force (gravity removed: reads −g·z_up at rest)
    baro_alt_m: float  # height above the origin, positive up
    gps_pos_ned_m: np.ndarray  # held between fixes; last good value while lost
    gps_vel_ned_m_s: np.ndarray
    gps_fix_type: int
    gps_satellites: int
    gps_lost: bool
    gps_fresh: bool  # a new GPS sample arrived at this call


class _Channel:
    """One channel's bias state; the normals it needs come from the suite in one draw."""

    def __init__(self, spec: NoiseSpec, size: int) -> None:
        self._spec = spec
        self._size = size
        self._bias = spec.bias_vector(size)
        self._t_s: float | None = None
        self._walks = spec.bias_walk_std_per_sqrt_s > 0
        self._white = spec.white_std > 0
        self.n_draws = size * (int(self._walks) + int(self._white))

    def corrupt(self, t_s: float, truth: np.ndarray, normals: np.ndarray) -> np.ndarray:
        spec = self._spec
        k = 0
        if self._walks:
            if self._t_s is not None and t_s > self._t_s:
                step = spec.bias_walk_std_per_sqrt_s * math.sqrt(t_s - self._t_s)
                self._bias = self._bias + step * normals[0 : self._size]
            k = self._size
        self._t_s = t_s
        out = truth + self._bias
        if self._white:
            out = out + spec.white_std * normals[k : k + self._size]
        return out


class SensorSuite:
    """Samples every sensor from the plant state; GPS is sample-and-hold at its rate."""

    def __init__(self, config: SensorConfig, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
        self.config = config
        self._rng = rng
        self._gyro = _Channel(config.gyro, 3)
        self._accel = _Channel(config.accel, 3)
        self._baro = _Channel(config.baro, 1)
        self._gps_pos = _Channel(config.gps_pos, 3)
        self._gps_vel = _Channel(config.gps_vel, 3)
        self._imu_draws = self._gyro.n_draws + self._accel.n_draws + self._baro.n_draws
        self._gps_draws = self._gps_pos.n_draws + self._gps_vel.n_draws
        self._no_normals = np.zeros(0)
        self._gps_period_s = 1.0 / config.gps_rate_hz
        self._next_gps_t_s: float | None = None
        self._gps_pos_ned_m = np.zeros(3)
        self._gps_vel_ned_m_s = np.zeros(3)
        self._last_t_s: float | None = None

    def gps_lost_at(self, t_s: float) -> bool:
        return any(start <= t_s < end for start, end in self.config.gps_outages_s)

    def sample(
        self, t_s: float, state: np.ndarray, specific_force_frd: np.ndarray
    ) -> SensorReadings:
        if self._last_t_s is not None and t_s < self._last_t_s:
            raise ValueError(
                f"sensors sampled at t={t_s} s, before the last sample {self._last_t_s} s"
            )
        self._last_t_s = t_s
        x = np.asarray(state, dtype=float)
        n = self._imu_draws
        z = self._rng.standard_normal(n) if n else self._no_normals
        g_end = self._gyro.n_draws
        a_end = g_end + self._accel.n_draws
        gyro = self._gyro.corrupt(t_s, x[I_RATE], z[:g_end])
        accel = self._accel.corrupt(
            t_s, np.asarray(specific_force_frd, dtype=float), z[g_end:a_end]
        )
        baro = float(self._baro.corrupt(t_s, -x[2:3], z[a_end:n])[0])

        lost = self.gps_lost_at(t_s)
        fresh = False
        # A small tolerance keeps a 10 Hz GPS on the 4 ms tick grid despite rounding.
        if self._next_gps_t_s is None or t_s >= self._next_gps_t_s - 1e-9:
            self._next_gps_t_s = (
                t_s if self._next_gps_t_s is None else self._next_gps_t_s
            ) + self._gps_period_s
            if not lost:
                n = self._gps_draws
                z = self._rng.standard_normal(n) if n else self._no_normals
                p_end = self._gps_pos.n_draws
                self._gps_pos_ned_m = self._gps_pos.corrupt(t_s, x[I_POS], z[:p_end])
                self._gps_vel_ned_m_s = self._gps_vel.corrupt(t_s, x[I_VEL], z[p_end:n])
                fresh = True
        return SensorReadings(
            t_s=t_s,
            gyro_frd_rad_s=gyro,
            accel_frd_m_s2=accel,
            baro_alt_m=baro,
            gps_pos_ned_m=self._gps_pos_ned_m.copy(),
            gps_vel_ned_m_s=self._gps_vel_ned_m_s.copy(),
            gps_fix_type=GPS_FIX_NONE if lost else GPS_FIX_3D,
            gps_satellites=0 if lost else self.config.gps_satellites,
            gps_lost=lost,
            gps_fresh=fresh,
        )
