"""The ground station without a screen: link + vehicle model + command sources.

``GcsClient.step()`` is one turn of the app loop: read the link, fold the
messages into the model and the request trackers, tick retries and timeouts,
and stream whatever command source is active (sticks at 25 Hz, trajectory
setpoints at 30 Hz). ``start()`` runs the loop in a thread; every public
method takes the lock, so viser callbacks (other threads) may call them.
The clock is injected: tests drive ``step`` with a fake one.

The public API is typed: ``arm()``, ``takeoff(alt_m)``, ``set_mode(Px4Mode)``,
``set_sticks(pitch=...)``, ``set_param(name, value)`` ... each returning the
``Request`` that ends with the vehicle's answer. With ``param_meta`` (the
vehicle's ``parameters.json``) a write outside a parameter's range or enum is
refused before anything is sent.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs import plan as qgc
from gcs.commands import (
    FENCE,
    MISSION,
    PLAN_NAMES,
    RALLY,
    Actions,
    CommandSender,
    MissionDownloader,
    MissionItem,
    MissionUploader,
    Outcome,
    ParamClient,
    Request,
)
from gcs.gamepad import Gamepad, GamepadError
from gcs.link import Link
from gcs.param_meta import ParamMetadata, ParamValueError
from gcs.plan import Plan
from gcs.sticks import MANUAL_CONTROL_RATE_HZ, StickStyle, VirtualSticks
from gcs.tlog import ConnectionLog
from gcs.trajectories import Trajectory, TrajectoryError, transit
from gcs.vehicle_clock import VehicleClock
from gcs.vehicle_model import VehicleModel
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.modes import Px4Mode
from mavcommon.units import MANUAL_CONTROL_FULL_SCALE

TRAJECTORY_RATE_HZ = 30.0
# PX4 accepts OFFBOARD only after setpoints have been arriving for about a second.
OFFBOARD_LEAD_S = 1.1
# Manual modes need MANUAL_CONTROL to be present before the switch.
MANUAL_LEAD_S = 0.3
# Modes that fail safe when MANUAL_CONTROL stops (COM_RC_LOSS_T, 0.5 s by default).
STICK_MODES = (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ACRO, Px4Mode.ALTCTL, Px4Mode.POSCTL)
HOVER_THRUST_PARAM = "MPC_THR_HOVER"
# What a PX4-like vehicle forwards of an offboard setpoint (larger components are
# dropped with an "Offboard: ..." warning): checked here, before anything is sent.
SETPOINT_VEL_LIMIT_M_S = 100.0
SETPOINT_ACC_LIMIT_M_S2 = 100.0
SPEED_LIMIT_PARAM = "MPC_XY_VEL_MAX"
TILT_LIMIT_PARAM = "MPC_TILTMAX_AIR"
GRAVITY_M_S2 = 9.81
# The vehicle's word that it dropped our setpoints.
OFFBOARD_REFUSAL_PREFIX = "Offboard:"
DEFAULT_HOVER_THRUST = 0.5
TRANSIT_SPEED_M_S = 1.0
GAMEPAD_KEEP_S = 0.3  # a gamepad reading holds the sticks this long (read at 25 Hz)
TRUTH_INTERVAL_US = 100_000.0  # SIM_STATE at 10 Hz: the error plot and the faint truth


class FlyVia(enum.Enum):
    """How a trajectory reaches the vehicle."""

    OFFBOARD = "offboard"  # streamed setpoints (position, velocity, acceleration) at 30 Hz
    MISSION = "mission"  # uploaded as waypoints and flown in AUTO.MISSION


class StickAxis(enum.Enum):
    THROTTLE = "throttle"
    YAW = "yaw"
    PITCH = "pitch"
    ROLL = "roll"


@dataclass(frozen=True, slots=True)
class StickPositions:
    """Throttle in [0, 1] (0.5 centre), the others in [-1, 1]."""

    throttle: float
    yaw: float
    pitch: float
    roll: float


def _mode(mode: Px4Mode | str) -> Px4Mode:
    if isinstance(mode, Px4Mode):
        return mode
    found = Px4Mode.from_name(mode)
    if found is None:
        known = ", ".join(m.label for m in Px4Mode)
        raise ValueError(f"unknown PX4 mode {mode!r}; choose one of {known}")
    return found


@dataclass
class _ModeSwitch:
    mode: Px4Mode
    at_s: float
    request: Request  # the caller's request, finished by the mode change


@dataclass
class ActiveTrajectory:
    """A trajectory being streamed. Its time runs on the vehicle's clock when the vehicle
    reports one (a simulator at 2x flies the feedforward velocity in its own seconds),
    else on ours."""

    trajectory: Trajectory
    t0_s: float | None = None  # None until OFFBOARD is accepted
    on_vehicle_clock: bool = False
    last_elapsed_s: float = 0.0

    def start(self, local_s: float, clock: VehicleClock) -> None:
        vehicle_s = clock.now_s(local_s)
        self.on_vehicle_clock = vehicle_s is not None
        self.t0_s = local_s if vehicle_s is None else vehicle_s

    def elapsed_s(self, local_s: float, clock: VehicleClock) -> float:
        if self.t0_s is None:
            return 0.0
        now_s = clock.now_s(local_s) if self.on_vehicle_clock else local_s
        if now_s is not None:
            # Held, not stepped back, if the vehicle reboots mid-flight.
            self.last_elapsed_s = max(self.last_elapsed_s, now_s - self.t0_s)
        return self.last_elapsed_s


class GcsClient:
    def __init__(
        self,
        link: Link,
        clock: Callable[[], float] = time.monotonic,
        log: ConnectionLog | None = None,
        sysid: int | None = None,
        plot_window_s: float = 60.0,
        param_meta: ParamMetadata | None = None,
        stream_truth: bool = False,
    ) -> None:
        self.link = link
        self.param_meta = param_meta
        self.clock = clock
        self.log = log
        if log is not None:
            link.tlog = log
        self.model = VehicleModel(link.description, sysid, plot_window_s)
        self.commands = CommandSender(self.link.send, self.model)
        self.params = ParamClient(self.link.send, self.model)
        self.mission = MissionUploader(self.link.send, self.model)
        self.downloader = MissionDownloader(self.link.send, self.model)
        # What the vehicle holds as far as we know: the last plan uploaded or downloaded.
        self.vehicle_plan: Plan | None = None
        self.gamepad: Gamepad | None = None
        self.gamepad_status = ""
        self.actions = Actions(self.commands, self.params, self.model)
        self.sticks = VirtualSticks()
        self.lock = threading.RLock()
        self._t_start_s = clock()
        self._sticks_on = False
        self._next_stick_s = -math.inf
        self._next_traj_s = -math.inf
        self._mode_switch: _ModeSwitch | None = None
        # Centred MANUAL_CONTROL kept going while a stick mode hands over to OFFBOARD,
        # which needs a second of setpoints first: without it the vehicle would see its
        # sticks vanish (COM_RC_LOSS_T) and fail safe before OFFBOARD engages.
        self._manual_bridge = False
        self._next_bridge_s = -math.inf
        self.trajectory: ActiveTrajectory | None = None
        self.mission_trajectory: Trajectory | None = None
        self.requests: list[Request] = []
        # The last thing the vehicle refused after first accepting it (a setpoint it
        # dropped mid-flight), with a serial so the page shows each one once.
        self.refusal: Request | None = None
        self.refusal_serial = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._params_requested = False
        # A simulator's truth (SIM_STATE, not streamed by default) for the estimate-vs-
        # truth view, asked for once connected; the page asks, a script need not.
        self._truth_requested = not stream_truth
        self._param_revision = 0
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
                self.downloader.handle(m, t)
                if m.get_type() == "PARAM_VALUE":
                    self._param_revision += 1
                elif m.get_type() == "STATUSTEXT":
                    self._check_refusal(m, t)
                for cb in self.listeners:
                    cb(m, t)
            self._on_connection(t)
            self.model.tick(t)
            self.commands.tick(t)
            self.params.tick(t)
            self.mission.tick(t)
            self.downloader.tick(t)
            self._stream(t)
            if self.log is not None:
                self.log.poll()
        return msgs

    def _check_refusal(self, m: Any, t: float) -> None:
        if self.trajectory is None or m.get_srcSystem() != self.model.sysid:
            return
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        text = text.rstrip("\x00")
        if not text.startswith(OFFBOARD_REFUSAL_PREFIX):
            return
        name = self.trajectory.trajectory.name
        self._stop_sources()
        self._track(self.actions.hold(t))
        self.refusal = self._track(
            Request.refused(f"fly {name}", t, f"the vehicle refused the setpoints: {text}")
        )
        self.refusal_serial += 1

    def check_feasible(self, traj: Trajectory) -> str | None:
        """Why the vehicle would drop this trajectory's setpoints, or None if it would not."""
        speed = float(np.max(np.abs(traj.vel_ned_m_s))) if len(traj.t_s) else 0.0
        acc = float(np.max(np.abs(traj.acc_ned_m_s2))) if len(traj.t_s) else 0.0
        if not (math.isfinite(speed) and math.isfinite(acc)):
            return "the trajectory has non-finite velocity or acceleration"
        if acc > SETPOINT_ACC_LIMIT_M_S2:
            return (
                f"needs {acc:.1f} m/s² of acceleration; the vehicle takes at most "
                f"±{SETPOINT_ACC_LIMIT_M_S2:g} m/s² (a longer period or a smaller size)"
            )
        if speed > SETPOINT_VEL_LIMIT_M_S:
            return (
                f"needs {speed:.1f} m/s; the vehicle takes at most ±{SETPOINT_VEL_LIMIT_M_S:g} m/s"
            )
        if not len(traj.t_s):
            return None
        hspeed = float(np.max(np.linalg.norm(traj.vel_ned_m_s[:, :2], axis=1)))
        e = self.model.params.get(SPEED_LIMIT_PARAM)
        if e is not None and hspeed > float(e.value) + 1e-6:
            return (
                f"needs {hspeed:.1f} m/s horizontally; the vehicle's {SPEED_LIMIT_PARAM} is "
                f"{float(e.value):g} m/s"
            )
        e = self.model.params.get(TILT_LIMIT_PARAM)
        if e is not None and 0.0 < float(e.value) < 90.0:
            # Level flight at tilt θ gives at most g·tan θ of horizontal acceleration.
            hacc_max = GRAVITY_M_S2 * math.tan(math.radians(float(e.value)))
            hacc = float(np.max(np.linalg.norm(traj.acc_ned_m_s2[:, :2], axis=1)))
            if hacc > hacc_max:
                return (
                    f"needs {hacc:.1f} m/s² horizontally; at {TILT_LIMIT_PARAM} "
                    f"{float(e.value):g}° the vehicle gives at most {hacc_max:.1f} m/s² "
                    "(a longer period or a smaller size)"
                )
        return None

    def _on_connection(self, t: float) -> None:
        if self.model.sysid is None or not self.model.connected:
            return
        if self.log is not None and self.log.writer is None:
            self.log.start(self.model.sysid)
        if not self._params_requested:
            self._params_requested = True
            self.params.request_list()
        if not self._truth_requested:
            # A real vehicle refuses or ignores it, and the view stays empty.
            self._truth_requested = True
            self.commands.command_long(
                "stream the simulator's truth (SIM_STATE)",
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                (float(mavlink.MAVLINK_MSG_ID_SIM_STATE), TRUTH_INTERVAL_US),
                t,
            )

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
        if self._manual_bridge and t >= self._next_bridge_s:
            self._next_bridge_s = _next_tick(self._next_bridge_s, t, MANUAL_CONTROL_RATE_HZ)
            centre = MANUAL_CONTROL_FULL_SCALE // 2
            self.link.send(
                mavlink.MAVLink_manual_control_message(self._target(), 0, 0, centre, 0, 0)
            )
        if self._sticks_on:
            if self.gamepad is not None and t >= self._next_stick_s:
                self._read_gamepad(t)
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
            ts = tr.elapsed_s(t, self.model.vehicle_clock)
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

    def _read_gamepad(self, t: float) -> None:
        assert self.gamepad is not None
        try:
            cmd = self.gamepad.read()
            why = f"{self.gamepad.backend.name}: lost"
        except GamepadError as exc:
            cmd, why = None, str(exc)
        if cmd is None:
            # Gone: the sticks spring back (throttle stays) as a released virtual stick.
            self.gamepad_status = why
            return
        self.gamepad_status = f"{self.gamepad.backend.name}: reading"
        # Kept a little past the next reading: a backend that stalls springs back.
        self.sticks.move_left(cmd.throttle, cmd.yaw, t, GAMEPAD_KEEP_S)
        self.sticks.move_right(cmd.pitch, cmd.roll, t, GAMEPAD_KEEP_S)

    def attach_gamepad(self, gamepad: Gamepad | None) -> None:
        """Take stick positions from a host gamepad while sticks are on (None: detach)."""
        with self.lock:
            self.gamepad = gamepad
            self.gamepad_status = "" if gamepad is None else f"{gamepad.backend.name}: attached"

    def _mode_done(self, sw: _ModeSwitch, r: Request) -> None:
        self._manual_bridge = False
        if r.ok and self.trajectory is not None and sw.mode is Px4Mode.OFFBOARD:
            self.trajectory.start(r.t_done_s, self.model.vehicle_clock)
        if not r.ok:
            self._stop_sources()
        sw.request.finish(r.outcome, r.t_done_s, r.reason)

    def _stop_sources(self) -> None:
        self._sticks_on = False
        self.trajectory = None
        self._mode_switch = None
        self._manual_bridge = False
        self.model.active_source = "none"
        self.model.setpoint_rate_frd_rad_s = None

    # -- typed API (thread-safe) ---------------------------------------------------------

    def _action(self, run: Callable[[float], Request], stops_sources: bool) -> Request:
        with self.lock:
            if stops_sources:
                self._stop_sources()
            return self._track(run(self.clock()))

    def arm(self) -> Request:
        return self._action(self.actions.arm, stops_sources=False)

    def disarm(self) -> Request:
        return self._action(self.actions.disarm, stops_sources=False)

    def kill(self) -> Request:
        """Motors off at once, in the air too (PX4's forced disarm)."""
        return self._action(self.actions.kill, stops_sources=True)

    def takeoff(self, alt_m: float | None = None) -> Request:
        """Climb to ``alt_m`` above home (written to MIS_TAKEOFF_ALT first), or PX4's default."""
        return self._action(lambda t: self.actions.takeoff(t, alt_m), stops_sources=True)

    def land(self) -> Request:
        return self._action(self.actions.land, stops_sources=True)

    def return_to_launch(self) -> Request:
        return self._action(self.actions.return_to_launch, stops_sources=True)

    def hold(self) -> Request:
        return self._action(self.actions.hold, stops_sources=True)

    def set_mode(self, mode: Px4Mode) -> Request:
        if not isinstance(mode, Px4Mode):
            raise TypeError(f"set_mode takes a Px4Mode, got {mode!r}")
        return self._action(lambda t: self.actions.set_mode(mode, t), stops_sources=False)

    def do(self, action: str, **kwargs: Any) -> Request:
        """An action by name, for scripts and the command line: arm, disarm, kill,
        takeoff (``altitude_m=``), land, rtl, hold."""
        if action == "takeoff":
            alt_m = kwargs.pop("altitude_m", None)
            if kwargs:
                raise TypeError(f"takeoff takes only altitude_m, got {sorted(kwargs)}")
            return self.takeoff(alt_m)
        if kwargs:
            raise TypeError(f"{action} takes no arguments, got {sorted(kwargs)}")
        actions: dict[str, Callable[[], Request]] = {
            "arm": self.arm,
            "disarm": self.disarm,
            "kill": self.kill,
            "land": self.land,
            "rtl": self.return_to_launch,
            "hold": self.hold,
        }
        run = actions.get(action)
        if run is None:
            raise ValueError(f"unknown action {action!r}: use {', '.join([*actions, 'takeoff'])}")
        return run()

    # -- parameters -----------------------------------------------------------------------

    def set_param(self, name: str, value: float | int) -> Request:
        """Write ``name``; with metadata, a value outside its range or enum is refused here."""
        with self.lock:
            t = self.clock()
            meta = None if self.param_meta is None else self.param_meta.get(name)
            if meta is not None:
                try:
                    meta.check(value)
                except ParamValueError as exc:
                    return self._track(Request.refused(f"set {name}={value}", t, str(exc)))
            param_type = (
                meta.param_type if meta is not None and name not in self.model.params else None
            )
            return self._track(self.params.set(name, value, t, param_type))

    def get_param(self, name: str) -> Request:
        with self.lock:
            return self._track(self.params.get(name, self.clock()))

    def refresh_params(self) -> None:
        """Ask for the whole table again (PARAM_REQUEST_LIST)."""
        with self.lock:
            self.params.request_list()

    @property
    def param_revision(self) -> int:
        """Counts PARAM_VALUE messages folded in: the editor redraws when it moves."""
        return self._param_revision

    # -- sticks ---------------------------------------------------------------------------

    def set_sticks(
        self,
        *,
        throttle: float | None = None,
        yaw: float | None = None,
        pitch: float | None = None,
        roll: float | None = None,
    ) -> None:
        """Move the sticks given (throttle 0..1, the rest -1..1); the others stay put."""
        with self.lock:
            k, t = self.sticks, self.clock()
            if throttle is not None or yaw is not None:
                k.move_left(
                    k.throttle if throttle is None else throttle, k.yaw if yaw is None else yaw, t
                )
            if pitch is not None or roll is not None:
                k.move_right(
                    k.pitch if pitch is None else pitch, k.roll if roll is None else roll, t
                )

    def nudge_stick(self, axis: StickAxis, direction: int) -> None:
        """One key press: ``axis`` moves one step towards ``direction`` (+1 or -1)."""
        with self.lock:
            self.sticks.nudge(axis.value, direction, self.clock())

    def hold_stick(self, axis: StickAxis, value: float) -> None:
        """A held button's repeat: ``axis`` stays at ``value`` until ``end_stick_hold``
        (or a second without repeats)."""
        with self.lock:
            self.sticks.hold(axis.value, value, self.clock())

    def end_stick_hold(self, axis: StickAxis) -> None:
        """The held button was let go: ``axis`` springs back now."""
        with self.lock:
            self.sticks.end_hold(axis.value, self.clock())

    @property
    def hover_thrust(self) -> float:
        """The vehicle's hover thrust (MPC_THR_HOVER) once read, else PX4's default."""
        e = self.model.params.get(HOVER_THRUST_PARAM)
        if e is None or not math.isfinite(float(e.value)) or not 0.0 < float(e.value) < 1.0:
            return DEFAULT_HOVER_THRUST
        return float(e.value)

    def stick_positions(self) -> StickPositions:
        with self.lock:
            k = self.sticks
            return StickPositions(k.throttle, k.yaw, k.pitch, k.roll)

    def start_sticks(self, style: StickStyle, mode: Px4Mode | str | None = None) -> Request:
        """Stream the sticks and, after a short lead, switch to ``mode``
        (default OFFBOARD for body rates, POSCTL for MANUAL_CONTROL)."""
        target = _mode(mode) if mode is not None else None
        with self.lock:
            t = self.clock()
            self._stop_sources()
            self.sticks.style = style
            self.sticks.release_all()
            if style is StickStyle.RATES:
                # The throttle stick is collective thrust: start where the vehicle hovers.
                self.sticks.throttle = self.hover_thrust
            else:
                self.sticks.throttle = 0.5  # centre: hold altitude in ALTCTL / POSCTL
            self._sticks_on = True
            self._next_stick_s = t
            self.model.active_source = f"sticks ({style.name})"
            if target is None:
                target = Px4Mode.OFFBOARD if style is StickStyle.RATES else Px4Mode.POSCTL
            current = Px4Mode.from_name(self.model.mode)
            if style is StickStyle.RATES and current in STICK_MODES:
                self._manual_bridge = True
                self._next_bridge_s = t
            lead = OFFBOARD_LEAD_S if target is Px4Mode.OFFBOARD else MANUAL_LEAD_S
            req = Request(f"sticks in {target.label}", t)
            self._mode_switch = _ModeSwitch(target, t + lead, req)
            return self._track(req)

    def release_sticks(self) -> Request:
        """Stop streaming and hold where the vehicle is."""
        return self.hold()

    def stop_sources(self) -> None:
        with self.lock:
            self._stop_sources()

    @property
    def sticks_active(self) -> bool:
        return self._sticks_on

    # -- link facts -------------------------------------------------------------------------

    def signing_status(self) -> str | None:
        """How the vehicle answers our signatures, or None when we do not sign."""
        signing = getattr(self.link, "signing", None)
        return None if signing is None else signing.stats.describe()

    def fly_trajectory(self, traj: Trajectory, via: FlyVia | str = FlyVia.OFFBOARD) -> Request:
        """Fly ``traj`` (local NED) by OFFBOARD streaming or as an uploaded mission."""
        try:
            how = FlyVia(via)
        except ValueError:
            raise ValueError(f"fly a trajectory via 'offboard' or 'mission', not {via!r}") from None
        with self.lock:
            t = self.clock()
            if not self.model.connected:
                return self._track(Request.refused(f"fly {traj.name}", t, "no vehicle connected"))
            why = self.check_feasible(traj)
            if why is not None:
                return self._track(Request.refused(f"fly {traj.name}", t, why))
            self._stop_sources()
            if how is FlyVia.MISSION:
                return self._track(self._fly_mission(traj, t))
            here = self.model.pos_ned_m
            if np.all(np.isfinite(here)):
                lead = transit(here, traj.pos_ned_m[0], TRANSIT_SPEED_M_S)
                traj = _concat(lead, traj)
            self.trajectory = ActiveTrajectory(traj)
            self._next_traj_s = t
            self.model.active_source = f"trajectory {traj.name} (offboard)"
            req = Request(f"fly {traj.name} (offboard)", t)
            self._mode_switch = _ModeSwitch(Px4Mode.OFFBOARD, t + OFFBOARD_LEAD_S, req)
            return self._track(req)

    def fly_plan(self, plan: Plan) -> Request:
        """Upload a QGroundControl plan (geofence, rally points, mission) and start it
        (AUTO.MISSION)."""
        with self.lock:
            t = self.clock()
            label = f"fly plan ({len(plan.items)} items)"
            if not self.model.connected:
                return self._track(Request.refused(label, t, "no vehicle connected"))
            if not plan.items:
                return self._track(Request.refused(label, t, "the plan has no mission items"))
            if not self.model.armed:
                # Said now, not after an upload that then waits for nothing.
                return self._track(
                    Request.refused(label, t, "arm first (the mission starts at once)")
                )
            self._stop_sources()
            outer = Request(label, t)
            self.model.active_source = "plan (mission)"

            def uploaded(r: Request) -> None:
                if not r.ok:
                    outer.finish(r.outcome, r.t_done_s, r.reason or r.outcome.value)
                    return
                start = self.actions.start_mission(r.t_done_s)
                start.on_done(lambda s: outer.finish(s.outcome, s.t_done_s, s.reason))

            self._upload_plan(plan, t).on_done(uploaded)
            return self._track(outer)

    def upload_plan(self, plan: Plan) -> Request:
        """Send a plan's geofence, rally points and mission to the vehicle, as
        QGroundControl's Upload does: the three replace what the vehicle had (an empty
        fence clears it). Accepted on the ground; nothing starts."""
        with self.lock:
            t = self.clock()
            label = f"upload plan ({len(plan.items)} items)"
            if not self.model.connected:
                return self._track(Request.refused(label, t, "no vehicle connected"))
            if not plan.items:
                return self._track(Request.refused(label, t, "the plan has no mission items"))
            return self._track(self._upload_plan(plan, t))

    def _upload_plan(self, plan: Plan, t: float) -> Request:
        try:
            fence = [_int_frame(it) for it in qgc.fence_items(qgc.fence_zones(plan))]
            rally = [_int_frame(it) for it in qgc.rally_items(qgc.rally_points(plan))]
        except qgc.PlanError as exc:
            return Request.refused("upload plan", t, str(exc))
        mission = [_int_frame(it) for it in plan.items]
        steps = [(FENCE, fence), (RALLY, rally), (MISSION, mission)]
        outer = Request(f"upload plan ({len(mission)} items)", t)

        def step(i: int, t_s: float) -> None:
            if i == len(steps):
                self.vehicle_plan = plan
                outer.finish(Outcome.ACCEPTED, t_s)
                return
            mtype, items = steps[i]

            def done(r: Request) -> None:
                if not r.ok:
                    what = PLAN_NAMES[mtype]
                    outer.finish(r.outcome, r.t_done_s, f"{what}: {r.reason or r.outcome.value}")
                else:
                    step(i + 1, r.t_done_s)

            self.mission.upload(items, t_s, mtype).on_done(done)

        step(0, t)
        return outer

    def download_plan(self) -> Request:
        """Read the vehicle's mission, geofence and rally points back (the mission
        protocol's download); ``vehicle_plan`` holds them once the request is ok."""
        with self.lock:
            t = self.clock()
            if not self.model.connected:
                return self._track(Request.refused("download plan", t, "no vehicle connected"))
            outer = Request("download plan", t)
            order = (MISSION, FENCE, RALLY)

            def step(i: int, t_s: float) -> None:
                if i == len(order):
                    got = self.downloader.items
                    self.vehicle_plan = self._plan_from_vehicle(
                        got[MISSION], got[FENCE], got[RALLY]
                    )
                    outer.finish(Outcome.ACCEPTED, t_s)
                    return

                def done(r: Request) -> None:
                    if not r.ok:
                        what = PLAN_NAMES[order[i]]
                        outer.finish(
                            r.outcome, r.t_done_s, f"{what}: {r.reason or r.outcome.value}"
                        )
                    else:
                        step(i + 1, r.t_done_s)

                self.downloader.download(t_s, order[i]).on_done(done)

            step(0, t)
            return self._track(outer)

    def _plan_from_vehicle(
        self, mission: list[MissionItem], fence: list[MissionItem], rally: list[MissionItem]
    ) -> Plan:
        m = self.model
        items = [_plain_frame(it) for it in mission]
        plan = Plan(items, m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m)
        plan.geofence = qgc.geofence_json(qgc.zones_from_items(fence))
        plan.rally_points = qgc.rally_json(qgc.rally_from_items(rally))
        return plan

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

    def reposition(self, north_m: float, east_m: float) -> Request:
        """Fly to a local north/east point at the current altitude (DO_REPOSITION, which
        PX4 flies in hold mode)."""
        with self.lock:
            t = self.clock()
            label = f"fly to {north_m:.1f} m N, {east_m:.1f} m E"
            if not (math.isfinite(north_m) and math.isfinite(east_m)):
                return self._track(Request.refused(label, t, "the point is not finite"))
            if not self.model.has_home or self.model.home_ned_m is None:
                return self._track(Request.refused(label, t, "vehicle has no home position yet"))
            if not self.model.in_air:
                return self._track(Request.refused(label, t, "take off first"))
            self._stop_sources()
            lat, lon = local_to_global(
                np.array([north_m, east_m, 0.0]),
                self.model.home_ned_m,
                self.model.home_lat_deg,
                self.model.home_lon_deg,
            )
            req = self.commands.command_int(
                label, mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL,
                # Default speed, switch to hold mode, yaw unchanged; altitude NaN = keep.
                [-1.0, float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), math.nan, math.nan],
                round(lat * 1e7), round(lon * 1e7), math.nan, t,
            )  # fmt: skip
            return self._track(req)

    def tracking_error_m(self) -> float:
        with self.lock:
            sp = self.model.setpoint_pos_ned_m
            if sp is None or self.trajectory is None:
                return math.nan
            return float(np.linalg.norm(self.model.pos_ned_m - sp))

    def last_outcomes(self) -> list[tuple[str, Outcome]]:
        with self.lock:
            return [(r.label, r.outcome) for r in self.requests]


EARTH_RADIUS_M = 6_371_000.0


def local_to_global(
    ned_m: np.ndarray, home_ned_m: np.ndarray, home_lat_deg: float, home_lon_deg: float
) -> tuple[float, float]:
    """Latitude and longitude of a local NED point, from home's (a flat earth about home:
    centimetres over the few hundred metres a click on the grid can reach)."""
    d_n = float(ned_m[0] - home_ned_m[0])
    d_e = float(ned_m[1] - home_ned_m[1])
    lat = home_lat_deg + math.degrees(d_n / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(d_e / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon


# MISSION_ITEM_INT carries the _INT frames; a .plan names the plain ones.
_INT_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}


_PLAIN_FRAMES = {v: k for k, v in _INT_FRAMES.items()}


def _plain_frame(it: MissionItem) -> MissionItem:
    """A downloaded item in the frame a .plan names (QGroundControl writes 3, not 6)."""
    return MissionItem(it.command, it.lat_deg, it.lon_deg, it.rel_alt_m, it.params,
                       _PLAIN_FRAMES.get(it.frame, it.frame))  # fmt: skip


def _int_frame(it: MissionItem) -> MissionItem:
    lat = it.lat_deg if math.isfinite(it.lat_deg) else 0.0
    lon = it.lon_deg if math.isfinite(it.lon_deg) else 0.0
    alt = it.rel_alt_m if math.isfinite(it.rel_alt_m) else 0.0
    return MissionItem(it.command, lat, lon, alt, it.params, _INT_FRAMES.get(it.frame, it.frame))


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
