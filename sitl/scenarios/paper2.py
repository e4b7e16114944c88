"""Paper 001 (Bunjaku et al.) §IV experiments: cascade trajectory tracking.

* ``paper2-takeoff-hover-land`` (§IV.A): minimum-jerk segments through
  ``TAKEOFF_HOVER_LAND_WAYPOINTS``: take off from the ground to 5 m, hover, move
  (4, 3) m north-east while yawing to 90°, hover, land on the same spot. Every
  segment is a quintic with zero velocity and acceleration at both ends, so position,
  velocity and acceleration feed-forward are continuous.
* ``paper2-helix`` (§IV.B): ``Helix`` of radius 2 m, 0.5 m climb per turn, 3 turns,
  12 s per turn at cruise, the angular rate brought up and down by 3 s smoothstep
  ramps; the yaw reference is the polar angle of the helix (nose radially out), a
  desired orientation trajectory with its rate as feed-forward (paper Fig. 11). The
  periodic torque pulses ``PAPER001_HELIX_DISTURBANCES`` act on the body.

Stacks compared: PID-PD (``AttitudeLaw.PD``), PID-MPC (``AttitudeLaw.MPC``, the
tuned ``default_mpc_config``) and the PX4-like cascade attitude-P → IVA-PI rate loop.
Errors are over every control tick: 3D position error |p − p_ref| (RMS and max) and
the wrapped yaw error ψ − ψ_ref (RMS and max).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.airframe import Airframe
from controllers.frames import quat_to_euler
from controllers.setpoints import TrajectorySetpoint, VehicleEstimate
from controllers.stack import AttitudeLaw, RateLaw, StackConfig
from controllers.trajectories import Helix, MinJerkPath, Reference, Waypoint
from sitl.environment import PAPER001_HELIX_DISTURBANCES, Environment
from sitl.plant import I_POS, I_QUAT, BatteryConfig, Plant
from sitl.scenarios.base import (
    PAPER_AIRFRAME_NAME,
    Scenario,
    ScenarioConfig,
    ScenarioError,
    ScenarioResult,
    final_state_dict,
    register,
    scenario_airframe,
)
from sitl.scenarios.paper1 import filter_source, option_source
from sitl.scenarios.plotting import plot_path_3d, plot_series
from sitl.scenarios.stacks import paper_stack
from sitl.sim import Rates, Recorder, Simulation

STACKS: dict[str, StackConfig] = {
    "pd": StackConfig(attitude_law=AttitudeLaw.PD),
    "mpc": StackConfig(attitude_law=AttitudeLaw.MPC),
    "p-rate/iva-pi": StackConfig(attitude_law=AttitudeLaw.P_RATE, rate_law=RateLaw.IVA_PI),
}


# (t [s], (north, east, down) [m], yaw [rad]); the vehicle starts on the ground at rest.
TAKEOFF_HOVER_LAND_WAYPOINTS: list[Waypoint] = [
    (0.0, (0.0, 0.0, 0.0), 0.0),
    (1.0, (0.0, 0.0, 0.0), 0.0),
    (6.0, (0.0, 0.0, -5.0), 0.0),
    (8.0, (0.0, 0.0, -5.0), 0.0),
    (16.0, (4.0, 3.0, -5.0), math.pi / 2),
    (19.0, (4.0, 3.0, -5.0), math.pi / 2),
    (25.0, (4.0, 3.0, 0.0), math.pi / 2),
    (26.0, (4.0, 3.0, 0.0), math.pi / 2),
]


@dataclass
class TrackFlight:
    t_s: np.ndarray
    pos_ned_m: np.ndarray
    pos_ref_ned_m: np.ndarray
    yaw_rad: np.ndarray
    yaw_ref_rad: np.ndarray
    final_state: np.ndarray

    def metrics(self) -> dict[str, float]:
        err = np.linalg.norm(self.pos_ned_m - self.pos_ref_ned_m, axis=1)
        yaw_err = (self.yaw_rad - self.yaw_ref_rad + math.pi) % (2.0 * math.pi) - math.pi
        return {
            "rms_error_m": float(np.sqrt(np.mean(err**2))),
            "max_error_m": float(err.max()),
            "yaw_rms_error_rad": float(np.sqrt(np.mean(yaw_err**2))),
            "yaw_max_error_rad": float(np.abs(yaw_err).max()),
        }


def fly_reference(
    airframe: Airframe,
    stack_config: StackConfig,
    ref: Reference,
    duration_s: float,
    state0_pos_ned_m: tuple[float, float, float],
    environment: Environment | None,
    source: str = "truth",
    seed: int = 0,
) -> TrackFlight:
    """Track ``ref`` with a full flight stack at a fixed 12 V, ground at down = 0;
    ``source="ekf"`` flies on the sensors (seeded by ``seed``) and a converged filter."""
    plant = Plant(airframe, BatteryConfig(fixed_voltage_v=airframe.nominal_voltage_v))
    stack = paper_stack(airframe, stack_config)

    def law(t_s: float, est: VehicleEstimate) -> np.ndarray:
        r = ref(t_s)
        sp = TrajectorySetpoint(
            r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2, r.yaw_rad, r.yaw_rate_rad_s
        )
        return stack.update(est, sp)

    rates = Rates()
    state0 = plant.hover_state(state0_pos_ned_m)
    nav = filter_source(source, plant, state0, seed)
    sim = Simulation(plant, law, state0, environment, rates=rates, estimate_source=nav)
    rec = Recorder(round(duration_s * 1e6) // rates.control_period_us)
    sim.run_for(duration_s, rec)
    r = rec.trimmed()
    refs = [ref(float(t)) for t in r.t_s]
    return TrackFlight(
        t_s=r.t_s,
        pos_ned_m=r.state[:, I_POS].copy(),
        pos_ref_ned_m=np.array([x.pos_ned_m for x in refs]),
        yaw_rad=np.array([quat_to_euler(q)[2] for q in r.state[:, I_QUAT]]),
        yaw_ref_rad=np.array([x.yaw_rad for x in refs]),
        final_state=sim.state,
    )


def _option_stacks(cfg: ScenarioConfig) -> tuple[str, ...]:
    raw = cfg.options.get("stacks")
    if raw is None:
        return tuple(STACKS)
    names = tuple(s.strip() for s in str(raw).split(",") if s.strip())
    bad = [n for n in names if n not in STACKS]
    if bad or not names:
        raise ScenarioError(f"option stacks={raw!r}: choose a comma list from {tuple(STACKS)}")
    return names


def _run_tracking(
    cfg: ScenarioConfig,
    name: str,
    ref: Reference,
    start_pos: tuple[float, float, float],
    environment: Environment | None,
) -> ScenarioResult:
    af = scenario_airframe(cfg, PAPER_AIRFRAME_NAME)
    metrics: dict[str, object] = {}
    series: dict[str, np.ndarray] = {}
    final = np.zeros(18)
    source = option_source(cfg)
    for stack in _option_stacks(cfg):
        fl = fly_reference(af, STACKS[stack], ref, cfg.duration_s, start_pos, environment,
                           source=source, seed=cfg.seed)  # fmt: skip
        metrics[stack] = fl.metrics()
        series["t_s"] = fl.t_s
        series["pos_ref_ned_m"] = fl.pos_ref_ned_m
        series["yaw_ref_rad"] = fl.yaw_ref_rad
        series[f"{stack}/pos_ned_m"] = fl.pos_ned_m
        series[f"{stack}/yaw_rad"] = fl.yaw_rad
        final = fl.final_state
    ranked = sorted(
        (k for k, v in metrics.items() if isinstance(v, dict)),
        key=lambda k: metrics[k]["rms_error_m"],  # type: ignore[index]
    )
    metrics["best_stack"] = ranked[0]
    return ScenarioResult(
        scenario=name,
        duration_s=cfg.duration_s,
        final_state=final_state_dict(final),
        metrics=metrics,
        series=series,
        tables={name: tracking_table(metrics)},
    )


def tracking_table(metrics: dict[str, object]) -> str:
    lines = [
        "| stack | RMS 3D error [m] | max 3D error [m] | yaw RMS error [rad] "
        "| yaw max error [rad] |",
        "|---|---|---|---|---|",
    ]
    for stack, m in metrics.items():
        if isinstance(m, dict):
            lines.append(
                f"| {stack} | {m['rms_error_m']:.4f} | {m['max_error_m']:.4f} | "
                f"{m['yaw_rms_error_rad']:.4f} | {m['yaw_max_error_rad']:.4f} |"
            )
    return "\n".join(lines)


def run_takeoff_hover_land(cfg: ScenarioConfig) -> ScenarioResult:
    path = MinJerkPath(TAKEOFF_HOVER_LAND_WAYPOINTS)
    return _run_tracking(cfg, "paper2-takeoff-hover-land", path, (0.0, 0.0, 0.0), None)


HELIX = Helix()
HELIX_EXTRA_S = 4.0


def run_helix(cfg: ScenarioConfig) -> ScenarioResult:
    disturbed = str(cfg.options.get("disturbances", "1")).lower() not in ("0", "false", "no")
    env = Environment(*PAPER001_HELIX_DISTURBANCES) if disturbed else None
    start = HELIX(0.0).pos_ned_m
    result = _run_tracking(
        cfg, "paper2-helix", HELIX, (float(start[0]), float(start[1]), float(start[2])), env
    )
    result.metrics["disturbances"] = disturbed
    return result


def plot_tracking(result: ScenarioResult, out_dir: Path) -> list[Path]:
    s = result.series
    t = s["t_s"]
    ref = s["pos_ref_ned_m"]
    stacks = [k.split("/pos_ned_m")[0] for k in s if k.endswith("/pos_ned_m")]
    name = result.scenario
    paths3d = {st: s[f"{st}/pos_ned_m"] for st in stacks}
    paths3d["ref"] = ref
    out = [plot_path_3d(out_dir, f"{name}-3d.png", paths3d, title=f"{name}: 3D path")]
    panels = []
    for i, axis in enumerate(("north [m]", "east [m]", "down [m]")):
        lines = {st: s[f"{st}/pos_ned_m"][:, i] for st in stacks}
        lines["ref"] = ref[:, i]
        panels.append((axis, lines))
    yaw_lines = {st: np.unwrap(s[f"{st}/yaw_rad"]) for st in stacks}
    yaw_lines["ref"] = np.unwrap(s["yaw_ref_rad"])
    panels.append(("yaw [rad]", yaw_lines))
    err_lines = {st: np.linalg.norm(s[f"{st}/pos_ned_m"] - ref, axis=1) for st in stacks}
    panels.append(("3D error [m]", err_lines))
    out.append(plot_series(out_dir, f"{name}-xyz.png", t, panels, title=f"{name}: tracking"))
    if name == "paper2-helix":
        out.append(_plot_top_view(out_dir, f"{name}-top.png", paths3d))
    return out


def _plot_top_view(out_dir: Path, filename: str, paths_ned_m: dict[str, np.ndarray]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 6))
    for label, p in paths_ned_m.items():
        ax.plot(p[:, 1], p[:, 0], "--" if label == "ref" else "-", label=label, lw=1.2)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("helix, top view")
    fig.tight_layout()
    path = out_dir / filename
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


register(
    Scenario(
        "paper2-takeoff-hover-land",
        "paper 001 §IV.A: take off, hover with x-y move and yaw to 90°, land; PD vs MPC vs P-rate",
        TAKEOFF_HOVER_LAND_WAYPOINTS[-1][0],
        run_takeoff_hover_land,
        plot_tracking,
    )
)
register(
    Scenario(
        "paper2-helix",
        "paper 001 §IV.B: 3-turn helix with periodic torque disturbances; PD vs MPC vs P-rate",
        HELIX.duration_s + HELIX_EXTRA_S,
        run_helix,
        plot_tracking,
    )
)
