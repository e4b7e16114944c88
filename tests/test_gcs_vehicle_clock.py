"""Offboard trajectories run on the vehicle's clock, as the vehicle flies their feedforward.

A simulator at 2x (or slowed by load) flies a setpoint's velocity in its own seconds; a
reference paced by the ground station's clock then moves at a speed other than the one
it sends, and the vehicle tracks it off by the difference. These tests drive a fake link
whose vehicle reports ``time_boot_ms`` at a chosen pace and look at the setpoints sent.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.client import OFFBOARD_LEAD_S, GcsClient
from gcs.link import FakeLink
from gcs.trajectories import helix
from gcs.vehicle_clock import MAX_EXTRAPOLATION_S, VehicleClock
from mavcommon.dialect import mavlink2 as mavlink

PX4 = mavlink.MAV_AUTOPILOT_PX4


@given(
    rate=st.floats(0.2, 20.0),
    jitter_s=st.floats(0.0, 0.004),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=60, deadline=None)
def test_the_clock_measures_the_vehicles_pace_through_receive_jitter(
    rate: float, jitter_s: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    clock = VehicleClock()
    local_s = 50.0
    for k in range(200):  # 4 s of 50 Hz telemetry
        boot_s = 10.0 + rate * k * 0.02
        clock.observe(round(boot_s * 1000) / 1000, local_s + k * 0.02 + rng.uniform(0, jitter_s))
    assert clock.running
    assert clock.rate == pytest.approx(rate, rel=0.05, abs=0.01)
    now = clock.now_s(local_s + 199 * 0.02 + 0.01)
    assert now is not None and now == pytest.approx(10.0 + rate * 3.99, abs=0.02 * rate + 0.01)


def test_a_stuck_boot_time_is_no_clock_and_a_silent_vehicle_does_not_advance() -> None:
    clock = VehicleClock()
    for k in range(100):
        clock.observe(0.0, 1.0 + 0.02 * k)
    assert not clock.running and clock.now_s(5.0) is None
    for k in range(100):
        clock.observe(0.02 * k, 10.0 + 0.02 * k)
    last = clock.now_s(12.0)
    assert last is not None
    # Silence: extrapolated at most MAX_EXTRAPOLATION_S, then frozen.
    assert clock.now_s(100.0) == pytest.approx(1.98 + MAX_EXTRAPOLATION_S, abs=1e-6)


def test_the_clock_never_steps_back_and_restarts_after_a_reboot() -> None:
    clock = VehicleClock()
    for k in range(100):
        clock.observe(0.02 * k, 0.02 * k)
    ahead = clock.now_s(1.98 + 0.3)  # extrapolated past the last frame
    clock.observe(1.99, 2.30)  # a late frame that says less
    after = clock.now_s(2.30)
    assert ahead is not None and after is not None and after >= ahead
    for k in range(100):
        clock.observe(0.02 * k, 10.0 + 0.02 * k)  # booted again
    again = clock.now_s(10.0 + 1.98)
    assert again is not None and again == pytest.approx(1.98, abs=1e-6)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _fly_helix_on_a_vehicle_at(pace: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(local time, setpoint position, setpoint velocity) streamed to a vehicle whose boot
    clock runs ``pace`` times ours."""
    clock = Clock()
    link = FakeLink()
    c = GcsClient(link, clock=clock)
    boot0_s = clock.t

    def telemetry() -> None:
        boot_ms = round((clock.t - boot0_s) * pace * 1000)
        link.inject(mavlink.MAVLink_local_position_ned_message(boot_ms, 0.0, 0.0, -3.0, 0, 0, 0))

    link.inject(mavlink.MAVLink_heartbeat_message(2, PX4, 1 | 128, (4 << 16) | (3 << 24), 3, 3))
    for _ in range(100):
        clock.t += 0.02
        telemetry()
        c.step()
    traj = helix(radius_m=2.0, turns=1.0, speed_m_s=1.5, centre_ned_m=(-2.0, 0.0, -3.0))
    c.fly_trajectory(traj)
    out: list[tuple[float, np.ndarray, np.ndarray]] = []
    acked = False
    for _ in range(int(6.0 / 0.01)):
        clock.t += 0.01
        if round(clock.t * 100) % 2 == 0:
            telemetry()
        if not acked and link.sent_of_type("COMMAND_LONG"):
            link.inject(mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 255, 190))
            acked = True
        n = len(link.sent)
        c.step()
        for m in link.sent[n:]:
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                out.append((clock.t, np.array([m.x, m.y, m.z]), np.array([m.vx, m.vy, m.vz])))
    c.close()
    assert acked and len(out) > 100
    return out


@pytest.mark.parametrize("pace", [0.5, 1.0, 2.0, 4.0])
def test_the_streamed_reference_moves_as_fast_as_its_velocity_says_in_vehicle_seconds(
    pace: float,
) -> None:
    sent = _fly_helix_on_a_vehicle_at(pace)
    moving = [s for s in sent if s[0] > sent[0][0] + OFFBOARD_LEAD_S + 0.5]
    # Over each pair of setpoints: distance moved / vehicle time elapsed = speed claimed.
    ratios = []
    for (t0, p0, v0), (t1, p1, _v1) in itertools.pairwise(moving):
        claimed = float(np.linalg.norm(v0))
        if claimed > 1.0 and t1 > t0:
            ratios.append(float(np.linalg.norm(p1 - p0)) / ((t1 - t0) * pace) / claimed)
    assert len(ratios) > 20
    assert np.median(ratios) == pytest.approx(1.0, abs=0.05), (pace, np.median(ratios))


def test_without_a_vehicle_clock_the_trajectory_runs_on_ours() -> None:
    sent = _fly_helix_on_a_vehicle_at(0.0)  # time_boot_ms stays 0
    moving = [s for s in sent if s[0] > sent[0][0] + OFFBOARD_LEAD_S + 0.5]
    (t0, p0, v0), (t1, p1, _) = moving[0], moving[10]
    assert math.isclose(
        float(np.linalg.norm(p1 - p0)) / (t1 - t0), float(np.linalg.norm(v0)), rel_tol=0.1
    )
