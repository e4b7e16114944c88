"""Sticks that hold: a held button streams an unbroken deflection, whatever the browser's
timer rate; switching stick style never lets the vehicle see its sticks vanish; body
rates + thrust starts at the vehicle's hover thrust.

The fast tests drive the client on a fake clock and link; the system test flies a real
``sitl run`` from the real page, with the browser's hold repeats sent over viser's
WebSocket at 4 a second, and reads the result from the ground station's tlog.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from gcs.client import GcsClient, StickAxis
from gcs.link import FakeLink, UdpLink, parse_endpoint
from gcs.sticks import HOLD_TIMEOUT_S, StickStyle, VirtualSticks
from gcs.tlog import ConnectionLog, TlogReader
from gcs.view import GcsView
from gcs.view.sticks import STICK_HOLD_DEFLECTION, STICK_HOLD_HZ
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.modes import Px4Mode
from mavcommon.tlog import LINK_SENT
from tests.conftest import SitlFactory
from tests.test_gcs_viser_ws import BrowserStandIn

PORT_OFFSET_BASE = 22700
BROWSER_TICKS_HZ = 4.0  # a loaded or background tab's timer rate
LOOP_DT_S = 0.01


class Clock:
    def __init__(self) -> None:
        self.t = 10.0

    def __call__(self) -> float:
        return self.t


ARMED_CUSTOM = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _heartbeat(main_mode: int) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        2, mavlink.MAV_AUTOPILOT_PX4, ARMED_CUSTOM, main_mode << 16, 4, 3
    )


def _client() -> tuple[GcsClient, FakeLink, Clock]:
    clock, link = Clock(), FakeLink()
    c = GcsClient(link, clock=clock)
    link.inject(_heartbeat(Px4Mode.POSCTL.main_mode))  # armed, flying in POSCTL
    c.step()
    link.clear_sent()
    return c, link, clock


def _run(c: GcsClient, clock: Clock, until_s: float, each=None, ack_modes: bool = True) -> None:
    """Step the client; the stand-in vehicle heartbeats and accepts every mode change."""
    main_mode = Px4Mode.from_name(c.model.mode) or Px4Mode.POSCTL
    next_hb = clock.t
    acked = 0
    while clock.t < until_s:
        clock.t += LOOP_DT_S
        if each is not None:
            each(clock.t)
        if ack_modes:
            cmds = [m for m in c.link.sent if m.get_type() == "COMMAND_LONG"]  # type: ignore[attr-defined]
            for cmd in cmds[acked:]:
                if cmd.command == mavlink.MAV_CMD_DO_SET_MODE:
                    main_mode = Px4Mode((int(cmd.param2), int(cmd.param3)))
                    ack = mavlink.MAVLink_command_ack_message(
                        cmd.command, mavlink.MAV_RESULT_ACCEPTED
                    )
                    c.link.inject(ack)  # type: ignore[attr-defined]
            acked = len(cmds)
        if clock.t >= next_hb:
            next_hb += 1.0
            c.link.inject(_heartbeat(main_mode.main_mode))  # type: ignore[attr-defined]
        c.step()


def _manual_x(link: FakeLink) -> list[int]:
    return [m.x for m in link.sent_of_type("MANUAL_CONTROL")]


# -- fast: fake clock --------------------------------------------------------------------


@pytest.mark.parametrize("ticks_hz", [BROWSER_TICKS_HZ, STICK_HOLD_HZ, 2.0])
def test_a_held_button_streams_one_unbroken_deflection_at_any_timer_rate(ticks_hz: float):
    c, link, clock = _client()
    c.start_sticks(StickStyle.MANUAL, Px4Mode.POSCTL)
    _run(c, clock, clock.t + 0.5)
    link.clear_sent()
    v = STICK_HOLD_DEFLECTION
    t0 = clock.t
    next_tick = [t0]

    def repeat(t: float) -> None:
        if t >= next_tick[0]:
            next_tick[0] += 1.0 / ticks_hz
            c.hold_stick(StickAxis.PITCH, v)

    _run(c, clock, t0 + 3.0, repeat)
    xs = _manual_x(link)
    want = round(v * 1000)
    assert len(xs) >= 3.0 * 25 * 0.95, f"only {len(xs)} MANUAL_CONTROL in 3 s"
    assert xs[0] == want or xs[1] == want
    assert all(x == want for x in xs[1:]), f"the held stick dropped out: {sorted(set(xs))}"
    # Let go: the click arrives and the next message is centred; a repeat that was
    # already in flight does not deflect it again.
    link.clear_sent()
    c.end_stick_hold(StickAxis.PITCH)
    c.hold_stick(StickAxis.PITCH, v)
    _run(c, clock, clock.t + 0.2)
    assert _manual_x(link) and all(x == 0 for x in _manual_x(link))


def test_a_held_button_whose_release_is_lost_springs_back_after_the_hold_timeout():
    c, _link, clock = _client()
    c.start_sticks(StickStyle.MANUAL, Px4Mode.POSCTL)
    c.hold_stick(StickAxis.ROLL, -0.6)
    t_last = clock.t
    _run(c, clock, t_last + HOLD_TIMEOUT_S + 0.1)
    k = c.stick_positions()
    assert k.roll == 0.0 and k.pitch == 0.0


def test_a_slider_left_alone_still_springs_back_quickly():
    k = VirtualSticks()
    k.move_right(0.5, 0.0, 0.0)
    k.tick(k.release_after_s - 0.01)
    assert k.pitch == 0.5
    k.tick(k.release_after_s + 0.01)
    assert k.pitch == 0.0


def test_bad_hold_axis_is_one_clear_error():
    with pytest.raises(ValueError, match="unknown stick axis 'elevator'"):
        VirtualSticks().hold("elevator", 0.5, 0.0)
    with pytest.raises(ValueError, match="hold_timeout_s must be positive"):
        VirtualSticks(hold_timeout_s=0.0)


def test_switching_from_manual_sticks_to_rates_keeps_manual_control_until_offboard():
    c, link, clock = _client()
    c.start_sticks(StickStyle.MANUAL, Px4Mode.POSCTL)
    _run(c, clock, clock.t + 1.0)
    link.clear_sent()
    req = c.start_sticks(StickStyle.RATES)
    t0 = clock.t
    _run(c, clock, t0 + 1.0, ack_modes=False)  # OFFBOARD not asked for yet: still bridging
    t_manual = [m for m in link.sent_of_type("MANUAL_CONTROL")]
    assert len(t_manual) >= 1.0 * 25 * 0.9, "MANUAL_CONTROL stopped while OFFBOARD was pending"
    assert all((m.x, m.y, m.z, m.r) == (0, 0, 500, 0) for m in t_manual), "bridge not centred"
    assert link.sent_of_type("SET_ATTITUDE_TARGET")
    # OFFBOARD asked for and accepted: the bridge ends.
    link.clear_sent()
    _run(c, clock, clock.t + 0.5)
    assert req.ok, req.summary()
    link.clear_sent()
    _run(c, clock, clock.t + 1.0)
    assert not link.sent_of_type("MANUAL_CONTROL")


def test_rates_start_at_the_vehicles_hover_thrust():
    c, link, clock = _client()
    assert c.hover_thrust == 0.5  # PX4's default until the vehicle says
    link.inject(mavlink.MAVLink_param_value_message(b"MPC_THR_HOVER", 0.37, 9, 100, 5))
    c.step()
    c.start_sticks(StickStyle.RATES)
    _run(c, clock, clock.t + 0.1)
    (sp, *_) = link.sent_of_type("SET_ATTITUDE_TARGET")
    assert sp.thrust == pytest.approx(0.37, abs=1e-6)


def test_the_sticks_tab_reads_throttle_hover_and_climb():
    c, link, _clock = _client()
    view = GcsView(c, host="127.0.0.1", port=0)
    try:
        link.inject(mavlink.MAVLink_local_position_ned_message(0, 1.0, 2.0, -5.0, 0.0, 0.0, -1.5))
        c.step()
        view.refresh()
        text = view.sticks.readout.content
        assert "throttle **50 %**" in text and "hover 50 %" in text and "+1.5 m/s" in text
    finally:
        view.close()


# -- system: the real page and vehicle -----------------------------------------------------


@pytest.fixture
def flying_page(
    sitl_factory: SitlFactory, tmp_path: Path
) -> Iterator[tuple[GcsClient, GcsView, BrowserStandIn, ConnectionLog]]:
    sp = sitl_factory(speed=1.0, params={"MIS_TAKEOFF_ALT": 3.0})
    link = UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}"))
    log = ConnectionLog(tmp_path, time.time)
    client = GcsClient(link, log=log)
    client.start()
    view = GcsView(client, host="127.0.0.1", port=0)
    view.start()
    browser = None
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        assert client.wait_for(lambda: client.model.gps_fix == "3D", 30), "no GPS fix"
        # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit.
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert client.wait_for(lambda: bool(client.model.sensors_health & prearm), 20), "not ready"
        assert client.wait_for(lambda: "MPC_THR_HOVER" in client.model.params, 30)
        browser = BrowserStandIn(view.port)
        assert client.wait_for(lambda: browser.frames > 0, 20), "the page sent nothing"
        yield client, view, browser, log
    finally:
        if browser is not None:
            browser.close()
        view.close()
        client.close()


def _hold(browser: BrowserStandIn, handle, seconds: float, hz: float) -> None:
    end = time.monotonic() + seconds
    msg = {"type": "GuiButtonHoldMessage", "uuid": handle._impl.uuid, "frequency": STICK_HOLD_HZ}
    while time.monotonic() < end:
        browser.ws.send(msgspec.msgpack.encode(msg))
        time.sleep(1.0 / hz)
    browser.press(handle)  # the click that ends the press


def test_holding_forward_for_3_s_at_4_ticks_is_unbroken_in_the_tlog_and_style_switch_is_safe(
    flying_page,
):
    c, view, browser, log = flying_page
    m = c.model
    r = c.arm()
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    r = c.takeoff(3.0)
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    assert c.wait_for(lambda: m.rel_alt_m > 2.5 and m.mode == "AUTO.LOITER", 40)

    browser.set(view.sticks.stick_style, StickStyle.MANUAL.value)
    browser.set(view.sticks.stick_mode, Px4Mode.POSCTL.label)
    browser.press(view.btn_sticks)
    assert c.wait_for(lambda: m.mode == "POSCTL", 5), m.mode
    n0 = float(m.pos_ned_m[0])
    t_hold0 = time.time()
    _hold(browser, view.sticks.hold_buttons["Forward"], 3.0, BROWSER_TICKS_HZ)
    t_hold1 = time.time()
    assert float(m.pos_ned_m[0]) - n0 > 1.0, "holding Forward did not fly the vehicle north"
    assert c.wait_for(lambda: c.sticks.centred, 1.0), "the stick did not spring back"

    # Body rates + thrust from POSCTL: OFFBOARD engages with no failsafe on the way.
    n_texts = len(m.statustexts)
    browser.set(view.sticks.stick_style, StickStyle.RATES.value)
    browser.press(view.btn_sticks)
    assert c.wait_for(lambda: m.mode == "OFFBOARD", 6), m.mode
    assert c.stick_positions().throttle == pytest.approx(c.hover_thrust)
    time.sleep(1.0)
    texts = [s.text for s in list(m.statustexts)[n_texts:]]
    assert not any("lost" in t.lower() or "failsafe" in t.lower() for t in texts), texts
    assert m.mode == "OFFBOARD" and m.armed
    r = c.land()
    assert c.wait_for(lambda: r.done, 5)

    assert log.writer is not None and log.path is not None
    log.writer.flush()
    parser = mavlink.MAVLink(None)
    sent = []
    for rec in TlogReader(log.path):
        if rec.link_id != LINK_SENT:
            continue
        msg = parser.decode(bytearray(rec.frame))
        if msg.get_type() == "MANUAL_CONTROL":
            sent.append((rec.t_unix_s, msg.x))  # pyright: ignore[reportAttributeAccessIssue]
    t = np.array([s[0] for s in sent])
    x = np.array([s[1] for s in sent])
    # From the first deflected message to the click: every message deflected, no gap.
    held = (t >= t_hold0) & (t <= t_hold1 - 0.1)
    first = int(np.argmax(held & (x != 0)))
    window = held & (t >= t[first])
    assert window.sum() >= 3.0 * 25 * 0.8, f"only {window.sum()} MANUAL_CONTROL while held"
    assert np.all(x[window] == round(STICK_HOLD_DEFLECTION * 1000)), sorted(set(x[window]))
    assert float(np.max(np.diff(t[window]))) < 0.2, "the MANUAL_CONTROL stream had a gap"
