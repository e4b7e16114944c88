"""Simulated sensors: IMU (gyro, accelerometer), barometer, magnetometer, GPS.

Every channel is ``truth·(1 + scale factor) + constant bias + random-walk bias +
Gauss–Markov error + white noise`` (``NoiseSpec``), with every error level multiplied by
``SensorConfig.noise_scale`` (the vehicle's ``SIM_NOISE_SCALE``). A config with every
noise term zero returns truth exactly (``SensorConfig.noiseless()``).

Timing is the simulation clock's alone: each sensor samples on its own grid of integer
microseconds (IMU 250 Hz, barometer and magnetometer 50 Hz, GPS 10 Hz by default) that
starts at the first call, and draws its normals from its own stream spawned from the
``numpy.random.Generator`` passed in, a fixed number per sample. So the readings depend
only on the seed and the true state at the sample times: calling every 1 ms or every 4 ms,
once or twice per tick, gives the same samples. The random walk and the Gauss–Markov
error advance with the sample period, so their statistics do not depend on the rate.

GPS fixes are measured at their sample time and delivered ``gps_latency_s`` later (the
receiver's processing and transport delay), each with its time of validity, fix type,
satellites, HDOP/VDOP and 1σ accuracies. Faults come from scheduled windows in the
config (scenarios) or from ``SensorSuite.faults`` (failure injection at run time).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numba
import numpy as np

from controllers.airframe import DEFAULT_AIRFRAME
from sitl.estimation import frame as fr
from sitl.estimation.geomag import MagneticField
from sitl.plant import I_POS, I_QUAT, I_VEL
from sitl.vehicle_api import GeoPoint

# PX4 SITL's default home (the Gazebo/SIH world near Zurich), as the vehicle's.
DEFAULT_SENSOR_HOME = GeoPoint(47.397742, 8.545594, 488.0)


@dataclass(frozen=True)
class NoiseSpec:
    """One channel's error model, in the unit of the channel.

    ``constant_bias`` is one number for every axis or a per-axis tuple;
    ``turn_on_bias_std`` draws a further constant bias per axis at start-up;
    ``bias_walk_std_per_sqrt_s`` is the random-walk rate (unit/√s);
    ``markov_std`` and ``markov_tau_s`` make a first-order Gauss–Markov error (stationary
    σ, correlation time), started from its stationary distribution;
    ``scale_factor_std`` draws a constant per-axis scale-factor error at start-up.
    """

    white_std: float = 0.0
    constant_bias: float | tuple[float, ...] = 0.0
    bias_walk_std_per_sqrt_s: float = 0.0
    turn_on_bias_std: float = 0.0
    markov_std: float = 0.0
    markov_tau_s: float = 60.0
    scale_factor_std: float = 0.0

    def __post_init__(self) -> None:
        if not (self.white_std >= 0 and self.bias_walk_std_per_sqrt_s >= 0):
            raise ValueError("white_std and bias_walk_std_per_sqrt_s must be >= 0")
        for name in ("turn_on_bias_std", "markov_std", "scale_factor_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.markov_tau_s) and self.markov_tau_s > 0):
            raise ValueError(f"markov_tau_s must be > 0, got {self.markov_tau_s}")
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

    def scaled(self, k: float) -> NoiseSpec:
        """Every error level times ``k`` (the correlation time is not a level)."""
        bias = self.constant_bias
        scaled_bias = (
            tuple(k * float(b) for b in bias) if isinstance(bias, tuple) else k * float(bias)
        )
        return replace(
            self,
            white_std=k * self.white_std,
            constant_bias=scaled_bias,
            bias_walk_std_per_sqrt_s=k * self.bias_walk_std_per_sqrt_s,
            turn_on_bias_std=k * self.turn_on_bias_std,
            markov_std=k * self.markov_std,
            scale_factor_std=k * self.scale_factor_std,
        )


ZERO_NOISE = NoiseSpec()


@dataclass(frozen=True)
class GpsGlitch:
    """A position jump of ``offset_ned_m`` in the fixes measured in [start_s, end_s)."""

    start_s: float
    end_s: float
    offset_ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class MagInterference:
    """A body-frame field offset (gauss) on the magnetometer in [start_s, end_s)."""

    start_s: float
    end_s: float
    offset_frd_gauss: tuple[float, float, float]


def _check_windows(name: str, windows: tuple[tuple[float, float], ...]) -> None:
    for window in windows:
        if len(window) != 2 or not window[0] < window[1]:
            raise ValueError(f"{name} {window!r} must be (start_s, end_s) with start < end")


@dataclass(frozen=True)
class SensorConfig:
    """Error models, rates and faults. Defaults are a typical small-drone IMU, baro, mag, GPS.

    White noise is σ per sample at the sensor's rate. ``gps_pos`` is the horizontal
    per-axis model; the vertical axis is scaled by ``gps_vdop / gps_hdop``.
    ``gps_outages_s`` lists (start, end) windows in which the receiver has no fix,
    ``gps_degraded_s`` windows of a poor fix (few satellites, HDOP ``gps_degraded_hdop``,
    white noise grown by the HDOP ratio); ``gps_glitches`` and ``mag_interference``
    add offsets. ``magnetic_field`` defaults to the IGRF-13 field at ``home``.
    """

    gyro: NoiseSpec = NoiseSpec(3e-3, 0.0, 1e-4, turn_on_bias_std=3e-3, scale_factor_std=1e-3)
    accel: NoiseSpec = NoiseSpec(5e-2, 0.0, 1e-3, turn_on_bias_std=3e-2, scale_factor_std=1e-3)
    baro: NoiseSpec = NoiseSpec(5e-2, 0.0, 5e-3, turn_on_bias_std=0.5)  # m
    gps_pos: NoiseSpec = NoiseSpec(0.3, markov_std=0.2, markov_tau_s=120.0)  # m
    gps_vel: NoiseSpec = NoiseSpec(5e-2, 0.0, 0.0)  # m/s
    mag: NoiseSpec = NoiseSpec(4e-3)  # gauss
    gps_rate_hz: float = 10.0
    gps_satellites: int = 12
    gps_outages_s: tuple[tuple[float, float], ...] = field(default_factory=tuple)
    noise_scale: float = 1.0
    imu_rate_hz: float = 250.0
    baro_rate_hz: float = 50.0
    mag_rate_hz: float = 50.0
    gps_latency_s: float = 0.15
    gps_hdop: float = 0.8
    gps_vdop: float = 1.2
    gps_degraded_hdop: float = 2.5
    gps_degraded_satellites: int = 6
    gps_degraded_s: tuple[tuple[float, float], ...] = field(default_factory=tuple)
    gps_glitches: tuple[GpsGlitch, ...] = field(default_factory=tuple)
    mag_interference: tuple[MagInterference, ...] = field(default_factory=tuple)
    # Rotor vibration: extra white noise, σ at the reference rotor speed, growing with
    # the square of the mean rotor speed (PPM units above θc; None = the hover speed).
    vibration_accel_std_m_s2: float = 0.0
    vibration_gyro_std_rad_s: float = 0.0
    vibration_ref_motor_unit: float | None = None
    home: GeoPoint = DEFAULT_SENSOR_HOME
    magnetic_field: MagneticField | None = None

    def __post_init__(self) -> None:
        for name in ("gps_rate_hz", "imu_rate_hz", "baro_rate_hz", "mag_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        if self.gps_satellites < 0 or self.gps_degraded_satellites < 0:
            raise ValueError(f"gps_satellites must be >= 0, got {self.gps_satellites}")
        if not (math.isfinite(self.noise_scale) and self.noise_scale >= 0):
            raise ValueError(f"noise_scale must be a finite number >= 0, got {self.noise_scale}")
        if not (math.isfinite(self.gps_latency_s) and 0 <= self.gps_latency_s <= 1.0):
            raise ValueError(f"gps_latency_s must lie in [0, 1] s, got {self.gps_latency_s}")
        for name in ("gps_hdop", "gps_vdop", "gps_degraded_hdop"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        for name in ("vibration_accel_std_m_s2", "vibration_gyro_std_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        ref = self.vibration_ref_motor_unit
        if ref is not None and not (math.isfinite(ref) and ref > 0):
            raise ValueError(f"vibration_ref_motor_unit must be > 0 or None, got {ref}")
        _check_windows("gps outage", self.gps_outages_s)
        _check_windows("gps degraded window", self.gps_degraded_s)
        for g in self.gps_glitches:
            _check_windows("gps glitch", ((g.start_s, g.end_s),))
            if len(g.offset_ned_m) != 3 or not all(math.isfinite(v) for v in g.offset_ned_m):
                raise ValueError(f"gps glitch offset {g.offset_ned_m!r} needs 3 finite values")
        for m in self.mag_interference:
            _check_windows("mag interference", ((m.start_s, m.end_s),))
            if len(m.offset_frd_gauss) != 3 or not all(
                math.isfinite(v) for v in m.offset_frd_gauss
            ):
                raise ValueError(f"mag interference {m.offset_frd_gauss!r} needs 3 finite values")

    @classmethod
    def noiseless(cls, **overrides: object) -> SensorConfig:
        """Every channel exact and on time: readings equal the truth."""
        kwargs: dict[str, object] = {
            "gyro": ZERO_NOISE,
            "accel": ZERO_NOISE,
            "baro": ZERO_NOISE,
            "gps_pos": ZERO_NOISE,
            "gps_vel": ZERO_NOISE,
            "mag": ZERO_NOISE,
            "gps_latency_s": 0.0,
        }
        kwargs.update(overrides)
        return cls(**kwargs)  # type: ignore[arg-type]

    @property
    def field(self) -> MagneticField:
        if self.magnetic_field is not None:
            return self.magnetic_field
        return MagneticField.at(self.home.lat_deg, self.home.lon_deg)

    @property
    def gps_vertical_factor(self) -> float:
        return self.gps_vdop / self.gps_hdop

    def effective(self, spec: NoiseSpec) -> NoiseSpec:
        """A channel's spec as flown: times ``noise_scale``."""
        return spec if self.noise_scale == 1.0 else spec.scaled(self.noise_scale)


# MAVLink GPS_FIX_TYPE values.
GPS_FIX_NONE = 0
GPS_FIX_2D = 2
GPS_FIX_3D = 3


@dataclass
class SensorFaults:
    """Faults switched at run time (failure injection); OR-ed with the config's windows."""

    gps_off: bool = False
    gps_stuck: bool = False
    gps_degraded: bool = False
    gps_glitch_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    baro_off: bool = False
    baro_stuck: bool = False
    mag_off: bool = False
    mag_stuck: bool = False
    mag_interference_frd_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu_off: bool = False


@dataclass(slots=True)
class SensorReadings:
    t_s: float
    gyro_frd_rad_s: np.ndarray
    accel_frd_m_s2: np.ndarray  # specific force (gravity removed: reads −g·z_up at rest)
    baro_alt_m: float  # height above the origin, positive up
    gps_pos_ned_m: np.ndarray  # of the last fix; last good value while lost
    gps_vel_ned_m_s: np.ndarray
    gps_fix_type: int
    gps_satellites: int
    gps_lost: bool  # the last message has no fix (or none has arrived yet)
    gps_fresh: bool  # a new GPS fix arrived at this call
    imu_fresh: bool = True
    baro_fresh: bool = False
    baro_pressure_pa: float = 101325.0
    baro_temperature_c: float = 15.0
    mag_frd_gauss: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mag_fresh: bool = False
    gps_t_valid_s: float = 0.0  # time of validity of the last fix
    gps_hdop: float = 99.99
    gps_vdop: float = 99.99
    gps_eph_m: float = 0.0
    gps_epv_m: float = 0.0
    gps_sacc_m_s: float = 0.0


# ================================ the noise kernel ================================

_N_PAR = 5  # per axis: white σ, walk σ/√s, Gauss–Markov σ, Gauss–Markov τ, extra σ
_DRAWS_PER_AXIS = 4


@numba.njit(
    "void(int64, float64, float64[::1], float64[::1], float64[::1], float64[::1], "
    "float64, float64, float64[::1], int64)",
    cache=True,
)
def _corrupt(n, dt, truth, par, st, pool, white_k, extra_k, out, off):  # pragma: no cover
    """One sample of an n-axis channel into out[off:off+n]; draws 4n normals from pool.

    st: constant bias [0:n], walk [n:2n], Gauss–Markov [2n:3n], scale factor [3n:4n],
    pool index at [4n].
    """
    k = int(st[4 * n])
    for i in range(n):
        p = _N_PAR * i
        z_walk = pool[k]
        z_gm = pool[k + 1]
        z_white = pool[k + 2]
        z_extra = pool[k + 3]
        k += _DRAWS_PER_AXIS
        if dt > 0.0:
            if par[p + 1] > 0.0:
                st[n + i] += par[p + 1] * math.sqrt(dt) * z_walk
            if par[p + 2] > 0.0:
                phi = math.exp(-dt / par[p + 3])
                st[2 * n + i] = phi * st[2 * n + i] + par[p + 2] * math.sqrt(1.0 - phi * phi) * z_gm
        v = truth[i] * (1.0 + st[3 * n + i]) + st[i] + st[n + i] + st[2 * n + i]
        v += white_k * par[p] * z_white
        if par[p + 4] > 0.0:
            v += extra_k * par[p + 4] * z_extra
        out[off + i] = v
    st[4 * n] = k


def _axes(spec: NoiseSpec, size: int, take: slice = slice(None)) -> list[tuple[NoiseSpec, float]]:
    """Per-axis (spec, constant bias) of a ``size``-axis sensor, optionally a subset."""
    return [(spec, float(b)) for b in spec.bias_vector(size)[take]]


# Schedule slots (integer microseconds): next sample and period of each sensor.
_S_IMU, _S_BARO, _S_MAG, _S_GPS = 0, 2, 4, 6
_S_DELIVERY = 8  # earliest GPS message delivery, or _NEVER
_S_IMU_STARTED = 9
_NEVER = 2**62


@numba.njit(
    "int64(int64, float64, float64[::1], float64[::1], int64[::1], float64[::1], float64[::1], "
    "float64[::1], float64, boolean, float64[::1], float64[::1], int64[::1])",
    cache=True,
)
def _tick(
    t_us, t_s, state, sf, sched, par, st, pool, vib_inv_ref2, imu_off, frame, truth, due
):  # pragma: no cover
    """The per-call work: schedules of every sensor, and the IMU samples that fell due.

    ``due`` receives how many baro, mag and GPS samples fell due and whether a GPS
    message is ready for delivery; those slower sensors are sampled by the caller.
    Returns -1 (having changed nothing) when the IMU's pre-drawn normals may not last
    this call, else 1 when a slower sensor needs the caller, 0 when nothing does: one
    test for the caller instead of one per sensor.
    """
    behind = t_us - sched[0] if sched[0] >= 0 else 0
    block = _DRAWS_PER_AXIS * 6
    if st[24] + (max(behind, 0) // sched[1] + 1) * block > pool.size - 64 * block:
        return -1
    frame[0] = t_s
    frame[1] = 0.0
    frame[9] = 0.0
    frame[14] = 0.0
    frame[19] = 0.0
    for j in range(4):
        k = 2 * j
        if sched[k] < 0:
            sched[k] = t_us
        n = 0
        if t_us >= sched[k]:
            n = (t_us - sched[k]) // sched[k + 1] + 1
            sched[k] += n * sched[k + 1]
        due[j] = n
    due[4] = 1 if sched[8] <= t_us else 0
    slow = 1 if due[1] + due[2] + due[3] + due[4] > 0 else 0
    n = due[0]
    if n == 0:
        return slow
    for i in range(3):
        truth[i] = state[10 + i]
        truth[3 + i] = sf[i]
    extra_k = 0.0
    if vib_inv_ref2 > 0.0:
        w_mean = 0.25 * (state[13] + state[14] + state[15] + state[16])
        extra_k = w_mean * w_mean * vib_inv_ref2
    dt = sched[1] * 1e-6
    for _ in range(n):
        step = dt if sched[9] else 0.0
        sched[9] = 1
        if imu_off:
            _corrupt(6, step, truth, par, st, pool, 1.0, extra_k, truth, 6)
        else:
            _corrupt(6, step, truth, par, st, pool, 1.0, extra_k, frame, 3)
    if not imu_off:
        frame[1] = 1.0
        frame[2] = t_us * 1e-6
    return slow


class _Channel:
    """An n-axis error model with its own normal stream (pre-drawn in blocks)."""

    _POOL_SAMPLES = 512

    def __init__(
        self,
        specs: list[tuple[NoiseSpec, float]],
        rng: np.random.Generator,
        init_rng: np.random.Generator,
        extra_std: list[float] | None = None,
    ) -> None:
        n = len(specs)
        self.n = n
        self._rng = rng
        self.par = np.zeros(_N_PAR * n)
        self.st = np.zeros(4 * n + 1)
        for i, (s, _) in enumerate(specs):
            p = _N_PAR * i
            self.par[p : p + 4] = (
                s.white_std,
                s.bias_walk_std_per_sqrt_s,
                s.markov_std,
                s.markov_tau_s,
            )
            self.par[p + 4] = 0.0 if extra_std is None else extra_std[i]
        # Start-up draws, a fixed number per axis, from the suite's initial stream.
        z = init_rng.standard_normal(3 * n)
        for i, (s, bias) in enumerate(specs):
            self.st[i] = bias + s.turn_on_bias_std * z[3 * i]
            self.st[2 * n + i] = s.markov_std * z[3 * i + 1]
            self.st[3 * n + i] = s.scale_factor_std * z[3 * i + 2]
        self._block = _DRAWS_PER_AXIS * n
        self.pool = rng.standard_normal(self._POOL_SAMPLES * self._block)
        self.limit = float(self.pool.size - 64 * self._block)
        self._started = False

    def ensure_pool(self, samples: int) -> None:
        """Room for ``samples`` more samples in the pre-drawn block."""
        used = int(self.st[4 * self.n])
        need = samples * self._block
        if used + need > self.pool.size:
            # Keep the stream exact: the unused tail first, then the next draws.
            more = max(used, used + need - self.pool.size)
            self.pool = np.concatenate(
                (self.pool[used:], self._rng.standard_normal(more)), dtype=np.float64
            )
            self.st[4 * self.n] = 0.0
            self.limit = float(self.pool.size - 64 * self._block)

    def sample(
        self,
        dt_s: float,
        truth: np.ndarray,
        out: np.ndarray,
        off: int,
        white_k: float = 1.0,
        extra_k: float = 0.0,
    ) -> None:
        """One sample ``dt_s`` after the previous one (the first has nothing to walk over)."""
        if not self._started:
            dt_s = 0.0
            self._started = True
        self.ensure_pool(1)
        _corrupt(self.n, dt_s, truth, self.par, self.st, self.pool, white_k, extra_k, out, off)

    @property
    def bias(self) -> np.ndarray:
        """Current additive error without white noise: constant + walk + Gauss–Markov."""
        n = self.n
        return self.st[0:n] + self.st[n : 2 * n] + self.st[2 * n : 3 * n]

    @property
    def scale_factor(self) -> np.ndarray:
        return self.st[3 * self.n : 4 * self.n].copy()


def _isa_pressure_pa(alt_amsl_m: float) -> float:
    # International Standard Atmosphere troposphere (ICAO Doc 7488).
    return 101325.0 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def _in_window(t_s: float, windows) -> bool:
    return any(start <= t_s < end for start, end in windows)


class SensorSuite:
    """Samples every sensor from the plant state on its own schedule (module docstring)."""

    def __init__(self, config: SensorConfig, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
        self.config = cfg = config
        self.faults = SensorFaults()
        init_rng, imu_rng, baro_rng, mag_rng, gps_rng = rng.spawn(5)
        eff = cfg.effective
        gyro, accel = eff(cfg.gyro), eff(cfg.accel)
        k = cfg.noise_scale
        vib = [k * cfg.vibration_gyro_std_rad_s] * 3 + [k * cfg.vibration_accel_std_m_s2] * 3
        self._imu = _Channel(_axes(gyro, 3) + _axes(accel, 3), imu_rng, init_rng, vib)
        self._baro = _Channel(_axes(eff(cfg.baro), 1), baro_rng, init_rng)
        self._mag = _Channel(_axes(eff(cfg.mag), 3), mag_rng, init_rng)
        pos_h = eff(cfg.gps_pos)
        vf = cfg.gps_vertical_factor
        pos_v = pos_h.scaled(vf)
        vel = eff(cfg.gps_vel)
        self._gps = _Channel(
            _axes(pos_h, 3, slice(0, 2)) + _axes(pos_v, 3, slice(2, 3)) + _axes(vel, 3),
            gps_rng,
            init_rng,
        )
        self._gps_white_h_m = pos_h.white_std
        self._gps_white_v_m = pos_v.white_std
        self._gps_white_vel_m_s = vel.white_std
        ref = cfg.vibration_ref_motor_unit
        if ref is None:
            ref = DEFAULT_AIRFRAME.hover_command_unit() - DEFAULT_AIRFRAME.theta_c_unit
        vibrates = cfg.vibration_accel_std_m_s2 > 0 or cfg.vibration_gyro_std_rad_s > 0
        self._vib_inv_ref2 = 1.0 / (ref * ref) if vibrates else 0.0

        self._field_ned = cfg.field.ned_gauss
        self._home_alt_m = cfg.home.alt_amsl_m
        self._sched = np.full(10, -1, dtype=np.int64)
        for slot, rate in (
            (_S_IMU, cfg.imu_rate_hz),
            (_S_BARO, cfg.baro_rate_hz),
            (_S_MAG, cfg.mag_rate_hz),
            (_S_GPS, cfg.gps_rate_hz),
        ):
            self._sched[slot + 1] = max(1, round(1e6 / rate))
        self._sched[_S_DELIVERY] = _NEVER
        self._sched[_S_IMU_STARTED] = 0
        self._due = np.zeros(5, dtype=np.int64)
        self._latency_us = round(cfg.gps_latency_s * 1e6)
        # Messages in flight: (delivery time us, message vector).
        self._gps_queue: deque[tuple[int, np.ndarray]] = deque()
        self._gps_msg = np.zeros(13)  # t_valid, pos 3, vel 3, fix, nsat, eph, epv, sacc, hdop
        self._gps_vdop = 99.99
        self._gps_meas = np.zeros(6)
        self._frame = np.zeros(fr.FRAME_SIZE)
        self._frame[fr.F_GPS_HDOP] = self._frame[fr.F_GPS_VDOP] = 99.99
        self._frame[fr.F_BARO_PA] = _isa_pressure_pa(self._home_alt_m)
        self._truth6 = np.zeros(12)
        self._truth3 = np.zeros(3)
        self._truth1 = np.zeros(1)
        self._last_t_us: int | None = None
        self._baro_value = np.zeros(1)
        self._mag_value = np.zeros(3)
        self._scratch = np.zeros(6)

    # --- scheduled faults ---------------------------------------------------------
    def gps_lost_at(self, t_s: float) -> bool:
        return self.faults.gps_off or _in_window(t_s, self.config.gps_outages_s)

    def gps_degraded_at(self, t_s: float) -> bool:
        return self.faults.gps_degraded or _in_window(t_s, self.config.gps_degraded_s)

    def gps_glitch_at(self, t_s: float) -> tuple[float, float, float]:
        n, e, d = self.faults.gps_glitch_ned_m
        for g in self.config.gps_glitches:
            if g.start_s <= t_s < g.end_s:
                n, e, d = n + g.offset_ned_m[0], e + g.offset_ned_m[1], d + g.offset_ned_m[2]
        return n, e, d

    def mag_interference_at(self, t_s: float) -> tuple[float, float, float]:
        x, y, z = self.faults.mag_interference_frd_gauss
        for m in self.config.mag_interference:
            if m.start_s <= t_s < m.end_s:
                x, y, z = (
                    x + m.offset_frd_gauss[0],
                    y + m.offset_frd_gauss[1],
                    z + m.offset_frd_gauss[2],
                )
        return x, y, z

    # --- true errors, for consistency checks ----------------------------------------
    @property
    def gyro_bias_frd_rad_s(self) -> np.ndarray:
        return self._imu.bias[0:3]

    @property
    def accel_bias_frd_m_s2(self) -> np.ndarray:
        return self._imu.bias[3:6]

    @property
    def baro_bias_m(self) -> float:
        return float(self._baro.bias[0])

    @property
    def gps_pos_error_ned_m(self) -> np.ndarray:
        """The correlated (Gauss–Markov + walk + bias) part of the GPS position error."""
        return self._gps.bias[0:3]

    @property
    def last_frame(self) -> np.ndarray:
        """The frame the last ``sample_frame`` filled (the array is reused, not copied)."""
        return self._frame

    # --- sampling -------------------------------------------------------------------
    def sample_frame(
        self, t_s: float, state: np.ndarray, specific_force_frd: np.ndarray
    ) -> np.ndarray:
        """Sample due sensors into the packed frame (``sitl.estimation.frame``); reused."""
        t_us = round(t_s * 1e6)
        if self._last_t_us is not None and t_us < self._last_t_us:
            raise ValueError(
                f"sensors sampled at t={t_s} s, before the last sample {self._last_t_us / 1e6} s"
            )
        self._last_t_us = t_us
        imu = self._imu
        sched = self._sched
        due = self._due
        f = self._frame
        faults = self.faults
        args = (self._vib_inv_ref2, faults.imu_off, f, self._truth6, due)
        slow = _tick(t_us, t_s, state, specific_force_frd, sched, imu.par, imu.st, imu.pool, *args)
        if slow < 0:
            # Near the end of the pre-drawn normals, or a caller far behind the IMU grid:
            # room for every sample that fell due (the stream stays the same), then again.
            behind_us = t_us - int(sched[_S_IMU]) if sched[_S_IMU] >= 0 else 0
            imu.ensure_pool(65 + max(0, behind_us) // int(sched[_S_IMU + 1]))
            slow = _tick(
                t_us, t_s, state, specific_force_frd, sched, imu.par, imu.st, imu.pool, *args
            )
        if slow:
            self._slow_sensors(t_us, state)
        if faults.gps_off and f[fr.F_GPS_FIX] != GPS_FIX_NONE:
            # A receiver switched off (PX4's SIM_GPS_BLOCK, an injected GPS off) stops
            # talking at once: the fixes still in its pipeline never come out.
            self._gps_queue.clear()
            sched[_S_DELIVERY] = _NEVER
            f[fr.F_GPS_FRESH] = 1.0
            f[fr.F_GPS_T] = t_s
            f[fr.F_GPS_FIX] = GPS_FIX_NONE
            f[fr.F_GPS_NSAT] = 0.0
            f[fr.F_GPS_HDOP] = f[fr.F_GPS_VDOP] = 99.99
        return f

    def _slow_sensors(self, t_us: int, state: np.ndarray) -> None:
        due = self._due
        if due[1]:
            self._sample_baro(int(due[1]), t_us, state)
        if due[2]:
            self._sample_mag(int(due[2]), t_us, state)
        if due[3]:
            self._measure_gps(int(due[3]), t_us, state)
        if self._sched[_S_DELIVERY] <= t_us:  # a fix measured now may be due at once
            self._deliver_gps(t_us)

    def _sample_baro(self, n: int, t_us: int, state: np.ndarray) -> None:
        self._truth1[0] = -state[2]
        dt = self._sched[_S_BARO + 1] * 1e-6
        value = self._baro_value
        stuck = self.faults.baro_stuck and self._baro_ever
        for _ in range(n):
            self._baro.sample(dt, self._truth1, self._scratch, 0)
        if self.faults.baro_off:
            return
        if not stuck:
            value[0] = self._scratch[0]
        self._baro_ever = True
        f = self._frame
        alt = float(value[0])
        f[fr.F_BARO_FRESH] = 1.0
        f[fr.F_BARO_T] = t_us * 1e-6
        f[fr.F_BARO_ALT] = alt
        amsl = self._home_alt_m + alt
        f[fr.F_BARO_PA] = _isa_pressure_pa(amsl)
        f[fr.F_BARO_TEMP_C] = 15.0 - 0.0065 * amsl

    def _sample_mag(self, n: int, t_us: int, state: np.ndarray) -> None:
        qw, qx, qy, qz = state[I_QUAT].tolist()
        mn, me, md = self._field_ned
        t = self._truth3
        # R^T · m_ned: the Earth's field seen in the body frame.
        t[0] = (1 - 2 * (qy * qy + qz * qz)) * mn + 2 * (qx * qy + qw * qz) * me
        t[0] += 2 * (qx * qz - qw * qy) * md
        t[1] = 2 * (qx * qy - qw * qz) * mn + (1 - 2 * (qx * qx + qz * qz)) * me
        t[1] += 2 * (qy * qz + qw * qx) * md
        t[2] = 2 * (qx * qz + qw * qy) * mn + 2 * (qy * qz - qw * qx) * me
        t[2] += (1 - 2 * (qx * qx + qy * qy)) * md
        dt = self._sched[_S_MAG + 1] * 1e-6
        stuck = self.faults.mag_stuck and self._mag_ever
        for _ in range(n):
            self._mag.sample(dt, t, self._scratch, 0)
        if self.faults.mag_off:
            return
        t_s = t_us * 1e-6
        if not stuck:
            ix, iy, iz = self.mag_interference_at(t_s)
            self._mag_value[0] = self._scratch[0] + ix
            self._mag_value[1] = self._scratch[1] + iy
            self._mag_value[2] = self._scratch[2] + iz
        self._mag_ever = True
        f = self._frame
        f[fr.F_MAG_FRESH] = 1.0
        f[fr.F_MAG_T] = t_s
        f[fr.F_MAG : fr.F_MAG + 3] = self._mag_value

    def _measure_gps(self, n: int, t_us: int, state: np.ndarray) -> None:
        truth = self._truth6
        truth[0:3] = state[I_POS]
        truth[3:6] = state[I_VEL]
        cfg = self.config
        t_s = t_us * 1e-6
        lost = self.gps_lost_at(t_s)
        degraded = self.gps_degraded_at(t_s)
        k = cfg.gps_degraded_hdop / cfg.gps_hdop if degraded else 1.0
        dt = self._sched[_S_GPS + 1] * 1e-6
        meas = self._gps_meas
        for _ in range(n):
            # The error processes run whether or not the receiver has a fix.
            self._gps.sample(dt, truth, meas, 0, k)
        msg = self._gps_msg.copy()
        msg[0] = t_s
        if lost:
            msg[7], msg[8], msg[12] = GPS_FIX_NONE, 0, 99.99
            vdop = 99.99
        else:
            if not (self.faults.gps_stuck and self._gps_ever):
                gn, ge, gd = self.gps_glitch_at(t_s)
                msg[1], msg[2], msg[3] = meas[0] + gn, meas[1] + ge, meas[2] + gd
                msg[4:7] = meas[3:6]
            self._gps_ever = True
            msg[7] = GPS_FIX_3D
            msg[8] = cfg.gps_degraded_satellites if degraded else cfg.gps_satellites
            msg[9] = k * self._gps_white_h_m
            msg[10] = k * self._gps_white_v_m
            msg[11] = k * self._gps_white_vel_m_s
            msg[12] = k * cfg.gps_hdop
            vdop = k * cfg.gps_vdop
        self._gps_msg = msg
        self._gps_queue.append((t_us + self._latency_us, np.append(msg, vdop)))
        self._sched[_S_DELIVERY] = self._gps_queue[0][0]

    def _deliver_gps(self, t_us: int) -> None:
        q = self._gps_queue
        msg = q.popleft()[1]
        while q and q[0][0] <= t_us:
            msg = q.popleft()[1]
        self._sched[_S_DELIVERY] = q[0][0] if q else _NEVER
        f = self._frame
        f[fr.F_GPS_FRESH] = 1.0
        f[fr.F_GPS_T] = msg[0]
        f[fr.F_GPS_POS : fr.F_GPS_POS + 3] = msg[1:4]
        f[fr.F_GPS_VEL : fr.F_GPS_VEL + 3] = msg[4:7]
        f[fr.F_GPS_FIX] = msg[7]
        f[fr.F_GPS_NSAT] = msg[8]
        f[fr.F_GPS_EPH] = msg[9]
        f[fr.F_GPS_EPV] = msg[10]
        f[fr.F_GPS_SACC] = msg[11]
        f[fr.F_GPS_HDOP] = msg[12]
        f[fr.F_GPS_VDOP] = msg[13]

    _baro_ever = False
    _mag_ever = False
    _gps_ever = False

    def sample(
        self, t_s: float, state: np.ndarray, specific_force_frd: np.ndarray
    ) -> SensorReadings:
        """Every sensor's latest reading at ``t_s`` (copies; see ``sample_frame``)."""
        x = np.asarray(state, dtype=float)
        f = self.sample_frame(t_s, x, np.asarray(specific_force_frd, dtype=float))
        fix = int(f[fr.F_GPS_FIX])
        return SensorReadings(
            t_s=t_s,
            gyro_frd_rad_s=f[fr.F_GYRO : fr.F_GYRO + 3].copy(),
            accel_frd_m_s2=f[fr.F_ACCEL : fr.F_ACCEL + 3].copy(),
            baro_alt_m=float(f[fr.F_BARO_ALT]),
            gps_pos_ned_m=f[fr.F_GPS_POS : fr.F_GPS_POS + 3].copy(),
            gps_vel_ned_m_s=f[fr.F_GPS_VEL : fr.F_GPS_VEL + 3].copy(),
            gps_fix_type=fix,
            gps_satellites=int(f[fr.F_GPS_NSAT]),
            gps_lost=fix < GPS_FIX_3D,
            gps_fresh=bool(f[fr.F_GPS_FRESH]) and fix >= GPS_FIX_3D,
            imu_fresh=bool(f[fr.F_IMU_FRESH]),
            baro_fresh=bool(f[fr.F_BARO_FRESH]),
            baro_pressure_pa=float(f[fr.F_BARO_PA]),
            baro_temperature_c=float(f[fr.F_BARO_TEMP_C]),
            mag_frd_gauss=f[fr.F_MAG : fr.F_MAG + 3].copy(),
            mag_fresh=bool(f[fr.F_MAG_FRESH]),
            gps_t_valid_s=float(f[fr.F_GPS_T]),
            gps_hdop=float(f[fr.F_GPS_HDOP]),
            gps_vdop=float(f[fr.F_GPS_VDOP]),
            gps_eph_m=float(f[fr.F_GPS_EPH]),
            gps_epv_m=float(f[fr.F_GPS_EPV]),
            gps_sacc_m_s=float(f[fr.F_GPS_SACC]),
        )
