"""Flight logs of the real vehicle (in process, lockstep, no sockets) read with pyulog.

One take-off to ``MIS_TAKEOFF_ALT``, hover (with a parameter change and a warning), and
landing, plus a second flight armed and disarmed on the ground, are flown once per module
with a ``FlightRecorder`` on the vehicle. The tests read the folder it wrote with
``pyulog.ULog`` and with pyulog's ``ulog_info`` / ``ulog_messages`` tools.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from sitl.ulog import topics as tp
from sitl.ulog.recorder import FlightRecorder
from sitl.vehicle import SitlVehicle, VehicleConfig
from sitl.vehicle_api import FlightMode

TAKEOFF_ALT_M = 4.0
UTC_AT_ZERO_S = 1_767_225_600.0  # 2026-01-01T00:00:00Z
TICK_HZ = 250
EXPECTED_TOPICS = {t.name for t in tp.TOPICS}


@dataclass
class Flown:
    root: Path
    logs: list[Path]
    vehicle: SitlVehicle
    recorder: FlightRecorder
    takeoff_t_s: float
    param_change_t_s: float


def run_until(v: SitlVehicle, pred: Callable[[], bool], max_s: float, what: str) -> None:
    """Tick the vehicle (keeping a ground-station link alive) until ``pred``; bounded."""
    for i in range(round(max_s * TICK_HZ)):
        if i % TICK_HZ == 0:
            v.autopilot.gcs_heartbeat(v.t_s)
        v.step()
        v.outgoing()
        if pred():
            return
    raise AssertionError(f"{what} not reached within {max_s} s of simulated time")


def run_to(v: SitlVehicle, t_s: float) -> None:
    run_until(v, lambda: v.t_s >= t_s - 1e-9, t_s - v.t_s + 1.0, f"t = {t_s} s")


def fly(root: Path, seed: int = 0, land: bool = True) -> Flown:
    v = SitlVehicle(VehicleConfig(seed=seed, params={"MIS_TAKEOFF_ALT": TAKEOFF_ALT_M}))
    rec = FlightRecorder(v, root, utc_at_sim_zero_s=UTC_AT_ZERO_S, boot_lines=("test boot",))
    ap = v.autopilot
    run_to(v, 1.0)
    # A ground station arms once the vehicle says it may (the filter has converged).
    run_until(v, lambda: ap.status().prearm_ok, 10.0, "ready to arm")
    assert ap.arm(v.t_s).ok
    takeoff_t = v.t_s
    assert ap.takeoff(v.t_s).ok
    run_until(v, lambda: ap.status().mode is FlightMode.AUTO_LOITER, 30.0, "take-off complete")
    if not land:
        run_to(v, takeoff_t + 8.0)
        rec.close()
        return Flown(root, rec.store.paths(), v, rec, takeoff_t, 0.0)
    run_to(v, takeoff_t + 8.0)
    assert v.params.set("MPC_XY_CRUISE", 4.0).ok
    change_t = v.t_s
    v.mavlink.text.outgoing(4, "a warning in flight")
    run_to(v, change_t + 1.0)
    assert ap.land(v.t_s).ok
    run_until(v, lambda: not ap.status().armed, 40.0, "landed and disarmed")
    run_to(v, change_t + 40.0)
    # A second flight, armed and disarmed on the ground.
    assert ap.arm(v.t_s).ok
    run_to(v, change_t + 41.0)
    assert ap.disarm(v.t_s).ok
    run_to(v, change_t + 41.5)
    rec.close()
    return Flown(root, rec.store.paths(), v, rec, takeoff_t, change_t)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Flown:
    return fly(tmp_path_factory.mktemp("ulog"))


@pytest.fixture(scope="module")
def first(flown: Flown) -> ULog:
    return ULog(str(flown.logs[0]))


def data(u: ULog, topic: str) -> dict[str, np.ndarray]:
    return u.get_dataset(topic).data


def test_one_log_per_flight_named_by_its_utc_start_as_px4(flown: Flown) -> None:
    assert [p.relative_to(flown.root).as_posix() for p in flown.logs] == [
        "2026-01-01/00_00_01.ulg",
        "2026-01-01/00_00_49.ulg",
    ]
    assert flown.recorder.logger.flights_logged == 2
    assert flown.recorder.logger.error == ""


def test_every_topic_is_logged_with_px4s_names(first: ULog) -> None:
    assert {d.name for d in first.data_list} == EXPECTED_TOPICS
    lpos = data(first, "vehicle_local_position")
    for field in ("x", "y", "z", "vx", "vy", "vz", "heading", "ref_lat", "ref_lon"):
        assert field in lpos
    assert "q[3]" in data(first, "vehicle_attitude")
    assert "q_d[0]" in data(first, "vehicle_attitude_setpoint")
    assert "output[15]" in data(first, "actuator_outputs")
    assert "control[11]" in data(first, "actuator_motors")


def test_take_off_reaches_minus_mis_takeoff_alt_in_local_z(first: ULog, flown: Flown) -> None:
    lpos = data(first, "vehicle_local_position")
    z = lpos["z"]
    t_s = lpos["timestamp"] * 1e-6
    hover = (t_s > flown.takeoff_t_s + 6.0) & (t_s < flown.param_change_t_s)
    assert hover.sum() > 10
    assert np.all(np.abs(z[hover] + TAKEOFF_ALT_M) < 0.3)
    assert z[0] == pytest.approx(0.0, abs=0.05)  # the log starts on the ground at arming
    assert z[-1] == pytest.approx(0.0, abs=0.1)  # and ends landed
    sp = data(first, "vehicle_local_position_setpoint")
    assert np.nanmin(sp["z"]) == pytest.approx(-TAKEOFF_ALT_M, abs=0.05)
    gpos = data(first, "vehicle_global_position")
    assert np.max(gpos["alt"]) - gpos["alt"][0] == pytest.approx(TAKEOFF_ALT_M, abs=0.3)


def test_vehicle_status_shows_arming_and_px4_nav_states(first: ULog) -> None:
    st = data(first, "vehicle_status")
    assert st["arming_state"][0] == tp.ARMING_STATE_ARMED
    assert st["arming_state"][-1] == tp.ARMING_STATE_DISARMED
    nav = [int(n) for n in st["nav_state"]]
    order = [n for i, n in enumerate(nav) if i == 0 or n != nav[i - 1]]
    assert order[:3] == [17, 4, 18]  # AUTO_TAKEOFF, AUTO_LOITER, AUTO_LAND
    landed = data(first, "vehicle_land_detected")["landed"]
    assert landed[-1] == 1 and 0 in landed


def test_topics_keep_px4s_default_logging_rates(first: ULog, flown: Flown) -> None:
    for topic, hz in [
        ("sensor_combined", 250),
        ("vehicle_angular_velocity", 50),
        ("vehicle_rates_setpoint", 50),
        ("vehicle_attitude", 20),
        ("vehicle_attitude_setpoint", 20),
        ("vehicle_local_position", 10),
        ("actuator_outputs", 10),
        ("vehicle_global_position", 5),
        ("battery_status", 5),
    ]:
        ts = data(first, topic)["timestamp"]
        span_s = (int(ts[-1]) - int(ts[0])) * 1e-6
        assert len(ts) - 1 == pytest.approx(hz * span_s, rel=0.02), topic
    # The attitude stage runs from arming until the landing is detected.
    att_sp_s = data(first, "vehicle_attitude_setpoint")["timestamp"] * 1e-6
    assert att_sp_s[0] == pytest.approx(flown.takeoff_t_s)
    assert att_sp_s[-1] > flown.param_change_t_s + 5.0
    for d in first.data_list:
        ts = d.data["timestamp"]
        assert np.all(np.diff(ts.astype(np.int64)) > 0), f"{d.name} timestamps not increasing"


def test_parameters_initial_values_and_the_change_in_flight(first: ULog, flown: Flown) -> None:
    assert set(first.initial_parameters) == {d.name for d in flown.vehicle.params}
    assert first.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(TAKEOFF_ALT_M)
    for d in flown.vehicle.params:
        want = int if d.type.name == "INT32" else float
        assert isinstance(first.initial_parameters[d.name], want), d.name
    changed = [(t * 1e-6, name, v) for t, name, v in first.changed_parameters]
    assert [(name, v) for _, name, v in changed] == [("MPC_XY_CRUISE", 4.0)]
    assert changed[0][0] == pytest.approx(flown.param_change_t_s, abs=0.25)
    second = ULog(str(flown.logs[1]))
    assert second.initial_parameters["MPC_XY_CRUISE"] == pytest.approx(4.0)


def test_statustext_becomes_logged_messages(first: ULog) -> None:
    msgs = [(m.log_level_str(), m.message) for m in first.logged_messages]
    texts = [m for _, m in msgs]
    assert "Armed" in texts[0]  # sent in the arming tick, kept for the log's start
    assert ("WARNING", "a warning in flight") in msgs
    assert any("Disarmed" in t for t in texts)


def test_info_says_px4_sitl_with_its_release_uuid_and_boot_output(first: ULog) -> None:
    info = first.msg_info_dict
    assert info["sys_name"] == "PX4"
    assert info["ver_hw"] == "PX4_SITL"
    assert info["ver_sw_release"] == 0x010F00FF
    assert info["sys_uuid"] == "5153494D0000000000000001"
    assert info["time_ref_utc"] == 0
    assert first.msg_info_multiple_dict["boot_console_output"] == [["test boot\n"]]
    gps = data(first, "vehicle_gps_position")
    utc0_us = gps["time_utc_usec"][0] - gps["timestamp"][0]
    assert utc0_us == round(UTC_AT_ZERO_S * 1e6)


def test_pyulog_command_line_tools_read_the_log(flown: Flown) -> None:
    path = str(flown.logs[0])
    info = subprocess.run(
        [sys.executable, "-c", "from pyulog.info import main; main()", path],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "sys_name: PX4" in info and "SW Version: v1.15.0" in info
    for topic in EXPECTED_TOPICS:
        assert f" {topic} (0," in info
    msgs = subprocess.run(
        [sys.executable, "-c", "from pyulog.messages import main; main()", path],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "INFO: Armed" in msgs and "WARNING: a warning in flight" in msgs


def test_second_flight_on_the_ground_is_short_and_complete(flown: Flown) -> None:
    u = ULog(str(flown.logs[1]))
    duration_s = (u.last_timestamp - u.start_timestamp) * 1e-6
    assert duration_s == pytest.approx(1.0, abs=0.05)
    st = data(u, "vehicle_status")["arming_state"]
    assert list(st[[0, -1]]) == [tp.ARMING_STATE_ARMED, tp.ARMING_STATE_DISARMED]


def test_logs_are_deterministic_and_do_not_change_the_flight(tmp_path: Path) -> None:
    a = fly(tmp_path / "a", seed=3, land=False)
    b = fly(tmp_path / "b", seed=3, land=False)
    assert a.logs[0].read_bytes() == b.logs[0].read_bytes()
    # The same flight without a recorder ends in the same state, bit for bit.
    v = SitlVehicle(VehicleConfig(seed=3, params={"MIS_TAKEOFF_ALT": TAKEOFF_ALT_M}))
    run_to(v, 1.0)
    run_until(v, lambda: v.autopilot.status().prearm_ok, 10.0, "ready to arm")
    assert v.autopilot.arm(v.t_s).ok and v.autopilot.takeoff(v.t_s).ok
    run_until(v, lambda: v.autopilot.status().mode is FlightMode.AUTO_LOITER, 30.0, "take-off")
    run_to(v, a.takeoff_t_s + 8.0)
    assert v.t_s == a.vehicle.t_s
    np.testing.assert_array_equal(v.state, a.vehicle.state)


def test_every_px4_mode_has_px4s_nav_state() -> None:
    assert tp.nav_state(FlightMode.AUTO_TAKEOFF) == 17
    assert tp.nav_state(FlightMode.AUTO_LAND) == 18
    assert tp.nav_state(FlightMode.OFFBOARD) == 14
    assert tp.nav_state(FlightMode.STABILIZED) == 15
    assert all(tp.nav_state(m) < tp.NAVIGATION_STATE_MAX for m in FlightMode)


def test_no_flight_no_log(tmp_path: Path) -> None:
    v = SitlVehicle(VehicleConfig())
    rec = FlightRecorder(v, tmp_path, utc_at_sim_zero_s=UTC_AT_ZERO_S)
    run_to(v, 2.0)
    rec.close()
    assert rec.store.paths() == []
    assert not tmp_path.joinpath("2026-01-01").exists()
