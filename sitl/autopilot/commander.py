"""The commander: arming, mode changes and failsafes around the active flight task.

``Autopilot`` implements ``AutopilotPort``. It owns the flight context, one task per
mode family, the mission plan, the failsafe monitor and the land detector, and each
tick runs them in PX4's order: failsafes, land detector, auto-disarm, flight task.

Two times reach it, both as numbers: the simulation time ``t_s`` of every call, and the
link clock's time (``link_time``), on which the ages of client inputs are measured
(heartbeats, sticks, offboard setpoints). Nobody injecting a link time means the
simulation clock is the link clock, as in lockstep tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from controllers.setpoints import Setpoint, TrajectorySetpoint, VehicleEstimate
from sitl.autopilot.auto_tasks import LandTask, LoiterTask, RtlTask, TakeoffTask
from sitl.autopilot.context import AuxTelemetry, FlightContext, FollowTarget, Sticks
from sitl.autopilot.events import (
    ArmingChanged,
    AutopilotEvent,
    MissionState,
    ModeChanged,
    Severity,
)
from sitl.autopilot.failsafe import ACTION_MODE, Action, FailsafeMonitor, FailsafeResponse
from sitl.autopilot.follow_task import FollowTask
from sitl.autopilot.geofence import parse_fence, parse_rally
from sitl.autopilot.land_detector import LandDetector
from sitl.autopilot.manual_tasks import AcroTask, AltitudeTask, PositionTask, StabilizedTask
from sitl.autopilot.mission import MissionPlan, land_start_index, mission_problem
from sitl.autopilot.mission_task import MissionTask
from sitl.autopilot.modes import REQUIREMENTS, arming_denial, mode_denial
from sitl.autopilot.navigation import Leg
from sitl.autopilot.offboard_task import OffboardTask, valid_setpoint
from sitl.autopilot.orbit_task import RADIUS_MIN_M, OrbitTask, OrbitYaw
from sitl.autopilot.params import AutopilotParams, check_param
from sitl.autopilot.status import StatusBuilder
from sitl.autopilot.task import FlightTask
from sitl.geo import GeoError, LocalTangentPlane, validate_geo
from sitl.vehicle_api import (
    AutopilotPort,
    CommandResult,
    FlightMode,
    GeoPoint,
    LandedState,
    MissionItem,
    OrbitReport,
    Outcome,
    VehicleStatus,
)

_MAX_TICK_DT_S = 0.1  # integrators never take a bigger step, however long the pause
_MAX_TAKEOFF_ALT_M = 10_000.0
# A failsafe never switches to a milder mode than the one flying: hold < RTL < land.
_RANK = {FlightMode.AUTO_LOITER: 1, FlightMode.AUTO_RTL: 2, FlightMode.AUTO_LAND: 3}


class Autopilot(AutopilotPort):
    """PX4-like commander + navigator on the simulation clock."""

    def __init__(
        self, home: GeoPoint, params: Mapping[str, float | int], ground_down_m: float = 0.0
    ) -> None:
        try:
            validate_geo(home, "home")
            ltp = LocalTangentPlane(home)
        except GeoError as exc:
            raise ValueError(f"invalid home position: {exc}") from exc
        if not math.isfinite(ground_down_m):
            raise ValueError(f"ground_down_m must be finite, got {ground_down_m}")
        self._values = {name: check_param(name, v) for name, v in params.items()}
        self._ctx = FlightContext(ltp, AutopilotParams.from_mapping(self._values), ground_down_m)
        self._plan = MissionPlan()
        self._status = StatusBuilder()
        self._monitor = FailsafeMonitor()
        self._land = LandDetector()
        stab = StabilizedTask()
        self._tasks: dict[FlightMode, FlightTask] = {
            FlightMode.MANUAL: stab, FlightMode.STABILIZED: stab, FlightMode.ACRO: AcroTask(),
            FlightMode.ALTCTL: AltitudeTask(), FlightMode.POSCTL: PositionTask(),
            FlightMode.AUTO_TAKEOFF: TakeoffTask(), FlightMode.AUTO_LOITER: LoiterTask(),
            FlightMode.AUTO_READY: LoiterTask(), FlightMode.AUTO_MISSION: MissionTask(self._plan),
            FlightMode.AUTO_RTL: RtlTask(), FlightMode.AUTO_LAND: LandTask(),
            FlightMode.OFFBOARD: OffboardTask(), FlightMode.ORBIT: OrbitTask(),
            FlightMode.AUTO_FOLLOW_TARGET: FollowTask(),
        }  # fmt: skip
        self._mode = FlightMode.AUTO_LOITER
        self._t_s: float | None = None
        self._link_t_s: float | None = None  # None: the simulation clock is the link clock
        self._failsafe = ""
        self._motor_fail = self._ctx.p.sim_motor_fail

    @property
    def _task(self) -> FlightTask:
        return self._tasks[self._mode]

    # -- parameters ---------------------------------------------------------------------
    def param_changed(self, name: str, value: float) -> None:
        self.on_params_changed({name: value})

    def on_params_changed(self, values: Mapping[str, float | int]) -> None:
        """New values for some parameters: rebuild the snapshot the tick reads."""
        checked = {name: check_param(name, v) for name, v in values.items()}
        self._values.update(checked)
        self._ctx.p = AutopilotParams.from_mapping(self._values)
        k = self._ctx.p.sim_motor_fail
        if k != self._motor_fail:
            self._motor_fail = k
            if k > 0:
                self._ctx.say(f"Motor {k} failure", Severity.CRITICAL)
            else:
                self._ctx.say("Motor failure cleared", Severity.NOTICE)

    # -- modes --------------------------------------------------------------------------
    def _enter_mode(self, mode: FlightMode, t_s: float, reason: str = "") -> FlightTask:
        previous = self._mode
        if previous is FlightMode.AUTO_MISSION and mode is not previous:
            self._plan.pause()
        self._mode = mode
        self._land.reset_contact()
        task = self._task
        task.activate(self._ctx, t_s)
        if mode is not previous:
            self._ctx.emit(ModeChanged(mode))
            self._ctx.say(f"{reason}{mode.label} mode")
            if not self._ctx.armed and REQUIREMENTS[mode].prevents_arming:
                # PX4 takes LAND and RTL while disarmed too, and then refuses to arm in
                # them; say so now rather than only at the refused arm.
                self._ctx.say(f"Disarmed in {mode.label}: switch mode to arm", Severity.NOTICE)
        return task

    def _handover(self, t_s: float, dt_s: float, sp: Setpoint) -> Setpoint:
        """Apply a finished task's request for the next mode."""
        h = self._task.handover
        if h is None:
            return sp
        task = self._enter_mode(h.mode, t_s)
        if isinstance(task, LoiterTask):
            task.hold_at(h)
        return task.update(self._ctx, t_s, dt_s) if h.rerun else sp

    def _arming_denial(self, t_s: float) -> str:
        link_t = self._link_now(t_s)
        link_lost = self._monitor.gcs_link_lost(self._ctx, link_t)
        return arming_denial(self._mode, self._ctx, link_t, bool(self._plan.items), link_lost)

    # -- the link clock -----------------------------------------------------------------
    def link_time(self, link_t_s: float) -> None:
        """The link clock reads ``link_t_s`` now: inputs arriving from here on are stamped
        with it, and the next tick measures their ages against it."""
        if not math.isfinite(link_t_s):
            raise ValueError(f"link time must be finite, got {link_t_s}")
        self._link_t_s = link_t_s

    def _link_now(self, t_s: float) -> float:
        return t_s if self._link_t_s is None else self._link_t_s

    # -- failsafes ----------------------------------------------------------------------
    def _apply(self, r: FailsafeResponse, t_s: float) -> None:
        ctx = self._ctx
        if r.action is Action.WARN:
            return
        if r.action is Action.DISARM:
            if not r.escalate:
                self._failsafe = r.text
            self._do_disarm(t_s, r.disarm_why, Severity.CRITICAL)
            return
        mode = ACTION_MODE[r.action]
        self._failsafe = r.text
        if r.escalate:
            if not ctx.armed or not ctx.in_air():
                return
            milder = self._mode in _RANK and _RANK[self._mode] >= _RANK[mode]
            if milder and not (r.restart and self._mode is mode):
                return
        if REQUIREMENTS[mode].position and not ctx.position_valid():
            mode = FlightMode.AUTO_LAND
        self._enter_mode(mode, t_s, "Failsafe: ")

    # -- the tick -----------------------------------------------------------------------
    def tick(self, t_s: float, est: VehicleEstimate, aux: AuxTelemetry) -> Setpoint | None:
        if not math.isfinite(t_s):
            raise ValueError(f"tick time must be finite, got {t_s}")
        if self._t_s is not None and t_s < self._t_s:
            raise ValueError(f"tick time went backwards: {t_s} after {self._t_s}")
        dt = 0.0 if self._t_s is None else min(t_s - self._t_s, _MAX_TICK_DT_S)
        ctx = self._ctx
        first = ctx.est is None
        self._t_s = ctx.t_s = t_s
        ctx.est, ctx.aux, ctx.have_aux = est, aux, True
        if first:
            self._task.activate(ctx, t_s)
        link_t = self._link_now(t_s)
        for check in self._monitor.checks():
            response = check(ctx, self._mode, link_t)
            if response is not None:
                self._apply(response, t_s)
        task = self._task
        self._land.update(ctx, t_s, task.descending, task.taking_off)
        why = self._land.auto_disarm_due(ctx, t_s)
        if why is not None:
            self._do_disarm(t_s, why)
        if not ctx.armed:
            ctx.last_sp_pos = None
            return None
        sp = self._handover(t_s, dt, self._task.update(ctx, t_s, dt))
        self._land.follow(ctx, t_s, self._task.taking_off)
        if isinstance(sp, TrajectorySetpoint):
            ctx.last_sp_pos = np.array(sp.pos_ned_m, dtype=float)
            vel = sp.vel_ned_m_s
            ctx.last_sp_vel = None if vel is None else np.array(vel, dtype=float)
        else:
            ctx.last_sp_pos = ctx.last_sp_vel = None
        return sp

    # -- AutopilotPort: state -----------------------------------------------------------
    def status(self) -> VehicleStatus:
        t = self._t_s if self._t_s is not None else 0.0
        prearm_ok = self._arming_denial(t) == ""
        status = self._status.build(
            self._ctx, self._mode, self._plan, self._failsafe, self._motor_fail, prearm_ok
        )
        task = self._task
        if isinstance(task, OrbitTask) and self._ctx.armed:
            o = task.status()
            try:
                centre = self._ctx.ltp.to_geo(o.center_ned_m)
                status.orbit = OrbitReport(o.radius_m, centre, int(o.yaw_behaviour))
            except GeoError:
                pass
        return status

    @property
    def state_key(self) -> tuple[bool, FlightMode, LandedState]:
        """Arming, mode and landed state, read without building a snapshot: the MAVLink
        side builds one only on ticks where a message or the flight log needs it, and
        these are the changes that must be seen on the tick they happen."""
        ctx = self._ctx
        return ctx.armed, self._mode, ctx.landed

    @property
    def home(self) -> GeoPoint:
        return self._ctx.ltp.to_geo(self._ctx.home_ned_m)

    @property
    def home_ned_m(self) -> np.ndarray:
        return self._ctx.home_ned_m.copy()

    def pop_events(self) -> list[AutopilotEvent]:
        return self._ctx.pop_events()

    # What a test of bad input compares before and after (the inputs the vehicle keeps).
    @property
    def _mission(self) -> list[MissionItem]:
        return self._plan.items

    @property
    def _ob_setpoint(self) -> Setpoint | None:
        return self._ctx.offboard.setpoint

    @property
    def _sticks(self) -> Sticks:
        return self._ctx.manual.sticks

    # -- AutopilotPort: arming ----------------------------------------------------------
    def _deny(self, text: str) -> CommandResult:
        self._ctx.say(text, Severity.CRITICAL)
        return CommandResult.denied(text)

    def arm(self, t_s: float) -> CommandResult:
        ctx = self._ctx
        if ctx.armed:
            return CommandResult.accepted()
        reason = self._arming_denial(t_s)
        if reason:
            return self._deny(f"Arming denied: {reason}")
        if ctx.position_valid():
            # PX4 sets home at arming; only move it when the vehicle has moved.
            pos = ctx.pos()
            if np.linalg.norm(pos[:2] - ctx.home_ned_m[:2]) > 1.0:
                ctx.home_ned_m = np.array([pos[0], pos[1], min(pos[2], ctx.ground_down_m)])
        ctx.armed = True
        self._monitor.armed_at_link_t_s = self._link_now(t_s)
        self._land.on_arm(ctx, t_s)
        self._failsafe = ""
        ctx.emit(ArmingChanged(True))
        ctx.say("Armed")
        # Re-run the mode entry: take-off, mission start and hold point need the armed state.
        self._task.activate(ctx, t_s)
        self._land.follow(ctx, t_s, self._task.taking_off)
        return CommandResult.accepted()

    def _do_disarm(self, t_s: float, why: str, severity: Severity = Severity.INFO) -> None:
        ctx = self._ctx
        ctx.armed = False
        ctx.emit(ArmingChanged(False, severity))
        ctx.say(f"Disarmed{why}", severity)
        if self._mode in (FlightMode.AUTO_LAND, FlightMode.AUTO_RTL, FlightMode.AUTO_TAKEOFF,
                          FlightMode.ORBIT, FlightMode.AUTO_FOLLOW_TARGET):  # fmt: skip
            self._enter_mode(FlightMode.AUTO_LOITER, t_s)
        self._land.on_disarm(ctx, t_s)

    def disarm(self, t_s: float, force: bool = False) -> CommandResult:
        ctx = self._ctx
        if not ctx.armed:
            return CommandResult.accepted()
        in_air = ctx.in_air()
        if in_air and not force:
            return self._deny("Disarming denied: not landed")
        self._do_disarm(t_s, " by kill" if force and in_air else "",
                        Severity.CRITICAL if in_air else Severity.INFO)  # fmt: skip
        return CommandResult.accepted()

    # -- AutopilotPort: modes and commands ----------------------------------------------
    def set_mode(self, mode: FlightMode, t_s: float) -> CommandResult:
        if mode is self._mode:
            return CommandResult.accepted()
        reason = mode_denial(mode, self._ctx, self._link_now(t_s), bool(self._plan.items))
        if reason:
            return self._deny(f"{mode.label} denied: {reason}")
        self._enter_mode(mode, t_s)
        return CommandResult.accepted()

    def takeoff(self, t_s: float, alt_rel_m: float | None = None) -> CommandResult:
        ctx = self._ctx
        if alt_rel_m is not None and not math.isfinite(alt_rel_m):
            alt_rel_m = None  # NAV_TAKEOFF with NaN altitude means MIS_TAKEOFF_ALT
        if alt_rel_m is not None and not 0.0 < alt_rel_m <= _MAX_TAKEOFF_ALT_M:
            return self._deny(f"Takeoff denied: altitude {alt_rel_m:.1f} m must be > 0")
        if not ctx.armed:
            return self._deny("Takeoff denied: not armed")
        if ctx.in_air():
            return self._deny("Takeoff denied: already in air")
        if not ctx.position_valid():
            return self._deny("Takeoff denied: no valid global position")
        minimum = ctx.p.mis_takeoff_alt
        if alt_rel_m is not None and alt_rel_m < minimum:
            # PX4's navigator raises a low take-off altitude to MIS_TAKEOFF_ALT and says so
            # (only when more than 10 cm short).
            if alt_rel_m < minimum - 0.1:
                ctx.say(f"Using minimum takeoff altitude: {minimum:.2f} m", Severity.CRITICAL)
            alt_rel_m = minimum
        task = self._enter_mode(FlightMode.AUTO_TAKEOFF, t_s)
        assert isinstance(task, TakeoffTask)
        task.activate(ctx, t_s, alt_rel_m)
        self._land.follow(ctx, t_s, task.taking_off)
        return CommandResult.accepted()

    def land(self, t_s: float) -> CommandResult:
        self._enter_mode(FlightMode.AUTO_LAND, t_s)
        return CommandResult.accepted()

    def reposition(self, target: GeoPoint, yaw_rad: float | None, t_s: float) -> CommandResult:
        ctx = self._ctx
        if not ctx.armed or not ctx.in_air():
            return self._deny("Reposition denied: not flying")
        if not ctx.position_valid():
            return self._deny("Reposition denied: no valid global position")
        here = ctx.ltp.to_geo(ctx.pos())
        lat = target.lat_deg if math.isfinite(target.lat_deg) else here.lat_deg
        lon = target.lon_deg if math.isfinite(target.lon_deg) else here.lon_deg
        alt = target.alt_amsl_m if math.isfinite(target.alt_amsl_m) else here.alt_amsl_m
        try:
            target_ned = ctx.ltp.to_ned(GeoPoint(lat, lon, alt))
        except GeoError as exc:
            return self._deny(f"Reposition denied: {exc}")
        if np.linalg.norm(target_ned[:2] - ctx.pos()[:2]) > max(ctx.p.mis_dist_1wp, 1.0):
            return self._deny("Reposition denied: target too far")
        if ctx.height_of(target_ned) < 0.0:
            return self._deny("Reposition denied: target below ground")
        start = ctx.current_sp_pos()
        task = self._enter_mode(FlightMode.AUTO_LOITER, t_s)
        assert isinstance(task, LoiterTask)
        yaw = yaw_rad if yaw_rad is not None and math.isfinite(yaw_rad) else ctx.yaw()
        task.fly_to(Leg(start, target_ned, ctx.speed_toward(target_ned - start)), yaw)
        return CommandResult.accepted()

    def change_speed(self, speed_m_s: float, t_s: float) -> CommandResult:
        if not math.isfinite(speed_m_s):
            return self._deny("Speed change denied: speed must be finite")
        if speed_m_s == -1.0 or speed_m_s == 0.0:
            self._ctx.speed_override_m_s = None  # MAVLink: -1 (PX4 also 0) = back to default
            return CommandResult.accepted()
        if speed_m_s < 0.0:
            return self._deny(f"Speed change denied: {speed_m_s} m/s is negative")
        self._ctx.speed_override_m_s = min(speed_m_s, self._ctx.p.mpc_xy_vel_max)
        return CommandResult.accepted()

    def orbit(self, radius_m: float | None, speed_m_s: float | None, yaw_behaviour: int | None,
              center: GeoPoint | None, t_s: float) -> CommandResult:  # fmt: skip
        ctx = self._ctx
        if not ctx.armed or not ctx.in_air():
            return self._deny("Orbit denied: not flying")
        if not ctx.position_valid():
            return self._deny("Orbit denied: no valid global position")
        if radius_m is not None and not RADIUS_MIN_M <= abs(radius_m) <= ctx.p.mc_orbit_rad_max:
            return self._deny("Orbit radius limit exceeded")
        if speed_m_s is not None and not math.isfinite(speed_m_s):
            speed_m_s = None
        yaw: OrbitYaw | None = None
        if yaw_behaviour is not None:
            try:
                yaw = OrbitYaw(yaw_behaviour)
            except ValueError:
                return self._deny(f"Orbit denied: yaw behaviour {yaw_behaviour} is not 0..4")
        center_ned: np.ndarray | None = None
        if center is not None:
            here = ctx.ltp.to_geo(ctx.pos())
            alt = center.alt_amsl_m if math.isfinite(center.alt_amsl_m) else here.alt_amsl_m
            try:
                center_ned = ctx.ltp.to_ned(GeoPoint(center.lat_deg, center.lon_deg, alt))
            except GeoError as exc:
                return self._deny(f"Orbit denied: {exc}")
            if np.linalg.norm(center_ned[:2] - ctx.pos()[:2]) > max(ctx.p.mis_dist_1wp, 1.0):
                return self._deny("Orbit denied: centre too far")
            if ctx.height_of(center_ned) < 0.0:
                return self._deny("Orbit denied: centre below ground")
        task = self._tasks[FlightMode.ORBIT]
        assert isinstance(task, OrbitTask)
        if self._mode is not FlightMode.ORBIT:
            self._enter_mode(FlightMode.ORBIT, t_s)
        task.configure(ctx, radius_m, speed_m_s, yaw, center_ned)
        return CommandResult.accepted()

    # -- AutopilotPort: inputs ----------------------------------------------------------
    def offboard_setpoint(self, setpoint: Setpoint, t_s: float) -> None:
        if math.isfinite(t_s) and valid_setpoint(setpoint):
            self._ctx.offboard.receive(setpoint, self._link_now(t_s))

    def manual_input(self, x: float, y: float, z: float, r: float, t_s: float) -> None:
        sticks = Sticks.accept(x, y, z, r)
        if sticks is None or not math.isfinite(t_s):
            return
        self._ctx.manual.update(sticks, self._link_now(t_s))
        self._monitor.manual_input_arrived(self._ctx, self._mode)

    def follow_target(self, position: GeoPoint, vel_ned_m_s: np.ndarray | None,
                      t_s: float) -> None:  # fmt: skip
        ctx = self._ctx
        if not math.isfinite(t_s):
            return
        try:
            validate_geo(position, "follow target")
            pos = ctx.ltp.to_ned(position)
        except GeoError:
            return  # a bad report is dropped, as a bad setpoint is
        if not np.all(np.isfinite(pos)):
            return
        vel = None if vel_ned_m_s is None else np.asarray(vel_ned_m_s, dtype=float)
        if vel is None or not np.all(np.isfinite(vel)):
            # No velocity reported: from the last two positions, as PX4's target estimator.
            last = ctx.follow
            vel = np.zeros(3)
            if last is not None and 0.05 < t_s - last.t_s < 5.0:
                vel = (pos - last.pos_ned_m) / (t_s - last.t_s)
        ctx.follow = FollowTarget(pos, vel, t_s)

    def gcs_heartbeat(self, t_s: float) -> None:
        if math.isfinite(t_s):
            self._monitor.gcs_heartbeat(self._ctx, self._link_now(t_s))

    # -- AutopilotPort: mission ---------------------------------------------------------
    def set_mission(self, items: list[MissionItem]) -> CommandResult:
        reason = mission_problem(self._ctx, items)
        if reason:
            return self._deny(f"Mission rejected: {reason}")
        self._plan.replace(items)
        task = self._task
        if isinstance(task, MissionTask):
            t = self._ctx.t_s
            if self._plan.items:
                task.restart(self._ctx)
            else:
                self._enter_mode(FlightMode.AUTO_LOITER, t)
        return CommandResult.accepted()

    def set_geofence(self, items: list[MissionItem]) -> CommandResult:
        fence = parse_fence(self._ctx.ltp, items)
        if isinstance(fence, str):
            return self._deny(f"Geofence rejected: {fence}")
        self._ctx.geofence = fence
        self._monitor.fence_breached = False
        return CommandResult.accepted()

    def set_rally_points(self, items: list[MissionItem]) -> CommandResult:
        points = parse_rally(self._ctx.ltp, items)
        if isinstance(points, str):
            return self._deny(f"Rally points rejected: {points}")
        self._ctx.rally_ned_m = points
        return CommandResult.accepted()

    def mission_land_start(self, t_s: float) -> CommandResult:
        """DO_LAND_START: fly the mission from its landing sequence, as PX4's navigator
        does (it turns the command into MISSION_START at that item)."""
        seq = land_start_index(self._plan.items)
        if seq is None:
            return self._deny("Land start denied: no landing sequence")
        reason = mode_denial(FlightMode.AUTO_MISSION, self._ctx, self._link_now(t_s), True)
        if reason:
            return self._deny(f"Land start denied: {reason}")
        result = self.set_mission_current(seq)
        if not result.ok:
            return result
        if self._mode is FlightMode.AUTO_MISSION:
            return CommandResult.accepted()
        return self.set_mode(FlightMode.AUTO_MISSION, t_s)

    def set_mission_current(self, seq: int) -> CommandResult:
        plan = self._plan
        if not 0 <= seq < len(plan.items):
            return CommandResult(
                Outcome.DENIED, f"mission item {seq} does not exist (count {len(plan.items)})"
            )
        plan.set_current(seq)
        task = self._tasks[FlightMode.AUTO_MISSION]
        assert isinstance(task, MissionTask)
        task.rewind()
        if self._mode is FlightMode.AUTO_MISSION:
            plan.state = MissionState.ACTIVE
        return CommandResult.accepted()


__all__ = ["Autopilot", "AuxTelemetry"]
