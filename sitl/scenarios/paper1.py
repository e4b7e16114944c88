"""Paper 000 (Zubowicz et al.) experiments on the nonlinear plant with the motor lag.

* ``paper1-rate-step``: a step of ``step_rad_s`` (default 0.5 rad/s) in one body rate
  (ω_x, ω_y, ω_z FRD = the paper's r1..r3) at a time, from hover, thrust r0 held at the
  hover fraction, for each rate controller at a fixed 12 V and 11 V. Overshoot and
  5 % settling time (``controllers.design.step_metrics``) per controller, voltage, axis.
* ``paper1-table2``: the paper's Table 2: ℓ1/ℓ2 of the rate errors e1..e3 and ℓ1/ℓ2/ℓ∞
  of the PPM commands u1..u4 over a deterministic sequence of rate doublets
  (``REFERENCE_SEQUENCE``), for the proposed controller at 12 V (Scen 1) and 11 V
  (Scen 2) and the classical PID at 12 V. Norm definitions: ``signal_norms``.

Everything is open loop above the rate loop (no attitude or altitude hold), as in the
paper's rate-control experiments, so the vehicle drifts in altitude; it flies in free
space (no ground) to keep the rate dynamics unobstructed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.airframe import Airframe
from controllers.design import paper_design, paper_tuned_gains, spec_rate_gains, step_metrics
from controllers.rate import RateGains
from controllers.setpoints import RateSetpoint, VehicleEstimate
from controllers.stack import FlightStack, RateLaw, StackConfig
from sitl.plant import I_RATE, BatteryConfig, Plant
from sitl.scenarios.base import (
    AIRFRAME_OPTION_PREFIX,
    PAPER_AIRFRAME_NAME,
    Scenario,
    ScenarioConfig,
    ScenarioError,
    ScenarioResult,
    airframe_from_options,
    airframe_option_names,
    final_state_dict,
    register,
    scenario_airframe,
)
from sitl.scenarios.plotting import plot_series
from sitl.scenarios.stacks import paper_stack
from sitl.sim import EstimateSource, Rates, Recorder, Simulation

AXES = ("roll", "pitch", "yaw")
VOLTAGES_V: dict[str, float] = {"12V": 12.0, "11V": 11.0}
# paper-ctg: IVA-PI with paper 000's design-stage gains (Table 1 CTG = DTG); paper-dtgt: its
# gains tuned on the plant (Table 1 DTGT).
CONTROLLERS = ("iva-pi", "pid", "paper-ctg", "paper-dtgt")
# The name paper-ctg had before the tuned column was added; sweep specs may still use it.
CONTROLLER_ALIASES = {"paper-gains": "paper-ctg"}
DEFAULT_STEP_RAD_S = 0.5
STEP_AT_S = 0.5
START_POS_NED_M = (0.0, 0.0, -50.0)
# Paper 000 §5.1 specification the proposed controller is designed to.
SPEC_OVERSHOOT_PCT = 2.0
SPEC_SETTLING_S = 1.0


def paper_rate_gains(airframe: Airframe, ts_s: float = 0.004, *, tuned: bool = False) -> RateGains:
    """IVA-PI with the paper's ζ = 1, Ω = 3 rad/s, b = 1 design (its Table 1 CTG column,
    the design stage), or with ``tuned`` its DTGT column; default output limits."""
    if tuned:
        gains = [paper_tuned_gains(airframe, axis, ts_s) for axis in range(3)]
    else:
        gains = [(d.kp, d.ki) for d in (paper_design(airframe, a, ts_s) for a in range(3))]
    limits = spec_rate_gains(airframe, ts_s).u_max
    return RateGains(
        kp=(gains[0][0], gains[1][0], gains[2][0]),
        ki=(gains[0][1], gains[1][1], gains[2][1]),
        u_max=limits,
        setpoint_weight=(1.0, 1.0, 1.0),
        ts_s=ts_s,
    )


def make_rate_stack(airframe: Airframe, controller: str) -> FlightStack:
    if controller == "iva-pi":
        return paper_stack(airframe, StackConfig(rate_law=RateLaw.IVA_PI))
    if controller == "pid":
        return paper_stack(airframe, StackConfig(rate_law=RateLaw.PID))
    controller = CONTROLLER_ALIASES.get(controller, controller)
    if controller in ("paper-ctg", "paper-dtgt"):
        return FlightStack(
            airframe,
            StackConfig(rate_law=RateLaw.IVA_PI, voltage_compensation=False),
            rate_gains=paper_rate_gains(airframe, tuned=controller == "paper-dtgt"),
        )
    raise ScenarioError(f"unknown rate controller {controller!r}; choose from {CONTROLLERS}")


def hover_thrust_01(airframe: Airframe) -> float:
    """r0 that holds the weight at nominal voltage (the paper's operating point P_op)."""
    return airframe.weight_n / airframe.max_thrust_n()


class RateReference:
    """Piecewise-constant body-rate reference: (t_start_s, t_end_s, rate_frd_rad_s)."""

    def __init__(self, pieces: list[tuple[float, float, tuple[float, float, float]]]) -> None:
        self.pieces = [(a, b, np.asarray(r, dtype=float)) for a, b, r in pieces]
        self._zero = np.zeros(3)

    def __call__(self, t_s: float) -> np.ndarray:
        for a, b, r in self.pieces:
            if a <= t_s < b:
                return r
        return self._zero

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        return np.array([self(float(t)) for t in t_s])


@dataclass
class RateFlight:
    t_s: np.ndarray
    rate_frd_rad_s: np.ndarray
    rate_ref_frd_rad_s: np.ndarray
    cmd_unit: np.ndarray
    final_state: np.ndarray


def fly_rates(
    airframe: Airframe,
    controller: str,
    voltage_v: float,
    ref: RateReference,
    duration_s: float,
    plant_airframe: Airframe | None = None,
    thrust_01: float | None = None,
    source: str = "truth",
    seed: int = 0,
) -> RateFlight:
    """Fly a rate reference from hover at a fixed battery voltage, r0 = hover fraction
    unless ``thrust_01`` gives another collective (the vehicle then climbs or sinks; the
    rate loop runs at that operating point of the motors).

    The controller is designed on ``airframe``; the plant flies ``plant_airframe``
    (default: the same), which is how a robustness check keeps the design fixed.
    ``source="ekf"`` flies on the sensors (seeded by ``seed``) and a converged filter.
    """
    plant_af = airframe if plant_airframe is None else plant_airframe
    plant = Plant(plant_af, BatteryConfig(fixed_voltage_v=voltage_v), ground_down_m=None)
    stack = make_rate_stack(airframe, controller)
    # The thrust the controller's own model says carries the actual weight.
    r0 = plant_af.weight_n / airframe.max_thrust_n() if thrust_01 is None else thrust_01

    def law(t_s: float, est: VehicleEstimate) -> np.ndarray:
        return stack.update(est, RateSetpoint(r0, ref(t_s)))

    rates = Rates()
    state0 = plant.hover_state(START_POS_NED_M)
    sim = Simulation(
        plant, law, state0, rates=rates, estimate_source=filter_source(source, plant, state0, seed)
    )
    rec = Recorder(round(duration_s * 1e6) // rates.control_period_us)
    sim.run_for(duration_s, rec)
    r = rec.trimmed()
    return RateFlight(r.t_s, r.state[:, I_RATE], ref.sample(r.t_s), r.cmd_unit, sim.state)


def _option_float(cfg: ScenarioConfig, key: str, default: float, lo: float, hi: float) -> float:
    raw = cfg.options.get(key)
    if raw is None:
        return default
    try:
        value = float(raw)
    except (TypeError, ValueError):
        raise ScenarioError(f"option {key}={raw!r} is not a number") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ScenarioError(f"option {key}={value} must lie in [{lo}, {hi}]")
    return value


SOURCES = ("truth", "ekf")


def option_source(cfg: ScenarioConfig) -> str:
    """What the flight stack flies on: ``truth`` (default, the reported figures) or ``ekf``."""
    source = str(cfg.options.get("source", "truth"))
    if source not in SOURCES:
        raise ScenarioError(f"option source={source!r}: choose one of {SOURCES}")
    return source


def filter_source(
    source: str, plant: Plant, state0: np.ndarray, seed: int
) -> EstimateSource | None:
    """None on the truth; for ``ekf`` seeded sensors and a filter converged on ``state0``."""
    if source == "truth":
        return None
    # Imported here: a flight on the truth never loads the filter's compiled kernels.
    from sitl.estimation.navigator import estimate_source_option

    return estimate_source_option(source, plant, state0, seed, Rates().control_period_us * 1e-6)


def _option_controllers(cfg: ScenarioConfig) -> tuple[str, ...]:
    raw = cfg.options.get("controllers")
    if raw is None:
        return CONTROLLERS
    names = tuple(
        CONTROLLER_ALIASES.get(s.strip(), s.strip()) for s in str(raw).split(",") if s.strip()
    )
    bad = [n for n in names if n not in CONTROLLERS]
    if bad or not names:
        raise ScenarioError(f"option controllers={raw!r}: choose a comma list from {CONTROLLERS}")
    return names


# ================================ paper1-rate-step ===================================


def run_rate_step(cfg: ScenarioConfig) -> ScenarioResult:
    af = scenario_airframe(cfg, PAPER_AIRFRAME_NAME)
    step = _option_float(cfg, "step_rad_s", DEFAULT_STEP_RAD_S, 0.01, 5.0)
    # The collective the steps are flown at: hover by default; far from hover (a heavy
    # payload, a fast climb) is where the inverse actuator model and the tangent PID differ.
    thrust_01 = (
        _option_float(cfg, "thrust_01", math.nan, 0.05, 0.95)
        if "thrust_01" in cfg.options
        else None
    )
    controllers = _option_controllers(cfg)
    source = option_source(cfg)
    if cfg.duration_s <= STEP_AT_S + 0.1:
        raise ScenarioError(f"duration must exceed {STEP_AT_S + 0.1} s (the step is at 0.5 s)")
    metrics: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    series: dict[str, np.ndarray] = {}
    final = np.zeros(18)
    for ctrl in controllers:
        metrics[ctrl] = {}
        for vname, volts in VOLTAGES_V.items():
            metrics[ctrl][vname] = {}
            for axis, aname in enumerate(AXES):
                rate = [0.0, 0.0, 0.0]
                rate[axis] = step
                ref = RateReference([(STEP_AT_S, math.inf, (rate[0], rate[1], rate[2]))])
                fl = fly_rates(af, ctrl, volts, ref, cfg.duration_s, thrust_01=thrust_01,
                               source=source, seed=cfg.seed)  # fmt: skip
                after = fl.t_s >= STEP_AT_S
                t_rel = fl.t_s[after] - STEP_AT_S
                y = fl.rate_frd_rad_s[after, axis]
                sm = step_metrics(t_rel, y, final_value=step)
                others = [i for i in range(3) if i != axis]
                metrics[ctrl][vname][aname] = {
                    "overshoot_pct": sm.overshoot_pct,
                    "settling_time_s": sm.settling_5pct_s,
                    "final_error_pct": float(abs(y[-1] - step) / step * 100.0),
                    "peak_cross_axis_rad_s": float(np.abs(fl.rate_frd_rad_s[:, others]).max()),
                }
                series[f"{ctrl}/{vname}/{aname}"] = fl.rate_frd_rad_s[:, axis]
                series["t_s"] = fl.t_s
                final = fl.final_state
    spec: dict[str, bool] = {}
    for ctrl in controllers:
        spec[ctrl] = all(
            m["overshoot_pct"] <= SPEC_OVERSHOOT_PCT and m["settling_time_s"] <= SPEC_SETTLING_S
            for per_v in metrics[ctrl].values()
            for m in per_v.values()
        )
    result_metrics: dict[str, object] = dict(metrics)
    result_metrics["step_rad_s"] = step
    result_metrics["meets_spec_2pct_1s"] = spec
    return ScenarioResult(
        scenario="paper1-rate-step",
        duration_s=cfg.duration_s,
        final_state=final_state_dict(final),
        metrics=result_metrics,
        series=series,
        tables={"rate-step": rate_step_table(metrics)},
    )


def rate_step_table(metrics: dict[str, dict[str, dict[str, dict[str, float]]]]) -> str:
    lines = [
        "| controller | battery | " + " | ".join(f"{a} P.O. / T_s5%" for a in AXES) + " |",
        "|---|---|" + "---|" * len(AXES),
    ]
    for ctrl, per_v in metrics.items():
        for vname, per_axis in per_v.items():
            cells = [
                f"{per_axis[a]['overshoot_pct']:.2f} % / {per_axis[a]['settling_time_s']:.3f} s"
                for a in AXES
            ]
            lines.append(f"| {ctrl} | {vname} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_rate_step(result: ScenarioResult, out_dir: Path) -> list[Path]:
    s = result.series
    t = s["t_s"]
    step = float(result.metrics["step_rad_s"])
    ctrls = [c for c in CONTROLLERS if f"{c}/12V/roll" in s]
    ref = np.where(t >= STEP_AT_S, step, 0.0)
    paths = []
    for vname in VOLTAGES_V:
        panels = []
        for aname in AXES:
            lines = {c: s[f"{c}/{vname}/{aname}"] for c in ctrls}
            lines["ref"] = ref
            panels.append((f"{aname} rate [rad/s]", lines))
        paths.append(
            plot_series(
                out_dir,
                f"paper1-rate-step-{vname}.png",
                t,
                panels,
                title=f"paper 000 rate steps at {vname}",
            )
        )
    return paths


# ================================= paper1-rate-spec ==================================

RATE_SPEC_OPTIONS = ("controller", "voltage_v", "step_rad_s", *airframe_option_names())


def run_rate_spec(cfg: ScenarioConfig) -> ScenarioResult:
    """Paper 000's §5.1 specification for one controller, one airframe, one battery voltage.

    The controller is designed on paper 000's airframe (the scenario's airframe, by default
    the ``paper000`` preset whose specification this is) and flies that airframe changed by
    the ``airframe.*`` options at the fixed ``voltage_v``: the question a robustness sweep
    asks. Metrics are flat scalars (one sweep column each).
    """
    design_af = scenario_airframe(cfg, PAPER_AIRFRAME_NAME)
    unknown = sorted(set(cfg.options) - set(RATE_SPEC_OPTIONS))
    if unknown:
        raise ScenarioError(
            f"paper1-rate-spec: unknown option {unknown[0]!r}; options: controller, voltage_v, "
            f"step_rad_s, {AIRFRAME_OPTION_PREFIX}*"
        )
    plant_af = airframe_from_options(cfg.options, base=design_af)
    controller = str(cfg.options.get("controller", "iva-pi"))
    controller = CONTROLLER_ALIASES.get(controller, controller)
    if controller not in CONTROLLERS:
        raise ScenarioError(f"option controller={controller!r}: choose one of {CONTROLLERS}")
    volts = _option_float(cfg, "voltage_v", design_af.nominal_voltage_v, 1.0, 60.0)
    step = _option_float(cfg, "step_rad_s", DEFAULT_STEP_RAD_S, 0.01, 5.0)
    if cfg.duration_s <= STEP_AT_S + 0.1:
        raise ScenarioError(f"duration must exceed {STEP_AT_S + 0.1} s (the step is at 0.5 s)")
    metrics: dict[str, object] = {}
    series: dict[str, np.ndarray] = {}
    final = np.zeros(18)
    overshoots: list[float] = []
    settlings: list[float] = []
    for axis, aname in enumerate(AXES):
        rate = [0.0, 0.0, 0.0]
        rate[axis] = step
        ref = RateReference([(STEP_AT_S, math.inf, (rate[0], rate[1], rate[2]))])
        fl = fly_rates(design_af, controller, volts, ref, cfg.duration_s, plant_airframe=plant_af)
        after = fl.t_s >= STEP_AT_S
        y = fl.rate_frd_rad_s[after, axis]
        sm = step_metrics(fl.t_s[after] - STEP_AT_S, y, final_value=step)
        others = [i for i in range(3) if i != axis]
        metrics[f"{aname}_overshoot_pct"] = sm.overshoot_pct
        metrics[f"{aname}_settling_time_s"] = sm.settling_5pct_s
        metrics[f"{aname}_final_error_pct"] = float(abs(y[-1] - step) / step * 100.0)
        metrics[f"{aname}_peak_cross_axis_rad_s"] = float(
            np.abs(fl.rate_frd_rad_s[:, others]).max()
        )
        overshoots.append(sm.overshoot_pct)
        settlings.append(sm.settling_5pct_s)
        series["t_s"] = fl.t_s
        series[f"{aname}"] = fl.rate_frd_rad_s[:, axis]
        final = fl.final_state
    metrics["worst_overshoot_pct"] = max(overshoots)
    metrics["worst_settling_time_s"] = max(settlings)
    metrics["meets_spec"] = (
        max(overshoots) <= SPEC_OVERSHOOT_PCT and max(settlings) <= SPEC_SETTLING_S
    )
    return ScenarioResult(
        scenario="paper1-rate-spec",
        duration_s=cfg.duration_s,
        final_state=final_state_dict(final),
        metrics=metrics,
        series=series,
    )


def plot_rate_spec(result: ScenarioResult, out_dir: Path) -> list[Path]:
    s = result.series
    t = s["t_s"]
    panels = [(f"{a} rate [rad/s]", {a: s[a]}) for a in AXES]
    return [plot_series(out_dir, "paper1-rate-spec.png", t, panels, title="paper 000 spec check")]


# ================================= paper1-table2 =====================================

DOUBLET_RAD_S = 0.5
# (start, end, rate FRD): a doublet per axis (+ then −, so the attitude returns), then
# all three together; single axes while the others are held at zero (paper Fig. 7-9).
REFERENCE_SEQUENCE: list[tuple[float, float, tuple[float, float, float]]] = [
    (1.0, 2.0, (DOUBLET_RAD_S, 0.0, 0.0)),
    (2.0, 3.0, (-DOUBLET_RAD_S, 0.0, 0.0)),
    (5.0, 6.0, (0.0, DOUBLET_RAD_S, 0.0)),
    (6.0, 7.0, (0.0, -DOUBLET_RAD_S, 0.0)),
    (9.0, 10.0, (0.0, 0.0, DOUBLET_RAD_S)),
    (10.0, 11.0, (0.0, 0.0, -DOUBLET_RAD_S)),
    (13.0, 14.0, (DOUBLET_RAD_S, DOUBLET_RAD_S, DOUBLET_RAD_S)),
    (14.0, 15.0, (-DOUBLET_RAD_S, -DOUBLET_RAD_S, -DOUBLET_RAD_S)),
]
TABLE2_CASES: dict[str, tuple[str, float]] = {
    "Scen 1": ("iva-pi", 12.0),
    "Scen 2": ("iva-pi", 11.0),
    "PID": ("pid", 12.0),
}
# Paper 000 Table 2 as printed: e1..e3 (ℓ1, ℓ2), u1..u4 (ℓ1, ℓ2, ℓ∞).
PAPER_TABLE2: dict[str, list[float]] = {
    "Scen 1": [
        1.1,
        9.6,
        1.5,
        12,
        2.3,
        20,
        36,
        4.7e3,
        3.5e2,
        49,
        6.9e3,
        3.4e2,
        45,
        1.0e4,
        5.5e2,
        45,
        6.0e3,
        3.4e2,
    ],
    "Scen 2": [
        1.3,
        11,
        1.7,
        13,
        2.6,
        23,
        41,
        5.3e3,
        3.5e2,
        54,
        7.6e3,
        3.3e2,
        50,
        1.1e4,
        5.5e2,
        49,
        6.5e3,
        3.3e2,
    ],
    "PID": [
        1.1,
        9.8,
        1.7,
        13,
        2.4,
        20,
        35,
        4.1e3,
        2.3e2,
        48,
        6.4e3,
        2.5e2,
        40,
        5.7e3,
        2.4e2,
        44,
        5.0e3,
        2.4e2,
    ],
}


def signal_norms(x: np.ndarray, ts_s: float) -> dict[str, float]:
    """Time-scaled discrete norms of a sampled signal x_k (one per control tick).

    ℓ1 = Ts·Σ|x_k| and ℓ2 = sqrt(Ts·Σx_k²) approximate the L1 and L2 norms of the
    continuous signal, so they do not depend on the sample rate; ℓ∞ = max|x_k|.
    """
    a = np.abs(np.asarray(x, dtype=float))
    return {
        "l1": float(ts_s * a.sum()),
        "l2": float(math.sqrt(ts_s * float(np.sum(a * a)))),
        "linf": float(a.max()) if a.size else 0.0,
    }


def run_table2(cfg: ScenarioConfig) -> ScenarioResult:
    af = scenario_airframe(cfg, PAPER_AIRFRAME_NAME)
    ts_s = Rates().control_period_us * 1e-6
    ref = RateReference(REFERENCE_SEQUENCE)
    u_hover = af.hover_command_unit()
    metrics: dict[str, object] = {}
    series: dict[str, np.ndarray] = {}
    final = np.zeros(18)
    source = option_source(cfg)
    for case, (ctrl, volts) in TABLE2_CASES.items():
        fl = fly_rates(af, ctrl, volts, ref, cfg.duration_s, source=source, seed=cfg.seed)
        err = fl.rate_ref_frd_rad_s - fl.rate_frd_rad_s
        du = fl.cmd_unit - u_hover
        row: dict[str, dict[str, float]] = {}
        for i in range(3):
            n = signal_norms(err[:, i], ts_s)
            row[f"e{i + 1}"] = {"l1": n["l1"], "l2": n["l2"]}
        for i in range(4):
            row[f"u{i + 1}"] = signal_norms(du[:, i], ts_s)
        metrics[case] = row
        series["t_s"] = fl.t_s
        series[f"{case}/rate"] = fl.rate_frd_rad_s
        series[f"{case}/cmd"] = fl.cmd_unit
        series["rate_ref"] = fl.rate_ref_frd_rad_s
        final = fl.final_state
    metrics["u_reference_unit"] = u_hover
    metrics["ts_s"] = ts_s
    return ScenarioResult(
        scenario="paper1-table2",
        duration_s=cfg.duration_s,
        final_state=final_state_dict(final),
        metrics=metrics,
        series=series,
        tables={"table2": table2_markdown(metrics)},
    )


def table2_markdown(metrics: dict[str, object]) -> str:
    head = ["e1 ℓ1", "e1 ℓ2", "e2 ℓ1", "e2 ℓ2", "e3 ℓ1", "e3 ℓ2"]
    for i in range(1, 5):
        head += [f"u{i} ℓ1", f"u{i} ℓ2", f"u{i} ℓ∞"]
    lines = ["| case | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for case in TABLE2_CASES:
        row = metrics.get(case)
        if not isinstance(row, dict):
            continue
        vals = []
        for i in range(1, 4):
            vals += [row[f"e{i}"]["l1"], row[f"e{i}"]["l2"]]
        for i in range(1, 5):
            vals += [row[f"u{i}"]["l1"], row[f"u{i}"]["l2"], row[f"u{i}"]["linf"]]
        lines.append(f"| {case} (this plant) | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    for case, vals in PAPER_TABLE2.items():
        lines.append(f"| {case} (paper) | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    return "\n".join(lines)


def plot_table2(result: ScenarioResult, out_dir: Path) -> list[Path]:
    s = result.series
    t = s["t_s"]
    ref = s["rate_ref"]
    cases = [c for c in TABLE2_CASES if f"{c}/rate" in s]
    panels = []
    for i, aname in enumerate(AXES):
        lines = {c: s[f"{c}/rate"][:, i] for c in cases}
        lines["ref"] = ref[:, i]
        panels.append((f"{aname} rate [rad/s]", lines))
    p1 = plot_series(
        out_dir, "paper1-table2-rates.png", t, panels, title="paper 000 Table 2 sequence: rates"
    )
    cmd_panels = [
        (f"u{i + 1} [PPM unit]", {c: s[f"{c}/cmd"][:, i] for c in cases}) for i in range(4)
    ]
    p2 = plot_series(
        out_dir, "paper1-table2-commands.png", t, cmd_panels, title="Table 2 sequence: commands"
    )
    return [p1, p2]


register(
    Scenario(
        "paper1-rate-step",
        "paper 000: 0.5 rad/s body-rate steps per axis, IVA-PI / PID / paper gains, 12 V and 11 V",
        3.0,
        run_rate_step,
        plot_rate_step,
    )
)
register(
    Scenario(
        "paper1-table2",
        "paper 000 Table 2: ℓ-norms of rate errors and commands over rate doublets",
        17.0,
        run_table2,
        plot_table2,
    )
)
register(
    Scenario(
        "paper1-rate-spec",
        "paper 000 spec (≤ 2 % overshoot, ≤ 1 s settling) of one rate controller designed on the "
        "default airframe, flown on an airframe/battery given by options; flat metrics for sweeps",
        3.0,
        run_rate_spec,
        plot_rate_spec,
        options=RATE_SPEC_OPTIONS,
    )
)
