"""The 3D scene (``server.scene``): the vehicle, its trail, home, setpoint and paths.

NED is converted to viser's +Z-up world with ``controllers.frames`` here and nowhere
else. Handles are kept and updated in place from ``refresh``.

The trail is a line kept as a ring of short chunks: each new point rewrites only the
last chunk (a few hundred bytes), a full chunk is left alone, and the oldest chunk is
removed when the ring is full, so the wire carries the new piece, never the whole
trail. The ground grid doubles in size whenever the flight nears its edge, with a
label giving its scale; a north arrow and a label mark home.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from controllers.frames import ned_to_enu, quat_frd_ned_to_flu_enu
from gcs.trajectories import Trajectory
from gcs.view.source import Snapshot

TRAIL_POINTS = 2048  # the ring's bound (points kept)
TRAIL_CHUNK_SEGMENTS = 32
TRAIL_STEP_M = 0.05  # a new trail point when the vehicle has moved this far
TRAIL_RGB = (40, 120, 255)
TRAIL_WIDTH_PX = 3.0
GRID_MIN_M = 40.0
GRID_MARGIN_M = 10.0
NORTH_ARROW_M = 2.0
ARM_LENGTH_M = 0.25
PATH_POINTS = 4000
GHOST_RGB = (255, 140, 0)
TRUTH_RGB = (150, 150, 150)
PATH_RGB = (120, 170, 230)


def enu(v: Any) -> np.ndarray:
    return ned_to_enu(np.asarray(v, dtype=float))


def enu_path(pos_ned: np.ndarray) -> np.ndarray:
    return np.column_stack([pos_ned[:, 1], pos_ned[:, 0], -pos_ned[:, 2]])


def thin(path: np.ndarray, points: int = PATH_POINTS) -> np.ndarray:
    return path[:: max(1, len(path) // points)]


def _disc_mesh(radius: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack(
        [[0, 0, 0], np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)])]
    )
    f = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    return v.astype(np.float32), f.astype(np.uint32)


class TrailLine:
    """The flown path as line segments in a bounded ring of chunks, sent piece by piece."""

    def __init__(self, scene: viser.SceneApi, name: str = "/trail") -> None:
        self._scene = scene
        self._name = name
        self._chunks: list[tuple[Any, list[np.ndarray]]] = []  # (handle, points)
        self._serial = 0
        self.max_chunks = max(1, TRAIL_POINTS // TRAIL_CHUNK_SEGMENTS)

    @property
    def last(self) -> np.ndarray | None:
        return self._chunks[-1][1][-1] if self._chunks else None

    def add(self, p_enu: np.ndarray) -> None:
        last = self.last
        if last is None:
            self._start_chunk([p_enu])
            return
        handle, pts = self._chunks[-1]
        if len(pts) > TRAIL_CHUNK_SEGMENTS:
            self._start_chunk([last, p_enu])  # the new chunk joins the full one
            return
        pts.append(p_enu)
        if handle is None:
            self._chunks[-1] = (self._draw(pts), pts)
        else:
            handle.points = _segments(pts)

    def _start_chunk(self, pts: list[np.ndarray]) -> None:
        handle = self._draw(pts) if len(pts) >= 2 else None
        self._chunks.append((handle, pts))
        while len(self._chunks) > self.max_chunks:
            old, _ = self._chunks.pop(0)
            if old is not None:
                old.remove()

    def _draw(self, pts: list[np.ndarray]) -> Any:
        self._serial += 1
        return self._scene.add_line_segments(
            f"{self._name}/c{self._serial}",
            _segments(pts),
            TRAIL_RGB,
            thickness=TRAIL_WIDTH_PX,
            thickness_units="screen",
        )

    def points(self) -> np.ndarray:
        if not self._chunks:
            return np.zeros((0, 3))
        return np.array([p for _, pts in self._chunks for p in pts])

    def clear(self) -> None:
        for handle, _ in self._chunks:
            if handle is not None:
                handle.remove()
        self._chunks.clear()


def _segments(pts: list[np.ndarray]) -> np.ndarray:
    a = np.asarray(pts, dtype=np.float32)
    return np.stack([a[:-1], a[1:]], axis=1)


def grid_size_m(reach_m: float) -> float:
    """The smallest grid (a doubling of ``GRID_MIN_M``) that holds ``reach_m`` from its
    centre with a margin."""
    size = GRID_MIN_M
    while size / 2 < reach_m + GRID_MARGIN_M:
        size *= 2
    return size


class Scene:
    def __init__(self, scene: viser.SceneApi) -> None:
        scene.set_up_direction("+z")
        self.scene = scene
        self.grid_size_m = GRID_MIN_M
        self.grid = scene.add_grid(
            "/ground", width=GRID_MIN_M, height=GRID_MIN_M, cell_size=1.0, section_size=10.0
        )
        self.grid_label = scene.add_label("/ground/scale", self._scale_text(), position=(0, 0, 0))
        self._place_scale_label()
        # Small: the vehicle sits on it before take-off and after landing.
        self.home = scene.add_icosphere("/home", radius=0.05, color=(40, 160, 40))
        scene.add_label("/home/label", "Home", position=(0.0, 0.0, 0.25))
        self.north = scene.add_arrows(
            "/home/north",
            np.array([[[0.0, 0.0, 0.02], [0.0, NORTH_ARROW_M, 0.02]]]),
            (200, 40, 40),
            shaft_radius=0.03,
            head_radius=0.09,
            head_length=0.25,
        )
        scene.add_label("/home/north_label", "N", position=(0.0, NORTH_ARROW_M + 0.3, 0.05))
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
        self.trail = TrailLine(scene)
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
        self.ghost: viser.FrameHandle | None = None
        # The simulator's true pose (SIM_STATE), faint, where the estimate is drawn solid.
        self.truth = scene.add_frame("/truth", axes_length=0.12, axes_radius=0.004)
        scene.add_box("/truth/body", TRUTH_RGB, (0.14, 0.10, 0.06), opacity=0.3)
        self.truth.visible = False
        self._last_ref: Trajectory | None = None
        self._last_mission: Trajectory | None = None
        self._generation = 0

    # -- extras a source asks for once ---------------------------------------------------

    def add_path(self, name: str, pos_ned_m: np.ndarray, rgb: tuple[int, int, int]) -> None:
        """A whole flown path, drawn once."""
        path = thin(pos_ned_m)
        if len(path):
            self.scene.add_point_cloud(name, enu_path(path), rgb, point_size=0.02)

    def add_ghost(self, label: str) -> None:
        self.ghost = self.scene.add_frame("/ghost", axes_length=0.2, axes_radius=0.008)
        self.scene.add_box("/ghost/body", GHOST_RGB, (0.14, 0.10, 0.06))
        self.scene.add_label("/ghost/label", label)
        self.ghost.visible = False

    # -- per tick --------------------------------------------------------------------------

    def refresh(self, snap: Snapshot) -> None:
        if snap.generation != self._generation:
            # The history starts over (a replay seeked back): so does the trail.
            self._generation = snap.generation
            self.clear_trail()
        m = snap.model
        if np.all(np.isfinite(m.pos_ned_m)):
            p = enu(m.pos_ned_m)
            self.vehicle.position = p
            self.vehicle.wxyz = quat_frd_ned_to_flu_enu(m.q_wxyz)
            last = self.trail.last
            if last is None or np.linalg.norm(p - last) > TRAIL_STEP_M:
                self.trail.add(p)
            self._cover(p)
        motors = np.clip(np.nan_to_num(m.motor_cmd_01[:4]), 0.0, 1.0)
        if len(motors) == 4:
            # Spinning rotors warm from grey to orange and grow a little.
            tint = np.outer(1 - motors, [120, 120, 120]) + np.outer(motors, [255, 120, 20])
            self.rotors.batched_colors = tint.astype(np.uint8)
            self.rotors.batched_scales = (0.7 + 0.5 * motors).astype(np.float32)
        if m.home_ned_m is not None:
            self.home.position = enu(m.home_ned_m)
        sp = m.setpoint_pos_ned_m
        self.setpoint.visible = snap.show_setpoint and sp is not None
        if sp is not None:
            self.setpoint.position = enu(sp)
        ref = snap.reference
        if ref is not self._last_ref:
            self._last_ref = ref
            self.reference.visible = ref is not None
            if ref is not None:
                self.clear_trail()  # a new flight begins: its trail is the one to compare
                self.reference.points = enu_path(ref.pos_ned_m[:: max(1, len(ref.t_s) // 800)])
        if snap.mission is not self._last_mission:
            self._last_mission = snap.mission
            if snap.mission is not None:
                self.clear_trail()
                self.mission.points = enu_path(snap.mission.pos_ned_m[::25])
                self.mission.visible = True
        truth = m.truth_pos_ned_m
        shown = bool(np.all(np.isfinite(truth)))
        if shown != self.truth.visible:
            self.truth.visible = shown
        if shown:
            self.truth.position = enu(truth)
            if m.truth_q_wxyz is not None:
                self.truth.wxyz = quat_frd_ned_to_flu_enu(m.truth_q_wxyz)
        if self.ghost is not None and snap.ghost is not None:
            g = snap.ghost
            self.ghost.visible = g.pos_ned_m is not None
            if g.pos_ned_m is not None:
                self.ghost.position = enu(g.pos_ned_m)
                self.ghost.wxyz = quat_frd_ned_to_flu_enu(g.q_wxyz)

    def clear_trail(self) -> None:
        self.trail.clear()

    # -- ground grid -----------------------------------------------------------------------

    def _scale_text(self) -> str:
        cell = self.grid.cell_size
        return f"grid {self.grid_size_m:.0f} m across · cells {cell:g} m · sections 10 m"

    def _place_scale_label(self) -> None:
        half = self.grid_size_m / 2
        self.grid_label.position = (half, -half, 0.0)

    def _cover(self, p_enu: np.ndarray) -> None:
        """Grow the grid (centred on the origin, the local frame's) to hold the vehicle."""
        reach = float(max(abs(p_enu[0]), abs(p_enu[1])))
        size = grid_size_m(reach)
        if size <= self.grid_size_m:
            return
        self.grid_size_m = size
        self.grid.width = size
        self.grid.height = size
        # Past 160 m a 1 m cell is a grey smear: coarser cells, same 10 m sections.
        self.grid.cell_size = 1.0 if size <= 160 else 5.0
        self.grid.section_size = 10.0 if size <= 640 else 100.0
        self.grid_label.text = self._scale_text()
        self._place_scale_label()

    def flight_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) ENU corners of the trail, the vehicle and home."""
        pts = [self.trail.points(), np.atleast_2d(np.asarray(self.vehicle.position, float))]
        pts.append(np.atleast_2d(np.asarray(self.home.position, float)))
        allp = np.vstack([p for p in pts if len(p)])
        allp = allp[np.all(np.isfinite(allp), axis=1)]
        if not len(allp):
            return None
        return allp.min(axis=0), allp.max(axis=0)
