"""System tests: the ground station's fleet layer on a real ``sitl run --count 5``.

The fleet listens on the swarm's shared ground-station port, as QGroundControl does on
14550, and must tell five vehicles apart, address one of them, and see only that one
answer and act. Offsets 27300-27399 belong to this module; every wait is bounded and
the swarm is stopped by its PID.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, OffsetAllocator, _child_env
from test_swarm_system import COUNT, start_swarm

from gcs.fleet import Fleet, FleetLink
from gcs.instruments import read
from gcs.trajectories import transit
from mavcommon.modes import Px4Mode

PORT_OFFSET_BASE = 27300
pytestmark = pytest.mark.system

_alloc = OffsetAllocator(PORT_OFFSET_BASE, width=100)


def _acks(fleet: Fleet) -> dict[int, int]:
    return {s: fleet.client(s).model.msg_counts.get("COMMAND_ACK", 0) for s in fleet.sysids}


@pytest.mark.timeout(150)
def test_the_fleet_sees_five_systems_and_a_command_to_one_is_answered_and_obeyed_by_it_alone():
    swarm = start_swarm(_alloc.next(instances=COUNT), "--spawn", "line:4")
    fleet = Fleet(FleetLink(f"udpin://127.0.0.1:{swarm.gcs_port}"))
    fleet.start()
    target = 3
    try:

        def all_connected() -> bool:
            return len(fleet.sysids) == COUNT and all(
                fleet.client(s).model.connected for s in fleet.sysids
            )

        assert fleet.wait_for(all_connected, 30.0), fleet.sysids
        assert fleet.sysids == list(range(1, COUNT + 1))
        assert fleet.wait_for(
            lambda: all(fleet.client(s).model.has_home for s in fleet.sysids), 30.0
        ), "homes not all known"
        # Homes 4 m apart northwards, all placed in one frame.
        fleet.select(1)
        poses = fleet.poses()
        for sysid, p in zip(poses.sysids, poses.pos_ned_m, strict=True):
            assert abs(p[0] - 4.0 * (sysid - 1)) < 0.5 and abs(p[1]) < 0.5, (sysid, p)
        fleet.select(target)
        before = _acks(fleet)
        # Position control needs a valid position: asked again until the vehicle has one.
        deadline = time.monotonic() + 30.0
        while True:
            req = fleet.command(lambda c: c.set_mode(Px4Mode.POSCTL))[target]
            assert fleet.wait_for(lambda r=req: r.done, 10.0), "no answer to the mode command"
            if req.ok or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        assert req.ok, req.reason
        assert fleet.wait_for(lambda: fleet.client(target).model.mode == "POSCTL", 5.0)
        others = [s for s in fleet.sysids if s != target]
        assert all(fleet.client(s).model.mode != "POSCTL" for s in others)
        # Position mode arms only with sticks: back to hold, then arm and take off.
        hold = fleet.do("hold")[target]
        assert fleet.wait_for(lambda: hold.done, 10.0) and hold.ok, hold.reason
        # As a ground station waits for "Ready to fly": the navigation filter converges.
        assert fleet.wait_for(lambda: read(fleet.client(target).model).ready, 30.0)
        arm = fleet.do("arm")[target]
        assert fleet.wait_for(lambda: arm.done and fleet.client(target).model.armed, 15.0), (
            arm.reason
        )
        takeoff = fleet.do("takeoff", altitude_m=2.0)[target]
        assert fleet.wait_for(lambda: fleet.client(target).model.rel_alt_m > 1.5, 30.0), (
            takeoff.reason
        )
        time.sleep(1.0)  # time for a stray arming or climb elsewhere to show
        after = _acks(fleet)
        with fleet.lock:
            rows = {r.sysid: r for r in fleet.rows()}
        assert after[target] >= before[target] + 4  # two modes, the arming, the take-off
        assert all(after[s] == before[s] for s in others), (before, after)
        assert rows[target].armed and rows[target].rel_alt_m > 1.5
        for s in others:
            assert not rows[s].armed and abs(rows[s].rel_alt_m) < 0.3, rows[s]
    finally:
        fleet.close()
        swarm.stop()
    assert swarm.proc.returncode is not None


def test_gcs_fleet_serves_the_page_and_stops_at_its_duration():
    cmd = [sys.executable, "-m", "gcs.cli", "--fleet", "--connect", "udpin://127.0.0.1:0"]
    cmd += ["--port", "0", "--duration", "2", "--no-log"]
    out = subprocess.run(
        cmd, cwd=ROOT, env=_child_env(), capture_output=True, text=True, timeout=90
    )
    assert out.returncode == 0, out.stderr
    assert "gcs: http://127.0.0.1:" in out.stdout and "fleet on udpin://127.0.0.1:" in out.stdout


def test_gcs_fleet_refuses_a_bad_connection_in_one_line():
    cmd = [sys.executable, "-m", "gcs.cli", "--fleet", "--connect", "tcp://x:1", "--port", "0"]
    out = subprocess.run(
        cmd, cwd=ROOT, env=_child_env(), capture_output=True, text=True, timeout=90
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs: error: unsupported connection")


@pytest.mark.timeout(150)
def test_a_trajectory_sent_to_all_is_flown_in_formation_offset_by_each_spawn_position():
    count, spacing_m = 3, 4.0
    swarm = start_swarm(_alloc.next(instances=count), "--spawn", f"line:{spacing_m:g}", count=count)
    fleet = Fleet(FleetLink(f"udpin://127.0.0.1:{swarm.gcs_port}"))
    fleet.start()
    leg_end_ned_m = np.array([1.0, 2.0, -2.5])  # each vehicle's own frame: about its home
    try:

        def ready() -> bool:
            return len(fleet.sysids) == count and all(
                fleet.client(s).model.has_home
                and fleet.client(s).model.gps_fix == "3D"
                and read(fleet.client(s).model).ready  # the navigation filter converged
                for s in fleet.sysids
            )

        assert fleet.wait_for(ready, 40.0), fleet.rows()
        arms = fleet.do("arm", "all")
        assert fleet.wait_for(lambda: all(r.done for r in arms.values()), 15.0)
        assert all(r.ok for r in arms.values()), {s: r.reason for s, r in arms.items()}
        takeoffs = fleet.do("takeoff", "all", altitude_m=2.5)
        assert all(not r.done or r.ok for r in takeoffs.values())

        def all_up() -> bool:
            return all(fleet.client(s).model.rel_alt_m > 2.2 for s in fleet.sysids)

        assert fleet.wait_for(all_up, 40.0), fleet.rows()
        here = fleet.client(1).model.pos_ned_m
        leg = transit(np.array([0.0, 0.0, float(here[2])]), leg_end_ned_m, 1.0)
        flights = fleet.command(lambda c: c.fly_trajectory(leg), "all")
        assert fleet.wait_for(lambda: all(r.done for r in flights.values()), 20.0)
        assert all(r.ok for r in flights.values()), {s: r.reason for s, r in flights.items()}

        def all_there() -> bool:
            with fleet.lock:
                clients = list(fleet.clients.values())
            return all(
                c.trajectory is None
                and float(np.linalg.norm(c.model.pos_ned_m - leg_end_ned_m)) < 0.4
                for c in clients
            )

        assert fleet.wait_for(all_there, 40.0), [c.model.pos_ned_m for c in fleet.clients.values()]
        fleet.select(1)
        poses = fleet.poses()
        for sysid, p in zip(poses.sysids, poses.pos_ned_m, strict=True):
            spawn_ned_m = np.array([spacing_m * (sysid - 1), 0.0, 0.0])
            assert np.linalg.norm(p - (spawn_ned_m + leg_end_ned_m)) < 0.5, (sysid, p)
    finally:
        fleet.close()
        swarm.stop()
