"""System tests: the telemetry of the real ``sitl run`` process, read by real clients.

MAVSDK (``mavsdk.asyncio``, API link) reads altitude, odometry, IMU and pressure after a
take-off and they must agree with the vehicle's position; a pymavlink ground station (GCS
link) requests every message the vehicle can produce, changes a stream's rate and measures
it, and flies a clean flight whose GCS-link tlog pymavlink's own ``mavloss.py`` must find
loss-free. Offsets 21500-21599 belong to this module. Every wait is bounded and every
process is stopped by its PID.
"""

from __future__ import annotations

import asyncio
import math
import re
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pymavlink
import pytest
from conftest import SitlFactory, SitlProcess
from fake_autopilot import FakeAutopilot
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from pymavlink import mavutil

from mavcommon.dialect import mavlink2 as mav
from sitl.mavlink.telemetry import (
    DEFAULT_RATES_HZ,
    ID_POSITION_TARGET_LOCAL_NED,
    ID_PROTOCOL_VERSION,
    ID_WIND_COV,
    PROFILE_NORMAL,
    MAVLink_protocol_version_message,
    TelemetryService,
    isa_altitude_m,
)

PORT_OFFSET_BASE = 21500
pytestmark = pytest.mark.system

SPEED = 4.0
WAIT_S = 5.0
TAKEOFF_ALT_M = 5.0
G = 9.80665
# Producible but only with data behind them: a wind estimate (none in the simulation yet)
# and a position setpoint (none while disarmed). Asked for without, the answer is
# TEMPORARILY_REJECTED, as the MAVLink spec says for "not available yet".
CONDITIONAL = {ID_WIND_COV, ID_POSITION_TARGET_LOCAL_NED}
PRODUCIBLE = sorted(TelemetryService(FakeAutopilot(), sysid=1).producible)


def _src_system(m: Any) -> int:
    # pymavlink leaves the header of a message it has no class for empty: read the frame.
    return m.get_msgbuf()[5] if m.get_type().startswith("UNKNOWN_") else m.get_srcSystem()


def _kind(msgid: int) -> str:
    if msgid == ID_PROTOCOL_VERSION:
        return "UNKNOWN_300"  # pymavlink's common dialect has no PROTOCOL_VERSION
    return mav.mavlink_map[msgid].msgname


# --------------------------------------------------------------------- MAVSDK ----


async def _first(gen: AsyncIterator[Any], what: str, timeout_s: float = 10.0) -> Any:
    async def take() -> Any:
        async for item in gen:
            return item
        raise AssertionError(f"{what}: the subscription ended")

    try:
        return await asyncio.wait_for(take(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"{what}: nothing within {timeout_s} s (wall)") from None
    finally:
        await gen.aclose()  # type: ignore[attr-defined]


async def _until(pred: Callable[[], Any], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if await pred():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"{what} not reached within {timeout_s} s (wall)")


async def _fly_and_read(sp: SitlProcess) -> dict[str, Any]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{sp.api_port}")
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
        assert system is not None, "no autopilot discovered"
        action, tel = ActionAsync(system), TelemetryAsync(system)
        try:

            async def ready() -> bool:
                h = await tel.health()
                return bool(h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

            await _until(ready, 15.0, "health ok")
            got: dict[str, Any] = {
                "ground_pressure": await _first(tel.subscribe_scaled_pressure(), "pressure"),
                "ground_altitude": await _first(tel.subscribe_altitude(), "altitude"),
            }
            await asyncio.wait_for(action.set_takeoff_altitude(TAKEOFF_ALT_M), 10.0)
            await asyncio.wait_for(action.arm(), 10.0)
            await asyncio.wait_for(action.takeoff(), 10.0)

            async def holding() -> bool:
                pos = await tel.position()
                mode = await tel.flight_mode()
                return (
                    abs(pos.relative_altitude_m - TAKEOFF_ALT_M) < 0.3 and mode == FlightMode.HOLD
                )

            await _until(holding, 30.0, "hover at the take-off altitude")
            await asyncio.sleep(1.0)  # settle: the messages below are sampled one after another
            got["position"] = await tel.position()
            got["altitude"] = await _first(tel.subscribe_altitude(), "altitude")
            got["odometry"] = await _first(tel.subscribe_odometry(), "odometry")
            got["imu"] = await _first(tel.subscribe_imu(), "imu")
            got["pressure"] = await _first(tel.subscribe_scaled_pressure(), "pressure")
            got["unix_us"] = await _first(tel.subscribe_unix_epoch_time(), "unix time")
            got["pvn"] = await tel.position_velocity_ned()
            return got
        finally:
            action.destroy()
            tel.destroy()


def test_mavsdk_altitude_odometry_imu_and_pressure_agree_with_the_position(
    sitl_factory: SitlFactory,
):
    # Exact sensors, still flown on the filter: the pressure's ISA altitude is held to
    # 0.5 m of the position, which a modelled baro's 0.5 m (1 sigma) turn-on bias is not.
    sp = sitl_factory(speed=SPEED, params={"SIM_NOISE_SCALE": 0.0})
    wall_before_us = time.time() * 1e6
    got = asyncio.run(asyncio.wait_for(_fly_and_read(sp), 120.0))
    pos, alt, odo, imu, pvn = (got[k] for k in ("position", "altitude", "odometry", "imu", "pvn"))
    hover_m = 0.25  # the vehicle moves that little at hover between two samples

    assert alt.altitude_relative_m == pytest.approx(pos.relative_altitude_m, abs=hover_m)
    assert alt.altitude_amsl_m == pytest.approx(pos.absolute_altitude_m, abs=hover_m)
    assert alt.altitude_local_m == pytest.approx(-pvn.position.down_m, abs=hover_m)
    assert alt.altitude_monotonic_m == pytest.approx(alt.altitude_amsl_m, abs=0.01)
    assert math.isnan(alt.altitude_terrain_m) and math.isnan(alt.bottom_clearance_m)
    assert got["ground_altitude"].altitude_relative_m == pytest.approx(0.0, abs=0.1)

    assert odo.position_body.z_m == pytest.approx(-alt.altitude_local_m, abs=hover_m)
    assert odo.position_body.x_m == pytest.approx(pvn.position.north_m, abs=hover_m)
    assert math.hypot(odo.velocity_body.x_m_s, odo.velocity_body.y_m_s) < 0.5
    q = odo.q
    assert math.sqrt(q.w**2 + q.x**2 + q.y**2 + q.z**2) == pytest.approx(1.0, abs=1e-4)

    # An accelerometer at hover reads the specific force: about -g along body z.
    assert imu.acceleration_frd.down_m_s2 == pytest.approx(-G, abs=0.6)
    assert abs(imu.acceleration_frd.forward_m_s2) < 0.6
    assert abs(imu.angular_velocity_frd.down_rad_s) < 0.2
    assert imu.magnetic_field_frd.down_gauss == pytest.approx(0.43, abs=0.05)

    # The barometer: the ISA altitude of the pressure, and it fell by the climb.
    ground, air = got["ground_pressure"], got["pressure"]
    assert isa_altitude_m(air.absolute_pressure_hpa * 100.0) == pytest.approx(
        pos.absolute_altitude_m, abs=0.5
    )
    climbed_m = isa_altitude_m(air.absolute_pressure_hpa * 100.0) - isa_altitude_m(
        ground.absolute_pressure_hpa * 100.0
    )
    assert climbed_m == pytest.approx(pos.relative_altitude_m, abs=0.5)

    # SYSTEM_TIME: the start wall time plus simulated time, so ahead of the wall clock at x4.
    assert got["unix_us"] > wall_before_us - 60e6
    assert got["unix_us"] < time.time() * 1e6 + 3600e6


# ------------------------------------------------------------------- pymavlink ----


class Gcs:
    """A pymavlink ground station (255/190) on the GCS link; sends are serialised so the
    heartbeat thread and the test never reuse a sequence number."""

    def __init__(self, sp: SitlProcess) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{sp.gcs_port}", source_system=255, source_component=190,
            dialect="common",
        )  # fmt: skip
        self.mav: Any = self.conn.mav
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, daemon=True)
        self._beat.start()

    def _heartbeats(self) -> None:
        while not self._stop.wait(1.0 / SPEED):
            self.send(lambda: self.mav.heartbeat_send(6, 8, 0, 0, 0))

    def close(self) -> None:
        self._stop.set()
        self._beat.join(timeout=5.0)
        self.conn.close()

    def send(self, fn: Callable[[], None]) -> None:
        with self._lock:
            fn()

    def wait(self, kind: str | list[str], cond: Callable[[Any], bool] = lambda m: True,
             timeout_s: float = WAIT_S) -> Any:  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is not None and _src_system(m) == 1 and cond(m):
                return m
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def command(self, cmd: int, *params: float) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(lambda: self.mav.command_long_send(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def drain(self, wall_s: float) -> None:
        """Read and drop whatever arrives for ``wall_s`` (frames still in flight)."""
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            self.conn.recv_match(blocking=True, timeout=0.05)

    def collect(self, kind: str, wall_s: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is not None and m.get_srcSystem() == 1:
                out.append(m)
        return out


@pytest.fixture
def gcs(sitl_factory: SitlFactory) -> Any:
    g = Gcs(sitl_factory(speed=SPEED))
    try:
        g.wait("HEARTBEAT", timeout_s=15.0)
        yield g
    finally:
        g.close()


def test_request_message_returns_every_producible_message_on_the_gcs_link(gcs: Gcs):
    # Quiet the link first, so what arrives below was sent because it was asked for.
    for msgid in DEFAULT_RATES_HZ[PROFILE_NORMAL]:
        ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, -1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
    gcs.drain(0.3)
    for msgid in PRODUCIBLE:
        ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, msgid)
        if msgid in CONDITIONAL and ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED:
            text = gcs.wait("STATUSTEXT", lambda m: "not available" in m.text)
            assert _kind(msgid) in text.text
            continue
        assert ack.result == mav.MAV_RESULT_ACCEPTED, _kind(msgid)
        got = gcs.wait(_kind(msgid), timeout_s=2.0)
        if msgid == ID_PROTOCOL_VERSION:
            frame = got.get_msgbuf()
            pv = MAVLink_protocol_version_message.decode(bytes(frame[10 : 10 + frame[1]]))
            assert (pv.version, pv.max_version) == (200, 200)


def test_unknown_message_ids_get_a_clear_refusal(gcs: Gcs):
    ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, 65)  # RC_CHANNELS: no RC in the simulation
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    text = gcs.wait("STATUSTEXT", lambda m: "RC_CHANNELS" in m.text)
    assert "not produced" in text.text
    assert gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999).result == mav.MAV_RESULT_UNSUPPORTED
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000)
    assert ack.result == mav.MAV_RESULT_DENIED
    gcs.wait("STATUSTEXT", lambda m: "9999" in m.text)
    gcs.wait("HEARTBEAT")  # and the vehicle carries on


def _rate_hz(msgs: list[Any]) -> float:
    """Messages per *simulated* second, from the vehicle's own time stamps."""
    stamps = [m.time_usec for m in msgs]
    assert len(stamps) >= 3, f"only {len(stamps)} messages"
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6)


def test_set_message_interval_changes_the_measured_rate_of_a_stream(gcs: Gcs):
    assert _rate_hz(gcs.collect("ALTITUDE", 6.0 / SPEED + 1.0)) == pytest.approx(1.0, rel=0.1)
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 141, 50_000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    gcs.drain(0.2)
    assert _rate_hz(gcs.collect("ALTITUDE", 1.5)) == pytest.approx(20.0, rel=0.1)
    ack = gcs.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 141)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert gcs.wait("MESSAGE_INTERVAL", lambda m: m.message_id == 141).interval_us == 50_000
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 141, -1)
    gcs.drain(0.3)
    assert gcs.collect("ALTITUDE", 1.0) == []
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 141, 0)  # back to the profile's 1 Hz
    assert _rate_hz(gcs.collect("ALTITUDE", 6.0 / SPEED + 1.0)) == pytest.approx(1.0, rel=0.1)


# ------------------------------------------------------------------------ tlog ----

_TOTAL = re.compile(r"^Total: (\d+) packets, (\d+) lost ([\d.]+)%", re.M)
_ROW = re.compile(r"^\s+(\d+)\s+(\d+)\s+(\d+)\s+(\d+)\s+[\d.]+%", re.M)


def _mavloss(path: Path) -> tuple[int, int, dict[tuple[int, int], int]]:
    """pymavlink's own mavloss.py on a file: (packets, lost, packets per source)."""
    tool = Path(pymavlink.__file__).parent / "tools" / "mavloss.py"
    out = subprocess.run(
        [sys.executable, str(tool), str(path)], capture_output=True, text=True, timeout=120
    ).stdout
    total = _TOTAL.search(out)
    assert total, out
    rows = {(int(a), int(b)): int(n) for a, b, n, _ in _ROW.findall(out)}
    return int(total.group(1)), int(total.group(2)), rows


def test_mavloss_finds_no_loss_in_the_gcs_link_tlog_of_a_clean_flight(
    sitl_factory: SitlFactory, tmp_path: Path
):
    log = tmp_path / "flight.tlog"
    sp = sitl_factory(
        speed=SPEED,
        params={"MIS_TAKEOFF_ALT": 2.0},
        extra=["--log", str(log), "--log-links", "all"],
    )
    g = Gcs(sp)
    try:
        g.wait("GPS_RAW_INT", lambda m: m.fix_type >= 3, timeout_s=15.0)
        for _ in range(20):
            if g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED:
                break
            time.sleep(0.25)
        else:
            raise AssertionError("arming was refused 20 times")
        nan = math.nan
        ack = g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        for sub_mode in (2, 3):  # AUTO.TAKEOFF, then AUTO.LOITER at the take-off altitude
            g.wait("HEARTBEAT", lambda m, sub=sub_mode: m.custom_mode == (sub << 24 | 4 << 16),
                   timeout_s=20.0)  # fmt: skip
        assert g.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED
        g.wait("HEARTBEAT", lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED,
               timeout_s=30.0)  # fmt: skip
    finally:
        g.close()
    assert sp.stop() == 0  # SIGTERM: the vehicle flushes and closes its tlogs

    packets, lost, by_source = _mavloss(log)
    assert lost == 0 and packets > 1000
    assert by_source[(1, 1)] > 1000 and by_source[(255, 190)] > 5  # both directions
    _, api_lost, api_sources = _mavloss(log.with_name("flight.api.tlog"))
    assert api_lost == 0 and api_sources[(1, 1)] > 1000
    # One link per file: the onboard-only streams stay out of the GCS link's record.
    reader = mavutil.mavlink_connection(str(log))
    kinds = set()
    while (m := reader.recv_match()) is not None:
        kinds.add(m.get_type())
    assert "ALTITUDE" in kinds and not kinds & {"ODOMETRY", "HIGHRES_IMU", "SYSTEM_TIME"}
