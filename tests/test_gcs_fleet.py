"""The ground station's fleet layer: many systems on one link, each its own vehicle.

Service tests drive ``Fleet`` over the in-memory ``FakeLink`` with a fake clock; the
routing test puts three plain UDP sockets on 127.0.0.1 in the vehicles' place, each
speaking MAVLink from its own port as a swarm's vehicles do; the scene test counts the
messages the page queues for the browser per frame.
"""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import numpy as np
import pytest

from gcs.fleet import Fleet, FleetError, FleetLink, world_ned_m
from gcs.link import FakeLink
from gcs.trajectories import Trajectory
from mavcommon.dialect import mavlink2 as mav

HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
M_PER_DEG_LAT = 111_195.0


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def _heartbeat(armed: bool = False) -> Any:
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    # PX4 AUTO.LOITER: main mode 4, sub mode 3.
    custom = (4 << 16) | (3 << 24)
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, custom, mav.MAV_STATE_STANDBY, 3
    )


def _fleet(n: int) -> tuple[Fleet, FakeLink, FakeClock]:
    link, clock = FakeLink(), FakeClock()
    fleet = Fleet(link, clock)
    for sysid in range(1, n + 1):
        link.inject(_heartbeat(), sysid=sysid)
    fleet.step()
    link.clear_sent()
    return fleet, link, clock


def _commands(link: FakeLink) -> list[Any]:
    return link.sent_of_type("COMMAND_LONG")


def test_every_autopilot_on_the_link_gets_its_own_vehicle_and_the_first_is_selected():
    fleet, _, _ = _fleet(5)
    assert fleet.sysids == [1, 2, 3, 4, 5]
    assert fleet.selected_sysid == 1
    assert all(fleet.client(s).model.sysid == s for s in fleet.sysids)
    assert all(fleet.client(s).model.connected for s in fleet.sysids)


def test_a_ground_station_or_a_camera_is_not_taken_for_a_vehicle():
    link, clock = FakeLink(), FakeClock()
    fleet = Fleet(link, clock)
    gcs = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    link.inject(gcs, sysid=200, compid=190)
    link.inject(_heartbeat(), sysid=7, compid=mav.MAV_COMP_ID_CAMERA)
    fleet.step()
    assert fleet.sysids == []
    assert fleet.selected.model.sysid is None  # the placeholder: "waiting for vehicle"


def test_each_vehicles_telemetry_lands_in_its_own_model_only():
    fleet, link, clock = _fleet(3)
    link.inject(_heartbeat(armed=True), sysid=2)
    link.inject(mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0), sysid=2)
    clock.t_s += 0.1
    fleet.step()
    rows = {r.sysid: r for r in fleet.rows()}
    assert rows[2].armed and not rows[1].armed and not rows[3].armed
    assert rows[2].rel_alt_m == pytest.approx(3.0)
    assert math.isnan(rows[1].rel_alt_m) and math.isnan(rows[3].rel_alt_m)


def test_a_command_to_one_system_is_addressed_to_it_alone_and_its_ack_ends_only_its_request():
    fleet, link, clock = _fleet(5)
    requests = fleet.do("arm", 3)
    assert list(requests) == [3]
    cmds = _commands(link)
    assert cmds and {c.target_system for c in cmds} == {3}
    # Another vehicle's answer to the same command number does not end system 3's request.
    ack = mav.MAVLink_command_ack_message(mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_RESULT_ACCEPTED)
    ack.target_system, ack.target_component = 255, 190
    link.inject(ack, sysid=4)
    clock.t_s += 0.05
    fleet.step()
    assert not requests[3].done
    link.inject(ack, sysid=3)
    clock.t_s += 0.05
    fleet.step()
    assert requests[3].ok


def test_a_command_to_all_goes_once_to_each_system_and_selected_follows_the_selection():
    fleet, link, _ = _fleet(4)
    requests = fleet.do("land", "all")
    assert sorted(requests) == [1, 2, 3, 4]
    assert sorted(c.target_system for c in _commands(link)) == [1, 2, 3, 4]
    link.clear_sent()
    fleet.select(4)
    fleet.do("hold")
    assert {c.target_system for c in _commands(link)} == {4}


def test_selecting_a_vehicle_reads_its_parameters_once_and_no_other_vehicles():
    fleet, link, _ = _fleet(3)
    first = link.sent_of_type("PARAM_REQUEST_LIST")
    assert first == []  # system 1's table was asked for when it was first heard, before
    fleet.select(2)
    fleet.select(1)
    fleet.select(2)
    asked = [m.target_system for m in link.sent_of_type("PARAM_REQUEST_LIST")]
    assert asked == [2]


@pytest.mark.parametrize("target", [9, "some", True, 0])
def test_a_target_the_fleet_does_not_know_is_refused_in_one_line_naming_the_known_ones(target):
    fleet, link, _ = _fleet(2)
    with pytest.raises(FleetError, match=r"known: 1, 2|'selected' or 'all'"):
        fleet.do("arm", target)
    assert _commands(link) == []
    with pytest.raises(FleetError, match="known: 1, 2"):
        fleet.select(9)


def test_without_vehicles_selected_commands_are_refused_not_sent_to_nobody():
    link, clock = FakeLink(), FakeClock()
    fleet = Fleet(link, clock)
    with pytest.raises(FleetError, match="no vehicle has been heard yet"):
        fleet.do("arm")
    assert fleet.do("arm", "all") == {}


def _home_msg(north_m: float, east_m: float) -> Any:
    lat = HOME_LAT_DEG + north_m / M_PER_DEG_LAT
    lon = HOME_LON_DEG + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME_LAT_DEG)))
    q = [1.0, 0.0, 0.0, 0.0]
    return mav.MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), 488_000, 0.0, 0.0, 0.0, q, 0.0, 0.0, 0.0
    )


def test_vehicles_are_placed_in_one_frame_by_their_homes_about_the_selected_ones():
    spawn_ne_m = {1: (0.0, 0.0), 2: (4.0, 0.0), 3: (0.0, -6.0)}
    fleet, link, clock = _fleet(3)
    for sysid, (n, e) in spawn_ne_m.items():
        link.inject(_home_msg(n, e), sysid=sysid)
        # Every vehicle the same 2 m north, 1 m up of its own home.
        link.inject(mav.MAVLink_local_position_ned_message(0, 2.0, 0.0, -1.0, 0, 0, 0), sysid=sysid)
    clock.t_s += 0.1
    fleet.step()
    for ref in (1, 2):
        fleet.select(ref)
        poses = fleet.poses()
        ref_n, ref_e = spawn_ne_m[ref]
        for sysid, p in zip(poses.sysids, poses.pos_ned_m, strict=True):
            n, e = spawn_ne_m[int(sysid)]
            np.testing.assert_allclose(p, [n - ref_n + 2.0, e - ref_e, -1.0], atol=0.05)
        assert poses.sysids[poses.selected].tolist() == [ref]


def test_a_vehicle_without_a_home_stays_in_its_own_local_frame():
    fleet, link, _ = _fleet(1)
    link.inject(mav.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0), sysid=1)
    fleet.step()
    p = world_ned_m(fleet.client(1).model, (HOME_LAT_DEG, HOME_LON_DEG))
    np.testing.assert_allclose(p, [1.0, 2.0, -3.0])


def test_a_formation_flies_one_trajectory_in_each_vehicles_own_frame():
    """Offboard setpoints are local to each vehicle's home, so the same trajectory sent to
    every vehicle is flown offset by each one's spawn position: the wire carries the same
    local setpoints to each system."""
    fleet, link, clock = _fleet(3)
    t = np.linspace(0.0, 4.0, 41)
    pos = np.column_stack([np.cos(t), np.sin(t), np.full_like(t, -2.0)])
    vel = np.gradient(pos, t, axis=0)
    traj = Trajectory("circle", t, pos, vel, np.gradient(vel, t, axis=0), np.zeros_like(t))
    for sysid in fleet.sysids:
        link.inject(mav.MAVLink_local_position_ned_message(0, 1.0, 0.0, -2.0, 0, 0, 0), sysid=sysid)
    fleet.step()
    requests = fleet.command(lambda c: c.fly_trajectory(traj), "all")
    assert sorted(requests) == [1, 2, 3]
    for _ in range(10):
        clock.t_s += 1.0 / 30.0
        fleet.step()
    by_target: dict[int, list[tuple[float, float, float]]] = {}
    for m in link.sent_of_type("SET_POSITION_TARGET_LOCAL_NED"):
        by_target.setdefault(m.target_system, []).append((m.x, m.y, m.z))
    assert sorted(by_target) == [1, 2, 3]
    assert by_target[1] == by_target[2] == by_target[3]
    assert len(by_target[1]) >= 5


# -- the shared UDP port -------------------------------------------------------------------


class _FakeVehicle:
    """A socket that speaks MAVLink as system ``sysid`` from a port of its own."""

    def __init__(self, sysid: int, gcs_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav: Any = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser: Any = mav.MAVLink(None)
        self.gcs = ("127.0.0.1", gcs_port)

    def heartbeat(self) -> None:
        self.sock.sendto(_heartbeat().pack(self.mav), self.gcs)

    def received(self, wall_s: float = 0.3) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            out += self.parser.parse_buffer(data) or []
        return out


def test_the_shared_port_sends_each_command_to_its_target_vehicles_socket_and_heartbeats_to_all():
    link = FleetLink("udpin://127.0.0.1:0")
    fleet = Fleet(link)
    vehicles = [_FakeVehicle(sysid, link.local_port) for sysid in (1, 2, 3)]
    try:
        deadline = time.monotonic() + 5.0
        while len(fleet.sysids) < 3 and time.monotonic() < deadline:
            for v in vehicles:
                v.heartbeat()
            fleet.step(timeout_s=0.05)
        assert fleet.sysids == [1, 2, 3]
        for v in vehicles:
            v.received(0.1)  # drop what came before
        fleet.do("arm", 2)
        got = {i + 1: v.received() for i, v in enumerate(vehicles)}
        cmds = {s: [m for m in ms if m.get_type() == "COMMAND_LONG"] for s, ms in got.items()}
        assert [c.target_system for c in cmds[2]] == [2]
        assert cmds[1] == [] and cmds[3] == []
        # The ground station's heartbeat (no target) reaches every vehicle.
        time.sleep(1.05)
        fleet.step()
        for v in vehicles:
            assert any(m.get_type() == "HEARTBEAT" for m in v.received()), "no GCS heartbeat"
    finally:
        for v in vehicles:
            v.sock.close()
        fleet.close()


# -- the page ------------------------------------------------------------------------------


@pytest.mark.parametrize("count", [5, 100])
def test_the_scene_moves_every_vehicle_with_the_same_few_messages_per_frame_whatever_n(count):
    from gcs.view.fleet import FleetPage

    fleet, link, clock = _fleet(count)
    page = FleetPage(fleet, port=0)
    try:
        queued: list[Any] = []
        ws = page.view.server.scene._websock_interface
        original = ws.queue_message

        def counting(message: Any) -> None:
            queued.append(message)
            original(message)

        ws.queue_message = counting  # type: ignore[method-assign]
        per_frame = []
        for k in range(3):
            for sysid in fleet.sysids:
                link.inject(
                    mav.MAVLink_local_position_ned_message(0, 0.1 * k, sysid, -1.0, 0, 0, 0),
                    sysid=sysid,
                )
            clock.t_s += 0.04
            fleet.step()
            queued.clear()
            page.scene.refresh()
            per_frame.append(len(queued))
        assert page.scene.count == count
        # After the first frame (which creates the batch) each frame is a fixed handful of
        # property updates for the whole fleet.
        assert all(n <= 4 for n in per_frame[1:]), per_frame
        positions = np.asarray(page.scene.handle.batched_positions)
        assert positions.shape == (count, 3)
        # ENU: east is the local y (the sysid here), up is -down.
        np.testing.assert_allclose(positions[:, 0], np.arange(1, count + 1), atol=1e-5)
        np.testing.assert_allclose(positions[:, 1], 0.2, atol=1e-5)
        np.testing.assert_allclose(positions[:, 2], 1.0, atol=1e-5)
        page.panel.refresh()
        assert page.panel.table.content.count("\n") == count + 1
        assert page.panel.selector.options == tuple(str(s) for s in range(1, count + 1))
    finally:
        page.close()


def test_the_page_shows_and_flies_whichever_vehicle_is_selected():
    from gcs.view.fleet import FleetPage

    fleet, link, _ = _fleet(3)
    page = FleetPage(fleet, port=0)
    try:
        page.panel.selector.value = "3"
        assert fleet.selected_sysid == 3
        link.clear_sent()
        page.source.pilot.arm()  # what the single-vehicle page's Arm button calls
        assert {c.target_system for c in _commands(link)} == {3}
        link.clear_sent()
        page.panel.send("land")
        assert {c.target_system for c in _commands(link)} == {3}
        link.clear_sent()
        page.panel.send_to.value = "all vehicles"
        page.panel.send("rtl")
        assert sorted(c.target_system for c in _commands(link)) == [1, 2, 3]
        snap = page.source.snapshot()
        assert snap.model.sysid == 3
    finally:
        page.close()


def test_each_vehicle_gets_its_own_tlog_with_only_its_frames_and_those_sent_to_it(tmp_path):
    from gcs.tlog import TlogReader
    from mavcommon.tlog import LINK_RECEIVED, LINK_SENT

    link = FleetLink("udpin://127.0.0.1:0")
    fleet = Fleet(link, log_folder=tmp_path)
    vehicles = [_FakeVehicle(sysid, link.local_port) for sysid in (1, 2)]
    try:
        deadline = time.monotonic() + 5.0
        while len(fleet.sysids) < 2 and time.monotonic() < deadline:
            for v in vehicles:
                v.heartbeat()
            fleet.step(timeout_s=0.05)
        for _ in range(3):
            for v in vehicles:
                v.heartbeat()
            fleet.step(timeout_s=0.05)
        fleet.do("arm", 2)
        fleet.step()
    finally:
        for v in vehicles:
            v.sock.close()
        fleet.close()
    paths = fleet.log_paths()
    assert sorted(paths) == [1, 2]
    assert paths[1] != paths[2] and paths[2].name.endswith("-sys2.tlog")
    for sysid, path in paths.items():
        parser: Any = mav.MAVLink(None)
        got: list[tuple[int, Any]] = [
            (r.link_id, parser.parse_char(r.frame)) for r in TlogReader(path)
        ]
        received = [m for lid, m in got if lid == LINK_RECEIVED]
        sent = [m for lid, m in got if lid == LINK_SENT]
        assert len(received) >= 4 and {m.get_srcSystem() for m in received} == {sysid}
        commands = [m for m in sent if m.get_type() == "COMMAND_LONG"]
        assert [m.target_system for m in commands] == ([2] if sysid == 2 else [])


def test_the_fleet_frame_is_the_selected_vehicles_local_frame_even_off_its_home():
    fleet, link, clock = _fleet(2)
    for sysid, (n, e) in {1: (0.0, 0.0), 2: (4.0, 0.0)}.items():
        home = _home_msg(n, e)
        home.x, home.y, home.z = 1.0, -2.0, 0.0  # each home off its local origin
        link.inject(home, sysid=sysid)
        pos = mav.MAVLink_local_position_ned_message(0, 1.0, -2.0, -1.0, 0, 0, 0)
        link.inject(pos, sysid=sysid)
    clock.t_s += 0.1
    fleet.step()
    poses = fleet.poses()
    # Vehicle 1 where its own page draws it (its local position); vehicle 2 over its home.
    np.testing.assert_allclose(poses.pos_ned_m[0], [1.0, -2.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(poses.pos_ned_m[1], [5.0, -2.0, -1.0], atol=0.05)
