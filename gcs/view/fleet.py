"""The ground station's multi-vehicle page (``gcs --fleet``).

The single-vehicle page (``GcsView``) is served unchanged for the *selected* vehicle:
``FleetSource`` is a ``LiveSource`` whose client is whichever vehicle is selected, and
``SelectedPilot`` forwards every panel's call to it, so the Fly, Sticks, Trajectory,
Plots and Params tabs work on any vehicle of the swarm. Beside them:

- ``FleetPanel``: the compact list (id, mode, armed, battery, altitude, link), the
  vehicle selector, and the commands sent to the selected vehicle or to all;
- ``FleetScene``: every vehicle in the 3D view as one batched mesh (one instance per
  vehicle), moved by a single message per frame for the whole fleet, whatever its size.

Positions are the fleet frame of ``gcs.fleet`` (NED about the selected vehicle's home),
which is the single-vehicle scene's frame too, so the selected vehicle's own model and
its instance in the batch coincide.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np
import viser

from controllers.frames import quat_frd_ned_to_flu_enu
from gcs.client import FlyVia, GcsClient, StickAxis
from gcs.commands import Outcome, Request
from gcs.fleet import Fleet, FleetError, FleetLink, FleetRow
from gcs.link import LinkError
from gcs.param_meta import ParamMetadata
from gcs.sticks import StickStyle
from gcs.trajectories import Trajectory
from gcs.view import GcsView, warn_if_public
from gcs.view.source import LiveSource, Snapshot
from mavcommon.modes import Px4Mode

FLEET_VIEW_RATE_HZ = 25.0
TABLE_EVERY_N_FRAMES = 5  # the list is text for people: 5 Hz is plenty
SELECTED_RGB = (255, 140, 0)
VEHICLE_RGB = (40, 120, 255)
LOST_RGB = (140, 140, 140)
ARM_SPAN_M = 0.5  # the default airframe's rotor-to-rotor span, drawn a little larger
ARM_WIDTH_M = 0.05
TARGET_SELECTED = "selected vehicle"
TARGET_ALL = "all vehicles"
ACTIONS = ("arm", "takeoff", "land", "rtl", "hold", "disarm")


class SelectedPilot:
    """The ``Pilot`` the single-vehicle panels call, always the selected vehicle."""

    def __init__(self, fleet: Fleet) -> None:
        self._fleet = fleet

    @property
    def _c(self) -> GcsClient:
        return self._fleet.selected

    @property
    def param_meta(self) -> ParamMetadata | None:
        return self._fleet.param_meta

    def arm(self) -> Request:
        return self._c.arm()

    def disarm(self) -> Request:
        return self._c.disarm()

    def kill(self) -> Request:
        return self._c.kill()

    def takeoff(self, alt_m: float | None = None) -> Request:
        return self._c.takeoff(alt_m)

    def land(self) -> Request:
        return self._c.land()

    def return_to_launch(self) -> Request:
        return self._c.return_to_launch()

    def hold(self) -> Request:
        return self._c.hold()

    def set_mode(self, mode: Px4Mode) -> Request:
        return self._c.set_mode(mode)

    def start_sticks(self, style: StickStyle, mode: Px4Mode | str | None = None) -> Request:
        return self._c.start_sticks(style, mode)

    def release_sticks(self) -> Request:
        return self._c.release_sticks()

    def set_sticks(
        self,
        *,
        throttle: float | None = None,
        yaw: float | None = None,
        pitch: float | None = None,
        roll: float | None = None,
    ) -> None:
        self._c.set_sticks(throttle=throttle, yaw=yaw, pitch=pitch, roll=roll)

    def nudge_stick(self, axis: StickAxis, direction: int) -> None:
        self._c.nudge_stick(axis, direction)

    def hold_stick(self, axis: StickAxis, value: float) -> None:
        self._c.hold_stick(axis, value)

    def end_stick_hold(self, axis: StickAxis) -> None:
        self._c.end_stick_hold(axis)

    @property
    def hover_thrust(self) -> float:
        return self._c.hover_thrust

    def fly_trajectory(self, traj: Trajectory, via: FlyVia | str = FlyVia.OFFBOARD) -> Request:
        return self._c.fly_trajectory(traj, via)

    def set_param(self, name: str, value: float | int) -> Request:
        return self._c.set_param(name, value)

    def refresh_params(self) -> None:
        self._c.refresh_params()

    def check_feasible(self, traj: Trajectory) -> str | None:
        return self._c.check_feasible(traj)

    def reposition(self, north_m: float, east_m: float) -> Request:
        return self._c.reposition(north_m, east_m)


class FleetSource(LiveSource):
    """The selected vehicle as the single-vehicle page's source."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._pilot = SelectedPilot(fleet)

    @property
    def client(self) -> GcsClient:  # type: ignore[override]  # follows the selection
        return self.fleet.selected

    @client.setter
    def client(self, value: GcsClient) -> None:
        raise AttributeError("the fleet's page shows the selected vehicle; use Fleet.select")

    @property
    def lock(self) -> AbstractContextManager[Any]:
        return self.fleet.selected.lock

    @property
    def pilot(self) -> SelectedPilot:  # type: ignore[override]
        return self._pilot

    def snapshot(self) -> Snapshot:
        # A new selection starts the trail over, as a replay's seek does.
        return dataclasses.replace(super().snapshot(), generation=self.fleet.selection_serial)


def _quad_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Two crossed flat bars (the arms, body FLU, X layout) and a nose wedge."""
    h, w = ARM_SPAN_M / 2, ARM_WIDTH_M / 2
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for ang in (math.pi / 4, -math.pi / 4):
        c, s = math.cos(ang), math.sin(ang)
        base = len(verts)
        for x, y in ((-h, -w), (h, -w), (h, w), (-h, w)):
            verts.append([c * x - s * y, s * x + c * y, 0.0])
        faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    base = len(verts)
    verts += [[0.22, 0.0, 0.01], [0.05, 0.06, 0.01], [0.05, -0.06, 0.01]]
    faces.append([base, base + 1, base + 2])
    return np.array(verts, np.float32), np.array(faces, np.uint32)


class FleetScene:
    """All vehicles as one batched mesh; ``refresh`` sends one update for the fleet."""

    def __init__(self, server: viser.ViserServer, fleet: Fleet) -> None:
        self.server = server
        self.fleet = fleet
        self._verts, self._faces = _quad_mesh()
        self.handle: Any = None
        self.count = 0
        self.updates = 0  # frames sent (one scene message batch each)

    def refresh(self) -> None:
        poses = self.fleet.poses()
        n = len(poses.sysids)
        if n == 0:
            return
        pos = poses.pos_ned_m
        known = np.all(np.isfinite(pos), axis=1)
        pos_enu = np.column_stack([pos[:, 1], pos[:, 0], -pos[:, 2]])
        pos_enu[~known] = 0.0
        q_enu = np.array([quat_frd_ned_to_flu_enu(q) for q in poses.q_wxyz], np.float32)
        rows = {r.sysid: r for r in self.fleet.rows()}
        colors = np.array(
            [
                SELECTED_RGB if sel else VEHICLE_RGB if rows[int(s)].connected else LOST_RGB
                for s, sel in zip(poses.sysids, poses.selected, strict=True)
            ],
            np.uint8,
        )
        # A vehicle without a position yet is drawn at zero size, not at the origin.
        scales = np.where(known, 1.0, 0.0).astype(np.float32)
        with self.server.atomic():
            if self.handle is None or n != self.count:
                if self.handle is not None:
                    self.handle.remove()
                self.handle = self.server.scene.add_batched_meshes_simple(
                    "/fleet/vehicles",
                    self._verts,
                    self._faces,
                    batched_wxyzs=q_enu,
                    batched_positions=pos_enu.astype(np.float32),
                    batched_scales=scales,
                    batched_colors=colors,
                    side="double",
                    lod="off",
                )
                self.count = n
            else:
                self.handle.batched_positions = pos_enu.astype(np.float32)
                self.handle.batched_wxyzs = q_enu
                self.handle.batched_scales = scales
                self.handle.batched_colors = colors
        self.updates += 1


def fleet_table(rows: list[FleetRow]) -> str:
    """The compact list as a markdown table (the selected vehicle marked)."""
    lines = ["| | id | mode | armed | batt | alt | link |", "|-|-|-|-|-|-|-|"]
    for r in rows:
        batt = "–" if math.isnan(r.battery_pct) else f"{r.battery_pct:.0f}%"
        alt = "–" if not math.isfinite(r.rel_alt_m) else f"{r.rel_alt_m:.1f} m"
        lines.append(
            f"| {'▶' if r.selected else ''} | {r.sysid} | {r.mode} | "
            f"{'yes' if r.armed else 'no'} | {batt} | {alt} | {r.link_text} |"
        )
    if not rows:
        lines.append("| | – | waiting for vehicles | | | | |")
    return "\n".join(lines)


def _button_label(action: str) -> str:
    return action.upper() if action == "rtl" else action.title()


class FleetPanel:
    """The list, the selector and the fleet's command buttons."""

    def __init__(self, gui: viser.GuiApi, fleet: Fleet) -> None:
        self.fleet = fleet
        self.folder = gui.add_folder("Fleet")
        with self.folder:
            no_vehicle: tuple[str, ...] = ("–",)
            none_yet: str = no_vehicle[0]
            self.selector: Any = gui.add_dropdown("Vehicle", no_vehicle, initial_value=none_yet)
            self.send_to = gui.add_dropdown(
                "Send to", (TARGET_SELECTED, TARGET_ALL), initial_value=TARGET_SELECTED
            )
            self.takeoff_alt = gui.add_number("Take-off alt (m)", 2.5, min=0.5, max=100.0)
            self.buttons = {
                a: gui.add_button(a.upper() if a == "rtl" else a.title()) for a in ACTIONS
            }
            self.answer = gui.add_markdown("")
            self.table = gui.add_markdown(fleet_table([]))
        self._options: tuple[str, ...] = ()
        self._table_text = ""
        self.selector.on_update(lambda _: self._on_select())
        for action, button in self.buttons.items():
            button.on_click(self._click(action))

    def _click(self, action: str) -> Callable[[Any], None]:
        def click(_: Any) -> None:
            self.send(action)

        return click

    def _on_select(self) -> None:
        value = self.selector.value
        if value.isdigit() and int(value) != self.fleet.selected_sysid:
            try:
                self.fleet.select(int(value))
            except FleetError as exc:
                self.answer.content = f"⚠️ {exc}"

    def send(self, action: str) -> dict[int, Request]:
        """Send ``action`` to the selected vehicle or to all, as the page says."""
        target = "all" if self.send_to.value == TARGET_ALL else "selected"
        kwargs: dict[str, Any] = {}
        if action == "takeoff":
            kwargs["altitude_m"] = float(self.takeoff_alt.value)
        try:
            requests = self.fleet.do(action, target, **kwargs)
        except FleetError as exc:
            self.answer.content = f"⚠️ {exc}"
            return {}
        self._show(action, requests)
        for r in requests.values():
            r.on_done(lambda _: self._show(action, requests))
        return requests

    def _show(self, action: str, requests: dict[int, Request]) -> None:
        marks = {Outcome.ACCEPTED: "✅", Outcome.PENDING: "⏳"}
        parts = [f"{sid} {marks.get(r.outcome, '⛔')}" for sid, r in sorted(requests.items())]
        refused = [f"{sid}: {r.reason}" for sid, r in sorted(requests.items()) if r.reason]
        text = f"**{action}** → " + " · ".join(parts)
        if refused:
            text += "  \n" + "; ".join(refused)
        self.answer.content = text

    def refresh(self) -> None:
        rows = self.fleet.rows()
        options = tuple(str(r.sysid) for r in rows) or ("–",)
        if options != self._options:
            self._options = options
            self.selector.options = options
        sel = self.fleet.selected_sysid
        if sel is not None and self.selector.value != str(sel):
            self.selector.value = str(sel)
        text = fleet_table(rows)
        if text != self._table_text:
            self._table_text = text
            self.table.content = text


class FleetPage:
    """The single-vehicle page for the selected vehicle plus the fleet's list and scene."""

    def __init__(self, fleet: Fleet, host: str = "127.0.0.1", port: int = 8080) -> None:
        self.fleet = fleet
        self.source = FleetSource(fleet)
        self.view = GcsView(self.source, host=host, port=port)
        self.panel = FleetPanel(self.view.server.gui, fleet)
        self.scene = FleetScene(self.view.server, fleet)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame = 0
        self.error = ""

    @property
    def url(self) -> str:
        return self.view.url

    def step(self) -> None:
        self.scene.refresh()
        if self._frame % TABLE_EVERY_N_FRAMES == 0:
            self.panel.refresh()
        self._frame += 1

    def start(self) -> None:
        self.view.start()
        self._thread = threading.Thread(target=self._run, name="gcs-fleet-view", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / FLEET_VIEW_RATE_HZ):
            try:
                self.step()
            except Exception as exc:  # keep the page alive; say what broke
                self.error = f"fleet view error: {exc!r}"
                self.panel.answer.content = self.error

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.view.close()


def serve_fleet(
    connect: str,
    host: str,
    port: int,
    duration_s: float | None = None,
    log_folder: Path | None = None,
) -> int:
    """``gcs --fleet``: every vehicle on the ``connect`` link, until Ctrl-C or ``duration_s``;
    one tlog per vehicle in ``log_folder``."""
    warning = warn_if_public(host)
    if warning:
        print(warning, flush=True)
    try:
        fleet = Fleet(FleetLink(connect), log_folder=log_folder)
    except LinkError as exc:
        print(f"gcs: error: {exc}", file=sys.stderr)
        return 2
    try:
        page = FleetPage(fleet, host=host, port=port)
    except OSError as exc:
        fleet.close()
        print(f"gcs: error: cannot serve on {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    fleet.start()
    page.start()
    print(f"gcs: {page.url}  (fleet on {fleet.link.description}; Ctrl-C to quit)", flush=True)
    deadline = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.wait(0.2):
            if deadline is not None and time.monotonic() >= deadline:
                break
    finally:
        page.close()
        fleet.close()
        for sysid, path in fleet.log_paths().items():
            print(f"gcs: system {sysid} telemetry log {path}", flush=True)
    return 0


__all__ = [
    "FleetPage",
    "FleetPanel",
    "FleetScene",
    "FleetSource",
    "SelectedPilot",
    "fleet_table",
    "serve_fleet",
]
