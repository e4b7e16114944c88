"""N vehicles stepped together: one compiled kernel, parallel over vehicles.

Each vehicle is what ``sitl.sim.Simulation`` flies with the default ``FlightStack`` on
a position setpoint, the true state as its estimate, and an ``Environment`` of torque
pulses and an Ornstein-Uhlenbeck wind; the batch gives the same trajectory to
round-off (tests/test_batch.py). State is structure-of-arrays: one row per vehicle of
the plant state, the plant parameters (``sitl.plant``'s packed vector), the stack's
gains and memory, and the environment.

Vehicles never interact, so the kernel gives each thread whole vehicles and runs every
tick of a call for one vehicle before the next (its rows stay in cache, scratch is
allocated once per vehicle and call). A tick is ``Simulation.tick``: environment at
t_k, estimate, control, command scaled by motor health, four RK4 substeps of 1 ms in
``sitl.plant._integrate``, the very integrator of the single-vehicle plant.

The turbulence draws come from each vehicle's own ``numpy.random.Generator`` in the
order a ``Wind`` draws them, so a seed gives the same gusts here as in one vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from controllers.airframe import DEFAULT_AIRFRAME, Airframe, BatteryConfig
from controllers.design import default_attitude_p_gains, default_rate_gains
from controllers.rate import tangent_rate_gains
from controllers.stack import FlightStack
from sitl.batch.control import (
    _C_THETA_C,
    CTRL_PARAMS_SIZE,
    CTRL_STATE_SIZE,
    pack_stack,
    stack_update,
)
from sitl.environment import TorquePulse
from sitl.plant import (
    _STEP_SCRATCH,
    NO_REFCOUNT,
    STATE_SIZE,
    Plant,
    _actuators,
    _integrate,
)
from sitl.sim import Rates

# --- environment row --------------------------------------------------------------
_E_WIND = 0  # 3: mean wind NED, m/s
_E_TURB_STD = 3
_E_TURB_TAU = 4
_E_DRAG = 5  # the wind's linear drag law (plants without aerodynamics)
_E_AERO = 6  # 1: the plant computes drag from the air velocity
_E_SCALE = 7  # 4: command scale per motor, sqrt(thrust efficiency)
_E_FIXED_V = 11  # fixed battery voltage, 0: from the pack model
ENV_SIZE = 12
# --- wind memory row ----------------------------------------------------------------
_W_GUST = 0  # 3
_W_T_PREV = 3
_W_STARTED = 4
WIND_STATE_SIZE = 5
# --- torque pulse: axis, magnitude, period, duty cycle, phase -----------------------
PULSE_SIZE = 5
# Pre-drawn turbulence per kernel call is bounded to this many floats; without
# turbulence a run is one call (every call starts and joins the threads).
_NOISE_FLOATS = 3_000_000
# Below this many vehicles the threads' start and join cost more than they share.
_PARALLEL_MIN_VEHICLES = 8
_VEHICLES_PER_CHUNK = 4


@dataclass(frozen=True)
class BatchVehicle:
    """One vehicle of a batch: airframe, pack, start, setpoint, environment, faults.

    ``setpoint_ned_m``: the position held (NaN components not controlled);
    ``yaw_sp_rad=None`` holds the start heading. Turbulence needs a ``seed`` (it seeds
    the vehicle's ``numpy.random.default_rng``, as ``Wind(rng=default_rng(seed))``).
    """

    airframe: Airframe = DEFAULT_AIRFRAME
    battery: BatteryConfig | None = None
    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, -10.0)
    hover_start: bool = True
    setpoint_ned_m: tuple[float, float, float] = (0.0, 0.0, -10.0)
    yaw_sp_rad: float | None = None
    ground_down_m: float | None = 0.0
    wind_mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_std_m_s: float = 0.0
    correlation_time_s: float = 2.0
    wind_drag_n_s_m: float = 0.3
    torque_pulses: tuple[TorquePulse, ...] = ()
    motor_health: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    seed: int | None = None
    stack: FlightStack | None = field(default=None, compare=False)

    def plant(self) -> Plant:
        return Plant(self.airframe, self.battery, self.ground_down_m)

    def state0(self) -> np.ndarray:
        p = self.plant()
        if self.hover_start:
            return p.hover_state(self.pos_ned_m)
        return p.initial_state(pos_ned_m=self.pos_ned_m)


@numba.njit(cache=True, **NO_REFCOUNT)
def _fly(  # pragma: no cover - jitted
    v,
    xv,
    pv,
    cv,
    sv,
    ev,
    wv,
    spv,
    pulses,
    noise,
    t0_us,
    n_ticks,
    period_us,
    substeps,
    dt_s,
    rec_state,
    rec_cmd,
    rec_k0,
    scratch,
):
    """``n_ticks`` control ticks of vehicle ``v`` (``Simulation.tick`` each).

    No runtime reference counting (``_nrt=False``): on this path it would cost more
    than the physics; ``scratch`` is the vehicle's preallocated work memory.
    """
    buf = scratch[0:_STEP_SCRATCH]
    work = scratch[_STEP_SCRATCH : _STEP_SCRATCH + 9]
    cmd = scratch[_STEP_SCRATCH + 9 : _STEP_SCRATCH + 13]
    applied = scratch[_STEP_SCRATCH + 13 : _STEP_SCRATCH + 17]
    force = scratch[_STEP_SCRATCH + 17 : _STEP_SCRATCH + 20]
    torque = scratch[_STEP_SCRATCH + 20 : _STEP_SCRATCH + 23]
    wind = scratch[_STEP_SCRATCH + 23 : _STEP_SCRATCH + 26]
    recording = rec_state.shape[1] > 0
    aero = ev[_E_AERO] > 0.5
    turb_std = ev[_E_TURB_STD]
    tc = cv[_C_THETA_C]
    kicks = 0
    for k in range(n_ticks):
        t_s = (t0_us + k * period_us) * 1e-6
        # Wind.velocity_ned_m_s: the OU gust advanced to t_s by its exact discretisation.
        if wv[_W_STARTED] < 0.5:
            wv[_W_T_PREV] = t_s
            wv[_W_STARTED] = 1.0
        elif t_s > wv[_W_T_PREV]:
            if turb_std > 0.0:
                decay = math.exp(-(t_s - wv[_W_T_PREV]) / ev[_E_TURB_TAU])
                kick = turb_std * math.sqrt(1.0 - decay * decay)
                for j in range(3):
                    wv[_W_GUST + j] = decay * wv[_W_GUST + j] + kick * noise[v, kicks, j]
                kicks += 1
            wv[_W_T_PREV] = t_s
        for j in range(3):
            wind[j] = ev[_E_WIND + j] + wv[_W_GUST + j]
            force[j] = 0.0
            torque[j] = 0.0
        # Environment.wrench: the disturbances in order, then the wind's drag law.
        for m in range(pulses.shape[1]):
            axis = int(pulses[v, m, 0])
            if axis < 0:
                continue
            phase = pulses[v, m, 4]
            period = pulses[v, m, 2]
            tq = 0.0
            if t_s >= phase:
                into = np.fmod(t_s - phase, period)
                if into < pulses[v, m, 3] * period:
                    tq = pulses[v, m, 1]
            for j in range(3):
                torque[j] += tq if j == axis else 0.0
        if not aero:
            for j in range(3):
                force[j] += ev[_E_DRAG] * (wind[j] - xv[3 + j])
                wind[j] = 0.0
        # truth_estimate: the battery voltage under the present rotor speeds.
        if ev[_E_FIXED_V] > 0.0:
            volt = ev[_E_FIXED_V]
        else:
            for j in range(4):
                work[j] = xv[13 + j]
            work[8] = 0.0
            volt, _ = _actuators(xv, pv, work)
        if recording:
            for j in range(18):
                rec_state[v, rec_k0 + k, j] = xv[j]
        stack_update(cv, sv, xv[0:3], xv[3:6], xv[6:10], xv[10:13], volt, spv, cmd)
        for j in range(4):
            applied[j] = tc + (cmd[j] - tc) * ev[_E_SCALE + j]
        if recording:
            for j in range(4):
                rec_cmd[v, rec_k0 + k, j] = applied[j]
        # A fresh plant step starts its battery Newton iteration cold.
        buf[_STEP_SCRATCH - 1] = 0.0
        _integrate(xv, applied, dt_s, substeps, pv, force, torque, wind, buf)


_SCRATCH = _STEP_SCRATCH + 26


# numba's on-disk cache of a kernel is keyed on its own file only, not on the kernels it
# inlines from sitl/batch/control.py and controllers/: a change there must also change this
# file (or clear __pycache__), or a checkout keeps flying the stale stack. Last: the outer
# loops' disturbance observer and the attitude-P's tilt/yaw split.
@numba.njit(cache=True, parallel=True)
def _run_kernel(  # pragma: no cover - jitted
    x,
    params,
    ctrl,
    ctrl_state,
    setpoint,
    env,
    wind_state,
    pulses,
    noise,
    t0_us,
    n_ticks,
    period_us,
    substeps,
    dt_s,
    rec_state,
    rec_cmd,
    rec_k0,
):
    scratch = np.zeros((x.shape[0], _SCRATCH))
    for v in numba.prange(x.shape[0]):
        _fly(
            v,
            x[v],
            params[v],
            ctrl[v],
            ctrl_state[v],
            env[v],
            wind_state[v],
            setpoint[v],
            pulses,
            noise,
            t0_us,
            n_ticks,
            period_us,
            substeps,
            dt_s,
            rec_state,
            rec_cmd,
            rec_k0,
            scratch[v],
        )


@numba.njit(cache=True)
def _run_serial(  # pragma: no cover - jitted
    x,
    params,
    ctrl,
    ctrl_state,
    setpoint,
    env,
    wind_state,
    pulses,
    noise,
    t0_us,
    n_ticks,
    period_us,
    substeps,
    dt_s,
    rec_state,
    rec_cmd,
    rec_k0,
):
    scratch = np.zeros((x.shape[0], _SCRATCH))
    for v in range(x.shape[0]):
        _fly(
            v,
            x[v],
            params[v],
            ctrl[v],
            ctrl_state[v],
            env[v],
            wind_state[v],
            setpoint[v],
            pulses,
            noise,
            t0_us,
            n_ticks,
            period_us,
            substeps,
            dt_s,
            rec_state,
            rec_cmd,
            rec_k0,
            scratch[v],
        )


def _default_stack(airframe: Airframe) -> FlightStack:
    """``FlightStack(airframe)`` without designing the classical PID it never flies.

    The gain design (scipy) costs far more than a flight of the batch; the PID's is a
    third of it.
    """
    rate = default_rate_gains(airframe)
    return FlightStack(
        airframe,
        rate_gains=rate,
        pid_gains=tangent_rate_gains(airframe, rate),
        attitude_p_gains=default_attitude_p_gains(airframe),
    )


class VehicleBatch:
    """N vehicles of ``BatchVehicle`` flown in lockstep; ``run_for`` advances them all.

    ``state`` is (N, 18) in ``sitl.plant``'s layout; ``t_s`` is the common clock.
    """

    def __init__(self, vehicles: Sequence[BatchVehicle], rates: Rates | None = None) -> None:
        if len(vehicles) == 0:
            raise ValueError("a batch needs at least one vehicle")
        self.rates = rates or Rates()
        self.vehicles = tuple(vehicles)
        n = len(self.vehicles)
        plants = [v.plant() for v in self.vehicles]
        width = max(p._params.shape[0] for p in plants)
        self.params = np.zeros((n, width))
        self.state = np.zeros((n, STATE_SIZE))
        self.ctrl = np.zeros((n, CTRL_PARAMS_SIZE))
        self.ctrl_state = np.zeros((n, CTRL_STATE_SIZE))
        self.setpoint = np.zeros((n, 4))
        self.env = np.zeros((n, ENV_SIZE))
        self.wind_state = np.zeros((n, WIND_STATE_SIZE))
        n_pulses = max(len(v.torque_pulses) for v in self.vehicles)
        self.pulses = np.full((n, max(n_pulses, 1), PULSE_SIZE), -1.0)
        self._rngs: list[np.random.Generator | None] = []
        stacks: dict[Airframe, FlightStack] = {}
        for i, (veh, plant) in enumerate(zip(self.vehicles, plants, strict=True)):
            self.params[i, : plant._params.shape[0]] = plant._params
            self.state[i] = veh.state0()
            stack = veh.stack
            if stack is None:
                # Vehicles of one airframe share its (pure) gain design.
                stack = stacks.get(veh.airframe)
                if stack is None:
                    stack = stacks[veh.airframe] = _default_stack(veh.airframe)
            if abs(stack.config.ts_s * 1e6 - self.rates.control_period_us) > 1e-6:
                raise ValueError(
                    f"vehicle {i}: the stack's period {stack.config.ts_s} s is not the "
                    f"control period {self.rates.control_period_us} µs"
                )
            self.ctrl[i] = pack_stack(stack)
            yaw = math.nan if veh.yaw_sp_rad is None else veh.yaw_sp_rad
            self.setpoint[i] = (*veh.setpoint_ned_m, yaw)
            self._pack_env(i, veh, plant)
            for m, pulse in enumerate(veh.torque_pulses):
                self.pulses[i, m] = (
                    pulse.axis,
                    pulse.magnitude_nm,
                    pulse.period_s,
                    pulse.duty_cycle,
                    pulse.phase_s,
                )
        self._t_us = 0

    def _pack_env(self, i: int, veh: BatchVehicle, plant: Plant) -> None:
        if not (veh.turbulence_std_m_s >= 0.0 and veh.correlation_time_s > 0.0):
            raise ValueError(
                f"vehicle {i}: turbulence_std_m_s must be >= 0 and correlation_time_s > 0"
            )
        health = np.asarray(veh.motor_health, dtype=float)
        if health.shape != (4,) or not np.all((health >= 0.0) & (health <= 1.0)):
            raise ValueError(f"vehicle {i}: motor_health must be 4 fractions in [0, 1]")
        e = self.env[i]
        e[_E_WIND : _E_WIND + 3] = veh.wind_mean_ned_m_s
        e[_E_TURB_STD] = veh.turbulence_std_m_s
        e[_E_TURB_TAU] = veh.correlation_time_s
        e[_E_DRAG] = veh.wind_drag_n_s_m
        e[_E_AERO] = 1.0 if plant.aerodynamic else 0.0
        e[_E_SCALE : _E_SCALE + 4] = np.sqrt(health)
        fixed = plant.battery.fixed_voltage_v
        e[_E_FIXED_V] = 0.0 if fixed is None else fixed
        rng: np.random.Generator | None = None
        if veh.turbulence_std_m_s > 0.0:
            if veh.seed is None:
                raise ValueError(f"vehicle {i}: turbulent wind needs a seed")
            rng = np.random.default_rng(veh.seed)
            # Wind starts its gust in the stationary distribution.
            self.wind_state[i, 0:3] = veh.turbulence_std_m_s * rng.standard_normal(3)
        self._rngs.append(rng)

    @property
    def n(self) -> int:
        return self.state.shape[0]

    @property
    def t_s(self) -> float:
        return self._t_us * 1e-6

    def run_for(
        self, duration_s: float, record: bool = False
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Advance ``duration_s``; with ``record``, (states (N, ticks, 18) at the start
        of each tick, applied commands (N, ticks, 4)) as ``sitl.sim.Recorder`` has them."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s}")
        period_us = self.rates.control_period_us
        n_ticks = round(duration_s * 1e6) // period_us
        rec_s = np.zeros((self.n, n_ticks if record else 0, STATE_SIZE))
        rec_c = np.zeros((self.n, n_ticks if record else 0, 4))
        turbulent = any(r is not None for r in self._rngs)
        per_call = max(1, _NOISE_FLOATS // (3 * self.n)) if turbulent else max(n_ticks, 1)
        kernel = _run_kernel if self.n >= _PARALLEL_MIN_VEHICLES else _run_serial
        # Vehicles handed out a few at a time: a thread the shared machine delays does
        # not hold a fixed half of the batch. (Set here: inside the kernel the call would
        # keep numba from caching it.)
        previous = numba.set_parallel_chunksize(_VEHICLES_PER_CHUNK)
        try:
            done = 0
            while done < n_ticks:
                chunk = min(per_call, n_ticks - done)
                kernel(
                    self.state,
                    self.params,
                    self.ctrl,
                    self.ctrl_state,
                    self.setpoint,
                    self.env,
                    self.wind_state,
                    self.pulses,
                    self._draw_noise(chunk),
                    self._t_us,
                    chunk,
                    period_us,
                    self.rates.substeps,
                    self.rates.physics_dt_s,
                    rec_s,
                    rec_c,
                    done,
                )
                self._t_us += chunk * period_us
                done += chunk
        finally:
            numba.set_parallel_chunksize(previous)
        return (rec_s, rec_c) if record else None

    def _draw_noise(self, chunk: int) -> np.ndarray:
        """The normal draws each turbulent vehicle's gust takes over the next ``chunk`` ticks."""
        turbulent = [i for i, r in enumerate(self._rngs) if r is not None]
        noise = np.zeros((self.n, chunk if turbulent else 0, 3))
        for i in turbulent:
            rng = self._rngs[i]
            assert rng is not None
            # The first query only starts the process's clock: no draw.
            kicks = chunk if self.wind_state[i, 4] > 0.5 else chunk - 1
            if kicks > 0:
                noise[i, :kicks] = rng.standard_normal((kicks, 3))
        return noise
