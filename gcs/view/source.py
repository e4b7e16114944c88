"""What the panels read and call: one typed source, live or replay, chosen once.

``Source`` is what every panel reads: a lock and a ``Snapshot`` of the vehicle at one
instant. ``LiveSource`` wraps a ``GcsClient`` and ``ReplayFeed`` a ``ReplaySource``;
the view picks the panel set once, from which of the two it was given, so no panel
asks whether it is live. The live panels call the client through ``Pilot`` (the
typed client API); the replay panel drives the timeline through ``ReplayControls``.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from gcs.client import FlyVia, GcsClient, StickAxis, StickPositions
from gcs.commands import Request
from gcs.logtools import Event, LoadedLog
from gcs.param_meta import ParamMetadata
from gcs.plan import Plan
from gcs.replay import GhostTrack, ReplaySource, ReplayTimeline
from gcs.sticks import StickStyle
from gcs.trajectories import Trajectory
from gcs.vehicle_model import VehicleModel
from mavcommon.modes import Px4Mode


@dataclass(frozen=True)
class Ghost:
    """Where the replay's second flight is at the cursor."""

    pos_ned_m: np.ndarray | None  # None outside the ghost's span
    q_wxyz: np.ndarray
    diff_t_s: np.ndarray  # main − ghost over the whole flight (for the plot window)
    diff_ned_m: np.ndarray


@dataclass(frozen=True)
class Snapshot:
    """The vehicle at one instant, as every panel reads it.

    ``model`` is the source's live model, so the big buffers (plot series, the
    parameter table) are not copied 25 times a second: read it only inside
    ``refresh``, which runs under the source's lock.
    """

    t_s: float
    model: VehicleModel
    tracking_error_m: float
    reference: Trajectory | None  # the trajectory being flown, drawn as a path
    mission: Trajectory | None  # the last mission flown from a trajectory
    show_setpoint: bool
    generation: int  # changes when the history starts over (a replay seeking back)
    status_head: str = ""  # a line above the vehicle's status
    status_tail: str = ""  # a line below it
    notify: bool = True  # warnings pop up (not while skimming a replay)
    sticks: StickPositions | None = None
    param_revision: int = 0
    ghost: Ghost | None = None
    refusal: Request | None = None  # the vehicle's latest refusal after an acceptance
    refusal_serial: int = 0
    vehicle_plan: Plan | None = None  # what the vehicle holds: last uploaded or downloaded


@runtime_checkable
class Source(Protocol):
    @property
    def lock(self) -> AbstractContextManager[Any]: ...

    @property
    def has_ghost(self) -> bool: ...

    def poll(self) -> None:
        """One view tick's work before the snapshot (a replay moves its cursor)."""
        ...

    def snapshot(self) -> Snapshot: ...


class Panel(Protocol):
    """One tab (or the status line): built once, then refreshed from each snapshot."""

    def refresh(self, snap: Snapshot) -> None: ...


class Pilot(Protocol):
    """The typed client API the live panels call (``GcsClient`` provides it)."""

    param_meta: ParamMetadata | None

    def arm(self) -> Request: ...
    def disarm(self) -> Request: ...
    def kill(self) -> Request: ...
    def takeoff(self, alt_m: float | None = None) -> Request: ...
    def land(self) -> Request: ...
    def return_to_launch(self) -> Request: ...
    def hold(self) -> Request: ...
    def set_mode(self, mode: Px4Mode) -> Request: ...
    def start_sticks(self, style: StickStyle, mode: Px4Mode | str | None = None) -> Request: ...
    def release_sticks(self) -> Request: ...
    def set_sticks(
        self,
        *,
        throttle: float | None = None,
        yaw: float | None = None,
        pitch: float | None = None,
        roll: float | None = None,
    ) -> None: ...
    def nudge_stick(self, axis: StickAxis, direction: int) -> None: ...
    def hold_stick(self, axis: StickAxis, value: float) -> None: ...
    def end_stick_hold(self, axis: StickAxis) -> None: ...
    @property
    def hover_thrust(self) -> float: ...
    def fly_trajectory(self, traj: Trajectory, via: FlyVia | str = ...) -> Request: ...
    def set_param(self, name: str, value: float | int) -> Request: ...
    def refresh_params(self) -> None: ...
    def check_feasible(self, traj: Trajectory) -> str | None: ...
    def reposition(self, north_m: float, east_m: float) -> Request: ...
    def upload_plan(self, plan: Plan) -> Request: ...
    def fly_plan(self, plan: Plan) -> Request: ...
    def download_plan(self) -> Request: ...


class ReplayControls(Protocol):
    """What the replay panel drives (``ReplaySource`` provides it)."""

    log: LoadedLog
    timeline: ReplayTimeline
    events: list[Event]
    ghost: GhostTrack | None
    ghost_alignment: str
    frame_kind: str
    path_ned_m: np.ndarray  # the whole flown path

    def toggle(self) -> float: ...
    def set_speed(self, speed: float) -> float: ...
    def seek(self, t_s: float) -> float: ...
    def step_record(self, n: int = 1) -> float: ...
    def step_frame(self, n: int = 1) -> float: ...
    def jump_to_event(self, i: int) -> float: ...


class LiveSource:
    """A ``GcsClient`` as the view's source."""

    has_ghost = False

    def __init__(self, client: GcsClient) -> None:
        self.client = client

    @property
    def lock(self) -> AbstractContextManager[Any]:
        return self.client.lock

    @property
    def pilot(self) -> Pilot:
        return self.client

    def poll(self) -> None:
        pass  # the client's own thread reads the link

    def snapshot(self) -> Snapshot:
        c = self.client
        signing = c.signing_status()
        active = c.trajectory
        return Snapshot(
            t_s=c.now(),
            model=c.model,
            tracking_error_m=c.tracking_error_m(),
            reference=active.trajectory if active is not None else None,
            mission=c.mission_trajectory,
            # Live, the setpoint marker is a trajectory's; sticks have no position setpoint.
            show_setpoint=active is not None and c.model.setpoint_pos_ned_m is not None,
            generation=0,
            status_tail="" if signing is None else f"signing on: {signing}",
            sticks=c.stick_positions(),
            param_revision=c.param_revision,
            refusal=c.refusal,
            refusal_serial=c.refusal_serial,
            vehicle_plan=c.vehicle_plan,
        )


class ReplayFeed:
    """A ``ReplaySource`` (a ``.tlog`` at a cursor) as the view's source."""

    def __init__(self, replay: ReplaySource) -> None:
        self.replay = replay

    @property
    def lock(self) -> AbstractContextManager[Any]:
        return self.replay.lock

    @property
    def controls(self) -> ReplayControls:
        return self.replay

    @property
    def has_ghost(self) -> bool:
        return self.replay.ghost is not None

    def poll(self) -> None:
        self.replay.poll()

    def snapshot(self) -> Snapshot:
        r = self.replay
        ghost = None
        if r.ghost is not None:
            ghost = Ghost(
                r.ghost_position_ned_m(),
                r.ghost.attitude_at(r.now()),
                r.ghost_diff_t_s,
                r.ghost_diff_ned_m,
            )
        return Snapshot(
            t_s=r.now(),
            model=r.model,
            tracking_error_m=r.tracking_error_m(),
            reference=None,
            mission=None,
            # The log's own setpoints, whoever sent them.
            show_setpoint=r.model.setpoint_pos_ned_m is not None,
            generation=r.generation,
            status_head=r.status_text,
            # A replay skimming at 20x would bury the page in pop-ups.
            notify=False,
            ghost=ghost,
        )


def as_source(obj: GcsClient | ReplaySource | LiveSource | ReplayFeed) -> LiveSource | ReplayFeed:
    if isinstance(obj, LiveSource | ReplayFeed):
        return obj
    if isinstance(obj, GcsClient):
        return LiveSource(obj)
    if isinstance(obj, ReplaySource):
        return ReplayFeed(obj)
    raise TypeError(f"the view shows a GcsClient or a ReplaySource, not {type(obj).__name__}")
