"""The parameter table: defaults are the flown values, PX4's metadata, parameters.json."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.airframe import DEFAULT_AIRFRAME, Airframe
from controllers.design import default_pid_gains, default_rate_gains
from controllers.frames import quat_to_euler
from controllers.position import default_altitude_gains, default_horizontal_gains
from controllers.rate import hover_tangent_slope_n_per_unit, tangent_rate_gains
from sitl.params import (
    PARAM_TABLE,
    ParamDef,
    ParamStore,
    ParamType,
    SetError,
    json_type_name,
    px4_metadata,
    table_from_px4_metadata,
)
from sitl.params_design import GENERATED_MODULE, design_gain_defaults, generated_source
from sitl.params_designed import DESIGNED_DEFAULTS
from sitl.sim import Rates, Simulation
from sitl.vehicle import SitlVehicle, VehicleConfig

ROOT = Path(__file__).resolve().parents[1]
BY_NAME = {d.name: d for d in PARAM_TABLE}

# -- designed defaults ------------------------------------------------------------------


def test_generated_defaults_are_what_the_design_gives_today():
    # Recomputes the design (scipy): fails while sitl/params_designed.py is stale.
    design_gain_defaults.cache_clear()
    assert design_gain_defaults(DEFAULT_AIRFRAME) == DESIGNED_DEFAULTS
    assert GENERATED_MODULE.read_text(encoding="utf-8") == generated_source()
    for name, value in DESIGNED_DEFAULTS.items():
        assert BY_NAME[name].default == value


def test_the_vehicle_flies_the_table_defaults_and_they_are_the_design():
    v = SitlVehicle()
    iva, want = v.stack.iva_rate.gains, default_rate_gains(DEFAULT_AIRFRAME)
    for got, ref in ((iva.kp, want.kp), (iva.ki, want.ki), (iva.kd, want.kd)):
        assert got == pytest.approx(ref, rel=1e-7, abs=1e-12)  # float32, as MAVLink
    assert (iva.u_max, iva.setpoint_weight, iva.ts_s) == (
        want.u_max,
        want.setpoint_weight,
        want.ts_s,
    )
    pid, want_pid = v.stack.pid_rate.gains, default_pid_gains(DEFAULT_AIRFRAME)
    assert pid.kp == pytest.approx(want_pid.kp, rel=1e-7)
    assert pid.ki == pytest.approx(want_pid.ki, rel=1e-7)
    assert pid.u_max == pytest.approx(want_pid.u_max, rel=1e-12)
    alt, hor = v.stack.position.altitude.gains, v.stack.position.horizontal.gains
    ref_alt, ref_hor = default_altitude_gains(DEFAULT_AIRFRAME), default_horizontal_gains()
    assert (alt.kp_1_s2, alt.ki_1_s3, alt.kd_1_s) == pytest.approx(
        (ref_alt.kp_1_s2, ref_alt.ki_1_s3, ref_alt.kd_1_s), rel=1e-7
    )
    assert (hor.kp_1_s2, hor.ki_1_s3, hor.kd_1_s) == pytest.approx(
        (ref_hor.kp_1_s2, ref_hor.ki_1_s3, ref_hor.kd_1_s), rel=1e-7
    )
    assert hor.tilt_max_rad == pytest.approx(math.radians(BY_NAME["MPC_TILTMAX_AIR"].default))


def test_the_classical_pid_is_the_iva_design_through_the_hover_tangent():
    for af in (DEFAULT_AIRFRAME, Airframe(mass_kg=1.6, inertia_kg_m2=(0.011, 0.012, 0.002))):
        got, want = tangent_rate_gains(af, default_rate_gains(af)), default_pid_gains(af)
        for a, b in ((got.kp, want.kp), (got.ki, want.ki), (got.u_max, want.u_max)):
            assert a == pytest.approx(b, rel=1e-12)
        assert got.setpoint_weight == pytest.approx(want.setpoint_weight, rel=1e-12)


def test_another_airframe_gets_its_own_designed_defaults():
    heavy = Airframe(mass_kg=1.6, inertia_kg_m2=(0.011, 0.012, 0.002))
    v = SitlVehicle(VehicleConfig(airframe=heavy))
    want = default_rate_gains(heavy)
    assert v.params.definition("MC_ROLLRATE_P").default == pytest.approx(want.kp[0], rel=1e-7)
    assert v.params.get("MC_ROLLRATE_P") == pytest.approx(want.kp[0], rel=1e-7)
    assert v.params.get("MC_ROLLRATE_P") != BY_NAME["MC_ROLLRATE_P"].default


def test_the_vehicle_starts_without_importing_the_design_or_the_mpc():
    code = (
        "import sys\n"
        "from sitl.vehicle import SitlVehicle\n"
        "v = SitlVehicle(); v.step()\n"
        "print(sorted(m for m in ('scipy.signal', 'osqp', 'controllers.design') "
        "if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# -- PX4's definitions ------------------------------------------------------------------
# From PX4-Autopilot's parameter definitions (src/modules/*/*params.yaml, module.yaml,
# src/lib/battery): type, min, max (None: PX4 leaves it open), unit.
F, INT = "Float", "Int32"
PX4: dict[str, tuple[str, float | None, float | None, str]] = {
    "MC_ROLLRATE_P": (F, 0.01, 0.5, ""),
    "MC_ROLLRATE_I": (F, 0.0, None, ""),
    "MC_ROLLRATE_D": (F, 0.0, 0.01, ""),
    "MC_PITCHRATE_P": (F, 0.01, 0.6, ""),
    "MC_PITCHRATE_I": (F, 0.0, None, ""),
    "MC_PITCHRATE_D": (F, 0.0, None, ""),
    "MC_YAWRATE_P": (F, 0.0, 0.6, ""),
    "MC_YAWRATE_I": (F, 0.0, None, ""),
    "MC_YAWRATE_D": (F, 0.0, None, ""),
    "MC_ROLLRATE_MAX": (F, 0.0, 1800.0, "deg/s"),
    "MC_PITCHRATE_MAX": (F, 0.0, 1800.0, "deg/s"),
    "MC_YAWRATE_MAX": (F, 0.0, 1800.0, "deg/s"),
    "MC_ROLL_P": (F, 0.0, 12.0, ""),
    "MC_PITCH_P": (F, 0.0, 12.0, ""),
    "MC_YAW_P": (F, 0.0, 5.0, ""),
    "MPC_XY_P": (F, 0.0, 2.0, ""),
    "MPC_Z_P": (F, 0.1, 1.5, ""),
    "MPC_XY_VEL_P_ACC": (F, 1.2, 5.0, ""),
    "MPC_XY_VEL_I_ACC": (F, 0.0, 60.0, ""),
    "MPC_XY_VEL_D_ACC": (F, 0.1, 2.0, ""),
    "MPC_Z_VEL_P_ACC": (F, 2.0, 15.0, ""),
    "MPC_Z_VEL_I_ACC": (F, 0.2, 3.0, ""),
    "MPC_Z_VEL_D_ACC": (F, 0.0, 2.0, ""),
    "MPC_THR_HOVER": (F, 0.1, 0.8, "norm"),
    "MPC_XY_CRUISE": (F, 3.0, 20.0, "m/s"),
    "MPC_XY_VEL_MAX": (F, 0.0, 20.0, "m/s"),
    "MPC_Z_VEL_MAX_UP": (F, 0.5, 8.0, "m/s"),
    "MPC_Z_VEL_MAX_DN": (F, 0.5, 4.0, "m/s"),
    "MPC_TKO_SPEED": (F, 1.0, 5.0, "m/s"),
    "MPC_LAND_SPEED": (F, 0.6, None, "m/s"),
    "MPC_TILTMAX_AIR": (F, 20.0, 89.0, "deg"),
    "MIS_TAKEOFF_ALT": (F, 0.0, None, "m"),
    "NAV_ACC_RAD": (F, 0.05, 200.0, "m"),
    "RTL_RETURN_ALT": (F, 0.0, None, "m"),
    "RTL_DESCEND_ALT": (F, 0.0, None, "m"),
    "RTL_LAND_DELAY": (F, -1.0, None, "s"),
    "COM_DISARM_LAND": (F, None, None, "s"),
    "COM_DISARM_PRFLT": (F, None, None, "s"),
    "COM_DL_LOSS_T": (INT, 5, 300, "s"),
    "NAV_DLL_ACT": (INT, 0, 6, ""),
    "COM_OF_LOSS_T": (F, 0.0, 60.0, "s"),
    "COM_OBL_RC_ACT": (INT, 0, 7, ""),
    "COM_RC_LOSS_T": (F, 0.0, 35.0, "s"),
    "NAV_RCL_ACT": (INT, 1, 7, ""),
    "COM_LOW_BAT_ACT": (INT, 0, 3, ""),
    "BAT_LOW_THR": (F, 0.12, 0.4, "norm"),
    "BAT_CRIT_THR": (F, 0.05, 0.1, "norm"),
    "BAT_EMERGEN_THR": (F, 0.03, 0.07, "norm"),
    "BAT1_CAPACITY": (F, -1.0, 100000.0, "mAh"),
    "BAT1_N_CELLS": (INT, 1, 16, ""),
    "SIM_BAT_MIN_PCT": (F, 0.0, 100.0, "%"),
    "SIM_GPS_BLOCK": (INT, 0, 1, ""),
    "MIS_DIST_1WP": (F, -1.0, 100000.0, "m"),
    "COM_ARM_WO_GPS": (INT, 0, 2, ""),
    "MPC_ACC_HOR": (F, 2.0, 15.0, "m/s^2"),
    "MPC_ACC_UP_MAX": (F, 2.0, 15.0, "m/s^2"),
    "MPC_ACC_DOWN_MAX": (F, 2.0, 15.0, "m/s^2"),
    "MPC_LAND_CRWL": (F, 0.1, None, "m/s"),
    "MPC_LAND_ALT1": (F, 0.0, 122.0, "m"),
    "MPC_LAND_ALT2": (F, 0.0, 122.0, "m"),
    "MPC_LAND_ALT3": (F, 0.0, 122.0, "m"),
    "MPC_MAN_TILT_MAX": (F, 1.0, 70.0, "deg"),
    "MPC_MAN_Y_MAX": (F, 0.0, 400.0, "deg/s"),
    "MPC_THR_MAX": (F, 0.0, 1.0, "norm"),
    "MPC_HOLD_DZ": (F, 0.0, 1.0, ""),
    "MPC_VEL_MANUAL": (F, 3.0, 20.0, "m/s"),
    "MPC_HOLD_MAX_XY": (F, 0.0, 3.0, "m/s"),
    "MC_ACRO_R_MAX": (F, 0.0, 1800.0, "deg/s"),
    "MC_ACRO_P_MAX": (F, 0.0, 1800.0, "deg/s"),
    "MC_ACRO_Y_MAX": (F, 0.0, 1800.0, "deg/s"),
    "NAV_MC_ALT_RAD": (F, 0.05, 200.0, "m"),
    "LNDMC_Z_VEL_MAX": (F, 0.0, None, "m/s"),
    "LNDMC_TRIG_TIME": (F, 0.1, 10.0, "s"),
    "LNDMC_LOW_T_THR": (F, 0.1, 0.9, "norm"),
    "MC_ORBIT_RAD_MAX": (F, 1.0, 10000.0, "m"),
    "MC_ORBIT_YAW_MOD": (INT, 0, 4, ""),
    "GF_ACTION": (INT, 0, 5, ""),
    "GF_MAX_HOR_DIST": (F, 0.0, 10000.0, "m"),
    "GF_MAX_VER_DIST": (F, 0.0, 10000.0, "m"),
    "FLW_TGT_HT": (F, 8.0, None, "m"),
    "FLW_TGT_DST": (F, 1.0, None, "m"),
    "FLW_TGT_FA": (F, -180.0, 180.0, ""),
    "FLW_TGT_ALT_M": (INT, None, None, ""),
    "FLW_TGT_MAX_VEL": (F, 0.0, 20.0, ""),
    "FLW_TGT_RS": (F, 0.0, 1.0, ""),
    "SYS_FAILURE_EN": (INT, 0, 1, ""),  # @boolean
}
# Names in PX4's style that PX4 does not have: project parameters, and why.
PROJECT_NAMED = {
    # PX4 1.16 requires about 1 s of setpoint stream before OFFBOARD, fixed in its code.
    "COM_OF_STREAM_T",
    # PX4's land detector has no height condition over known flat ground.
    "LNDMC_GND_ALT",
}
PX4_ENUMS = {
    "NAV_DLL_ACT": {0, 1, 2, 3, 5, 6},
    "COM_OBL_RC_ACT": set(range(8)),
    "NAV_RCL_ACT": {1, 2, 3, 5, 6, 7},
    "COM_LOW_BAT_ACT": {0, 2, 3},
    "BAT1_N_CELLS": set(range(1, 17)),
    "COM_ARM_WO_GPS": {0, 1, 2},
    "SIM_GPS_BLOCK": {0, 1},
    "MC_ORBIT_YAW_MOD": set(range(5)),
    "GF_ACTION": set(range(6)),
    "FLW_TGT_ALT_M": {0, 1, 2},
    "SYS_FAILURE_EN": {0, 1},
}
# Where the table keeps a narrower or wider range than today's PX4, and why.
DEVIATIONS: dict[tuple[str, str], float] = {
    # PX4 up to v1.13 bounded it at 80 m; a write of 1e6 m is refused (bad-input table).
    ("MIS_TAKEOFF_ALT", "max"): 80.0,
    # PX4 up to v1.13: 0..10000. Today's -1 (= no check) is not what the autopilot does.
    ("MIS_DIST_1WP", "min"): 0.0,
    ("MIS_DIST_1WP", "max"): 10000.0,
    # The rate gains here are per-motor newtons (the IVA-PI law's units), not PX4's
    # normalized output: the designed roll P is 0.72, beyond PX4's 0.5.
    **{
        (f"MC_{axis}RATE_{term}", bound): value
        for axis in ("ROLL", "PITCH", "YAW")
        for term, lo, hi in (("P", 0.0, 5.0), ("I", 0.0, 20.0), ("D", 0.0, 1.0))
        for bound, value in (("min", lo), ("max", hi))
    },
    # PX4's 7 (hold as a plain mode change, no failsafe) is not flown by the autopilot.
    ("NAV_RCL_ACT", "max"): 6,
    # Read live here; widened so a 100 mAh test pack reaches the thresholds in seconds.
    ("BAT_LOW_THR", "max"): 0.5,
    ("BAT_CRIT_THR", "max"): 0.5,
    ("BAT_EMERGEN_THR", "max"): 0.5,
    # PX4 lists the choices 0-2 without bounds; the table bounds them there.
    ("FLW_TGT_ALT_M", "min"): 0,
    ("FLW_TGT_ALT_M", "max"): 2,
}


@pytest.mark.parametrize("name", sorted(PX4))
def test_a_px4_parameter_has_px4s_type_range_and_unit(name: str):
    d = BY_NAME[name]
    kind, lo, hi, unit = PX4[name]
    assert json_type_name(d.type) == kind
    assert d.unit == unit
    want_lo = DEVIATIONS.get((name, "min"), lo)
    want_hi = DEVIATIONS.get((name, "max"), hi)
    assert (d.lower if d.bounded_below else None) == want_lo
    assert (d.upper if d.bounded_above else None) == want_hi
    if name in PX4_ENUMS:
        choices = {v for v, _ in d.values}
        assert choices and choices <= PX4_ENUMS[name]


def test_every_px4_style_name_is_checked_against_px4_or_said_to_be_the_projects():
    unchecked = {d.name for d in PARAM_TABLE if not d.name.startswith("SIM_")}
    unchecked -= set(PX4) | PROJECT_NAMED
    assert not unchecked, f"add PX4's type, range and unit for {sorted(unchecked)}"


def test_int32_parameters_refuse_fractions_and_enums_refuse_gaps_on_the_vehicle():
    v = SitlVehicle()
    assert v.params.set("COM_DL_LOSS_T", 7).ok and v.params.get("COM_DL_LOSS_T") == 7
    assert "integer" in v.params.set("COM_DL_LOSS_T", 7.5).reason
    gap = v.params.set("NAV_DLL_ACT", 4)
    assert not gap.ok and gap.error is SetError.INVALID and "not one of" in gap.reason


def test_keyword_only_definitions_check_their_own_consistency():
    with pytest.raises(TypeError):
        ParamDef("A", ParamType.REAL32, 0.0, "a", "g")  # type: ignore[misc]
    with pytest.raises(ValueError, match="not one of"):
        ParamDef(name="A", type=ParamType.INT32, default=4, short_desc="a", group="g",
                 values=((0, "x"), (1, "y")))  # fmt: skip
    with pytest.raises(ValueError, match="INT32"):
        ParamDef(name="A", type=ParamType.REAL32, default=0, short_desc="a", group="g",
                 values=((0, "x"),))  # fmt: skip


def test_a_subscriber_hears_every_accepted_write_and_nothing_else():
    store = ParamStore()
    heard: list[frozenset[str]] = []
    unsubscribe = store.subscribe(lambda s, names: heard.append(names))
    assert store.set("MIS_TAKEOFF_ALT", 4.0).ok
    assert not store.set("MIS_TAKEOFF_ALT", 1e6).ok
    assert store.set("MIS_TAKEOFF_ALT", 4.0).ok  # a rewrite is a write
    unsubscribe()
    assert store.set("MIS_TAKEOFF_ALT", 5.0).ok
    assert heard == [frozenset({"MIS_TAKEOFF_ALT"})] * 2


# -- what the vehicle does with them ----------------------------------------------------


def test_a_rate_gain_reaches_the_law_that_is_flying():
    v = SitlVehicle(VehicleConfig(params={"SIM_RATE_CTRL": 1}))
    slope = hover_tangent_slope_n_per_unit(v.airframe)
    assert v.params.set("MC_ROLLRATE_P", 0.3).ok
    assert v.stack.rate_controller is v.stack.pid_rate
    assert v.stack.pid_rate.gains.kp[0] == pytest.approx(0.3 / slope)
    assert v.stack.iva_rate.gains.kp[0] == pytest.approx(0.3)  # and the other law's
    assert v.params.set("SIM_RATE_CTRL", 0).ok
    assert v.stack.rate_controller is v.stack.iva_rate


def test_sim_motor_eff_is_the_fraction_of_thrust_the_failed_motor_gives():
    v = SitlVehicle(VehicleConfig(params={"SIM_MOTOR_FAIL": 2, "SIM_MOTOR_EFF": 0.5}))
    sim = Simulation(v.plant, lambda t, est: np.full(4, 70.0), v.plant.initial_state(),
                     rates=Rates(), motor_health=v.sim.motor_health)  # fmt: skip
    for _ in range(250):  # 1 s: 20 motor time constants
        sim.tick()
    thrust = v.plant.motor_thrusts_n(sim.state)
    assert thrust[1] / thrust[0] == pytest.approx(0.5, rel=1e-6)
    assert thrust[0] == pytest.approx(thrust[2], rel=1e-9)


def _max_tilts_deg(tilt_max_deg: float) -> tuple[float, float]:
    """(largest commanded, largest flown) tilt of a 60 m reposition from a hover."""
    import tests.test_params_walk as walk

    f = walk.Flight({}, {"MPC_TILTMAX_AIR": tilt_max_deg})
    f.airborne()
    f.ap.reposition(walk._north_east(42.4, 42.4, 2.5), None, f.t)
    commanded = flown = 0.0
    for _ in range(2500):
        f.tick()
        r, p, _ = quat_to_euler(f.v.state[6:10].tolist())
        flown = max(flown, math.degrees(math.acos(math.cos(r) * math.cos(p))))
        tgt = f.v.stack.last_attitude_target
        if tgt is not None:
            c = math.cos(tgt.roll_rad) * math.cos(tgt.pitch_rad)
            commanded = max(commanded, math.degrees(math.acos(c)))
    return commanded, flown


def test_mpc_tiltmax_air_bounds_the_tilt_of_position_controlled_flight():
    low_cmd, low_flown = _max_tilts_deg(20.0)
    high_cmd, high_flown = _max_tilts_deg(30.0)
    assert 19.0 < low_cmd <= 20.0 + 1e-9 and high_cmd <= 30.0 + 1e-9
    # The attitude loop's overshoot comes on top of the bound; a lower bound still flies lower.
    assert low_flown < high_flown
    print(f"tilt at 20°: commanded {low_cmd:.1f}°, flown {low_flown:.1f}°; "
          f"at 30°: {high_cmd:.1f}°, {high_flown:.1f}°")  # fmt: skip


# -- parameters.json --------------------------------------------------------------------
# The keys of mavlink's component_metadata/parameter.schema.json (what QGC reads).
SCHEMA_TOP_REQUIRED = {"version", "parameters"}
SCHEMA_TOP_KEYS = {"version", "parameters", "translation"}
SCHEMA_PARAM_REQUIRED = {"name", "type"}
SCHEMA_PARAM_KEYS = {
    "name", "type", "shortDesc", "longDesc", "units", "default", "decimalPlaces", "min", "max",
    "increment", "rebootRequired", "group", "category", "volatile", "values", "bitmask",
}  # fmt: skip
SCHEMA_TYPES = {"Uint8", "Int8", "Uint16", "Int16", "Uint32", "Int32", "Float"}


def _check_schema(doc: dict) -> None:
    assert SCHEMA_TOP_REQUIRED <= set(doc) <= SCHEMA_TOP_KEYS
    assert doc["version"] == 1  # what PX4's generator writes and QGC accepts
    for e in doc["parameters"]:
        assert SCHEMA_PARAM_REQUIRED <= set(e) <= SCHEMA_PARAM_KEYS, e
        assert e["type"] in SCHEMA_TYPES
        assert 1 <= len(e["name"]) <= 16
        for key in ("shortDesc", "longDesc", "units", "group", "category"):
            assert isinstance(e.get(key, ""), str)
        for key in ("default", "min", "max"):
            if key in e:
                assert isinstance(e[key], int if e["type"] == "Int32" else float)
        assert isinstance(e.get("rebootRequired", False), bool)
        assert isinstance(e.get("decimalPlaces", 0), int)
        for choice in e.get("values", []):
            assert set(choice) == {"value", "description"}
            assert isinstance(choice["value"], int) and isinstance(choice["description"], str)


def _same(a: ParamDef, b: ParamDef) -> None:
    for f in ("name", "type", "default", "min", "max", "unit", "short_desc", "group",
              "values", "reboot_required", "decimal_places"):  # fmt: skip
        assert getattr(a, f) == getattr(b, f), (a.name, f)


def test_parameters_json_follows_the_schema_and_round_trips_every_entry():
    doc = px4_metadata()
    _check_schema(doc)
    back = table_from_px4_metadata(json.loads(json.dumps(doc)))
    assert len(back) == len(PARAM_TABLE)
    for a, b in zip(PARAM_TABLE, back, strict=True):
        _same(a, b)
    unsupported = {e["name"]: e["longDesc"] for e in doc["parameters"]}
    assert "Not supported by this vehicle" in unsupported["MPC_XY_P"]


def _sitl_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_params_json_prints_the_table_and_out_writes_the_same(tmp_path: Path):
    out = _sitl_cli("params", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    _check_schema(doc)
    assert doc == px4_metadata()
    target = tmp_path / "parameters.json"
    assert _sitl_cli("params", "--json", "--out", str(target)).returncode == 0
    assert json.loads(target.read_text(encoding="utf-8")) == doc
    bad = _sitl_cli("params", "--json", "--out", str(tmp_path / "no" / "such" / "dir.json"))
    assert bad.returncode == 2 and "cannot write" in bad.stderr
