"""The papers' scenarios on the navigation filter (``source=ekf``); the truth stays the default."""

from __future__ import annotations

import math

import pytest

from sitl.scenarios import ScenarioConfig, ScenarioError, get_scenario


def test_rate_step_on_the_filter_still_meets_the_iva_pi_spec_and_truth_is_the_default() -> None:
    step = get_scenario("paper1-rate-step")
    opts = {"controllers": "iva-pi"}
    truth = step.run(ScenarioConfig(duration_s=2.0, options=opts))
    default = step.run(ScenarioConfig(duration_s=2.0, options=opts | {"source": "truth"}))
    assert truth.metrics == default.metrics
    ekf = step.run(ScenarioConfig(duration_s=2.0, options=opts | {"source": "ekf"}))
    for axis in ("roll", "pitch", "yaw"):
        m = ekf.metrics["iva-pi"]["12V"][axis]
        # Gyro noise and bias reach the loop: a few percent, not the paper-gains' 19 %.
        assert m["overshoot_pct"] < 3.0 and m["settling_time_s"] < 1.0, (axis, m)


@pytest.mark.parametrize("seed", [1, 4])
def test_take_off_from_the_ground_on_the_filter_tracks_within_its_gps_error(seed: int) -> None:
    # Seed 1 once diverged: the stack tilted the vehicle on the ground, the plant levelled
    # it without a rate the gyro could see, and the filter took off 7 degrees tilted.
    scenario = get_scenario("paper2-takeoff-hover-land")
    result = scenario.run(
        ScenarioConfig(
            scenario.default_duration_s, seed=seed, options={"source": "ekf", "stacks": "mpc"}
        )
    )
    m = result.metrics["mpc"]
    assert m["rms_error_m"] < 1.0 and m["max_error_m"] < 1.5, m
    assert math.isfinite(m["yaw_rms_error_rad"]) and m["yaw_rms_error_rad"] < 0.05, m


def test_an_unknown_source_is_refused_with_the_choices() -> None:
    with pytest.raises(ScenarioError, match=r"source='gps'.*truth.*ekf"):
        get_scenario("paper2-helix").run(ScenarioConfig(duration_s=1.0, options={"source": "gps"}))
