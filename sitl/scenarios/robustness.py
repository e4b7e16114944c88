"""``robustness``: every stack over a grid of plant and environment perturbations.

The grid is one-factor-at-a-time around nominal (mass ±20 %, inertia ±30 %, battery
10.5 / 12.6 V, motor lag 30 / 80 ms, wind 5 / 10 m/s with 2 m/s Dryden turbulence,
torque pulses ×5, one motor at 70 % thrust): 13 cells × 2 trajectories × 4 stacks is
104 flights of 30-50 s each, while the full factorial would be ~2 900 cells. A cell is
a plain ``Cell`` value and ``run_cell`` a pure function of it, so a sweep tool can fan
cells (or a factorial of them) out to a process pool.

The controllers are always built on the nominal airframe: the perturbation lives in
the plant only, which is what robustness means. Per cell: RMS and max 3D tracking
error, max tilt, ground impact speed, a loss-of-control flag (tilt > 60° or ground
impact faster than 2 m/s, or a non-finite state), and how the attitude settles after
the trajectory's last motion. The default stack is also checked on a 10° roll step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.airframe import Airframe
from controllers.frames import euler_to_quat, quat_to_euler
from controllers.setpoints import AttitudeSetpoint, TrajectorySetpoint, VehicleEstimate
from controllers.stack import AttitudeLaw, FlightStack, RateLaw, StackConfig
from controllers.trajectories import Helix, MinJerkPath, Reference
from sitl.environment import PAPER001_HELIX_DISTURBANCES, Environment, Wind
from sitl.plant import I_POS, I_QUAT, I_VEL, BatteryConfig, Plant
from sitl.scenarios.base import (
    Scenario,
    ScenarioConfig,
    ScenarioError,
    ScenarioResult,
    final_state_dict,
    register,
    scenario_airframe,
)
from sitl.scenarios.paper2 import TAKEOFF_HOVER_LAND_WAYPOINTS
from sitl.scenarios.stacks import paper_stack
from sitl.sim import Rates, Recorder, Simulation

STACK_NAMES = ("default", "p-rate/iva-pi", "pd", "mpc")
_PAPER_CONFIGS = {
    "p-rate/iva-pi": StackConfig(attitude_law=AttitudeLaw.P_RATE, rate_law=RateLaw.IVA_PI),
    "pd": StackConfig(attitude_law=AttitudeLaw.PD),
    "mpc": StackConfig(attitude_law=AttitudeLaw.MPC),
}
TRAJECTORIES = ("helix", "takeoff-hover-land")

LOC_TILT_RAD = math.radians(60.0)
LOC_IMPACT_M_S = 2.0
TURBULENCE_SIGMA_M_S = 2.0
SETTLE_BAND_RAD = math.radians(2.0)
# Sign flips smaller than this are noise, not an overshoot.
OVERSHOOT_DEADBAND_RAD = math.radians(0.5)
HELIX = Helix()
HELIX_TAIL_S = 4.0
THL_END_S = TAKEOFF_HOVER_LAND_WAYPOINTS[-2][0]  # touchdown: the last motion ends here
THL_TAIL_S = 3.0
# ``wind_start=trimmed``: the vehicle hovers this long at the start point in the cell's
# wind before the trajectory starts, as a real vehicle taking off in steady wind would;
# only the trajectory is measured. ``step`` (the default): the wind is switched on at full
# strength at t = 0 on a vehicle trimmed for still air.
WIND_STARTS = ("step", "trimmed")
LEAD_IN_S = 10.0
TARGET_HELIX_RMS_STILL_M = 0.05
TARGET_HELIX_RMS_WIND_M = 0.3
TARGET_STEP_OVERSHOOT = 0.10
STEP_RAD = math.radians(10.0)


@dataclass(frozen=True)
class Cell:
    """One point of the grid: which factor is off nominal, and the plant it gives."""

    factor: str = "nominal"
    level: str = "nominal"
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    voltage_v: float = 12.0
    motor_tau_s: float | None = None  # None: the airframe's own
    wind_m_s: float = 0.0
    turbulence_m_s: float = 0.0
    pulse_scale: float = 1.0
    motor1_thrust_eff: float = 1.0

    @property
    def name(self) -> str:
        return "nominal" if self.factor == "nominal" else f"{self.factor}={self.level}"


def default_grid() -> tuple[Cell, ...]:
    t = TURBULENCE_SIGMA_M_S
    return (
        Cell(),
        Cell("mass", "-20%", mass_scale=0.8),
        Cell("mass", "+20%", mass_scale=1.2),
        Cell("inertia", "-30%", inertia_scale=0.7),
        Cell("inertia", "+30%", inertia_scale=1.3),
        Cell("battery", "10.5V", voltage_v=10.5),
        Cell("battery", "12.6V", voltage_v=12.6),
        Cell("lag", "30ms", motor_tau_s=0.03),
        Cell("lag", "80ms", motor_tau_s=0.08),
        Cell("wind", "5m/s", wind_m_s=5.0, turbulence_m_s=t),
        Cell("wind", "10m/s", wind_m_s=10.0, turbulence_m_s=t),
        Cell("pulses", "x5", pulse_scale=5.0),
        Cell("motor", "70%", motor1_thrust_eff=0.7),
    )


QUICK_CELLS = ("nominal", "motor=dead")
DEAD_MOTOR = Cell("motor", "dead", motor1_thrust_eff=0.0)


def plant_airframe(nominal: Airframe, cell: Cell) -> Airframe:
    ix, iy, iz = nominal.inertia_kg_m2
    k = cell.inertia_scale
    return dataclasses.replace(
        nominal,
        mass_kg=nominal.mass_kg * cell.mass_scale,
        inertia_kg_m2=(ix * k, iy * k, iz * k),
        motor_tau_s=nominal.motor_tau_s if cell.motor_tau_s is None else cell.motor_tau_s,
    )


def build_stack(name: str, airframe: Airframe) -> FlightStack:
    if name == "default":
        return FlightStack(airframe, StackConfig())
    return paper_stack(airframe, _PAPER_CONFIGS[name])


def _environment(cell: Cell, seed: int) -> Environment | None:
    pulses = tuple(
        dataclasses.replace(p, magnitude_nm=p.magnitude_nm * cell.pulse_scale)
        for p in PAPER001_HELIX_DISTURBANCES
    )
    wind = None
    if cell.wind_m_s > 0 or cell.turbulence_m_s > 0:
        wind = Wind(
            (cell.wind_m_s, 0.0, 0.0),
            turbulence_std_m_s=cell.turbulence_m_s,
            rng=np.random.default_rng(seed),
            turbulence_model="dryden",
            altitude_m=5.0,
        )
    if cell.pulse_scale == 0 and wind is None:
        return None
    return Environment(*(pulses if cell.pulse_scale > 0 else ()), wind=wind)


def _reference(trajectory: str) -> tuple[Reference, float, float]:
    """(reference, time its last motion ends [s], flight duration [s])."""
    if trajectory == "helix":
        return HELIX, HELIX.duration_s, HELIX.duration_s + HELIX_TAIL_S
    if trajectory == "takeoff-hover-land":
        return MinJerkPath(TAKEOFF_HOVER_LAND_WAYPOINTS), THL_END_S, THL_END_S + THL_TAIL_S
    raise ScenarioError(f"unknown trajectory {trajectory!r}; choose from {TRAJECTORIES}")


def _settling(t_s: np.ndarray, euler_rad: np.ndarray, t_end_s: float) -> dict[str, Any]:
    """Attitude after the trajectory ends: deviations from the last second's mean."""
    after = t_s >= t_end_s
    e = euler_rad[after]
    tt = t_s[after] - t_end_s
    final = e[tt >= tt[-1] - 1.0].mean(axis=0)
    dev = e - final
    dev[:, 2] = (dev[:, 2] + math.pi) % (2 * math.pi) - math.pi
    late = tt >= 1.0
    settled = bool(late.any() and np.abs(dev[late]).max() <= SETTLE_BAND_RAD)
    overshoots = 0
    for axis in range(3):
        big = dev[np.abs(dev[:, axis]) > OVERSHOOT_DEADBAND_RAD, axis]
        overshoots = max(overshoots, int(np.count_nonzero(np.diff(np.sign(big)))))
    return {
        "settled_within_1s": settled,
        "max_deviation_after_1s_rad": float(np.abs(dev[late]).max()) if late.any() else None,
        "overshoots": overshoots,
    }


def run_cell(
    nominal: Airframe,
    stack_name: str,
    trajectory: str,
    cell: Cell,
    seed: int = 0,
    lead_in_s: float = 0.0,
) -> dict[str, Any]:
    """Fly one stack on one trajectory in one cell; plain metrics out. ``lead_in_s``: hover
    that long at the start point first (see ``WIND_STARTS``); the metrics start after it,
    the loss-of-control flag covers the whole flight."""
    if not (math.isfinite(lead_in_s) and lead_in_s >= 0.0):
        raise ScenarioError(f"lead_in_s must be finite and >= 0, got {lead_in_s}")
    traj_ref, traj_end_s, traj_duration_s = _reference(trajectory)

    def ref(t_s: float) -> Any:
        return traj_ref(max(0.0, t_s - lead_in_s))

    t_end_s, duration_s = traj_end_s + lead_in_s, traj_duration_s + lead_in_s
    plant = Plant(plant_airframe(nominal, cell), BatteryConfig(fixed_voltage_v=cell.voltage_v))
    stack = build_stack(stack_name, nominal)

    def law(t_s: float, est: VehicleEstimate) -> np.ndarray:
        r = ref(t_s)
        sp = TrajectorySetpoint(
            r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2, r.yaw_rad, r.yaw_rate_rad_s
        )
        return stack.update(est, sp)

    start = ref(0.0).pos_ned_m
    state0 = plant.hover_state((float(start[0]), float(start[1]), float(start[2])))
    # Thrust ∝ w², so a rotor at thrust efficiency η turns at √η of its commanded speed.
    health = np.ones(4)
    health[0] = math.sqrt(cell.motor1_thrust_eff)
    rates = Rates()
    sim = Simulation(plant, law, state0, _environment(cell, seed), rates=rates, motor_health=health)
    rec = Recorder(round(duration_s * 1e6) // rates.control_period_us)
    # A diverged state is a loss of control, reported below, not an error.
    with np.errstate(all="ignore"), contextlib.suppress(ValueError, ArithmeticError):
        sim.run_for(duration_s, rec)
    whole = rec.trimmed()
    finite = bool(np.all(np.isfinite(whole.state))) and len(whole.t_s) > 0
    if not finite:
        return {"loss_of_control": True, "diverged": True}
    q_all = whole.state[:, I_QUAT]
    tilt_all = np.arccos(np.clip(1.0 - 2.0 * (q_all[:, 1] ** 2 + q_all[:, 2] ** 2), -1.0, 1.0))
    lost_in_lead_in = bool(tilt_all[whole.t_s < lead_in_s].max(initial=0.0) > LOC_TILT_RAD)
    keep = whole.t_s >= lead_in_s
    r = Recorder(0)
    r.t_s, r.state = whole.t_s[keep], whole.state[keep]
    pos = r.state[:, I_POS]
    refs = np.array([ref(float(t)).pos_ned_m for t in r.t_s])
    err = np.linalg.norm(pos - refs, axis=1)
    q = r.state[:, I_QUAT]
    # Tilt: angle between body z and vertical, from the quaternion directly.
    cos_tilt = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    tilt = np.arccos(np.clip(cos_tilt, -1.0, 1.0))
    vel_d = r.state[:, I_VEL][:, 2]
    ground = plant.ground_down_m if plant.ground_down_m is not None else math.inf
    on_ground = pos[:, 2] >= ground - 1e-6
    touch = np.flatnonzero(~on_ground[:-1] & on_ground[1:])
    impact = float(vel_d[touch].max()) if touch.size else 0.0
    max_tilt = float(tilt.max())
    euler = np.array([quat_to_euler(qq) for qq in q])
    out: dict[str, Any] = {
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "max_error_m": float(err.max()),
        "max_tilt_deg": math.degrees(max_tilt),
        "impact_speed_m_s": impact,
        "loss_of_control": bool(
            max_tilt > LOC_TILT_RAD or impact > LOC_IMPACT_M_S or lost_in_lead_in
        ),
        "diverged": False,
    }
    out.update(_settling(r.t_s, euler, t_end_s))
    return out


def attitude_step(nominal: Airframe, stack_name: str) -> dict[str, float]:
    """A 10° roll step from hover on the nonlinear plant, free space, 12 V."""
    plant = Plant(nominal, BatteryConfig(fixed_voltage_v=nominal.nominal_voltage_v), None)
    stack = build_stack(stack_name, nominal)
    thrust_01 = nominal.weight_n / nominal.max_thrust_n()
    t_step_s = 0.2
    q_level = np.array(euler_to_quat(0.0, 0.0, 0.0))
    q_step = np.array(euler_to_quat(STEP_RAD, 0.0, 0.0))

    def law(t_s: float, est: VehicleEstimate) -> np.ndarray:
        q = q_step if t_s >= t_step_s else q_level
        return stack.update(est, AttitudeSetpoint(q, thrust_01 / math.cos(STEP_RAD), 0.0))

    rates = Rates()
    sim = Simulation(plant, law, plant.hover_state((0.0, 0.0, -50.0)), rates=rates)
    rec = Recorder(round(2.5e6) // rates.control_period_us)
    sim.run_for(2.5, rec)
    r = rec.trimmed()
    roll = np.array([quat_to_euler(qq)[0] for qq in r.state[:, I_QUAT]])
    after = r.t_s >= t_step_s
    over = max(0.0, (roll[after].max() - STEP_RAD) / STEP_RAD)
    outside = np.flatnonzero(np.abs(roll[after] - STEP_RAD) > 0.05 * STEP_RAD)
    t_after = r.t_s[after] - t_step_s
    settle = float(t_after[outside[-1]]) if outside.size else 0.0
    return {"overshoot": float(over), "settling_5pct_s": settle}


def _selected(cfg: ScenarioConfig) -> tuple[tuple[str, ...], tuple[str, ...], tuple[Cell, ...]]:
    def names(key: str, known: tuple[str, ...], default: tuple[str, ...]) -> tuple[str, ...]:
        raw = cfg.options.get(key)
        if raw is None:
            return default
        got = tuple(s.strip() for s in str(raw).split(",") if s.strip())
        bad = [n for n in got if n not in known]
        if bad or not got:
            raise ScenarioError(f"option {key}={raw!r}: choose a comma list from {known}")
        return got

    quick = str(cfg.options.get("quick", "0")).lower() in ("1", "true", "yes")
    grid = {c.name: c for c in (*default_grid(), DEAD_MOTOR)}
    cell_names = names(
        "cells", tuple(grid), QUICK_CELLS if quick else tuple(c.name for c in default_grid())
    )
    stacks = names("stacks", STACK_NAMES, ("default",) if quick else STACK_NAMES)
    trajs = names("trajectories", TRAJECTORIES, ("helix",) if quick else TRAJECTORIES)
    return stacks, trajs, tuple(grid[n] for n in cell_names)


def _lead_in_s(cfg: ScenarioConfig) -> float:
    start = str(cfg.options.get("wind_start", "step"))
    if start not in WIND_STARTS:
        raise ScenarioError(f"option wind_start={start!r}: choose from {WIND_STARTS}")
    return LEAD_IN_S if start == "trimmed" else 0.0


def _targets(cells: dict[str, dict[str, Any]], step: dict[str, float] | None) -> dict[str, Any]:
    """The default stack's targets, each None when this run did not measure it."""
    d = {k: v for k, v in cells.items() if k.startswith("default|")}
    out: dict[str, Any] = {}
    if d:
        kept = [k for k, m in d.items() if "motor=dead" not in k and not m["loss_of_control"]]
        lost = [k for k, m in d.items() if "motor=dead" not in k and m["loss_of_control"]]
        out["control_kept_every_cell"] = {"pass": not lost, "lost": lost, "kept": len(kept)}
    nominal = d.get("default|helix|nominal")
    if nominal is not None and "rms_error_m" in nominal:
        rms = nominal["rms_error_m"]
        out["helix_rms_still_air_m"] = {"value": rms, "pass": rms <= TARGET_HELIX_RMS_STILL_M}
    windy = d.get("default|helix|wind=10m/s")
    if windy is not None and "rms_error_m" in windy:
        rms = windy["rms_error_m"]
        out["helix_rms_wind10_turb2_m"] = {"value": rms, "pass": rms <= TARGET_HELIX_RMS_WIND_M}
    if step is not None:
        out["attitude_step_10deg_overshoot"] = {
            "value": step["overshoot"],
            "pass": step["overshoot"] <= TARGET_STEP_OVERSHOOT,
        }
    settle = {
        k: m
        for k, m in d.items()
        if "settled_within_1s" in m and "motor=dead" not in k and not m["loss_of_control"]
    }
    if settle:
        bad = [
            k for k, m in settle.items() if not (m["settled_within_1s"] and m["overshoots"] <= 1)
        ]
        out["settles_1s_one_overshoot"] = {"pass": not bad, "failing": bad}
    return out


def run_robustness(cfg: ScenarioConfig) -> ScenarioResult:
    af = scenario_airframe(cfg, "default")
    stacks, trajs, cells = _selected(cfg)
    lead_in_s = _lead_in_s(cfg)
    results: dict[str, dict[str, Any]] = {}
    simulated = 0.0
    for stack in stacks:
        for traj in trajs:
            for cell in cells:
                results[f"{stack}|{traj}|{cell.name}"] = run_cell(
                    af, stack, traj, cell, cfg.seed, lead_in_s
                )
                simulated += _reference(traj)[2] + lead_in_s
    step = attitude_step(af, "default") if "default" in stacks else None
    metrics: dict[str, Any] = {
        "grid": "one-factor-at-a-time around nominal",
        "wind_start": "trimmed" if lead_in_s > 0 else "step",
        "cells": results,
        "targets": _targets(results, step),
    }
    if step is not None:
        metrics["attitude_step_10deg"] = {"default": step}
    return ScenarioResult(
        scenario="robustness",
        duration_s=simulated,
        final_state=final_state_dict(np.zeros(18)),
        metrics=metrics,
        tables={"robustness": robustness_table(results), "targets": targets_table(metrics)},
    )


def robustness_table(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| stack | trajectory | cell | RMS [m] | max [m] | max tilt [°] | impact [m/s] "
        "| LOC | settled 1 s | overshoots |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, m in results.items():
        stack, traj, cell = key.split("|")
        if m.get("diverged"):
            lines.append(f"| {stack} | {traj} | {cell} | diverged | | | | yes | | |")
            continue
        lines.append(
            f"| {stack} | {traj} | {cell} | {m['rms_error_m']:.3f} | {m['max_error_m']:.3f} "
            f"| {m['max_tilt_deg']:.1f} | {m['impact_speed_m_s']:.2f} "
            f"| {'yes' if m['loss_of_control'] else 'no'} "
            f"| {'yes' if m['settled_within_1s'] else 'no'} | {m['overshoots']} |"
        )
    return "\n".join(lines)


def targets_table(metrics: dict[str, Any]) -> str:
    lines = ["| default-stack target | measured | pass |", "|---|---|---|"]
    for name, t in metrics["targets"].items():
        if "value" in t:
            shown = f"{t['value']:.4g}"
        else:
            shown = ", ".join(t.get("lost", t.get("failing", []))) or "all cells"
        lines.append(f"| {name} | {shown} | {'PASS' if t['pass'] else 'FAIL'} |")
    return "\n".join(lines)


def plot_robustness(result: ScenarioResult, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    cells: dict[str, dict[str, Any]] = result.metrics["cells"]
    keys = [k.split("|") for k in cells]
    stacks = list(dict.fromkeys(k[0] for k in keys))
    trajs = list(dict.fromkeys(k[1] for k in keys))
    cell_names = list(dict.fromkeys(k[2] for k in keys))
    written: list[Path] = []
    for traj in trajs:
        for metric, label in (("rms_error_m", "RMS error [m]"), ("max_tilt_deg", "max tilt [°]")):
            grid = np.full((len(stacks), len(cell_names)), np.nan)
            loc = np.zeros_like(grid, dtype=bool)
            for i, s in enumerate(stacks):
                for j, c in enumerate(cell_names):
                    m = cells.get(f"{s}|{traj}|{c}")
                    if m is None:
                        continue
                    loc[i, j] = bool(m["loss_of_control"])
                    if metric in m:
                        grid[i, j] = m[metric]
            fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(cell_names), 1.5 + 0.5 * len(stacks)))
            im = ax.imshow(np.log10(grid) if metric == "rms_error_m" else grid, aspect="auto")
            for i in range(len(stacks)):
                for j in range(len(cell_names)):
                    text = "LOC" if loc[i, j] else f"{grid[i, j]:.3g}"
                    ax.text(j, i, text, ha="center", va="center", fontsize=7, color="w")
            ax.set_xticks(range(len(cell_names)), cell_names, rotation=45, ha="right", fontsize=8)
            ax.set_yticks(range(len(stacks)), stacks, fontsize=8)
            fig.colorbar(im, ax=ax, label=("log10 " if metric == "rms_error_m" else "") + label)
            ax.set_title(f"robustness, {traj}: {label}")
            fig.tight_layout()
            path = out_dir / f"robustness-{traj}-{metric}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    table = out_dir / "robustness.md"
    table.write_text(
        "\n\n".join([result.tables["targets"], result.tables["robustness"]]) + "\n",
        encoding="utf-8",
    )
    return [table, *written]


register(
    Scenario(
        "robustness",
        "every stack over a one-factor-at-a-time perturbation grid; default-stack targets",
        float(len(default_grid()) * len(STACK_NAMES))
        * (HELIX.duration_s + HELIX_TAIL_S + THL_END_S + THL_TAIL_S),
        run_robustness,
        plot_robustness,
    )
)
