"""The ground station without a screen: link + vehicle model + command sources.

``GcsClient.step()`` is one turn of the app loop: read the link, fold the
messages into the model and the request trackers, tick retries and timeouts,
and stream whatever command source is active (sticks at 25 Hz, trajectory
setpoints at 30 Hz). ``start()`` runs the loop in a thread; every public
method takes the lock, so viser callbacks (other threads) may call them.
The clock is injected: tests drive ``step`` with a fake one.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.commands import (
    Actions,
    CommandSender,
    MissionUploader,
    Outcome,
    ParamClient,
    Request,
)
from gcs.link import Link
from gcs.sticks import MANUAL_CONTROL_RATE_HZ, StickStyle, VirtualSticks
from gcs.tlog import ConnectionLog
from gcs.trajectories import Trajectory, TrajectoryError, transit
from gcs.vehicle_model import VehicleModel

TRAJECTORY_RATE_HZ = 30.0
# PX4 accepts OFFBOARD only after setpoints have been arriving for about a second.
OFFBOARD_LEAD_S = 1.1
# Manual modes need MANUAL_CONTROL to be present before the switch.
MANUAL_LEAD_S = 0.3
TRANSIT_SPEED_M_S = 1.0


@dataclass
class _ModeSwitch:
    mode: str
    at_s: float
    request: Request  # the caller's request, finished by the mode change


@dataclass
class ActiveTrajectory:
    trajectory: Trajectory
    t0_s: float | None = None  # None until OFFBOARD is accepted

    def elapsed_s(self, now_s: float) -> float:
        return 0.0 if self.t0_s is None else now_s - self.t0_s


class GcsClient:
    def __init__(
        self,
        link: Link,
        clock: Callable[[], float] = time.monotonic,
        log: ConnectionLog | None = None,
        sysid: int | None = None,
        plot_window_s: float = 60.0,
    ) -> None:
        self.link = link
        self.clock = clock
        self.log = log
        if log is not None:
            link.tlog = log
        self.model = VehicleModel(link.description, sysid, plot_window_s)
        self.commands = CommandSender(self.link.send, self.model)
        self.params = ParamClient(self.link.send, self.model)
        self.mission = MissionUploader(self.link.send, self.model)
        self.actions = Actions(self.commands, self.params, self.model)
        self.sticks = VirtualSticks()
        self.lock = threading.RLock()
        self._t_start_s = clock()
        self._sticks_on = False
        self._next_stick_s = -math.inf
        self._next_traj_s = -math.inf
        self._mode_switch: _ModeSwitch | None = None
        self.trajectory: ActiveTrajectory | None = None
        self.mission_trajectory: Trajectory | None = None
        self.requests: list[Request] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._params_requested = False
        self.listeners: list[Callable[[Any, float], None]] = []

    # -- loop --------------------------------------------------------------------------

    def now(self) -> float:
        return self.clock()

    def _boot_ms(self, t_s: float) -> int:
        return int((t_s - self._t_start_s) * 1000) & 0xFFFFFFFF

    def step(self, timeout_s: float = 0.0) -> list[Any]:
        msgs = self.link.poll(self.clock(), timeout_s)
        with self.lock:
            t = self.clock()
            for m in msgs:
                self.model.handle(m, t)
                self.commands.handle(m, t)
                self.params.handle(m, t)
                self.mission.handle(m, t)
                for cb in self.listeners:
                    cb(m, t)
            self._on_connection(t)
            self.model.tick(t)
            self.commands.tick(t)
            self.params.tick(t)
            self.mission.tick(t)
            self._stream(t)
            if self.log is not None:
                self.log.poll()
        return msgs

    def _on_connection(self, t: float) -> None:
        if self.model.sysid is None or not self.model.connected:
            return
        if self.log is not None and self.log.writer is None:
            self.log.start(self.model.sysid)
        if not self._params_requested:
            self._params_requested = True
            self.params.request_list()

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gcs-link", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.step(timeout_s=0.01)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.link.close()
        if self.log is not None:
            self.log.close()

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Bounded wait on the real clock (the loop thread must be running)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if predicate():
                    return True
            time.sleep(0.02)
        with self.lock:
            return predicate()

    # -- sources -----------------------------------------------------------------------

    def _track(self, r: Request) -> Request:
        self.requests.append(r)
        del self.requests[:-50]
        return r

    def _target(self) -> int:
        return self.model.sysid or 1

    def _stream(self, t: float) -> None:
        if self._sticks_on:
            self.sticks.tick(t)
            if t >= self._next_stick_s:
                self._next_stick_s = _next_tick(self._next_stick_s, t, MANUAL_CONTROL_RATE_HZ)
                self.link.send(self.sticks.message(self._target(), self._boot_ms(t)))
                if self.sticks.style is StickStyle.RATES:
                    self.model.setpoint_rate_frd_rad_s = np.array(
                        self.sticks.body_rates_frd_rad_s()
                    )
        if self.trajectory is not None and t >= self._next_traj_s:
            self._next_traj_s = _next_tick(self._next_traj_s, t, TRAJECTORY_RATE_HZ)
            tr = self.trajectory
            ts = tr.elapsed_s(t)
            self.link.send(tr.trajectory.setpoint_message(ts, self._target(), self._boot_ms(t)))
            self.model.setpoint_pos_ned_m = tr.trajectory.sample(ts)[0]
            if tr.t0_s is not None and ts > tr.trajectory.duration_s + 0.5:
                self.trajectory = None
                self.model.active_source = "none"
                self._track(self.actions.hold(t))
        sw = self._mode_switch
        if sw is not None and t >= sw.at_s:
            self._mode_switch = None
            inner = self.actions.set_mode(sw.mode, t)
            inner.on_done(lambda r: self._mode_done(sw, r))

    def _mode_done(self, sw: _ModeSwitch, r: Request) -> None:
        if r.ok and self.trajectory is not None and sw.mode == "OFFBOARD":
            self.trajectory.t0_s = r.t_done_s
        if not r.ok:
            self._stop_sources()
        sw.request.finish(r.outcome, r.t_done_s, r.reason)

    def _stop_sources(self) -> None:
        self._sticks_on = False
        self.trajectory = None
        self._mode_switch = None
        self.model.active_source = "none"
        self.model.setpoint_rate_frd_rad_s = None

    # Public API (thread-safe) ----------------------------------------------------------

    def do(self, action: str, **kwargs: Any) -> Request:
        """Run one of arm, disarm, kill, takeoff, land, rtl, hold."""
        with self.lock:
            t = self.clock()
            fn = getattr(self.actions, action, None)
            if action not in ("arm", "disarm", "kill", "takeoff", "land", "rtl", "hold"):
                raise ValueError(f"unknown action {action!r}")
            assert fn is not None
            if action in ("land", "rtl", "hold", "kill", "takeoff"):
                self._stop_sources()
            return self._track(fn(t, **kwargs))

    def set_mode(self, name: str) -> Request:
        with self.lock:
            return self._track(self.actions.set_mode(name, self.clock()))

    def set_param(self, name: str, value: float | int) -> Request:
        with self.lock:
            return self._track(self.params.set(name, value, self.clock()))

    def get_param(self, name: str) -> Request:
        with self.lock:
            return self._track(self.params.get(name, self.clock()))

    def refresh_params(self) -> None:
        with self.lock:
            self.params.request_list()

    def start_sticks(self, style: StickStyle, mode: str | None = None) -> Request:
        """Stream the sticks and, after a short lead, switch to ``mode``
        (default OFFBOARD for body rates, POSCTL for MANUAL_CONTROL)."""
        with self.lock:
            t = self.clock()
            self._stop_sources()
            self.sticks.style = style
            self.sticks.release_all()
            if style is StickStyle.RATES:
                # Rates style: the throttle stick is collective thrust; start at hover-ish.
                self.sticks.throttle = 0.5
            self._sticks_on = True
            self._next_stick_s = t
            self.model.active_source = f"sticks ({style.name})"
            target = mode or ("OFFBOARD" if style is StickStyle.RATES else "POSCTL")
            lead = OFFBOARD_LEAD_S if target == "OFFBOARD" else MANUAL_LEAD_S
            req = Request(f"sticks in {target}", t)
            self._mode_switch = _ModeSwitch(target, t + lead, req)
            return self._track(req)

    def stop_sources(self) -> None:
        with self.lock:
            self._stop_sources()

    @property
    def sticks_active(self) -> bool:
        return self._sticks_on

    def fly_trajectory(self, traj: Trajectory, via: str = "offboard") -> Request:
        """Fly ``traj`` (local NED) by OFFBOARD streaming or as an uploaded mission."""
        with self.lock:
            t = self.clock()
            if via not in ("offboard", "mission"):
                raise ValueError(f"fly a trajectory via 'offboard' or 'mission', not {via!r}")
            if not self.model.connected:
                return self._track(Request.refused(f"fly {traj.name}", t, "no vehicle connected"))
            self._stop_sources()
            if via == "mission":
                return self._track(self._fly_mission(traj, t))
            here = self.model.pos_ned_m
            if np.all(np.isfinite(here)):
                lead = transit(here, traj.pos_ned_m[0], TRANSIT_SPEED_M_S)
                traj = _concat(lead, traj)
            self.trajectory = ActiveTrajectory(traj)
            self._next_traj_s = t
            self.model.active_source = f"trajectory {traj.name} (offboard)"
            req = Request(f"fly {traj.name} (offboard)", t)
            self._mode_switch = _ModeSwitch("OFFBOARD", t + OFFBOARD_LEAD_S, req)
            return self._track(req)

    def _fly_mission(self, traj: Trajectory, t: float) -> Request:
        if not self.model.has_home:
            return Request.refused(f"fly {traj.name}", t, "vehicle has no home position yet")
        home_ned = self.model.home_ned_m if self.model.home_ned_m is not None else np.zeros(3)
        try:
            items = traj.offset(-home_ned).to_mission(
                self.model.home_lat_deg, self.model.home_lon_deg
            )
        except TrajectoryError as exc:
            return Request.refused(f"fly {traj.name}", t, str(exc))
        outer = Request(f"fly {traj.name} (mission, {len(items)} items)", t)
        self.mission_trajectory = traj
        self.model.active_source = f"trajectory {traj.name} (mission)"

        def uploaded(r: Request) -> None:
            if not r.ok:
                outer.finish(r.outcome, r.t_done_s, f"upload: {r.reason or r.outcome.value}")
                return
            start = self.actions.start_mission(r.t_done_s)
            start.on_done(lambda s: outer.finish(s.outcome, s.t_done_s, s.reason))

        self.mission.upload(items, t).on_done(uploaded)
        return outer

    def tracking_error_m(self) -> float:
        with self.lock:
            sp = self.model.setpoint_pos_ned_m
            if sp is None or self.trajectory is None:
                return math.nan
            return float(np.linalg.norm(self.model.pos_ned_m - sp))

    def last_outcomes(self) -> list[tuple[str, Outcome]]:
        with self.lock:
            return [(r.label, r.outcome) for r in self.requests]


def _next_tick(prev_s: float, now_s: float, rate_hz: float) -> float:
    """Keep the average rate even when the loop is coarser than the period."""
    nxt = prev_s + 1.0 / rate_hz
    return nxt if nxt > now_s - 1.0 / rate_hz else now_s + 1.0 / rate_hz


def _concat(a: Trajectory, b: Trajectory) -> Trajectory:
    shift = a.t_s[-1] + (b.t_s[1] - b.t_s[0])
    return Trajectory(
        b.name,
        np.concatenate([a.t_s, b.t_s + shift]),
        np.vstack([a.pos_ned_m, b.pos_ned_m]),
        np.vstack([a.vel_ned_m_s, b.vel_ned_m_s]),
        np.vstack([a.acc_ned_m_s2, b.acc_ned_m_s2]),
        np.concatenate([np.full(len(a.t_s), b.yaw_rad[0]), b.yaw_rad]),
    )
