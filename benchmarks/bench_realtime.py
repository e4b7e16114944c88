"""Real-time factor of the headless hover scenario, the plant step with and without
aerodynamics, and RotorPy's default hover.

    uv run --group bench python benchmarks/bench_realtime.py [--sim-seconds 10] [--repeat 3]

Ours: 1 kHz RK4 physics, 250 Hz control, one process; the hover flown on the true state
and, beside it, on the sensors and the navigation filter (``source=ekf``). The plant
figure is one ``Plant.step`` of four 1 ms substeps on the default airframe, with its
rotor aerodynamics and with them switched off (batches alternated). RotorPy: its
``Environment`` defaults (100 Hz ``sim_rate``, SE3 controller, Crazyflie
parameters, ``HoverTraj``). Each figure is the best of ``--repeat`` runs
(simulated seconds per wall second); the machine is shared, so the best run is
the least disturbed one. Last, the simulated time the ``sitl run`` vehicle needs from
start until it is ready to arm, on its navigation filter and on the truth.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from controllers.airframe import DEFAULT_AIRFRAME, Airframe
from sitl.plant import BatteryConfig, Plant
from sitl.scenarios import ScenarioConfig, get_scenario


def ours(sim_s: float, repeat: int, name: str, options: dict[str, str] | None = None) -> float:
    """Best real-time factor of one scenario run (``bench_vehicle`` reads this one)."""
    return ours_alternating(sim_s, repeat, name, [options or {}])[0]


def ours_alternating(
    sim_s: float, repeat: int, name: str, variants: list[dict[str, str]]
) -> list[float]:
    """Best real-time factor of ``name`` under each option set; the runs alternate between
    the variants so that load from other jobs on the machine falls on all of them alike."""
    scenario = get_scenario(name)
    for opts in variants:  # JIT warm-up, not measured
        scenario.run(ScenarioConfig(duration_s=0.5, options=opts))
    best = [0.0] * len(variants)
    for _ in range(repeat):
        for i, opts in enumerate(variants):
            t0 = time.perf_counter()
            scenario.run(ScenarioConfig(duration_s=sim_s, options=opts))
            best[i] = max(best[i], sim_s / (time.perf_counter() - t0))
    return best


def ready_to_arm_s(est: int, limit_s: float = 30.0) -> float:
    """Simulated seconds from start until the vehicle of ``sitl run`` reports itself
    ready to arm (SYS_STATUS's pre-arm bit, what MAVSDK's ``health.is_armable`` reads)."""
    from sitl.vehicle import SitlVehicle, VehicleConfig

    v = SitlVehicle(VehicleConfig(params={"SIM_EST": est}))
    while v.t_s < limit_s:
        v.step()
        if v.autopilot.status().prearm_ok:
            return v.t_s
    return math.inf


def plant_step_us(airframes: list[Airframe], repeat: int, n: int = 10000) -> list[float]:
    """Best time of one 4-substep ``Plant.step`` from hover at 10 m (ground effect on,
    3 m/s wind) per airframe; batches alternate between the airframes so that load
    from other jobs on the machine falls on all of them alike."""
    cases = []
    for af in airframes:
        plant = Plant(af, BatteryConfig(fixed_voltage_v=12.0), ground_down_m=0.0)
        x = plant.hover_state((0.0, 0.0, -10.0))
        cmd = np.full(4, af.hover_command_unit())
        for _ in range(1000):  # JIT warm-up
            plant.step(x, cmd, 0.001, 4, None, None, np.array([3.0, 1.0, 0.0]))
        cases.append((plant, x, cmd))
    zero = np.zeros(3)
    wind = np.array([3.0, 1.0, 0.0])
    best = [float("inf")] * len(cases)
    for _ in range(max(repeat, 5)):
        for i, (plant, x, cmd) in enumerate(cases):
            t0 = time.perf_counter()
            for _ in range(n):
                plant.step(x, cmd, 0.001, 4, zero, zero, wind)
            best[i] = min(best[i], (time.perf_counter() - t0) / n)
    return [b * 1e6 for b in best]


def rotorpy_hover(sim_s: float, repeat: int) -> float | None:
    # rotorpy lives in the optional "bench" group, so the type checker may not see it.
    try:
        from rotorpy.controllers.quadrotor_control import (  # pyright: ignore[reportMissingImports]
            SE3Control,
        )
        from rotorpy.environments import Environment  # pyright: ignore[reportMissingImports]
        from rotorpy.trajectories.hover_traj import (  # pyright: ignore[reportMissingImports]
            HoverTraj,
        )
        from rotorpy.vehicles.crazyflie_params import (  # pyright: ignore[reportMissingImports]
            quad_params,
        )
        from rotorpy.vehicles.multirotor import Multirotor  # pyright: ignore[reportMissingImports]
    except ImportError:
        return None
    best = 0.0
    for _ in range(repeat):
        env = Environment(
            vehicle=Multirotor(quad_params),
            controller=SE3Control(quad_params),
            trajectory=HoverTraj(),
        )
        t0 = time.perf_counter()
        env.run(
            t_final=sim_s,  # type: ignore[arg-type]  # rotorpy annotates int, takes float
            terminate=False,
            plot=False,
            animate_bool=False,
            verbose=False,
        )
        best = max(best, sim_s / (time.perf_counter() - t0))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description="Real-time factor: ours vs RotorPy")
    ap.add_argument("--sim-seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="hover")
    args = ap.parse_args()
    variants: list[dict[str, str]] = [{}]
    if args.scenario == "hover":
        variants.append({"source": "ekf"})
    rtfs = ours_alternating(args.sim_seconds, args.repeat, args.scenario, variants)
    rtf = rtfs[0]
    print(f"ours   {args.scenario} (1 kHz RK4, 250 Hz control): {rtf:8.1f}x real time")
    if args.scenario == "hover":
        print(f"ours   hover on sensors + EKF (same loop):    {rtfs[1]:8.1f}x real time")
    for est, label in ((1, "navigation filter (default)"), (0, "truth")):
        ready_s = ready_to_arm_s(est)
        print(f"sitl run vehicle ready to arm on the {label}: {ready_s:6.2f} s simulated")
    aero_us, plain_us = plant_step_us(
        [DEFAULT_AIRFRAME, DEFAULT_AIRFRAME.without_aerodynamics()], 3 * args.repeat
    )
    print(f"plant step, default airframe, aerodynamics on:  {aero_us:8.2f} us")
    print(f"plant step, default airframe, aerodynamics off: {plain_us:8.2f} us")
    print(f"aerodynamics cost:                              {aero_us / plain_us - 1:+8.1%}")
    rp = rotorpy_hover(args.sim_seconds, args.repeat)
    if rp is None:
        print("rotorpy not installed: run with `uv run --group bench ...` to compare")
        return
    print(f"rotorpy default hover (100 Hz sim_rate):      {rp:8.1f}x real time")
    print(f"ratio ours / rotorpy:                           {rtf / rp:8.1f}")


if __name__ == "__main__":
    main()
