"""The swarm's parts without a process: spawn patterns, PX4's multi-vehicle ports, the
configuration's refusals, the worker split, the collision check, and one in-process swarm
on real UDP sockets (127.0.0.1) whose vehicles stay in lockstep and speak as themselves."""

from __future__ import annotations

import itertools
import math
import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from conftest import OffsetAllocator

from mavcommon.dialect import mavlink2 as mav
from sitl.clock import Pacer
from sitl.geo import geo_to_ned
from sitl.plant import I_POS
from sitl.swarm import (
    CollisionMonitor,
    PortPlan,
    Spawn,
    SwarmConfig,
    SwarmError,
    SwarmRunner,
    build_members,
    spawn_homes,
)
from sitl.vehicle import DEFAULT_HOME

PORT_OFFSET_BASE = 27100


def _pairwise_m(p: np.ndarray) -> np.ndarray:
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    return d[np.triu_indices(len(p), k=1)]


@pytest.mark.parametrize("count", [2, 5, 10, 37])
@pytest.mark.parametrize("pattern", ["line", "grid", "circle"])
def test_spawn_patterns_keep_every_pair_at_least_the_spacing_apart_and_neighbours_at_it(
    pattern: str, count: int
):
    spacing_m = 2.5
    p = Spawn(pattern, spacing_m).offsets_ne_m(count)
    assert p.shape == (count, 2)
    d = _pairwise_m(p)
    assert d.min() == pytest.approx(spacing_m, rel=1e-9)


def test_circle_stands_every_vehicle_at_one_radius_around_home():
    p = Spawn("circle", 3.0).offsets_ne_m(12)
    r = np.hypot(p[:, 0], p[:, 1])
    assert np.allclose(r, r[0]) and r[0] > 3.0
    assert np.allclose(p.mean(axis=0), 0.0, atol=1e-9)


def test_line_runs_north_from_home_as_px4s_multi_vehicle_script():
    p = Spawn.parse("line").offsets_ne_m(4)
    assert np.allclose(p[:, 1], 0.0)
    assert np.allclose(np.diff(p[:, 0]), 3.0)
    assert np.allclose(p[0], 0.0)


def test_each_home_is_the_swarm_home_moved_by_its_spawn_offset():
    spawn = Spawn.parse("grid:4")
    homes = spawn_homes(DEFAULT_HOME, spawn, 9)
    for home, off in zip(homes, spawn.offsets_ne_m(9), strict=True):
        ned = geo_to_ned(home, DEFAULT_HOME)
        assert ned[:2] == pytest.approx(off, abs=1e-3)
        assert home.alt_amsl_m == DEFAULT_HOME.alt_amsl_m


@pytest.mark.parametrize("text", ["hex", "line:", "line:-1", "circle:nan", "grid:abc", ""])
def test_bad_spawn_is_refused_with_one_line(text: str):
    with pytest.raises(SwarmError) as err:
        Spawn.parse(text)
    assert "\n" not in str(err.value)


def test_ports_follow_px4_multi_vehicle_sitl_including_its_rule_past_instance_9():
    plan = PortPlan()
    for i in range(0, 254):
        ports = plan.for_instance(i)
        assert ports.sysid == i + 1
        assert ports.gcs_remote[1] == 14550
        assert ports.gcs_local[1] == 18570 + i
        assert ports.api_local[1] == 14580 + i
        assert ports.api_remote[1] == (14540 + i if i <= 9 else 14549)
    # No API link ever lands on the ground station's port.
    assert all(plan.for_instance(i).api_remote[1] != 14550 for i in range(254))


def test_port_offset_moves_every_port_of_every_instance():
    a, b = PortPlan().for_instance(12), PortPlan(port_offset=700).for_instance(12)
    for x, y in ((a.gcs_remote, b.gcs_remote), (a.gcs_local, b.gcs_local)):
        assert y[1] - x[1] == 700
    assert b.api_remote[1] - a.api_remote[1] == 700
    assert b.api_local[1] - a.api_local[1] == 700


@pytest.mark.parametrize(
    "kwargs",
    [
        {"count": 0},
        {"count": 255},
        {"count": 10, "instance_base": 245},
        {"count": 3, "workers": 4},
        {"count": 3, "workers": 0},
        {"count": 2, "log_links": "all"},
        {"count": 2, "ports": PortPlan(port_offset=60000)},
    ],
)
def test_swarm_settings_that_cannot_work_are_refused_with_one_line(kwargs: dict):
    with pytest.raises(SwarmError) as err:
        SwarmConfig(**kwargs)
    assert "\n" not in str(err.value)


def test_instance_base_k_fits_exactly_up_to_system_id_254():
    cfg = SwarmConfig(count=4, instance_base=250)
    assert list(cfg.instances) == [250, 251, 252, 253]


@pytest.mark.parametrize(("count", "workers"), [(1, 1), (5, 2), (100, 3), (254, 7), (7, 7)])
def test_workers_split_the_vehicles_into_contiguous_nearly_equal_slices(count, workers):
    slices = SwarmConfig(count=count, workers=workers).slices()
    assert len(slices) == workers
    assert list(itertools.chain.from_iterable(slices)) == list(range(count))
    sizes = [len(s) for s in slices]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1


def test_member_logs_are_one_per_system_id(tmp_path):
    cfg = SwarmConfig(count=3, log=tmp_path / "fleet.tlog", ulog_dir=tmp_path / "ulog")
    assert cfg.member_log(2) == tmp_path / "fleet.sys2.tlog"
    assert cfg.member_ulog_dir(3) == tmp_path / "ulog" / "sys3"


def test_collision_monitor_reports_a_pair_once_as_it_closes_in_and_again_after_separating():
    offsets = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
    mon = CollisionMonitor(offsets, distance_m=1.0)
    still = np.zeros((3, 3))
    assert mon.check(still) == []  # first look: the reference
    assert mon.check(still) == []
    near = still.copy()
    near[1] = (-2.3, 0.0, 0.0)  # 0.7 m from vehicle 0, 3.7 m from vehicle 2
    hits = mon.check(near)
    assert [(i, j) for i, j, _ in hits] == [(0, 1)]
    assert hits[0][2] == pytest.approx(0.7)
    assert mon.check(near) == []  # still close: no repeat
    slightly = still.copy()
    slightly[1] = (-1.8, 0.0, 0.0)  # 1.2 m: not yet separated past 1.5 m
    assert mon.check(slightly) == []
    assert mon.check(near) == []
    assert mon.check(still) == []  # 3 m apart: re-armed
    assert [(i, j) for i, j, _ in mon.check(near)] == [(0, 1)]


def test_collision_monitor_stays_silent_for_vehicles_parked_closer_than_the_threshold():
    offsets = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    mon = CollisionMonitor(offsets, distance_m=1.0)
    assert mon.check(np.zeros((2, 3))) == []
    assert mon.check(np.zeros((2, 3))) == []


# --- one swarm in this process, on real sockets --------------------------------------------

_alloc = OffsetAllocator(PORT_OFFSET_BASE, width=100)


def _listener(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.05)
    return s


def _drain(sock: socket.socket, wall_s: float) -> list[tuple[Any, tuple[str, int]]]:
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    out = []
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        try:
            data, addr = sock.recvfrom(65535)
        except TimeoutError:
            continue
        for m in parser.parse_buffer(data) or []:
            out.append((m, addr))
    return out


def test_in_process_swarm_steps_in_lockstep_and_each_vehicle_speaks_as_itself_from_its_port():
    offset = _alloc.next(instances=3)
    cfg = SwarmConfig(count=3, speed=None, ulog=False, ports=PortPlan(port_offset=offset))
    members = build_members(cfg, range(3))
    gcs = _listener(14550 + offset)
    try:
        runner = SwarmRunner(members, Pacer(None))
        stop = threading.Event()
        th = threading.Thread(target=runner.run, kwargs={"duration_s": 3.0, "stop": stop})
        th.start()
        try:
            got = _drain(gcs, 3.0)
        finally:
            stop.set()
            th.join(timeout=30.0)
        assert not th.is_alive()
        times = {m.vehicle.clock.now_us() for m in members}
        assert len(times) == 1, times
        beats = [(m.get_srcSystem(), addr[1]) for m, addr in got if m.get_type() == "HEARTBEAT"]
        assert {s for s, _ in beats} == {1, 2, 3}
        # Each system id from its own instance's socket, 18570 + i.
        assert {(s, p - offset) for s, p in beats} == {(1, 18570), (2, 18571), (3, 18572)}
    finally:
        gcs.close()
        for m in members:
            m.close()


def test_collision_warning_reaches_the_ground_station_from_both_vehicles_of_the_pair():
    offset = _alloc.next(instances=2)
    cfg = SwarmConfig(count=2, speed=None, ulog=False, ports=PortPlan(port_offset=offset))
    members = build_members(cfg, range(2))
    gcs = _listener(14550 + offset)
    try:
        runner = SwarmRunner(members, Pacer(None))
        runner.open_links()
        runner._check_collisions()  # the reference: 3 m apart on the ground
        # Vehicle 2 (home 3 m north) moved to 2.6 m south of its home: 0.4 m from vehicle 1.
        members[1].vehicle.state[I_POS] = (-2.6, 0.0, -0.5)
        runner._check_collisions()
        texts = [
            (m.get_srcSystem(), m.text, m.severity)
            for m, _ in _drain(gcs, 0.5)
            if m.get_type() == "STATUSTEXT"
        ]
        assert {s for s, _, _ in texts} == {1, 2}
        for sysid, text, severity in texts:
            assert f"system {3 - sysid}" in text
            assert severity == mav.MAV_SEVERITY_WARNING
            dist = float(text.split()[-3])
            assert math.isclose(dist, math.hypot(0.4, 0.5), abs_tol=0.06)
    finally:
        gcs.close()
        for m in members:
            m.close()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--count", "3", "--spawn", "hex"], "spawn pattern"),
        (["--count", "0"], "--count"),
        (["--count", "10", "--instance-base", "250"], "system ids"),
        (["--count", "2", "--workers", "3"], "--workers"),
        (["--workers", "2"], "need --count"),
        (["--downwash"], "need --count"),
        (["--count", "2", "--instance", "4"], "--instance-base"),
        (["--count", "2", "--param", "NO_SUCH_PARAM=1"], "NO_SUCH_PARAM"),
    ],
)
def test_sitl_run_count_refuses_bad_swarm_options_in_one_line_and_binds_nothing(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
):
    from sitl.cli import main

    assert main(["run", *argv, "--no-ulog", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sitl: error:") and "\n" not in err
    assert needle in err
