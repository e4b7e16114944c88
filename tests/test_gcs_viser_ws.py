"""The page's controls, from two tabs, over viser's WebSocket protocol, fly the real SITL.

A test client speaks the browser's side of the protocol: subprotocol
``viser-v<version>``, then a ``ViewerCameraMessage`` (viser counts a client as
connected, and runs GUI callbacks for it, only after its first camera message),
then msgpack-encoded ``GuiUpdateMessage`` frames carrying a widget's uuid and its
new value (a button press is ``{"value": True}``). The server's zstd-compressed
frames are drained but not decoded. Each control is
checked by what the vehicle does, as seen in its telemetry.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from websockets.sync.client import connect

from gcs.client import GcsClient
from gcs.instruments import read
from gcs.link import UdpLink, parse_endpoint
from gcs.sticks import StickStyle
from gcs.view import GcsView
from tests.conftest import SitlFactory

PORT_OFFSET_BASE = 22100


class BrowserStandIn:
    """The browser's half of viser's WebSocket protocol."""

    def __init__(self, port: int) -> None:
        self.ws = connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
            open_timeout=20,
        )
        self.frames = 0
        self._send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [10.0, 10.0, 10.0],
                "fov": 1.0,
                "near": 0.01,
                "far": 1000.0,
                "image_height": 720,
                "image_width": 1280,
                "look_at": [0.0, 0.0, 0.0],
                "up_direction": [0.0, 0.0, 1.0],
            }
        )
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                self.ws.recv(timeout=0.2)
                self.frames += 1
            except TimeoutError:
                continue
            except Exception:
                return

    def _send(self, msg: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(msg))

    def set(self, handle: Any, value: Any) -> None:
        self._send(
            {"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}
        )

    def press(self, handle: Any) -> None:
        self.set(handle, True)

    def close(self) -> None:
        self._stop.set()
        self.ws.close()
        self._reader.join(5)


@pytest.fixture
def page(sitl_factory: SitlFactory) -> Iterator[tuple[GcsClient, GcsView, BrowserStandIn]]:
    sp = sitl_factory(speed=2.0, params={"MIS_TAKEOFF_ALT": 3.0})
    link = UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}"))
    client = GcsClient(link)
    client.start()
    view = GcsView(client, host="127.0.0.1", port=0)
    view.start()
    browser = None
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        assert client.wait_for(lambda: client.model.gps_fix == "3D", 30), "no GPS fix"
        # As an operator waits for "Ready to fly": the navigation filter converges first.
        assert client.wait_for(lambda: read(client.model).ready, 30), read(client.model).readiness
        browser = BrowserStandIn(view.port)
        assert client.wait_for(lambda: browser.frames > 0, 20), "the page sent nothing"
        yield client, view, browser
    finally:
        if browser is not None:
            browser.close()
        view.close()
        client.close()


def test_arm_takeoff_stick_and_helix_from_the_page(
    page: tuple[GcsClient, GcsView, BrowserStandIn],
) -> None:
    client, view, browser = page
    model = client.model

    browser.press(view.btn_arm)
    assert client.wait_for(lambda: model.armed, 10), (
        "Arm did not arm",
        [(r.label, r.outcome, r.reason) for r in client.requests],
    )

    browser.set(view.takeoff_alt, 3.0)
    browser.press(view.btn_takeoff)
    assert client.wait_for(lambda: -model.pos_ned_m[2] > 2.5, 40), "Take off did not climb"
    assert client.wait_for(lambda: model.mode == "AUTO.LOITER", 20), model.mode

    start = model.pos_ned_m.copy()
    browser.set(view.stick_style, StickStyle.MANUAL.value)
    browser.set(view.stick_mode, "POSCTL")
    browser.press(view.btn_sticks)
    assert client.wait_for(lambda: model.mode == "POSCTL", 10), model.mode

    def push_forward() -> bool:
        # A slider left alone springs back, as a stick does: keep it deflected.
        browser.set(view.s_pitch, 0.6)
        time.sleep(0.1)
        return model.pos_ned_m[0] - start[0] > 2.0

    assert client.wait_for(push_forward, 30), "stick forward did not move north"
    drift_east = abs(model.pos_ned_m[1] - start[1])
    assert drift_east < 0.5

    # A second tab, opened mid-flight, flies the helix while the first stays connected.
    second = BrowserStandIn(view.port)
    try:
        assert client.wait_for(lambda: second.frames > 0, 20), "the second tab got nothing"
        before_helix = model.pos_ned_m.copy()
        second.set(view.traj_kind, "helix")
        second.set(view.h_radius, 2.0)
        second.set(view.h_turns, 1.0)
        second.press(view.btn_fly)
    finally:
        second.close()
    assert client.wait_for(lambda: model.mode == "OFFBOARD", 15), model.mode
    # On the helix: it moves away from where it was, and (once it has joined the
    # reference from where the stick left it) tracks it closely.
    assert client.wait_for(
        lambda: float(np.linalg.norm(model.pos_ned_m - before_helix)) > 2.0, 60
    ), "no helix flown"

    def tracking() -> bool:
        err = client.tracking_error_m()
        return math.isfinite(err) and err < 0.5

    assert client.wait_for(tracking, 60), client.tracking_error_m()
