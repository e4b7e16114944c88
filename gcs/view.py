"""The web view: a thin viser layer over a ``GcsClient`` or a ``ReplaySource``.

Mirrors viser's split: ``_Scene`` owns the 3D handles (``server.scene``),
``_Panels`` the widgets (``server.gui``); both keep their handles and update
them in place from ``refresh()``, which a view thread calls at 25 Hz (plots
at 4 Hz). Widget callbacks only call the client's thread-safe API. NED is
converted to viser's +Z-up world with ``controllers.frames`` and nowhere else.

Both sources offer ``model`` (the ``VehicleModel``), ``lock``, ``now()``,
``tracking_error_m()``, ``trajectory`` and ``mission_trajectory``. In replay the
live-only tabs (actions, sticks, trajectory, parameter editing) are not built;
a Replay tab drives the timeline instead, and the whole flown path (and a
ghost flight, if given) is drawn.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
from viser import uplot

from controllers.frames import ned_to_enu, quat_frd_ned_to_flu_enu, quat_to_euler
from gcs.client import GcsClient
from gcs.commands import Outcome, Request
from gcs.replay import SPEED_MAX, SPEED_MIN, ReplaySource
from gcs.sticks import StickStyle
from gcs.trajectories import (
    Trajectory,
    TrajectoryError,
    YawMode,
    figure_eight,
    helix,
    takeoff_hover_land,
)
from gcs.vehicle_model import SELECTABLE_MODES, SEVERITY_WARNING

VIEW_RATE_HZ = 25.0
PLOT_RATE_HZ = 4.0
TRAIL_POINTS = 600
ARM_LENGTH_M = 0.25
PLOT_WINDOWS_S = {"10 s": 10.0, "30 s": 30.0, "60 s": 60.0}
PATH_POINTS = 4000
GHOST_RGB = (255, 140, 0)
PATH_RGB = (120, 170, 230)
STICK_HOLD_HZ = 10.0
STICK_HOLD_DEFLECTION = 0.6


def _enu(v: Any) -> np.ndarray:
    return ned_to_enu(np.asarray(v, dtype=float))


def _enu_path(pos_ned: np.ndarray) -> np.ndarray:
    return np.column_stack([pos_ned[:, 1], pos_ned[:, 0], -pos_ned[:, 2]])


def _fmt(x: float, unit: str, digits: int = 1) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f} {unit}"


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


class _Scene:
    def __init__(self, scene: viser.SceneApi) -> None:
        scene.set_up_direction("+z")
        self.grid = scene.add_grid("/ground", width=40.0, height=40.0, cell_size=1.0)
        # Small: the vehicle sits on it before take-off and after landing.
        self.home = scene.add_icosphere("/home", radius=0.05, color=(40, 160, 40))
        self.vehicle = scene.add_frame("/vehicle", axes_length=0.3, axes_radius=0.012)
        arm_dirs = np.array([[1, -1], [-1, 1], [1, 1], [-1, -1]], float) / math.sqrt(2)
        # Rotor positions in body FLU (PX4 quad X order: front-right, rear-left, ...).
        self._rotor_pos = np.column_stack([arm_dirs * ARM_LENGTH_M, np.full(4, 0.03)])
        arms = np.stack([np.zeros((4, 3)), self._rotor_pos], axis=1)
        self.arms = scene.add_line_segments("/vehicle/arms", arms, (60, 60, 60), thickness=0.03)
        self.body = scene.add_box("/vehicle/body", (70, 70, 90), (0.12, 0.08, 0.05))
        disc_v, disc_f = _disc_mesh(0.1, 24)
        self.rotors = scene.add_batched_meshes_simple(
            "/vehicle/rotors",
            disc_v,
            disc_f,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (4, 1)),
            batched_positions=self._rotor_pos,
            batched_colors=np.tile([120, 120, 120], (4, 1)).astype(np.uint8),
            side="double",
        )
        self.trail = scene.add_point_cloud(
            "/trail", np.zeros((1, 3)), np.zeros((1, 3), np.uint8), point_size=0.04
        )
        self.setpoint = scene.add_icosphere("/setpoint", radius=0.08, color=(230, 60, 60))
        self.setpoint.visible = False
        self.reference = scene.add_point_cloud(
            "/reference", np.zeros((1, 3)), (230, 60, 60), point_size=0.025
        )
        self.reference.visible = False
        self.mission = scene.add_point_cloud(
            "/mission", np.zeros((1, 3)), (240, 200, 40), point_size=0.1
        )
        self.mission.visible = False
        self.scene = scene
        self.ghost = None
        self._trail: list[np.ndarray] = []
        self._last_ref: Trajectory | None = None
        self._last_mission: Trajectory | None = None

    def show_replay(self, source: ReplaySource) -> None:
        """The whole flown path and, with a ghost, its vehicle and path."""
        path = source.path_ned_m[:: max(1, len(source.path_ned_m) // PATH_POINTS)]
        if len(path):
            self.scene.add_point_cloud("/replay/path", _enu_path(path), PATH_RGB, point_size=0.02)
        g = source.ghost
        self.ghost: viser.FrameHandle | None = None
        if g is not None:
            gp = g.pos_ned_m[:: max(1, len(g.pos_ned_m) // PATH_POINTS)]
            if len(gp):
                self.scene.add_point_cloud("/ghost_path", _enu_path(gp), GHOST_RGB, point_size=0.02)
            self.ghost = self.scene.add_frame("/ghost", axes_length=0.2, axes_radius=0.008)
            self.scene.add_box("/ghost/body", GHOST_RGB, (0.14, 0.10, 0.06))
            self.scene.add_label("/ghost/label", f"ghost {g.name}")
            self.ghost.visible = False

    def refresh_ghost(self, source: ReplaySource) -> None:
        if self.ghost is None or source.ghost is None:
            return
        p = source.ghost_position_ned_m()
        self.ghost.visible = p is not None
        if p is not None:
            self.ghost.position = _enu(p)
            self.ghost.wxyz = quat_frd_ned_to_flu_enu(source.ghost.attitude_at(source.now()))

    def refresh(self, c: GcsClient | ReplaySource) -> None:
        m = c.model
        if np.all(np.isfinite(m.pos_ned_m)):
            p = _enu(m.pos_ned_m)
            self.vehicle.position = p
            self.vehicle.wxyz = quat_frd_ned_to_flu_enu(m.q_wxyz)
            if not self._trail or np.linalg.norm(p - self._trail[-1]) > 0.05:
                self._trail.append(p)
                del self._trail[:-TRAIL_POINTS]
                pts = np.array(self._trail)
                fade = np.linspace(0.15, 1.0, len(pts))[:, None]
                self.trail.points = pts
                self.trail.colors = (fade * np.array([40, 120, 255])).astype(np.uint8)
        motors = np.clip(np.nan_to_num(m.motor_cmd_01[:4]), 0.0, 1.0)
        if len(motors) == 4:
            # Spinning rotors warm from grey to orange and grow a little.
            tint = np.outer(1 - motors, [120, 120, 120]) + np.outer(motors, [255, 120, 20])
            self.rotors.batched_colors = tint.astype(np.uint8)
            self.rotors.batched_scales = (0.7 + 0.5 * motors).astype(np.float32)
        if m.home_ned_m is not None:
            self.home.position = _enu(m.home_ned_m)
        sp = m.setpoint_pos_ned_m
        # A replay shows the log's setpoints; live, only a trajectory's.
        self.setpoint.visible = sp is not None and (
            c.trajectory is not None or isinstance(c, ReplaySource)
        )
        if sp is not None:
            self.setpoint.position = _enu(sp)
        ref = c.trajectory.trajectory if c.trajectory is not None else None
        if ref is not self._last_ref:
            self._last_ref = ref
            self.reference.visible = ref is not None
            if ref is not None:
                self.reference.points = _enu_path(ref.pos_ned_m[:: max(1, len(ref.t_s) // 800)])
        if c.mission_trajectory is not self._last_mission:
            self._last_mission = c.mission_trajectory
            if self._last_mission is not None:
                self.mission.points = _enu_path(self._last_mission.pos_ned_m[::25])
                self.mission.visible = True

    def clear_trail(self) -> None:
        self._trail.clear()


def _discard(fn: Callable[[], object]) -> Callable[[Any], None]:
    """A widget callback that runs ``fn`` and drops its result."""

    def cb(_: Any) -> None:
        fn()

    return cb


def _disc_mesh(radius: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack(
        [[0, 0, 0], np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)])]
    )
    f = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    return v.astype(np.float32), f.astype(np.uint32)


class GcsView:
    """Serves the ground-station page for one ``GcsClient`` (live) or ``ReplaySource``."""

    client: GcsClient  # set when live
    replay: ReplaySource  # set in replay

    def __init__(
        self, client: GcsClient | ReplaySource, host: str = "127.0.0.1", port: int = 8080
    ) -> None:
        self.source = client
        self.live = isinstance(client, GcsClient)
        if isinstance(client, GcsClient):
            self.client = client
        else:
            self.replay = client
        self._generation = -1
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host = host
        self._syncing = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_text_s = -math.inf
        self._next_plot_s = 0.0
        self.scene = _Scene(self.server.scene)
        if not self.live:
            self.scene.show_replay(self.replay)
        self._build_gui()
        self.server.on_client_connect(self._on_client)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}"

    # -- GUI -----------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown("**waiting for vehicle**")
        self.answer = gui.add_markdown("")
        tabs = gui.add_tab_group()
        if not self.live:
            with tabs.add_tab("Replay"):
                self._build_replay(gui)
            with tabs.add_tab("Plots"):
                self._build_plots(gui)
            with tabs.add_tab("Log"):
                self.log = gui.add_markdown("")
            return
        with tabs.add_tab("Fly"):
            self._build_actions(gui)
        with tabs.add_tab("Sticks"):
            self._build_sticks(gui)
        with tabs.add_tab("Trajectory"):
            self._build_trajectory(gui)
        with tabs.add_tab("Plots"):
            self._build_plots(gui)
        with tabs.add_tab("Params"):
            self._build_params(gui)
        with tabs.add_tab("Log"):
            self.log = gui.add_markdown("")

    def _build_replay(self, gui: viser.GuiApi) -> None:
        src = self.replay
        tl = src.timeline
        ghost = ""
        if src.ghost is not None:
            ghost = f"  \nghost **{src.ghost.name}** (orange), aligned by {src.ghost_alignment}"
        self.replay_info = gui.add_markdown(
            f"**{src.log.path.name}**: {tl.duration_s:.1f} s, {len(tl.times_s)} records, "
            f"{src.log.corruption_text}; frame = one {src.frame_kind}{ghost}"
        )
        self.btn_play = gui.add_button("Play / pause", color="blue")
        self.speed = gui.add_slider("Speed (×)", SPEED_MIN, SPEED_MAX, 0.1, tl.speed)
        self.timeline = gui.add_slider(
            "Time (s)", 0.0, max(tl.duration_s, 0.01), 0.01, tl.cursor_s - tl.start_s
        )
        self.btn_rec_back = gui.add_button("◀ record")
        self.btn_rec_fwd = gui.add_button("record ▶")
        self.btn_frame_back = gui.add_button("◀ frame")
        self.btn_frame_fwd = gui.add_button("frame ▶")
        labels = tuple(f"{i}: {e.label}" for i, e in enumerate(src.events)) or ("(no events)",)
        self.event_pick = gui.add_dropdown("Events", labels, initial_value=labels[0])
        self.btn_event = gui.add_button("Go to event")
        self.follow = gui.add_checkbox("Follow camera", False)
        controls: tuple[tuple[Any, Callable[[], float]], ...] = (
            (self.btn_play, src.toggle),
            (self.btn_rec_back, lambda: src.step_record(-1)),
            (self.btn_rec_fwd, lambda: src.step_record(1)),
            (self.btn_frame_back, lambda: src.step_frame(-1)),
            (self.btn_frame_fwd, lambda: src.step_frame(1)),
        )
        for btn, fn in controls:
            btn.on_click(_discard(fn))

        @self.speed.on_update
        def _(_: Any) -> None:
            if not self._syncing:
                src.set_speed(float(self.speed.value))

        @self.timeline.on_update
        def _(_: Any) -> None:
            if not self._syncing:
                src.seek(tl.start_s + float(self.timeline.value))

        @self.btn_event.on_click
        def _(_: Any) -> None:
            if src.events:
                src.jump_to_event(int(str(self.event_pick.value).split(":")[0]))

    def _refresh_replay(self) -> None:
        tl = self.replay.timeline
        self._syncing = True
        try:
            self.timeline.value = round(tl.cursor_s - tl.start_s, 2)
            self.speed.value = tl.speed
        finally:
            self._syncing = False

    def _show(self, r: Request) -> None:
        def render(req: Request) -> None:
            mark = {Outcome.ACCEPTED: "✅", Outcome.PENDING: "⏳"}.get(req.outcome, "⚠️")
            self.answer.content = f"{mark} **{req.summary()}**"

        render(r)
        r.on_done(render)

    def _build_actions(self, gui: viser.GuiApi) -> None:
        c = self.client
        self.btn_arm = gui.add_button("Arm", color="green")
        self.btn_disarm = gui.add_button("Disarm")
        self.takeoff_alt = gui.add_number("Takeoff altitude (m)", 5.0, min=0.5, max=100.0, step=0.5)
        self.btn_takeoff = gui.add_button("Take off", color="blue")
        self.btn_land = gui.add_button("Land")
        self.btn_rtl = gui.add_button("Return to launch")
        self.btn_hold = gui.add_button("Hold")
        self.mode = gui.add_dropdown("Mode", SELECTABLE_MODES, initial_value="AUTO.LOITER")
        self.btn_mode = gui.add_button("Set mode")
        self.btn_kill = gui.add_button("KILL (motors off)", color="red")
        # On by default when live: a 37 cm quad is lost from a fixed camera within seconds.
        self.follow = gui.add_checkbox("Follow camera", True)
        self.btn_arm.on_click(lambda _: self._show(c.do("arm")))
        self.btn_disarm.on_click(lambda _: self._show(c.do("disarm")))
        self.btn_takeoff.on_click(
            lambda _: self._show(c.do("takeoff", altitude_m=float(self.takeoff_alt.value)))
        )
        self.btn_land.on_click(lambda _: self._show(c.do("land")))
        self.btn_rtl.on_click(lambda _: self._show(c.do("rtl")))
        self.btn_hold.on_click(lambda _: self._show(c.do("hold")))
        self.btn_mode.on_click(lambda _: self._show(c.set_mode(str(self.mode.value))))
        self.btn_kill.on_click(self._confirm_kill)

    def _confirm_kill(self, event: Any) -> None:
        client = event.client
        if client is None:
            return
        with client.gui.add_modal("Kill the motors?") as modal:
            client.gui.add_markdown("The vehicle falls if it is flying.")
            yes = client.gui.add_button("Kill now", color="red")
            no = client.gui.add_button("Cancel")

            @yes.on_click
            def _(_: Any) -> None:
                self._show(self.client.do("kill"))
                modal.close()

            no.on_click(lambda _: modal.close())

    def _build_sticks(self, gui: viser.GuiApi) -> None:
        c = self.client
        gui.add_markdown(
            "Hold the arrow buttons (or drag the sliders) like sticks: pitch, roll and yaw "
            "spring back to centre when released; throttle stays. Hotkeys: W/S pitch, "
            "A/D roll, Q/E yaw, R/F throttle (press repeatedly)."
        )
        self.stick_style = gui.add_dropdown(
            "Style", [s.value for s in StickStyle], initial_value=StickStyle.MANUAL.value
        )
        self.stick_mode = gui.add_dropdown(
            "Mode (MANUAL_CONTROL)",
            ("POSCTL", "ALTCTL", "STABILIZED", "ACRO"),
            initial_value="POSCTL",
        )
        self.btn_sticks = gui.add_button("Take the sticks", color="blue")
        self.btn_sticks_off = gui.add_button("Release the sticks (hold)")
        self.s_throttle = gui.add_slider("Throttle", 0.0, 1.0, 0.01, 0.5)
        self.s_yaw = gui.add_slider("Yaw", -1.0, 1.0, 0.01, 0.0)
        self.s_pitch = gui.add_slider("Pitch (fwd +)", -1.0, 1.0, 0.01, 0.0)
        self.s_roll = gui.add_slider("Roll (right +)", -1.0, 1.0, 0.01, 0.0)

        def left(_: Any) -> None:
            if not self._syncing:
                with c.lock:
                    c.sticks.move_left(self.s_throttle.value, self.s_yaw.value, c.now())

        def right(_: Any) -> None:
            if not self._syncing:
                with c.lock:
                    c.sticks.move_right(self.s_pitch.value, self.s_roll.value, c.now())

        for s in (self.s_throttle, self.s_yaw):
            s.on_update(left)
        for s in (self.s_pitch, self.s_roll):
            s.on_update(right)
        grid = (
            ("Forward", "pitch", 1),
            ("Back", "pitch", -1),
            ("Left", "roll", -1),
            ("Right", "roll", 1),
            ("Yaw left", "yaw", -1),
            ("Yaw right", "yaw", 1),
        )
        for label, axis, sign in grid:
            btn = gui.add_button(label)
            btn.on_hold(self._holder(axis, sign), callback_hz=STICK_HOLD_HZ)
        hot: tuple[tuple[Any, str, int], ...] = (
            ("W", "pitch", 1),
            ("S", "pitch", -1),
            ("A", "roll", -1),
            ("D", "roll", 1),
            ("Q", "yaw", -1),
            ("E", "yaw", 1),
            ("R", "throttle", 1),
            ("F", "throttle", -1),
        )
        for key, axis, sign in hot:
            label = f"Stick {axis} {'+' if sign > 0 else '-'}"
            cmd = gui.add_command(label, hotkey=key)
            cmd.on_trigger(lambda _, a=axis, s=sign: self._nudge(a, s))

        @self.btn_sticks.on_click
        def _(_: Any) -> None:
            style = StickStyle(self.stick_style.value)
            mode = None if style is StickStyle.RATES else str(self.stick_mode.value)
            self._show(c.start_sticks(style, mode))

        @self.btn_sticks_off.on_click
        def _(_: Any) -> None:
            c.stop_sources()
            self._show(c.do("hold"))

    def _holder(self, axis: str, sign: int):
        c = self.client

        def hold(_: Any) -> None:
            with c.lock:
                t = c.now()
                v = STICK_HOLD_DEFLECTION * sign
                if axis == "pitch":
                    c.sticks.move_right(v, c.sticks.roll, t)
                elif axis == "roll":
                    c.sticks.move_right(c.sticks.pitch, v, t)
                else:
                    c.sticks.move_left(c.sticks.throttle, v, t)

        return hold

    def _nudge(self, axis: str, sign: int) -> None:
        with self.client.lock:
            self.client.sticks.nudge(axis, sign, self.client.now())

    def _build_trajectory(self, gui: viser.GuiApi) -> None:
        self.traj_kind = gui.add_dropdown(
            "Trajectory", ("helix", "figure-8", "takeoff-hover-land"), initial_value="helix"
        )
        self.h_radius = gui.add_number("Radius / size (m)", 3.0, step=0.5)
        self.h_pitch = gui.add_number("Climb per turn (m)", 1.0, step=0.5)
        self.h_turns = gui.add_number("Turns / loops", 2.0, step=0.5)
        self.h_speed = gui.add_number("Speed (m/s) / period (s)", 1.5, step=0.1)
        self.h_alt = gui.add_number("Start altitude (m)", 3.0, step=0.5)
        self.h_yaw = gui.add_dropdown("Yaw", [y.value for y in YawMode], initial_value="fixed")
        self.traj_via = gui.add_dropdown(
            "Fly by", ("offboard", "mission"), initial_value="offboard"
        )
        self.btn_fly = gui.add_button("Fly it", color="blue")
        self.btn_traj_stop = gui.add_button("Stop (hold)")
        self.traj_msg = gui.add_markdown("")
        self.track_err = gui.add_markdown("tracking error: –")
        self.btn_fly.on_click(lambda _: self._fly())
        self.btn_traj_stop.on_click(lambda _: self._show(self.client.do("hold")))

    def build_trajectory(self) -> Trajectory:
        """The trajectory the panel describes, about the vehicle's position (home if unknown)."""
        m = self.client.model
        here = m.pos_ned_m if np.all(np.isfinite(m.pos_ned_m)) else np.zeros(3)
        alt = float(self.h_alt.value)
        kind = self.traj_kind.value
        if kind == "helix":
            r = float(self.h_radius.value)
            # Centre so the vehicle starts on the circle, not flown across it.
            centre = (float(here[0]) - r, float(here[1]), -alt)
            return helix(
                r,
                float(self.h_pitch.value),
                float(self.h_turns.value),
                float(self.h_speed.value),
                str(self.h_yaw.value),
                centre,
            )
        if kind == "figure-8":
            centre = (float(here[0]), float(here[1]), -alt)
            return figure_eight(
                float(self.h_radius.value),
                float(self.h_speed.value),
                float(self.h_turns.value),
                centre,
            )
        return takeoff_hover_land(alt, 10.0, 1.0, (float(here[0]), float(here[1]), 0.0))

    def _fly(self) -> None:
        try:
            traj = self.build_trajectory()
        except (TrajectoryError, ValueError) as exc:
            self.traj_msg.content = f"⚠️ **refused: {exc}**"
            return
        self.traj_msg.content = f"{traj.name}: {traj.duration_s:.0f} s"
        self.scene.clear_trail()
        self._show(self.client.fly_trajectory(traj, str(self.traj_via.value)))

    def _build_plots(self, gui: viser.GuiApi) -> None:
        self.plot_window = gui.add_dropdown("Window", tuple(PLOT_WINDOWS_S), initial_value="30 s")
        empty = (np.zeros(1),)

        def plot(title: str, labels: tuple[str, ...]) -> Any:
            colours = ("#d62728", "#2ca02c", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b")
            series = [uplot.Series(label="t (s)")]
            for i, lab in enumerate(labels):
                if lab.endswith(("ref", "sp")):
                    series.append(
                        uplot.Series(label=lab, stroke=colours[i % 6], width=1.0, dash=(6.0, 4.0))
                    )
                else:
                    series.append(uplot.Series(label=lab, stroke=colours[i % 6], width=1.5))
            data = (*empty, *(np.zeros(1) for _ in labels))
            return gui.add_uplot(data, tuple(series), title=title, aspect=2.0)

        self.p_rates = plot("Body rates (rad/s)", ("p", "q", "r", "p sp", "q sp", "r sp"))
        self.p_att = plot("Attitude (deg)", ("roll", "pitch", "yaw"))
        self.p_pos = plot("Position NED (m)", ("n", "e", "d", "n ref", "e ref", "d ref"))
        self.p_motors = plot("Motor commands", ("m1", "m2", "m3", "m4"))
        self.p_batt = plot("Battery (V)", ("V",))
        self.p_ghost = None
        if not self.live and self.replay.ghost is not None:
            self.p_ghost = plot("Position − ghost (m)", ("|Δ|", "Δn", "Δe", "Δd"))

    def _refresh_plots(self) -> None:
        m = self.source.model
        w = PLOT_WINDOWS_S.get(str(self.plot_window.value), 30.0)
        t_now = self.source.now()

        def put(handle: Any, series: Any, scale: float = 1.0, cols: int | None = None) -> None:
            t, v = series.arrays(w)
            if len(t) < 2:
                return
            v = v if cols is None else v[:, :cols]
            handle.data = (t - t_now, *(v[:, i] * scale for i in range(v.shape[1])))

        put(self.p_rates, m.series_rates)
        put(self.p_att, m.series_attitude, 180 / math.pi)
        put(self.p_pos, m.series_position)
        put(self.p_motors, m.series_motors)
        put(self.p_batt, m.series_battery, cols=1)
        if self.p_ghost is not None:
            src = self.replay
            t, d = src.ghost_diff_t_s, src.ghost_diff_ned_m
            keep = (t <= t_now) & (t >= t_now - w)
            if np.count_nonzero(keep) >= 2:
                d = d[keep]
                norm = np.linalg.norm(d, axis=1)
                self.p_ghost.data = (t[keep] - t_now, norm, d[:, 0], d[:, 1], d[:, 2])

    def _build_params(self, gui: viser.GuiApi) -> None:
        c = self.client
        self.rate_ctrl = gui.add_dropdown(
            "Rate controller (SIM_RATE_CTRL)",
            ("0: IVA-PI (paper 000)", "1: classical PID"),
            initial_value="0: IVA-PI (paper 000)",
        )
        self.att_ctrl = gui.add_dropdown(
            "Attitude controller (SIM_ATT_CTRL)",
            ("0: attitude P → rates", "1: PD torque (paper 001)", "2: MPC (paper 001)"),
            initial_value="0: attitude P → rates",
        )
        self.rate_ctrl.on_update(lambda _: self._set_stack("SIM_RATE_CTRL", self.rate_ctrl.value))
        self.att_ctrl.on_update(lambda _: self._set_stack("SIM_ATT_CTRL", self.att_ctrl.value))
        self.p_search = gui.add_text("Search", "")
        self.p_name: Any = gui.add_dropdown("Parameter", ("(loading)",))
        self.p_value = gui.add_number("Value", 0.0, step=0.001)
        self.p_set = gui.add_button("Write")
        self.p_reload = gui.add_button("Reload all")
        self.p_list = gui.add_markdown("")
        self.p_search.on_update(lambda _: self._refresh_param_list(force=True))
        self.p_name.on_update(lambda _: self._load_param_value())
        self.p_set.on_click(
            lambda _: self._show(c.set_param(str(self.p_name.value), float(self.p_value.value)))
        )
        self.p_reload.on_click(lambda _: c.refresh_params())
        self._param_names: tuple[str, ...] = ()

    def _set_stack(self, name: str, label: str) -> None:
        if self._syncing:
            return
        self._show(self.client.set_param(name, int(label.split(":")[0])))

    def _load_param_value(self) -> None:
        e = self.client.model.params.get(str(self.p_name.value))
        if e is not None:
            self._syncing = True
            self.p_value.value = float(e.value)
            self._syncing = False

    def _refresh_param_list(self, force: bool = False) -> None:
        params = self.client.model.params
        q = str(self.p_search.value).strip().upper()
        names = tuple(sorted(n for n in params if q in n))
        if names and (force or names != self._param_names):
            self._param_names = names
            current = self.p_name.value
            self.p_name.options = names
            if current in names:
                self.p_name.value = current
            rows = [f"| {n} | {params[n].value:g} |" for n in names[:40]]
            self.p_list.content = "| name | value |\n|---|---|\n" + "\n".join(rows)

    # -- per-client and periodic --------------------------------------------------------

    def _on_client(self, client: viser.ClientHandle) -> None:
        client.camera.position = (-2.5, -2.5, 1.8)
        client.camera.look_at = (0.0, 0.0, 0.3)

    def _status_text(self) -> str:
        m = self.source.model
        armed = "**ARMED**" if m.armed else "disarmed"
        err = self.source.tracking_error_m()
        head = "" if self.live else self.replay.status_text + "  \n"
        return head + (
            f"**{m.connection_text}** · mode **{m.mode}** · {armed} · {m.landed_state}  \n"
            f"battery {_fmt(m.battery_v, 'V')} {_fmt(m.battery_pct, '%', 0)} · "
            f"GPS {m.gps_fix} ({m.gps_sats} sats) · flight {m.flight_time_s:.0f} s · "
            f"alt {_fmt(m.rel_alt_m, 'm')} · source {m.active_source}"
            + (f" · track err {err:.2f} m" if math.isfinite(err) else "")
            + self._signing_text()
        )

    def _signing_text(self) -> str:
        signing = getattr(self.client.link, "signing", None) if self.live else None
        return "" if signing is None else f"  \nsigning on: {signing.stats.describe()}"

    def refresh(self) -> None:
        c = self.source
        with c.lock:
            status = self._status_text()
            if not self.live and self.replay.generation != self._generation:
                # The cursor jumped back: the trail and the message list start over.
                self._generation = self.replay.generation
                self.scene.clear_trail()
                self._last_text_s = -math.inf
            texts = c.model.new_statustexts(self._last_text_s)
            statustexts = list(c.model.statustexts)[-30:]
            err = c.tracking_error_m()
            sticks = (0.0, 0.0, 0.0, 0.0)
            params_changed = False
            if self.live:
                k = self.client.sticks
                sticks = (k.throttle, k.yaw, k.pitch, k.roll)
                params_changed = len(c.model.params) != len(self._param_names)
            with self.server.atomic():
                self.scene.refresh(c)
                if not self.live:
                    self.scene.refresh_ghost(self.replay)
        self.status.content = status
        if texts:
            self._last_text_s = texts[-1].t_s
            # A replay skimming at 20x would bury the page in pop-ups: live only.
            for s in texts if self.live else ():
                if s.severity <= SEVERITY_WARNING:
                    for client in self.server.get_clients().values():
                        colour = "red" if s.severity < SEVERITY_WARNING else "yellow"
                        client.add_notification(
                            s.severity_name.title(), s.text, color=colour, auto_close_seconds=6.0
                        )
        if texts or not self.live:
            lines = [f"`{s.severity_name:<8}` {s.text}" for s in statustexts]
            self.log.content = "  \n".join(reversed(lines))
        if self.live:
            self._syncing = True
            try:
                for slider, v in zip(
                    (self.s_throttle, self.s_yaw, self.s_pitch, self.s_roll), sticks, strict=True
                ):
                    if abs(slider.value - v) > 1e-6:
                        slider.value = round(v, 2)
            finally:
                self._syncing = False
            self.track_err.content = f"tracking error: {err:.2f} m" if math.isfinite(err) else ""
            if params_changed:
                self._refresh_param_list()
        else:
            self._refresh_replay()
        if self.follow.value:
            p = self.scene.vehicle.position
            for client in self.server.get_clients().values():
                client.camera.look_at = tuple(p)
                # Close enough that the 37 cm airframe and its rotors read on screen.
                client.camera.position = (p[0] - 1.6, p[1] - 1.6, p[2] + 0.9)
        now = time.monotonic()
        if now >= self._next_plot_s:
            self._next_plot_s = now + 1.0 / PLOT_RATE_HZ
            self._refresh_plots()

    def step(self) -> None:
        """One view tick: in replay, move the cursor first."""
        if not self.live:
            self.replay.poll()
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


def attitude_deg(q_wxyz: np.ndarray) -> tuple[float, float, float]:
    r, p, y = quat_to_euler(q_wxyz)
    return math.degrees(r), math.degrees(p), math.degrees(y)
