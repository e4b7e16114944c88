"""System tests: the ground station flies a real ``sitl run`` over UDP on 127.0.0.1
(non-default ports), through the same client API the web page's buttons call, and
a headless Chromium loads the page and presses a button."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs.client import GcsClient
from gcs.instruments import read
from gcs.link import UdpLink
from gcs.sticks import StickStyle
from gcs.tlog import ConnectionLog, TlogReader
from gcs.trajectories import helix

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
STARTUP_S = 90.0  # first start JIT-compiles the plant


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def flying(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GcsClient]:
    logs = tmp_path_factory.mktemp("logs")
    log = ConnectionLog(logs, time.time)
    link = UdpLink(f"udpin://127.0.0.1:{_free_port()}")
    cmd = [
        sys.executable, "-m", "sitl.cli", "run", "--realtime", "--seed", "1",
        "--gcs-port", str(link.local_port), "--api-port", str(_free_port()),
        "--listen-port", str(_free_port()), "--api-listen-port", str(_free_port()),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    client = GcsClient(link, log=log)
    client.start()
    try:
        if not client.wait_for(lambda: client.model.connected, STARTUP_S):
            proc.kill()
            err = proc.communicate(timeout=5)[1].decode(errors="replace")[-2000:]
            pytest.fail(f"no heartbeat from sitl run within {STARTUP_S} s: {err}")
        assert client.wait_for(lambda: client.model.has_home and client.model.gps_fix == "3D", 20)
        # As a ground station waits for "Ready to fly": the navigation filter converges.
        assert client.wait_for(lambda: read(client.model).ready, 30), read(client.model).readiness
        yield client
    finally:
        client.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def _done(c: GcsClient, r, timeout_s: float = 5.0):
    assert c.wait_for(lambda: r.done, timeout_s), f"{r.label} got no answer"
    return r


def test_e2e_arm_takeoff_stick_helix_param_over_udp(flying: GcsClient):
    c = flying
    m = c.model
    assert m.mode == "AUTO.LOITER" and not m.armed and m.landed_state == "ON_GROUND"
    assert c.wait_for(lambda: len(m.params) >= 10, 10), "parameter list never arrived"

    # A refusal comes back with the vehicle's reason.
    r = _done(c, c.set_param("SIM_ATT_CTRL", 9))
    assert r.outcome.value == "denied" and r.reason

    assert _done(c, c.do("arm")).ok
    assert c.wait_for(lambda: m.armed, 3)
    assert _done(c, c.do("takeoff", altitude_m=4.0)).ok
    assert c.wait_for(lambda: m.rel_alt_m > 3.5 and m.mode == "AUTO.LOITER", 30)

    # Right stick forward in POSCTL: the vehicle moves north; released, it stops.
    r = c.start_sticks(StickStyle.MANUAL, "POSCTL")
    assert _done(c, r).ok and m.mode == "POSCTL"
    n0 = float(m.pos_ned_m[0])
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        with c.lock:
            c.sticks.move_right(0.7, 0.0, c.now())
        time.sleep(0.1)
    moved_m = float(m.pos_ned_m[0]) - n0
    assert moved_m > 0.5, f"right stick forward moved the vehicle {moved_m:.2f} m north"
    assert c.wait_for(lambda: c.sticks.centred, 1.0)
    assert c.wait_for(lambda: float(np.linalg.norm(m.vel_ned_m_s[:2])) < 0.3, 10), (
        f"still moving at {m.vel_ned_m_s} after the sticks were released"
    )

    # Helix by OFFBOARD streaming: accepted, followed within a metre.
    here = m.pos_ned_m.copy()
    h = helix(radius_m=2.0, pitch_m_per_turn=0.5, turns=1.0, speed_m_s=1.0,
              centre_ned_m=(here[0] - 2.0, here[1], here[2]))  # fmt: skip
    r = _done(c, c.fly_trajectory(h), 6.0)
    assert r.ok, r.summary()
    assert c.wait_for(lambda: m.mode == "OFFBOARD", 3)
    errors = []
    t_end = time.monotonic() + 6.0
    while time.monotonic() < t_end:
        errors.append(c.tracking_error_m())
        time.sleep(0.1)
    errs = np.array([e for e in errors if np.isfinite(e)])
    assert len(errs) > 20, f"only {len(errs)} tracking samples"
    assert float(np.median(errs)) < 1.5, f"median helix tracking error {np.median(errs):.2f} m"

    assert _done(c, c.do("land")).ok
    assert c.wait_for(lambda: m.mode == "AUTO.LAND", 3)


def test_e2e_tlog_holds_both_directions(flying: GcsClient):
    assert flying.log is not None and flying.log.path is not None
    flying.log.writer.flush()  # type: ignore[union-attr]
    r = TlogReader(flying.log.path)
    ids = {rec.link_id for rec in r}
    assert len(r) > 100 and ids == {0, 3} and r.skipped_bytes == 0


# -- browser -------------------------------------------------------------------------


class _Cdp:
    """Minimal Chrome DevTools Protocol client over the installed ``websockets``."""

    def __init__(self, ws_url: str) -> None:
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=64 * 2**20, open_timeout=10)
        self._id = 0

    def call(self, method: str, timeout_s: float = 20.0, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]
        raise TimeoutError(method)

    def js(self, expr: str):
        return self.call("Runtime.evaluate", expression=expr, returnByValue=True)["result"].get(
            "value"
        )


@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason="chromium not installed (apt-get install chromium)"
)
def test_browser_renders_page_and_a_click_reaches_the_vehicle(flying: GcsClient):
    from urllib.request import urlopen

    from gcs.view import GcsView

    view = GcsView(flying, host="127.0.0.1", port=0)
    view.start()
    profile = Path(tempfile.mkdtemp(prefix="gcs-chromium-"))
    out = ROOT / "out"
    out.mkdir(exist_ok=True)
    browser = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--remote-debugging-port=0",
         "--window-size=1280,900", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not port_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert port_file.exists(), "chromium did not open its debugging port"
        devtools_port = int(port_file.read_text().split()[0])
        with urlopen(f"http://127.0.0.1:{devtools_port}/json/list", timeout=10) as resp:
            pages = [t for t in json.load(resp) if t["type"] == "page"]
        cdp = _Cdp(pages[0]["webSocketDebuggerUrl"])
        cdp.call("Page.enable")
        cdp.call("Page.navigate", url=view.url)

        def wait_js(expr: str, timeout_s: float = 40.0) -> bool:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                if cdp.js(expr):
                    return True
                time.sleep(0.25)
            return False

        assert wait_js("document.querySelectorAll('canvas').length > 0"), "no 3D canvas"
        assert wait_js("document.body.innerText.includes('connected to system')"), "no status"
        assert wait_js(
            "[...document.querySelectorAll('button')].some(b => b.innerText.trim() == 'Hold')"
        )
        shot = cdp.call("Page.captureScreenshot", format="png", timeout_s=40)
        import base64

        (out / "gcs_page.png").write_bytes(base64.b64decode(shot["data"]))
        assert (out / "gcs_page.png").stat().st_size > 10_000
        n_before = len(flying.requests)
        clicked = cdp.js(
            "(() => { const b = [...document.querySelectorAll('button')]"
            ".find(b => b.innerText.trim() == 'Hold');"
            " if (!b) return false; b.click(); return true; })()"
        )
        assert clicked
        assert flying.wait_for(
            lambda: any(r.label == "hold" for r in flying.requests[n_before:]), 10
        ), "the click did not reach the ground station"
        hold = next(r for r in flying.requests[n_before:] if r.label == "hold")
        assert flying.wait_for(lambda: hold.done, 5) and hold.ok
        assert wait_js("document.body.innerText.includes('hold: accepted')", 10)
    finally:
        browser.terminate()
        try:
            browser.wait(timeout=10)
        except subprocess.TimeoutExpired:
            browser.kill()
            browser.wait(timeout=5)
        view.close()
        shutil.rmtree(profile, ignore_errors=True)
