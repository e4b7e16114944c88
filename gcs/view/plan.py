"""Plan tab: a mission drawn by clicking the ground, its geofence and rally points; upload,
fly, download, and QGroundControl ``.plan`` import / export.

A click on the ground (routed here by the view while "Clicks on the ground" is not off)
adds a waypoint, a fence vertex or a rally point to the draft (``gcs.plan_draft``). Each
waypoint is a numbered gizmo that drags in the horizontal plane; its altitude is set
per item. The vehicle's plan (the last one uploaded or downloaded) is drawn apart: its
numbered items and legs, the current item highlighted, the fence and the rally points.
"""

from __future__ import annotations

import enum
import math
import threading
from typing import Any

import numpy as np
import viser

from gcs import plan as qgc
from gcs.plan import Plan
from gcs.plan_draft import DraftError, Home, PlanDraft, plan_points_ned
from gcs.view.source import Pilot, Snapshot
from gcs.view.widgets import Answer

DRAFT_RGB = (230, 60, 200)
MISSION_RGB = (250, 200, 40)
CURRENT_RGB = (40, 220, 90)
FENCE_IN_RGB = (230, 40, 40)
FENCE_OUT_RGB = (255, 140, 0)
RALLY_RGB = (60, 200, 255)
CIRCLE_SIDES = 48


class ClickAction(enum.Enum):
    OFF = "off"
    WAYPOINT = "add waypoint"
    FENCE_VERTEX = "add fence vertex"
    RALLY = "add rally point"


def _loop_segments(pts_enu: np.ndarray) -> np.ndarray:
    return np.stack([pts_enu, np.roll(pts_enu, -1, axis=0)], axis=1)


def _path_segments(pts_enu: np.ndarray) -> np.ndarray:
    return np.stack([pts_enu[:-1], pts_enu[1:]], axis=1)


def _circle_ne(centre: tuple[float, float], radius_m: float) -> list[tuple[float, float]]:
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_SIDES, endpoint=False)
    return [(centre[0] + radius_m * math.cos(x), centre[1] + radius_m * math.sin(x)) for x in a]


class Shapes:
    """A group of scene nodes redrawn together (removed and added again)."""

    def __init__(self, scene: viser.SceneApi, prefix: str) -> None:
        self._scene = scene
        self._prefix = prefix
        self._handles: list[Any] = []
        self._serial = 0

    def clear(self) -> None:
        for h in self._handles:
            h.remove()
        self._handles.clear()

    def _name(self, what: str) -> str:
        self._serial += 1
        return f"{self._prefix}/{what}{self._serial}"

    def lines(self, segments: np.ndarray, rgb: tuple[int, int, int], width_px: float = 3.0) -> Any:
        if len(segments) == 0:
            return None
        h = self._scene.add_line_segments(
            self._name("lines"), segments.astype(np.float32), rgb,
            thickness=width_px, thickness_units="screen",
        )  # fmt: skip
        self._handles.append(h)
        return h

    def label(self, text: str, p_enu: np.ndarray) -> None:
        self._handles.append(self._scene.add_label(self._name("label"), text, position=p_enu))

    def fence(self, ne_lists: list[tuple[list[tuple[float, float]], bool]], up_m: float) -> None:
        for verts, inclusion in ne_lists:
            pts = np.array([(e, n, up_m) for n, e in verts], float)
            self.lines(_loop_segments(pts), FENCE_IN_RGB if inclusion else FENCE_OUT_RGB)


class PlanPanel:
    def __init__(
        self, gui: viser.GuiApi, scene: viser.SceneApi, pilot: Pilot, answer: Answer
    ) -> None:
        self._pilot = pilot
        self._answer = answer
        self._scene = scene
        self._lock = threading.RLock()
        self.draft = PlanDraft()
        self._home: Home | None = None
        self.clicks = gui.add_dropdown(
            "Clicks on the ground", tuple(a.value for a in ClickAction), initial_value="off"
        )
        self.new_alt = gui.add_number(
            "Altitude of new items (m)", 5.0, min=0.5, max=500.0, step=0.5
        )
        # Any: its options change with the draft (viser types them by the first set).
        self.item: Any = gui.add_dropdown("Waypoint", ("none",))
        self.item_alt = gui.add_number("Its altitude (m)", 5.0, min=0.5, max=500.0, step=0.5)
        self.btn_remove = gui.add_button("Remove this waypoint")
        self.fence_inclusion = gui.add_checkbox("Fence keeps the vehicle inside", True)
        self.btn_close_fence = gui.add_button("Close the fence polygon")
        self.fence_radius = gui.add_number("Fence circle radius (m)", 30.0, min=1.0, step=1.0)
        self.btn_fence_circle = gui.add_button("Fence circle about home")
        self.btn_clear = gui.add_button("Clear the draft")
        self.btn_upload = gui.add_button("Upload", color="blue")
        self.btn_fly = gui.add_button("Fly the plan", color="green")
        self.btn_download = gui.add_button("Download the vehicle's plan")
        self.btn_import = gui.add_upload_button("Import .plan", mime_type=".plan,application/json")
        self.btn_export = gui.add_button("Export .plan")
        self.summary = gui.add_markdown("Draft: empty")
        self._draft_shapes = Shapes(scene, "/plan/draft")
        self._vehicle_shapes = Shapes(scene, "/plan/vehicle")
        self._gizmos: list[Any] = []
        self._drawn_revision = -1
        self._drawn_plan: Plan | None = None
        self._plan_points_enu = np.zeros((0, 3))
        self._current: Any = None
        self._current_seq = -2
        self.item.on_update(lambda _: self._show_item())
        self.item_alt.on_update(lambda _: self._edit(self._set_alt))
        self.btn_remove.on_click(lambda _: self._edit(self._remove))
        self.btn_close_fence.on_click(
            lambda _: self._edit(lambda: self.draft.close_fence(bool(self.fence_inclusion.value)))
        )
        self.btn_fence_circle.on_click(lambda _: self._edit(self._circle_about_home))
        self.btn_clear.on_click(lambda _: self._edit(self.draft.clear))
        self.btn_upload.on_click(lambda _: self._send(pilot.upload_plan))
        self.btn_fly.on_click(lambda _: self._send(pilot.fly_plan))
        self.btn_download.on_click(lambda _: answer.show(pilot.download_plan()))
        self.btn_import.on_upload(self._import)
        self.btn_export.on_click(self._export)

    # -- edits -------------------------------------------------------------------------
    def _edit(self, fn: Any) -> None:
        with self._lock:
            try:
                fn()
            except DraftError as exc:
                self._answer.say(f"⛔ REFUSED: {exc}")

    def _selected(self) -> int | None:
        label = str(self.item.value)
        return int(label) - 1 if label.isdigit() else None

    def _show_item(self) -> None:
        i = self._selected()
        with self._lock:
            if i is not None and i < len(self.draft.waypoints):
                alt = self.draft.waypoints[i][2]
                if self.item_alt.value != alt:
                    self.item_alt.value = alt

    def _set_alt(self) -> None:
        i = self._selected()
        if i is not None and self.draft.waypoints[i][2] != float(self.item_alt.value):
            self.draft.set_altitude(i, float(self.item_alt.value))

    def _remove(self) -> None:
        i = self._selected()
        if i is None:
            raise DraftError("no waypoint selected")
        self.draft.remove_waypoint(i)

    def _circle_about_home(self) -> None:
        home = self._require_home()
        inclusion = bool(self.fence_inclusion.value)
        self.draft.add_fence_circle(
            home.ned_m[0], home.ned_m[1], float(self.fence_radius.value), inclusion
        )

    def _require_home(self) -> Home:
        if self._home is None:
            raise DraftError("the vehicle has no home position yet")
        return self._home

    def on_ground_click(self, north_m: float, east_m: float) -> None:
        """A click on the ground, in the vehicle's local frame."""
        action = ClickAction(self.clicks.value)
        alt = float(self.new_alt.value)

        def add() -> None:
            if action is ClickAction.WAYPOINT:
                i = self.draft.add_waypoint(north_m, east_m, alt)
                self._answer.say(f"waypoint {i + 1} at {north_m:.1f} m N, {east_m:.1f} m E")
            elif action is ClickAction.FENCE_VERTEX:
                self.draft.add_fence_vertex(north_m, east_m)
            elif action is ClickAction.RALLY:
                self.draft.add_rally_point(north_m, east_m, alt)

        self._edit(add)

    def plan(self) -> Plan:
        """The draft as a plan about the vehicle's home (``DraftError`` if it cannot be)."""
        with self._lock:
            return self.draft.to_plan(self._require_home())

    def _send(self, action: Any) -> None:
        try:
            plan = self.plan()
        except DraftError as exc:
            self._answer.say(f"⛔ REFUSED: {exc}")
            return
        self._answer.show(action(plan))

    def _import(self, event: Any) -> None:
        try:
            plan = qgc.from_json(self.btn_import.value.content.decode("utf-8", "replace"))
            with self._lock:
                home = self._require_home()
                self.draft = PlanDraft.from_plan(plan, home)
                self.draft.revision = self._drawn_revision + 1
        except (qgc.PlanError, DraftError) as exc:
            self._answer.say(f"⛔ REFUSED: import: {exc}")
            return
        self._answer.say(f"imported {self.btn_import.value.name}")

    def export_text(self) -> str:
        return qgc.dumps(self.plan()) + "\n"

    def _export(self, event: Any) -> None:
        try:
            text = self.export_text()
        except DraftError as exc:
            self._answer.say(f"⛔ REFUSED: export: {exc}")
            return
        if event.client is not None:
            event.client.send_file_download("mission.plan", text.encode())

    # -- drawing -----------------------------------------------------------------------
    def _up_m(self) -> float:
        return 0.0 if self._home is None else -float(self._home.ned_m[2])

    def _wp_enu(self, wp: list[float]) -> np.ndarray:
        return np.array([wp[1], wp[0], self._up_m() + wp[2]])

    def _on_drag(self, i: int, handle: Any) -> None:
        e, n = float(handle.position[0]), float(handle.position[1])
        with self._lock:
            if i < len(self.draft.waypoints):
                self.draft.move_waypoint(i, n, e)

    def _draw_draft(self) -> None:
        d = self.draft
        if len(self._gizmos) != len(d.waypoints):
            for g in self._gizmos:
                g.remove()
            self._gizmos = []
            for i, wp in enumerate(d.waypoints):
                g = self._scene.add_transform_controls(
                    f"/plan/draft/wp{i}", scale=1.5, active_axes=(True, True, False),
                    disable_rotations=True, position=self._wp_enu(wp),
                )  # fmt: skip
                self._scene.add_label(f"/plan/draft/wp{i}/n", str(i + 1))
                g.on_update(lambda h, i=i: self._on_drag(i, h.target))
                self._gizmos.append(g)
            labels = tuple(str(i + 1) for i in range(len(d.waypoints))) or ("none",)
            self.item.options = labels
            self.item.value = labels[-1]
        for g, wp in zip(self._gizmos, d.waypoints, strict=True):
            p = self._wp_enu(wp)
            if float(np.linalg.norm(np.asarray(g.position) - p)) > 1e-3:
                g.position = p
        s = self._draft_shapes
        s.clear()
        if d.waypoints:
            pts = np.array([self._wp_enu(wp) for wp in d.waypoints])
            s.lines(_path_segments(pts), DRAFT_RGB)
        zones = []
        for z in d.zones:
            if z.vertices_ne_m is not None:
                zones.append((z.vertices_ne_m, z.inclusion))
            elif z.centre_ne_m is not None:
                zones.append((_circle_ne(z.centre_ne_m, z.radius_m), z.inclusion))
        s.fence(zones, self._up_m() + 0.05)
        if len(d.open_fence_ne_m) >= 2:
            pts = np.array([(e, n, self._up_m() + 0.05) for n, e in d.open_fence_ne_m])
            s.lines(_path_segments(pts), DRAFT_RGB, 2.0)
        for k, (n, e, alt) in enumerate(d.rally):
            s.label(f"R{k + 1}", np.array([e, n, self._up_m() + alt]))
        self.summary.content = (
            f"Draft: {len(d.waypoints)} waypoints, {len(d.zones)} fence zones"
            f"{f' (+{len(d.open_fence_ne_m)} open vertices)' if d.open_fence_ne_m else ''}"
            f", {len(d.rally)} rally points"
        )

    def _draw_vehicle_plan(self, plan: Plan | None) -> None:
        s = self._vehicle_shapes
        s.clear()
        self._plan_points_enu = np.zeros((0, 3))
        if plan is None or self._home is None:
            return
        ned = plan_points_ned(plan, self._home)
        enu = np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]])
        self._plan_points_enu = enu
        placed = enu[np.all(np.isfinite(enu), axis=1)]
        if len(placed) >= 2:
            s.lines(_path_segments(placed), MISSION_RGB)
        for seq, p in enumerate(enu):
            if np.all(np.isfinite(p)):
                s.label(f"{seq}", p)
        zones = []
        for z in qgc.fence_zones(plan):
            if isinstance(z, qgc.FencePolygon):
                verts = [self._home.to_local(lat, lon) for lat, lon in z.vertices_deg]
            else:
                verts = _circle_ne(self._home.to_local(z.lat_deg, z.lon_deg), z.radius_m)
            zones.append((verts, z.inclusion))
        s.fence(zones, self._up_m() + 0.1)
        for k, r in enumerate(qgc.rally_points(plan)):
            n, e = self._home.to_local(r.lat_deg, r.lon_deg)
            s.label(f"R{k + 1}", np.array([e, n, self._up_m() + r.rel_alt_m]))

    def _highlight(self, seq: int) -> None:
        if seq == self._current_seq:
            return
        self._current_seq = seq
        pts = self._plan_points_enu
        if not 0 <= seq < len(pts) or not np.all(np.isfinite(pts[seq])):
            if self._current is not None:
                self._current.visible = False
            return
        if self._current is None:
            self._current = self._scene.add_icosphere(
                "/plan/current", radius=0.35, color=CURRENT_RGB, position=pts[seq]
            )
        else:
            self._current.position = pts[seq]
            self._current.visible = True

    @property
    def current_item_position_enu(self) -> np.ndarray | None:
        c = self._current
        return None if c is None or not c.visible else np.asarray(c.position, float)

    def refresh(self, snap: Snapshot) -> None:
        m = snap.model
        if m.has_home and m.home_ned_m is not None:
            n, e, d = (float(x) for x in m.home_ned_m)
            home = Home((n, e, d), m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m)
            if home != self._home:
                self._home = home
                self._drawn_revision = -1
                self._drawn_plan = None
        with self._lock:
            if self.draft.revision != self._drawn_revision:
                self._drawn_revision = self.draft.revision
                self._draw_draft()
        if snap.vehicle_plan is not self._drawn_plan:
            self._drawn_plan = snap.vehicle_plan
            self._draw_vehicle_plan(snap.vehicle_plan)
            self._current_seq = -2
        self._highlight(m.mission_seq if m.mission_total or snap.vehicle_plan else -1)


def build(gui: viser.GuiApi, scene: viser.SceneApi, pilot: Pilot, answer: Answer) -> PlanPanel:
    return PlanPanel(gui, scene, pilot, answer)
