"""The web view: a thin viser layer over one typed source, live or replay.

Mirrors viser's split: ``scene.Scene`` owns the 3D handles (``server.scene``), one
module per tab owns its widgets (``server.gui``): ``fly``, ``sticks``, ``trajectory``,
``plots``, ``params``, ``replay``, plus the status line and the log (``status``). Each
panel is built once (``build(gui, ...)``) and updated in place from
``refresh(snapshot)``; a view thread takes one ``Snapshot`` of the source under its
lock 25 times a second and hands it to every panel (plots redraw at 4 Hz).

The source is chosen once (``source.as_source``): a ``GcsClient`` becomes a
``LiveSource`` and gets the Fly / Sticks / Trajectory / Plots / Params / Log tabs; a
``ReplaySource`` becomes a ``ReplayFeed`` and gets Replay / Plots / Log, the whole
flown path and, with a ghost flight, its vehicle and path. No panel asks which it has.
Widget callbacks call the client's typed API (``Pilot``) or the replay's controls,
never their internals.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import viser

from gcs.client import GcsClient
from gcs.replay import ReplaySource
from gcs.view import fly, instruments, params, plan, plots, replay, sticks, trajectory
from gcs.view.plots import PLOT_RATE_HZ, PLOT_WINDOWS_S
from gcs.view.scene import Scene
from gcs.view.source import LiveSource, Panel, Pilot, ReplayFeed, Snapshot, Source, as_source
from gcs.view.status import LogPanel, StatusLine
from gcs.view.widgets import Answer

__all__ = [
    "PLOT_RATE_HZ",
    "PLOT_WINDOWS_S",
    "VIEW_RATE_HZ",
    "GcsView",
    "Snapshot",
    "Source",
    "warn_if_public",
]

VIEW_RATE_HZ = 25.0
FOLLOW_OFFSET_M = np.array([-1.6, -1.6, 0.9])
FOLLOW_STEP_M = 0.02  # smaller moves wait, so a still vehicle sends no camera updates


def ground_point(
    origin: tuple[float, float, float] | None, direction: tuple[float, float, float] | None
) -> tuple[float, float] | None:
    """Where a click's ray meets the ground (z = 0, viser's world, ENU), or None."""
    if origin is None or direction is None:
        return None
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))) or d[2] >= -1e-9:
        return None  # pointing at the sky or along the ground
    s = -o[2] / d[2]
    p = o + s * d
    return float(p[0]), float(p[1])


def warn_if_public(host: str, token: bool = False) -> str | None:
    if host in ("0.0.0.0", "::", ""):
        where = host or "all interfaces"
        if token:
            # The token keeps strangers off the page, but plain HTTP shows it to the network.
            return (
                f"warning: the ground station listens on {where}: the page needs the token, "
                "but HTTP is unencrypted, so anyone who can watch the network can read it"
            )
        return (
            f"warning: the ground station listens on {where}: anyone on "
            "the network can fly the vehicle; use --host 127.0.0.1 unless you mean it"
        )
    return None


class GcsView:
    """Serves the ground-station page for one ``GcsClient`` (live) or ``ReplaySource``."""

    def __init__(
        self,
        source: GcsClient | ReplaySource | LiveSource | ReplayFeed,
        host: str = "127.0.0.1",
        port: int = 8080,
    ) -> None:
        self.source: LiveSource | ReplayFeed = as_source(source)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host = host
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.scene = Scene(self.server.scene)
        gui = self.server.gui
        self.status_line = StatusLine(gui)
        self.status = self.status_line.markdown
        self.instruments = instruments.build(gui)
        self.btn_fit = gui.add_button("Fit flight", hint="Frame the whole trail, home and vehicle")
        self.btn_fit.on_click(lambda e: self._fit(e.client))
        self._follow_anchor: np.ndarray | None = None
        self.fly_to_dialog: tuple[Any, Any] | None = None
        self._pointer_on = False
        self.answer = Answer(gui)
        tabs = gui.add_tab_group()
        match self.source:
            case LiveSource(pilot=pilot):
                with tabs.add_tab("Fly"):
                    self.fly = fly.build(gui, pilot, self.answer)
                with tabs.add_tab("Sticks"):
                    self.sticks = sticks.build(gui, pilot, self.answer)
                with tabs.add_tab("Trajectory"):
                    self.trajectory = trajectory.build(gui, pilot, self.answer)
                with tabs.add_tab("Plan"):
                    self.plan = plan.build(gui, self.server.scene, pilot, self.answer)
                with tabs.add_tab("Plots"):
                    self.plots = plots.build(gui, has_ghost=False)
                with tabs.add_tab("Params"):
                    self.params = params.build(gui, pilot, self.answer)
                self.follow = self.fly.follow
                self.fly.click_to_fly.on_update(lambda _: self._clicks_changed(pilot, "fly"))
                self.plan.clicks.on_update(lambda _: self._clicks_changed(pilot, "plan"))
                panels: list[Panel] = [
                    self.fly, self.sticks, self.trajectory, self.plan, self.params
                ]  # fmt: skip
                self._expose_live_widgets()
            case ReplayFeed(controls=controls, has_ghost=has_ghost):
                with tabs.add_tab("Replay"):
                    self.replay = replay.build(gui, controls, self.scene)
                with tabs.add_tab("Plots"):
                    self.plots = plots.build(gui, has_ghost=has_ghost)
                self.follow = self.replay.follow
                panels = [self.replay]
                self._expose_replay_widgets()
        with tabs.add_tab("Log"):
            self.log_panel = LogPanel(gui, self.server)
        self.log = self.log_panel.log
        self.p_ghost = self.plots.p_ghost
        self._panels: list[Panel] = [
            self.status_line,
            self.instruments,
            self.answer,
            *panels,
            self.log_panel,
        ]
        self.server.on_client_connect(self._on_client)

    def _expose_live_widgets(self) -> None:
        # The widgets scripts and tests drive, under the page's flat names.
        self.btn_arm = self.fly.btn_arm
        self.btn_hold = self.fly.btn_hold
        self.takeoff_alt = self.fly.takeoff_alt
        self.btn_takeoff = self.fly.btn_takeoff
        self.stick_style = self.sticks.stick_style
        self.stick_mode = self.sticks.stick_mode
        self.btn_sticks = self.sticks.btn_sticks
        self.s_throttle = self.sticks.s_throttle
        self.s_yaw = self.sticks.s_yaw
        self.s_pitch = self.sticks.s_pitch
        self.s_roll = self.sticks.s_roll
        self.traj_kind = self.trajectory.traj_kind
        self.h_radius = self.trajectory.h_radius
        self.h_turns = self.trajectory.h_turns
        self.btn_fly = self.trajectory.btn_fly
        self.p_set = self.params.p_set

    def _expose_replay_widgets(self) -> None:
        self.timeline = self.replay.timeline
        self.speed = self.replay.speed
        self.btn_play = self.replay.btn_play
        self.btn_frame_back = self.replay.btn_frame_back
        self.btn_frame_fwd = self.replay.btn_frame_fwd

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}"

    # -- per-client and periodic --------------------------------------------------------

    def _on_client(self, client: viser.ClientHandle) -> None:
        p = np.asarray(self.scene.vehicle.position, float)
        # Close enough that the 37 cm airframe and its rotors read on screen.
        client.camera.position = tuple(p + FOLLOW_OFFSET_M)
        client.camera.look_at = tuple(p)  # after the position, which would move it

    def _clicks_changed(self, pilot: Pilot, which: str) -> None:
        """One use for a ground click at a time: flying there (Fly tab) or planning (Plan
        tab); turning one on turns the other off."""
        scene = self.server.scene
        flying = bool(self.fly.click_to_fly.value)
        planning = self.plan.clicks.value != plan.ClickAction.OFF.value
        if flying and planning:
            if which == "fly":
                self.plan.clicks.value = plan.ClickAction.OFF.value
            else:
                self.fly.click_to_fly.value = False
            return  # the assignment above calls back here with one of them on
        if not (flying or planning):
            if self._pointer_on:
                scene.remove_pointer_callback()
                self._pointer_on = False
            return
        if self._pointer_on:
            return

        @scene.on_pointer_event("click")
        def _(event: viser.ScenePointerEvent) -> None:
            point = ground_point(event.ray_origin, event.ray_direction)
            if point is None:
                self.answer.say("click the ground (that click missed it)")
                return
            self.ground_click(event.client, pilot, point)

        self._pointer_on = True

    def ground_click(
        self, client: viser.ClientHandle | None, pilot: Pilot, point_enu: tuple[float, float]
    ) -> None:
        """A click that met the ground at ``point_enu`` (east, north in the local frame)."""
        if self.fly.click_to_fly.value:
            if client is not None:
                self.confirm_fly_to(client, pilot, point_enu)
        elif self.plan.clicks.value != plan.ClickAction.OFF.value:
            self.plan.on_ground_click(point_enu[1], point_enu[0])

    def confirm_fly_to(
        self, client: viser.ClientHandle, pilot: Pilot, point_enu: tuple[float, float]
    ) -> None:
        """Ask before flying to a clicked point; Cancel is first, as in the kill dialog."""
        east, north = point_enu
        with client.gui.add_modal("Fly there?") as modal:
            client.gui.add_markdown(
                f"Fly to **{north:.1f} m north, {east:.1f} m east** of the origin at the "
                "current altitude (DO_REPOSITION; the vehicle holds there)."
            )
            no = client.gui.add_button("Cancel", color="blue")
            yes = client.gui.add_button("Fly there", color="green")
            self.fly_to_dialog = (no, yes)
            no.on_click(lambda _: modal.close())

            @yes.on_click
            def _(_: Any) -> None:
                self.answer.show(pilot.reposition(north, east))
                modal.close()

    def _fit(self, client: viser.ClientHandle | None) -> None:
        """Frame the whole flight: look at its centre from far enough to see all of it."""
        bounds = self.scene.flight_bounds()
        clients = [client] if client is not None else list(self.server.get_clients().values())
        if bounds is None:
            return
        lo, hi = bounds
        centre = (lo + hi) / 2
        radius = max(2.0, float(np.linalg.norm(hi - lo)) / 2)
        for c in clients:
            fov = float(c.camera.fov) or 1.0
            dist = radius / math.sin(fov / 2) * 1.1
            # From the south-west and above, as the follow camera starts.
            view_dir = FOLLOW_OFFSET_M / np.linalg.norm(FOLLOW_OFFSET_M)
            with c.atomic():
                c.camera.position = tuple(centre + view_dir * dist)
                c.camera.look_at = tuple(centre)

    def _follow(self) -> None:
        """Keep every camera on the vehicle with the user's own orbit and zoom: the
        camera's offset from its target (which only the user changes) is kept and the
        target is put on the vehicle. The offset, not the camera's position, is read
        back, so a browser's camera report that lags our last move loses nothing."""
        if not self.follow.value:
            self._follow_anchor = None
            return
        # A copy: viser may update the handle's own array in place.
        p = np.array(self.scene.vehicle.position, dtype=float)
        if not np.all(np.isfinite(p)):
            return
        anchor = self._follow_anchor
        if anchor is not None and float(np.linalg.norm(p - anchor)) < FOLLOW_STEP_M:
            return  # nothing sent: the user's drag and zoom are left alone
        for c in self.server.get_clients().values():
            offset = np.asarray(c.camera.position) - np.asarray(c.camera.look_at)
            with c.atomic():
                c.camera.position = tuple(p + offset)
                c.camera.look_at = tuple(p)  # after the position, which moves it too
        self._follow_anchor = p

    def refresh(self) -> None:
        with self.source.lock:
            snap = self.source.snapshot()
            with self.server.atomic():
                self.scene.refresh(snap)
            for panel in self._panels:
                panel.refresh(snap)
            self.plots.refresh(snap)
        self._follow()

    def _refresh_plots(self) -> None:
        """Redraw the plots now (the view thread does it at ``PLOT_RATE_HZ``)."""
        with self.source.lock:
            self.plots.redraw(self.source.snapshot())

    def step(self) -> None:
        """One view tick: the source moves first (a replay's cursor), then the page."""
        self.source.poll()
        self.refresh()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="gcs-view", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / VIEW_RATE_HZ):
            try:
                self.step()
            except Exception as exc:  # keep the page alive; the error goes to the log tab
                self.log.content = f"view error: {exc!r}"

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.server.stop()
