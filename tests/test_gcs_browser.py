"""A real browser flies the real vehicle: headless Chromium, driven over the DevTools
protocol with real pointer events, opens the page, waits for "Ready to fly", arms and
takes off by clicking, holds the Forward stick button for 3 s (the tlog shows one
unbroken MANUAL_CONTROL stream), and saves a screenshot of every tab under
``out/gcs-browser/``. A second flight is an operator's map work: a fence circle and a
3-waypoint mission clicked on the 3D view and flown, then a clicked point beyond the
fence confirmed in the dialog, flown to and stopped by the fence with PX4's message on
the page; every plot holds data on a seconds axis; screenshots in the test's folder."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.request import urlopen

import numpy as np
import pytest

from gcs.client import GcsClient
from gcs.link import UdpLink, parse_endpoint
from gcs.tlog import ConnectionLog, TlogReader
from gcs.view import GcsView
from gcs.view.sticks import STICK_HOLD_DEFLECTION
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.tlog import LINK_SENT
from tests.conftest import SitlFactory
from tests.test_gcs_e2e import _Cdp

PORT_OFFSET_BASE = 22900
ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "gcs-browser"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
TABS = ("Fly", "Sticks", "Trajectory", "Plots", "Params", "Log")

pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason="chromium not installed (apt-get install chromium)"
)


class Page:
    def __init__(self, cdp: _Cdp) -> None:
        self.cdp = cdp

    def wait(self, expr: str, timeout_s: float = 30.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.cdp.js(expr):
                return True
            time.sleep(0.2)
        return False

    def centre(self, selector: str, text: str) -> tuple[float, float]:
        found = self.cdp.js(
            f"(() => {{ const e = [...document.querySelectorAll({json.dumps(selector)})]"
            f".find(e => e.innerText.trim() == {json.dumps(text)});"
            " if (!e) return null; e.scrollIntoView({block: 'center'});"
            " const r = e.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2, e.disabled === true]; })()"
        )
        assert found is not None, f"no {selector} reading {text!r} on the page"
        return float(found[0]), float(found[1])  # type: ignore[index]

    def disabled(self, text: str) -> bool:
        return bool(
            self.cdp.js(
                "[...document.querySelectorAll('button')]"
                f".find(b => b.innerText.trim() == {json.dumps(text)})?.disabled === true"
            )
        )

    def mouse(self, kind: str, x: float, y: float) -> None:
        self.cdp.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def click(self, text: str, selector: str = "button") -> None:
        x, y = self.centre(selector, text)
        self.mouse("mousePressed", x, y)
        self.mouse("mouseReleased", x, y)

    def tab(self, name: str) -> None:
        self.click(name, "[role=tab]")
        time.sleep(0.5)

    def screenshot(self, path: Path) -> None:
        shot = self.cdp.call("Page.captureScreenshot", format="png", timeout_s=40)
        path.write_bytes(base64.b64decode(shot["data"]))


@pytest.fixture
def browser_page(
    sitl_factory: SitlFactory, tmp_path: Path
) -> Iterator[tuple[GcsClient, GcsView, Page, ConnectionLog]]:
    sp = sitl_factory(speed=1.0, params={"MIS_TAKEOFF_ALT": 3.0})
    log = ConnectionLog(tmp_path, time.time)
    link = UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}"))
    client = GcsClient(link, log=log, stream_truth=True)  # as the gcs command's page
    client.start()
    view = GcsView(client, host="127.0.0.1", port=0)
    view.start()
    profile = Path(tempfile.mkdtemp(prefix="gcs-chromium-"))
    chromium = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--remote-debugging-port=0",
         "--window-size=1100,800", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    cdp = None
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not port_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert port_file.exists(), "chromium did not open its debugging port"
        port = int(port_file.read_text().split()[0])
        with urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
            pages = [t for t in json.load(resp) if t["type"] == "page"]
        cdp = _Cdp(pages[0]["webSocketDebuggerUrl"])
        cdp.call("Page.enable")
        cdp.call("Page.navigate", url=view.url)
        yield client, view, Page(cdp), log
    finally:
        if cdp is not None:
            cdp.ws.close()
        chromium.terminate()
        try:
            chromium.wait(timeout=10)
        except subprocess.TimeoutExpired:
            chromium.kill()
            chromium.wait(timeout=5)
        view.close()
        client.close()
        shutil.rmtree(profile, ignore_errors=True)


def _manual_control(log: ConnectionLog) -> tuple[np.ndarray, np.ndarray]:
    assert log.writer is not None and log.path is not None
    log.writer.flush()
    parser = mavlink.MAVLink(None)
    t, x = [], []
    for rec in TlogReader(log.path):
        if rec.link_id == LINK_SENT:
            msg = parser.decode(bytearray(rec.frame))
            if msg.get_type() == "MANUAL_CONTROL":
                t.append(rec.t_unix_s)
                x.append(msg.x)  # pyright: ignore[reportAttributeAccessIssue]
    return np.array(t), np.array(x)


def test_a_browser_arms_takes_off_and_holds_a_stick_button_unbroken(browser_page):
    c, _view, page, log = browser_page
    m = c.model
    OUT.mkdir(parents=True, exist_ok=True)
    assert page.wait("document.querySelectorAll('canvas').length > 0", 40), "no 3D canvas"
    assert page.wait("document.body.innerText.includes('Ready to fly')", 60), "never ready"
    assert page.disabled("Take off") and not page.disabled("Arm")

    page.click("Arm")
    assert c.wait_for(lambda: m.armed, 10), "the click did not arm"
    assert page.wait("[...document.querySelectorAll('button')]"
                     ".find(b => b.innerText.trim() == 'Arm')?.disabled === true", 5)  # fmt: skip
    page.click("Take off")
    assert c.wait_for(lambda: m.rel_alt_m > 4.0 and m.mode == "AUTO.LOITER", 40), m.mode
    assert page.wait("document.body.innerText.includes('Armed, flying')", 30)

    page.tab("Sticks")
    page.click("Take the sticks")
    assert c.wait_for(lambda: m.mode == "POSCTL", 8), m.mode
    n0 = float(m.pos_ned_m[0])
    x, y = page.centre("button", "Forward")
    t_down = time.time()
    page.mouse("mousePressed", x, y)
    time.sleep(3.0)
    t_up = time.time()
    page.mouse("mouseReleased", x, y)
    assert float(m.pos_ned_m[0]) - n0 > 1.0, "holding Forward did not fly north"
    assert c.wait_for(lambda: c.sticks.centred, 1.5), "the stick stayed deflected"

    t, xs = _manual_control(log)
    held = (t > t_down) & (t < t_up - 0.15)
    first = int(np.argmax(held & (xs != 0)))
    window = held & (t >= t[first])
    assert window.sum() >= 3.0 * 25 * 0.7, f"{window.sum()} MANUAL_CONTROL while held"
    bad = window & (xs != round(STICK_HOLD_DEFLECTION * 1000))
    assert not bad.any(), (
        f"the held stick dropped to {sorted(set(xs[bad]))} at T+{t[bad] - t_down} s"
    )
    assert float(np.max(np.diff(t[window]))) < 0.2, "a gap in the MANUAL_CONTROL stream"

    for name in TABS:
        page.tab(name)
        page.screenshot(OUT / f"{name.lower()}.png")
        assert (OUT / f"{name.lower()}.png").stat().st_size > 10_000
    r = c.land()
    assert c.wait_for(lambda: r.done, 5)


class Operator(Page):
    """The pointer work of an operator: the 3D canvas, checkboxes, dropdowns, text."""

    def canvas_centre(self) -> tuple[float, float]:
        r = self.cdp.js(
            "(() => { const c = [...document.querySelectorAll('canvas')]"
            ".sort((a, b) => b.width * b.height - a.width * a.height)[0];"
            " const r = c.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        assert r is not None, "no canvas"
        return float(r[0]), float(r[1])  # type: ignore[index]

    def click_at(self, x: float, y: float) -> None:
        self.mouse("mouseMoved", x, y)
        self.mouse("mousePressed", x, y)
        self.mouse("mouseReleased", x, y)

    def beside(self, text: str, selector: str) -> tuple[float, float]:
        """The centre of the ``selector`` element in the row of the label ``text``."""
        found = self.cdp.js(
            "(() => { const norm = s => s.replace(/\\s+/g, ' ').trim();"
            " const l = [...document.querySelectorAll('label, p, div, span')]"
            f".filter(e => norm(e.innerText || '') == {json.dumps(text)})"
            ".filter(e => e.offsetParent !== null)"
            ".sort((a, b) => a.innerText.length - b.innerText.length)[0];"
            " if (!l) return null; let row = l;"
            f" while (row && !row.querySelector({json.dumps(selector)})) row = row.parentElement;"
            f" if (!row) return null; const i = row.querySelector({json.dumps(selector)});"
            " i.scrollIntoView({block: 'center'}); const r = i.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        assert found is not None, f"no {selector} beside {text!r}"
        return float(found[0]), float(found[1])  # type: ignore[index]

    def click_label(self, text: str) -> None:
        """Tick or untick the checkbox beside ``text`` (a click on the box itself)."""
        self.click_at(*self.beside(text, "input[type=checkbox]"))

    def choose(self, current: str, option: str) -> None:
        """Open the dropdown showing ``current`` and pick ``option``."""
        found = self.cdp.js(
            f"(() => {{ const e = [...document.querySelectorAll('input')]"
            f".find(i => i.value == {json.dumps(current)} && i.offsetParent !== null);"
            " if (!e) return null; e.scrollIntoView({block: 'center'});"
            " const r = e.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        assert found is not None, f"no dropdown showing {current!r}"
        self.click_at(float(found[0]), float(found[1]))  # type: ignore[index]
        assert self.wait(
            "[...document.querySelectorAll('[role=option]')]"
            f".some(o => o.innerText.trim() == {json.dumps(option)})",
            5,
        ), f"no option {option!r}"
        self.click(option, "[role=option]")

    def type_into(self, label: str, text: str) -> None:
        """Replace the text of the input beside ``label`` with ``text``, as typed keys."""
        self.click_at(*self.beside(label, "input"))
        self.cdp.js("document.activeElement && document.activeElement.select()")
        self.cdp.call("Input.insertText", text=text)

    def text_has(self, needle: str, timeout_s: float = 30.0) -> bool:
        return self.wait(f"document.body.innerText.includes({json.dumps(needle)})", timeout_s)


ENABLED = (
    "[...document.querySelectorAll('button')]"
    ".find(b => b.innerText.trim() == {})?.disabled === false"
)
ALL_TABS = ("Fly", "Sticks", "Trajectory", "Plan", "Plots", "Params", "Log")


def _look_down(view: GcsView, north_m: float, east_m: float, up_m: float) -> None:
    """A camera high above (north, east): the canvas is then a map of the ground."""
    for cl in view.server.get_clients().values():
        with cl.atomic():
            cl.camera.position = (east_m, north_m - 1.0, up_m)
            cl.camera.look_at = (east_m, north_m, 0.0)


def test_an_operator_flies_to_a_clicked_point_a_clicked_mission_and_into_a_fence(
    browser_page, tmp_path: Path
):
    c, view, page0, _log = browser_page
    page = Operator(page0.cdp)
    m = c.model
    assert page.text_has("Ready to fly", 60), "never ready"
    # Arming and taking off by clicking is the test above; here they only set the scene.
    r = c.arm()
    assert c.wait_for(lambda: r.done, 10) and r.ok, r.summary()
    r = c.takeoff(5.0)
    assert c.wait_for(lambda: m.rel_alt_m > 2.5 and m.mode == "AUTO.LOITER", 60), (
        m.mode, m.rel_alt_m, [q.summary() for q in c.requests[-4:]],
    )  # fmt: skip
    assert m.home_ned_m is not None
    hn, he = float(m.home_ned_m[0]), float(m.home_ned_m[1])

    # A map view: follow camera off (its checkbox), the camera high above home.
    page.click_label("Follow camera")
    assert c.wait_for(lambda: not view.follow.value, 5)
    _look_down(view, hn, he, 90.0)
    time.sleep(1.0)
    cx, cy = page.canvas_centre()

    # Plan: a fence circle about home (30 m), three waypoints clicked on the map.
    page.tab("Plan")
    page.click("Fence circle about home")
    page.choose("off", "add waypoint")
    assert c.wait_for(lambda: view.plan.clicks.value == "add waypoint", 5)
    time.sleep(1.5)  # the page learns that the scene now listens for clicks
    for k, (dx, dy) in enumerate([(0, -50), (50, -50), (50, 0)]):
        page.click_at(cx + dx, cy + dy)
        assert c.wait_for(lambda k=k: len(view.plan.draft.waypoints) == k + 1, 10), k
    legs = [np.array(w[:2]) for w in view.plan.draft.waypoints]
    # North is up on the map, east to the right: the clicks went where they were made.
    assert legs[0][0] > hn + 2 and abs(legs[0][1] - he) < 2, legs
    assert legs[1][1] > he + 2 and legs[2][0] < legs[1][0] - 2, legs
    assert all(float(np.linalg.norm(p - (hn, he))) < 25 for p in legs), legs
    page.screenshot(tmp_path / "plan-draft.png")
    page.click("Fly the plan")
    assert c.wait_for(lambda: m.mode == "AUTO.MISSION", 30), (m.mode, c.requests[-1].summary())
    for k, p in enumerate(legs):
        ok = c.wait_for(lambda p=p: float(np.linalg.norm(m.pos_ned_m[:2] - p)) < 1.5, 60)
        assert ok, f"never near waypoint {k + 1} at {p}; at {m.pos_ned_m[:2]}"
    page.tab("Fly")
    page.click("Hold")
    assert c.wait_for(lambda: m.mode == "AUTO.LOITER", 10), m.mode

    # Fly to a clicked point beyond the fence: the dialog asks, the vehicle goes, the
    # fence stops it with PX4's message on the page.
    page.click_label("Click the ground to fly there")
    ok = c.wait_for(lambda: bool(view.fly.click_to_fly.value), 5)
    assert ok, view.plan.clicks.value
    _look_down(view, hn, he, 90.0)
    time.sleep(1.5)
    page.click_at(cx, cy - 240)  # north, clear of the panel on the right
    assert page.text_has("Fly to ", 10), "no confirmation dialog"
    page.screenshot(tmp_path / "fly-there.png")
    page.click("Fly there")
    assert c.wait_for(lambda: float(m.pos_ned_m[0] - hn) > 10.0, 40), m.pos_ned_m
    assert c.wait_for(lambda: any("Geofence violated" in s.text for s in m.statustexts), 60)
    assert page.text_has("Geofence violated", 20), "the breach is not on the page"
    assert c.wait_for(lambda: m.mode == "AUTO.LOITER", 10), m.mode
    page.screenshot(tmp_path / "fence-breach.png")

    # Plots: every chart holds finite samples on a seconds axis (seconds before now).
    page.tab("Plots")
    time.sleep(1.0)
    pl = view.plots
    charts = {"rates": pl.p_rates, "attitude": pl.p_att, "position": pl.p_pos,
              "motors": pl.p_motors, "battery": pl.p_batt,
              "estimate - truth": pl.p_est}  # fmt: skip
    assert page.cdp.js("document.querySelectorAll('.uplot').length") == len(charts)
    for name, chart in charts.items():
        t = np.asarray(chart.data[0], float)
        ys = [np.asarray(y, float) for y in chart.data[1:]]
        assert len(t) > 10 and np.all(np.isfinite(t)) and t.max() <= 0.0 < -t.min(), name
        assert any(np.isfinite(y).sum() > 10 for y in ys), f"{name}: no data"
        x_series, x_scale = dict(chart.series[0]), dict(chart.scales["x"])
        assert x_series["label"] == "t (s)" and x_scale["time"] is False, name

    for name in ALL_TABS:
        page.tab(name)
        page.screenshot(tmp_path / f"{name.lower()}.png")
        assert (tmp_path / f"{name.lower()}.png").stat().st_size > 10_000
    r = c.land()
    assert c.wait_for(lambda: r.done, 5)


def test_a_parameter_typed_in_the_browser_is_written_and_the_page_shows_the_vehicles_value(
    browser_page,
):
    c, view, page, _log = browser_page
    op = Operator(page.cdp)
    m = c.model
    name = "MPC_XY_VEL_MAX"
    assert op.text_has("Ready to fly", 60), "never ready"
    assert c.wait_for(lambda: name in m.params, 30), "parameters never arrived"
    old = float(m.params[name].value)
    new = 7.25 if old != 7.25 else 6.5
    op.tab("Params")
    assert op.wait(
        "[...document.querySelectorAll('button')]"
        ".some(b => b.innerText.trim() == 'Write' && b.offsetParent !== null)",
        10,
    ), "the Params tab did not open"
    op.type_into("Search", name)
    assert c.wait_for(lambda: view.params.selected == name, 10), view.params.selected
    # The page first puts the vehicle's value in the box; typing before it lands would be
    # overwritten by it.
    shown = json.dumps(str(view.params.p_value.value))
    assert op.wait(
        f"[...document.querySelectorAll('input')].some(i => i.value == {shown}"
        " && i.offsetParent !== null)",
        10,
    ), f"the box never showed {shown}"
    op.type_into("Value", f"{new:g}")
    assert c.wait_for(lambda: str(view.params.p_value.value) == f"{new:g}", 10), (
        view.params.p_value.value
    )
    op.click("Write")
    # The vehicle's PARAM_VALUE echo is what the table and the box then show.
    assert c.wait_for(lambda: float(m.params[name].value) == new, 15), m.params[name]
    assert op.wait(
        f"[...document.querySelectorAll('td')].some(td => td.innerText.trim() == '{new:g}')",
        15,
    ), "the parameter table does not show the written value"
    assert op.wait(
        "[...document.querySelectorAll('input')]"
        f".some(i => i.value == '{new:g}' && i.offsetParent !== null)",
        10,
    )
