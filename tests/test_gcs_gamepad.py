"""A host gamepad through an injected backend: deadband and expo by their properties,
the mode-2 axis map, and the MANUAL_CONTROL it streams from a fake link on a fake clock."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.client import GcsClient
from gcs.gamepad import AxisMap, Gamepad, GamepadError, PygameBackend, ScriptedBackend, shape
from gcs.link import FakeLink
from gcs.sticks import StickStyle
from mavcommon.dialect import mavlink2 as mavlink

PX4 = mavlink.MAV_AUTOPILOT_PX4
unit = st.floats(-1.0, 1.0)
deadband = st.floats(0.0, 0.3)
expo = st.floats(0.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(unit, unit, deadband, expo)
def test_shaping_is_odd_monotonic_and_keeps_full_travel(a: float, b: float, db: float, e: float):
    assert shape(-a, db, e) == pytest.approx(-shape(a, db, e), abs=1e-12)
    lo, hi = sorted((a, b))
    assert shape(lo, db, e) <= shape(hi, db, e) + 1e-12
    assert shape(1.0, db, e) == pytest.approx(1.0) and shape(-1.0, db, e) == pytest.approx(-1.0)
    if abs(a) <= db:
        assert shape(a, db, e) == 0.0
    assert -1.0 <= shape(a, db, e) <= 1.0


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 0.99), st.floats(0.05, 1.0))
def test_expo_softens_the_centre(v: float, e: float):
    assert shape(v, 0.0, e) < v
    assert shape(v, 0.0, 0.0) == pytest.approx(v)


def test_the_deadband_edge_is_continuous():
    assert shape(0.0501, 0.05, 0.3) == pytest.approx(0.0, abs=1e-3)
    assert shape(2.0, 0.05, 0.3) == 1.0 and shape(float("nan"), 0.05, 0.3) == 0.0


def test_mode_two_maps_the_sticks_as_a_pilot_holds_them():
    dev = ScriptedBackend(4)
    pad = Gamepad(dev, AxisMap(deadband=0.0, expo=0.0))
    # SDL: up and left are negative.
    dev.axes = (-1.0, -1.0, 1.0, -1.0)  # left stick up-left, right stick up-right
    cmd = pad.read()
    assert cmd is not None
    assert (cmd.throttle, cmd.yaw, cmd.pitch, cmd.roll) == (1.0, -1.0, 1.0, 1.0)
    dev.axes = (0.0, 0.0, 0.0, 0.0)
    cmd = pad.read()
    assert cmd is not None and (cmd.throttle, cmd.pitch) == (0.5, 0.0)
    dev.axes = None
    assert pad.read() is None
    with pytest.raises(ValueError, match="deadband"):
        AxisMap(deadband=0.7)
    with pytest.raises(GamepadError, match="axis 3 asked for, the device has 2"):
        Gamepad(ScriptedBackend(2)).read()


def test_a_missing_backend_is_one_clear_error():
    try:
        import pygame  # noqa: F401  # pyright: ignore[reportMissingImports]
    except ImportError:
        with pytest.raises(GamepadError, match="pygame is not installed"):
            PygameBackend()
    else:
        pytest.skip("pygame is installed here")


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _heartbeat(link: FakeLink) -> None:
    link.inject(mavlink.MAVLink_heartbeat_message(2, PX4, 1 | 128, (3 << 16), 3, 3))


def _advance(c: GcsClient, link: FakeLink, clock: Clock, seconds: float) -> None:
    end = clock.t + seconds
    while clock.t < end - 1e-9:
        clock.t += 0.01
        if round(clock.t * 100) % 50 == 0:
            _heartbeat(link)
        c.step()


def test_the_gamepad_streams_shaped_manual_control_and_springs_back_when_lost():
    clock, link = Clock(), FakeLink()
    c = GcsClient(link, clock=clock)
    _heartbeat(link)
    c.step()
    dev = ScriptedBackend(4)
    mapping = AxisMap(deadband=0.05, expo=0.3)
    c.attach_gamepad(Gamepad(dev, mapping))
    c.start_sticks(StickStyle.MANUAL)
    _advance(c, link, clock, 0.4)
    link.inject(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_SET_MODE, 0))
    dev.axes = (0.0, -0.6, 0.0, -0.8)  # throttle up a little, pitch forward
    link.clear_sent()
    _advance(c, link, clock, 2.0)
    mc = link.sent_of_type("MANUAL_CONTROL")
    assert 45 <= len(mc) <= 55  # 25 Hz, unbroken
    want_x = round(shape(0.8, 0.05, 0.3) * 1000)
    want_z = round((shape(0.6, 0.05, 0.3) + 1) / 2 * 1000)
    steady = mc[2:]
    assert all(abs(m.x - want_x) <= 1 and abs(m.z - want_z) <= 1 for m in steady), [
        (m.x, m.z) for m in steady[:5]
    ]
    assert all(m.y == 0 and m.r == 0 for m in steady)
    assert "reading" in c.gamepad_status
    # Unplugged: pitch springs back within a few readings, throttle stays where it was.
    dev.axes = None
    link.clear_sent()
    _advance(c, link, clock, 1.0)
    mc = link.sent_of_type("MANUAL_CONTROL")
    assert len(mc) >= 20 and mc[-1].x == 0 and abs(mc[-1].z - want_z) <= 1
    assert "lost" in c.gamepad_status
    first_centre = next(i for i, m in enumerate(mc) if m.x == 0)
    assert first_centre <= 10  # 0.4 s at 25 Hz


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("joystick", "use pygame[:INDEX] or evdev:PATH"),
        ("pygame:left", "needs a joystick number"),
        ("evdev", "needs a device"),
        ("evdev:/nonexistent/event9", "evdev"),
    ],
)
def test_a_bad_gamepad_spec_is_one_line(spec: str, needle: str):
    from gcs.cli import CliError, open_gamepad

    with pytest.raises(CliError) as exc:
        open_gamepad(spec)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
