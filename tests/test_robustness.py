"""The robustness campaign measures what it claims, checked by property."""

from __future__ import annotations

import json
import math

import pytest

from controllers.airframe import load_airframe
from sitl.scenarios import ScenarioConfig, ScenarioError, get_scenario
from sitl.scenarios.base import _plain
from sitl.scenarios.robustness import (
    DEAD_MOTOR,
    LEAD_IN_S,
    Cell,
    default_grid,
    plant_airframe,
    run_cell,
)


@pytest.fixture(scope="module")
def quick():
    sc = get_scenario("robustness")
    return sc.run(ScenarioConfig(duration_s=sc.default_duration_s, options={"quick": "1"}))


def test_quick_nominal_keeps_control_and_dead_motor_loses_it(quick) -> None:
    cells = quick.metrics["cells"]
    nominal = cells["default|helix|nominal"]
    dead = cells["default|helix|motor=dead"]
    assert not nominal["loss_of_control"]
    assert nominal["max_tilt_deg"] < 30.0
    assert nominal["rms_error_m"] < 0.5
    assert nominal["max_error_m"] >= nominal["rms_error_m"]
    assert dead["loss_of_control"]
    assert dead["max_tilt_deg"] > 60.0 or dead["impact_speed_m_s"] > 2.0


def test_quick_reports_targets_and_is_json_safe(quick) -> None:
    targets = quick.metrics["targets"]
    # The dead-motor cell is exempt from the keep-control target.
    assert targets["control_kept_every_cell"]["pass"]
    assert "helix_rms_still_air_m" in targets
    step = quick.metrics["attitude_step_10deg"]["default"]
    assert 0.0 <= step["overshoot"] < 1.0
    json.dumps(_plain(quick.metrics))
    assert "PASS" in quick.tables["targets"] or "FAIL" in quick.tables["targets"]


def test_cell_is_pure_function_of_its_config() -> None:
    af = load_airframe("default")
    cell = Cell("wind", "5m/s", wind_m_s=5.0, turbulence_m_s=2.0)
    a = run_cell(af, "default", "takeoff-hover-land", cell, seed=3)
    b = run_cell(af, "default", "takeoff-hover-land", cell, seed=3)
    assert a == b
    assert not a["loss_of_control"]
    # A gentle landing: the impact flag is not tripped by touchdown itself.
    assert a["impact_speed_m_s"] < 2.0


def test_perturbation_reaches_the_plant_only() -> None:
    af = load_airframe("default")
    cell = Cell("mass", "+20%", mass_scale=1.2, inertia_scale=1.3, motor_tau_s=0.08)
    p = plant_airframe(af, cell)
    assert math.isclose(p.mass_kg, 1.2 * af.mass_kg)
    assert math.isclose(p.inertia_kg_m2[2], 1.3 * af.inertia_kg_m2[2])
    assert p.motor_tau_s == 0.08
    assert af.mass_kg == load_airframe("default").mass_kg


def test_grid_is_one_factor_at_a_time() -> None:
    names = [c.name for c in default_grid()]
    assert names[0] == "nominal" and len(names) == len(set(names))
    assert DEAD_MOTOR.name not in names


def test_bad_option_is_a_clear_error() -> None:
    sc = get_scenario("robustness")
    with pytest.raises(ScenarioError, match="stacks"):
        sc.run(ScenarioConfig(duration_s=1.0, options={"stacks": "nope"}))


def test_bad_wind_start_is_a_clear_error() -> None:
    sc = get_scenario("robustness")
    with pytest.raises(ScenarioError, match="wind_start"):
        sc.run(ScenarioConfig(duration_s=1.0, options={"wind_start": "gusty"}))


def test_a_trimmed_start_meets_the_wind_before_the_helix_and_measures_the_helix_only() -> None:
    """Hovering in the wind first, the vehicle starts the helix trimmed: the excursion of a
    wind switched on at full strength at t = 0 is gone from the measured flight."""
    af = load_airframe("default")
    steady = Cell("wind", "10m/s-steady", wind_m_s=10.0)
    step = run_cell(af, "default", "helix", steady, 0)
    trimmed = run_cell(af, "default", "helix", steady, 0, lead_in_s=LEAD_IN_S)
    assert not step["loss_of_control"] and not trimmed["loss_of_control"]
    assert trimmed["max_error_m"] < 0.7 * step["max_error_m"], (trimmed, step)
    assert trimmed["rms_error_m"] < step["rms_error_m"]
    with pytest.raises(ScenarioError, match="lead_in_s"):
        run_cell(af, "default", "helix", steady, 0, lead_in_s=-1.0)
