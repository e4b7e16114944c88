"""System tests: the real ``sitl run`` process against a pymavlink ground station over UDP.

These cover what MAVSDK does not exercise: the parameter and mission protocols byte by byte,
command refusals, stream control, robustness to garbage, the ``udpout`` path, two instances
side by side, and the GCS link-loss failsafe. Offsets 20200-20299 belong to this module.
Read-only checks share one SITL (module fixture); tests that fly or change failsafe state
start their own. Every wait is bounded and every process is stopped by its PID.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from conftest import OffsetAllocator, SitlFactory, SitlProcess, start_sitl
from pymavlink import mavutil

from mavcommon.dialect import mavlink2 as mav

PORT_OFFSET_BASE = 20200
pytestmark = pytest.mark.system

WAIT_S = 5.0
SPEED = 4.0
PX4_AUTO = 4
PX4_SUB_RTL = 5
PX4_SUB_LOITER = 3


class Gcs:
    """A pymavlink ground station: 245/190, as MAVSDK and QGC identify themselves."""

    def __init__(self, url: str) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            url, source_system=245, source_component=190, dialect="common"
        )
        self.mav: Any = self.conn.mav

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def raw(self, data: bytes) -> None:
        self.conn.write(data)

    def wait(
        self,
        kind: str | list[str],
        cond: Callable[[Any], bool] = lambda m: True,
        timeout_s: float = WAIT_S,
        sysid: int | None = 1,
    ) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is None:
                continue
            if sysid is not None and m.get_srcSystem() != sysid:
                continue
            if cond(m):
                return m
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def none(self, kind: str, cond: Callable[[Any], bool], within_s: float) -> None:
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is not None and cond(m):
                raise AssertionError(f"unexpected {m}")

    def collect(self, kinds: list[str], wall_s: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kinds, blocking=True, timeout=0.05)
            if m is not None and m.get_srcSystem() == 1:
                out.append(m)
        return out

    def command(self, cmd: int, *params: float, target: int = 1) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.command_long_send(target, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def param(self, name: str) -> Any:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name)


@pytest.fixture(scope="module")
def shared_sitl() -> Iterator[SitlProcess]:
    alloc = OffsetAllocator(PORT_OFFSET_BASE + 50, width=50)
    sp = start_sitl(alloc.next(), speed=SPEED)
    try:
        yield sp
    finally:
        sp.stop()


@pytest.fixture
def gcs(shared_sitl: SitlProcess) -> Iterator[Gcs]:
    g = Gcs(f"udpin:127.0.0.1:{shared_sitl.gcs_port}")
    try:
        g.wait("HEARTBEAT")
        g.heartbeat()
        yield g
    finally:
        g.close()


def _int_bits(value: int) -> float:
    """PX4's bytewise INT32 encoding: the int's bytes reinterpreted as a float32."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _float_bits(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


# ------------------------------------------------------------------------- params --


def test_param_request_list_sends_every_index_once_with_a_consistent_count(gcs: Gcs):
    gcs.mav.param_request_list_send(1, 1)
    first = gcs.wait("PARAM_VALUE")
    count = first.param_count
    assert count > 50
    seen = {first.param_index: first.param_id}
    deadline = time.monotonic() + 15.0
    while len(seen) < count and time.monotonic() < deadline:
        m = gcs.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
        if m is None or m.get_srcSystem() != 1:
            continue
        assert m.param_count == count
        seen.setdefault(m.param_index, m.param_id)
    assert sorted(seen) == list(range(count))
    assert len(set(seen.values())) == count  # names unique
    # Reading by index returns the same name.
    gcs.mav.param_request_read_send(1, 1, b"", 7)
    by_index = gcs.wait("PARAM_VALUE", lambda m: m.param_index == 7)
    assert by_index.param_id == seen[7]


def test_int32_param_set_is_echoed_bytewise_and_applied(gcs: Gcs):
    before = gcs.param("COM_OBL_RC_ACT")
    assert before.param_type == mav.MAV_PARAM_TYPE_INT32
    gcs.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", _int_bits(4), mav.MAV_PARAM_TYPE_INT32)
    echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert echo.param_type == mav.MAV_PARAM_TYPE_INT32
    assert _float_bits(echo.param_value) == 4
    assert _float_bits(gcs.param("COM_OBL_RC_ACT").param_value) == 4
    gcs.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", before.param_value, mav.MAV_PARAM_TYPE_INT32)
    restored = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert _float_bits(restored.param_value) == _float_bits(before.param_value)


def test_out_of_range_param_set_is_refused_with_unchanged_echo_and_statustext(gcs: Gcs):
    before = gcs.param("COM_DL_LOSS_T").param_value
    gcs.mav.param_set_send(1, 1, b"COM_DL_LOSS_T", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T")
    assert echo.param_value == before
    text = gcs.wait("STATUSTEXT", lambda m: "COM_DL_LOSS_T" in m.text)
    assert text.severity <= mav.MAV_SEVERITY_WARNING
    # NaN is refused the same way.
    gcs.mav.param_set_send(1, 1, b"COM_DL_LOSS_T", math.nan, mav.MAV_PARAM_TYPE_REAL32)
    echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "COM_DL_LOSS_T")
    assert echo.param_value == before
    assert gcs.param("COM_DL_LOSS_T").param_value == before


# ------------------------------------------------------------------------ mission --


def _item(seq: int, north_m: float, alt_m: float = 5.0) -> Any:
    lat = round((47.397742 + north_m / 111_320.0) * 1e7)
    return mav.MAVLink_mission_item_int_message(
        1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0.0, 2.0, 0.0, math.nan, lat, 85455940, alt_m, mav.MAV_MISSION_TYPE_MISSION,
    )  # fmt: skip


def _upload(gcs: Gcs, items: list[Any]) -> Any:
    gcs.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
    while True:
        m = gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"])
        if m.get_type() == "MISSION_ACK":
            return m
        gcs.mav.send(items[m.seq])


def test_mission_upload_then_download_returns_the_same_items(gcs: Gcs):
    items = [_item(i, 5.0 * (i + 1)) for i in range(3)]
    ack = _upload(gcs, items)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    count = gcs.wait("MISSION_COUNT").count
    assert count == 3
    back = []
    for seq in range(count):
        gcs.mav.mission_request_int_send(1, 1, seq, mav.MAV_MISSION_TYPE_MISSION)
        back.append(gcs.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
    gcs.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
    for sent, got in zip(items, back, strict=True):
        assert (got.x, got.y, got.command) == (sent.x, sent.y, sent.command)
        assert got.z == pytest.approx(sent.z)


def test_mission_item_out_of_sequence_is_nacked_and_old_mission_kept(gcs: Gcs):
    _upload(gcs, [_item(0, 3.0)])
    gcs.mav.mission_count_send(1, 1, 2, mav.MAV_MISSION_TYPE_MISSION)
    req = gcs.wait("MISSION_REQUEST_INT")
    assert req.seq == 0
    gcs.mav.send(_item(1, 9.0))  # seq 1 while 0 was asked for
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == mav.MAV_MISSION_INVALID_SEQUENCE
    gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT").count == 1
    # A download request past the end is refused too.
    gcs.mav.mission_request_int_send(1, 1, 5, mav.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_ACK").type != mav.MAV_MISSION_ACCEPTED


# ----------------------------------------------------------------------- commands --


def test_unknown_command_gets_unsupported(gcs: Gcs):
    ack = gcs.command(31999, 1.0)
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    assert ack.target_system in (0, 245)


def test_command_for_another_system_is_ignored(gcs: Gcs):
    gcs.mav.command_long_send(42, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    gcs.none("COMMAND_ACK", lambda m: m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    hb = gcs.wait("HEARTBEAT")
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_set_message_interval_is_honoured_on_the_simulation_clock(gcs: Gcs):
    for hz in (20.0, 5.0):
        ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 1e6 / hz)  # ATTITUDE
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        gcs.collect(["ATTITUDE"], 0.3)  # let the old schedule drain
        msgs = gcs.collect(["ATTITUDE"], 2.0)
        t_ms = [m.time_boot_ms for m in msgs]
        span_s = (t_ms[-1] - t_ms[0]) / 1000.0
        rate_hz = (len(t_ms) - 1) / span_s
        # Rate in simulated seconds; a 4 ms tick quantises the period, hence 5 %.
        assert rate_hz == pytest.approx(hz, rel=0.05), (hz, rate_hz)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0)  # back to the default


def test_request_message_is_acked_and_answered(gcs: Gcs):
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    ack = gcs.wait("COMMAND_ACK", lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    version = gcs.wait("AUTOPILOT_VERSION")
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
    home = gcs.wait("HOME_POSITION")
    assert home.latitude == pytest.approx(473977420, abs=2)


def test_garbage_and_nan_fields_neither_crash_nor_change_state(gcs: Gcs, shared_sitl):
    hb0 = gcs.wait("HEARTBEAT")
    junk = [b"", b"\x00", b"\xfd" * 300, bytes(range(256)), b"\xfe\x09" + b"\xff" * 20]
    frame = gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
    junk += [frame[: len(frame) // 2], frame[:-1] + bytes([frame[-1] ^ 0xFF])]  # cut, bad CRC
    for data in junk:
        gcs.raw(data)
    # NaN where numbers belong: arm with NaN param1, mode with NaN, NaN offboard target.
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0,
                              0, 0)  # fmt: skip
    gcs.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, math.nan, math.nan, 0, 0,
                              0, 0)  # fmt: skip
    gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, math.nan, math.nan, math.nan,
        0, 0, 0, 0, 0, 0, math.nan, 0,
    )  # fmt: skip
    gcs.mav.manual_control_send(1, 32767, -32768, 0, 0, 0)
    time.sleep(0.5)
    assert shared_sitl.alive()
    hb = gcs.wait("HEARTBEAT")
    assert hb.custom_mode == hb0.custom_mode
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    pos = gcs.wait("LOCAL_POSITION_NED")
    assert all(math.isfinite(v) for v in (pos.x, pos.y, pos.z))
    # And it still answers.
    assert gcs.command(31999).result == mav.MAV_RESULT_UNSUPPORTED


# --------------------------------------------------------------------- transports --


def test_udpout_client_sending_first_gets_telemetry_back(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED)
    # Nobody listens on the default GCS port: all traffic must come back to this client.
    client = Gcs(f"udpout:127.0.0.1:{sp.gcs_listen_port}")
    try:
        deadline = time.monotonic() + WAIT_S
        got = None
        while got is None and time.monotonic() < deadline:
            client.heartbeat()
            got = client.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        assert got is not None and got.get_srcSystem() == 1
        assert got.autopilot == mav.MAV_AUTOPILOT_PX4
        client.wait("GLOBAL_POSITION_INT")
        assert client.command(31999).result == mav.MAV_RESULT_UNSUPPORTED
    finally:
        client.close()


def test_two_instances_side_by_side_are_sysid_1_and_2(sitl_factory: SitlFactory):
    first = sitl_factory(instance=0, instances=2, speed=SPEED)
    second = sitl_factory(instance=1, port_offset=first.port_offset, speed=SPEED)
    assert second.sysid == 2
    g = Gcs(f"udpin:127.0.0.1:{first.gcs_port}")
    try:
        seen: set[int] = set()
        deadline = time.monotonic() + WAIT_S
        while seen != {1, 2} and time.monotonic() < deadline:
            m = g.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if m is not None:
                seen.add(m.get_srcSystem())
        assert seen == {1, 2}
        # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit (the
        # navigation filter has converged).
        g.wait(
            "SYS_STATUS",
            lambda m: bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK),
            sysid=2,
        )
        # A command for system 2 is answered by system 2 only; system 1 stays disarmed.
        g.heartbeat()
        g.mav.command_long_send(2, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = g.wait("COMMAND_ACK", lambda m: m.command == 400, sysid=2)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        g.wait("HEARTBEAT", lambda m: bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED), sysid=2)
        hb1 = g.wait("HEARTBEAT", sysid=1)
        assert not hb1.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        g.close()


# ---------------------------------------------------------------------- failsafe --


def _px4_mode(hb: Any) -> tuple[int, int]:
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def _time_boot_s(m: Any) -> float:
    return m.time_boot_ms * 1e-3 if hasattr(m, "time_boot_ms") else 0.0


def _drain_sim_time(g: Gcs) -> float:
    """The vehicle's simulated time in the newest frame waiting on the socket."""
    sim_s = 0.0
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        m = g.conn.recv_match(blocking=sim_s == 0.0, timeout=0.05)
        if m is None and sim_s > 0.0:
            return sim_s
        if m is not None and m.get_srcSystem() == 1:
            sim_s = max(sim_s, _time_boot_s(m))
    raise AssertionError(f"no timed message from the vehicle within {WAIT_S} s")


def test_gcs_heartbeat_loss_triggers_rtl_with_the_default_action(sitl_factory: SitlFactory):
    # Only COM_DL_LOSS_T is shortened (to its minimum); NAV_DLL_ACT keeps its default.
    # The loss is timed in simulated seconds below, so the link clock is the simulation's.
    sp = sitl_factory(
        speed=SPEED,
        params={"COM_DL_LOSS_T": 5.0, "MIS_TAKEOFF_ALT": 3.0},
        extra=["--link-clock", "sim"],
    )
    g = Gcs(f"udpin:127.0.0.1:{sp.gcs_port}")
    try:
        g.wait("HEARTBEAT")
        g.heartbeat()
        g.wait("GPS_RAW_INT", lambda m: m.fix_type >= 3)
        # Heartbeats at 5 Hz wall (0.8 s simulated apart at x4), while arming and climbing.
        last_hb = 0.0

        def beat() -> None:
            nonlocal last_hb
            if time.monotonic() - last_hb >= 0.2:
                g.heartbeat()
                last_hb = time.monotonic()

        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            beat()
            g.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = g.wait("COMMAND_ACK", lambda m: m.command == 400)
            if ack.result == mav.MAV_RESULT_ACCEPTED:
                break
            time.sleep(0.2)
        g.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan,
                                math.nan, math.nan)  # fmt: skip
        deadline = time.monotonic() + 15.0
        loiter = False
        while not loiter and time.monotonic() < deadline:
            beat()
            hb = g.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
            if hb is not None and hb.get_srcSystem() == 1:
                loiter = _px4_mode(hb) == (PX4_AUTO, PX4_SUB_LOITER)
        assert loiter, "take-off did not end in hold"
        # Stop the heartbeats: within COM_DL_LOSS_T (5 s simulated) plus margin the vehicle
        # reports RTL in its heartbeat and says why. Time is read from the vehicle's own
        # clock (time_boot_ms), so a machine that slows the vehicle slows the wait with it;
        # the wall limit only bounds a vehicle that stopped.
        t_stop_sim_s = sim_s = _drain_sim_time(g)
        rtl_hb, text = None, None
        wall_deadline = time.monotonic() + 60.0
        while (
            (rtl_hb is None or text is None)
            and sim_s - t_stop_sim_s < 15.0
            and time.monotonic() < wall_deadline
        ):
            m = g.conn.recv_match(blocking=True, timeout=0.05)
            if m is None or m.get_srcSystem() != 1:
                continue
            sim_s = max(sim_s, _time_boot_s(m))
            if m.get_type() == "STATUSTEXT" and "Data link lost" in m.text:
                text = m
            elif (
                m.get_type() == "HEARTBEAT"
                and rtl_hb is None
                and _px4_mode(m) == (PX4_AUTO, PX4_SUB_RTL)
            ):
                rtl_hb = m
                elapsed_sim_s = sim_s - t_stop_sim_s
                assert elapsed_sim_s > 4.0  # not before the timeout (less one beat period)
        assert rtl_hb is not None, "no RTL in the heartbeat after the link loss"
        assert text is not None and text.severity <= mav.MAV_SEVERITY_WARNING
        assert rtl_hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        g.close()
