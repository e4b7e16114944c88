"""The estimator view: the filter's health and its error against a simulator's truth,
from ESTIMATOR_STATUS and SIM_STATE (fake link), and from the real vehicle over UDP."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs.client import GcsClient
from gcs.instruments import Level, read
from gcs.link import FakeLink, UdpLink, parse_endpoint
from gcs.logtools import load_tlog
from gcs.replay import ReplaySource
from gcs.tlog import ConnectionLog
from mavcommon.dialect import mavlink2 as mavlink
from tests.conftest import SitlFactory

PORT_OFFSET_BASE = 24700
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
M_PER_DEG_LAT = math.pi / 180.0 * 6378137.0

# ESTIMATOR_STATUS_FLAGS of a healthy GPS-aided solution.
HEALTHY = (
    mavlink.ESTIMATOR_ATTITUDE
    | mavlink.ESTIMATOR_VELOCITY_HORIZ
    | mavlink.ESTIMATOR_VELOCITY_VERT
    | mavlink.ESTIMATOR_POS_HORIZ_ABS
    | mavlink.ESTIMATOR_POS_VERT_ABS
)


class Clock:
    def __init__(self) -> None:
        self.t = 10.0

    def __call__(self) -> float:
        return self.t


def _client(stream_truth: bool = True) -> tuple[GcsClient, FakeLink, Clock]:
    link, clock = FakeLink(), Clock()
    c = GcsClient(link, clock=clock, stream_truth=stream_truth)
    link.inject(mavlink.MAVLink_heartbeat_message(2, mavlink.MAV_AUTOPILOT_PX4, 1, 0, 3, 3))
    c.step()
    return c, link, clock


def _estimate(link: FakeLink, north_m: float, east_m: float, up_m: float, vel=(0.0, 0.0, 0.0)):
    lat = LAT0 + north_m / M_PER_DEG_LAT
    lon = LON0 + east_m / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))
    link.inject(mavlink.MAVLink_local_position_ned_message(0, north_m, east_m, -up_m, *vel))
    link.inject(
        mavlink.MAVLink_global_position_int_message(
            0, round(lat * 1e7), round(lon * 1e7), round((ALT0 + up_m) * 1000),
            round(up_m * 1000), round(vel[0] * 100), round(vel[1] * 100), round(vel[2] * 100),
            0,
        )
    )  # fmt: skip


def _truth(link: FakeLink, north_m: float, east_m: float, up_m: float) -> None:
    lat = LAT0 + north_m / M_PER_DEG_LAT
    lon = LON0 + east_m / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))
    link.inject(
        mavlink.MAVLink_sim_state_message(
            1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0,
            lat, lon, ALT0 + up_m, 0.0, 0.0, 0.0, 0.0, 0.0,
            round(lat * 1e7), round(lon * 1e7),
        )
    )  # fmt: skip


def test_estimate_minus_truth_is_the_offset_between_them_in_ned():
    c, link, _ = _client()
    # Estimate at (10 N, -4 E, 5 up); truth 0.6 m south, 0.3 m east and 0.2 m higher.
    _estimate(link, 10.0, -4.0, 5.0)
    _truth(link, 9.4, -3.7, 5.2)
    c.step()
    err = c.model.est_error_ned_m
    # Δd = estimate down − truth down = −5 − (−5.2) = +0.2; degE7 quantisation ~1 cm.
    np.testing.assert_allclose(err, [0.6, -0.3, 0.2], atol=0.02)
    np.testing.assert_allclose(c.model.truth_pos_ned_m, [9.4, -3.7, -5.2], atol=0.02)
    t, v = c.model.series_est_error.arrays()
    assert len(t) == 1 and v[0, 0] == pytest.approx(math.hypot(0.6, 0.3, 0.2), abs=0.02)


def test_an_estimate_received_earlier_is_carried_forward_on_its_velocity():
    c, link, clock = _client()
    # Flying north at 5 m/s: the truth arrives 40 ms after the estimate, 0.2 m further on.
    _estimate(link, 0.0, 0.0, 5.0, vel=(5.0, 0.0, 0.0))
    c.step()
    clock.t += 0.04
    _truth(link, 0.2, 0.0, 5.0)
    c.step()
    np.testing.assert_allclose(c.model.est_error_ned_m, [0.0, 0.0, 0.0], atol=0.02)


def test_the_instruments_say_what_the_filter_reports():
    c, link, _ = _client()
    assert read(c.model).estimator_level is Level.UNKNOWN  # nothing reported yet

    def status(flags: int, pos_ratio: float = 0.2) -> None:
        # Test ratios: velocity, horizontal and vertical position, mag, HAGL, airspeed.
        link.inject(
            mavlink.MAVLink_estimator_status_message(
                0, flags, 0.1, pos_ratio, 0.3, 0.1, 0.0, 0.0, 0.4, 0.7
            )
        )

    status(HEALTHY)
    c.step()
    i = read(c.model)
    assert i.estimator_level is Level.OK and "±0.4 m" in i.estimator, i.estimator
    status(HEALTHY & ~mavlink.ESTIMATOR_POS_HORIZ_ABS)
    c.step()
    i = read(c.model)
    assert i.estimator_level is Level.CRITICAL and "no horizontal position" in i.estimator
    status(HEALTHY | mavlink.ESTIMATOR_GPS_GLITCH, pos_ratio=3.0)
    c.step()
    i = read(c.model)
    assert "GPS glitch" in i.estimator and "pos test ratio 3.0" in i.estimator, i.estimator


@pytest.mark.parametrize("stream_truth", [True, False])
def test_the_page_s_client_asks_the_vehicle_for_its_truth_once_connected(stream_truth: bool):
    _, link, _ = _client(stream_truth)
    asks = [
        m
        for m in link.sent_of_type("COMMAND_LONG")
        if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        and int(m.param1) == mavlink.MAVLINK_MSG_ID_SIM_STATE
    ]
    assert len(asks) == (1 if stream_truth else 0)
    assert all(a.param2 > 0 for a in asks)


@pytest.fixture
def vehicle(sitl_factory: SitlFactory, tmp_path: Path) -> Iterator[tuple[GcsClient, Path]]:
    # On its navigation filter (the default, said here so the test does not hang on it);
    # the ground station logs a tlog.
    sp = sitl_factory(speed=2.0, params={"SIM_EST": 1})
    log = ConnectionLog(tmp_path, time.time)
    link = UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}"))
    client = GcsClient(link, log=log, stream_truth=True)
    client.start()
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        yield client, tmp_path
    finally:
        client.close()


def test_the_real_vehicle_on_its_filter_shows_a_small_error_live_and_in_replay(
    vehicle: tuple[GcsClient, Path],
):
    c, log_dir = vehicle
    m = c.model
    assert c.wait_for(lambda: len(m.series_est_error) >= 20, 30), m.msg_counts
    assert c.wait_for(lambda: m.estimator_seen and not m.estimator_problems, 30), (
        m.estimator_problems
    )
    _, err = m.series_est_error.arrays()
    # GPS-aided filter at rest: metres at most, and not the exact truth (it is an estimate).
    assert np.all(err[:, 0] < 3.0), err[:, 0].max()
    assert np.any(err[:, 0] > 1e-3), "the estimate equals the truth: no filter in the loop"
    assert np.all(np.isfinite(m.truth_pos_ned_m))
    assert read(c.model).estimator_level is Level.OK
    c.close()
    tlogs = sorted(log_dir.glob("*.tlog"))
    assert tlogs, list(log_dir.iterdir())
    log = load_tlog(tlogs[-1])
    replay = ReplaySource(log)
    replay.seek(log.messages[-1].t_s)
    t, v = replay.model.series_est_error.arrays()
    assert len(t) >= 20 and np.all(v[:, 0] < 3.0)
