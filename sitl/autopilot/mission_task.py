"""AUTO.MISSION: fly the plan's items one after another."""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from controllers.frames import wrap_pi
from controllers.setpoints import Setpoint
from sitl.autopilot.context import FlightContext
from sitl.autopilot.events import MavCmd, MissionState, Severity
from sitl.autopilot.mission import (
    NAV_POSITION_CMDS,
    MissionPlan,
    apply_speed_item,
    item_down,
    item_target,
)
from sitl.autopilot.navigation import (
    Leg,
    alt_reached,
    hold_setpoint,
    idle_setpoint,
    land_setpoint,
    leg_setpoint,
)
from sitl.autopilot.task import FlightTask, Handover
from sitl.vehicle_api import FlightMode, LandedState, MissionItem


class MissionPhase(enum.Enum):
    START = "start"
    TAKEOFF = "takeoff"  # implicit take-off before a mission whose first item is not one
    FLY = "fly"
    HOLD = "hold"
    LAND = "land"


class MissionTask(FlightTask):
    def __init__(self, plan: MissionPlan) -> None:
        super().__init__()
        self.plan = plan
        self.phase = MissionPhase.START
        self.leg: Leg | None = None
        self.leg_yaw_rad: float | None = None
        self.hold_until_s = 0.0

    @property
    def descending(self) -> bool:  # type: ignore[override]
        return self.phase is MissionPhase.LAND

    @property
    def taking_off(self) -> bool:  # type: ignore[override]
        if self.phase is MissionPhase.TAKEOFF:
            return True
        plan = self.plan
        return (
            self.phase is MissionPhase.FLY
            and plan.seq < len(plan.items)
            and plan.current.command == MavCmd.NAV_TAKEOFF
        )

    def activate(self, ctx: FlightContext, t_s: float) -> None:
        super().activate(ctx, t_s)
        self.leg, self.leg_yaw_rad = None, None
        self.phase = MissionPhase.START
        if ctx.armed:
            self.plan.start(ctx)

    def restart(self, ctx: FlightContext) -> None:
        """A new plan while flying it: start over at its current item."""
        self.phase = MissionPhase.START
        self.plan.start(ctx)

    def rewind(self) -> None:
        """The current item was changed (DO_SET_MISSION_CURRENT)."""
        self.phase = MissionPhase.START

    # -- progress -----------------------------------------------------------------------
    def _advance(self, ctx: FlightContext) -> None:
        plan = self.plan
        plan.report_reached(ctx, plan.seq)
        if not plan.on_last:
            plan.seq += 1
            self.phase = MissionPhase.START
            return
        plan.state = MissionState.COMPLETE
        ctx.say("Mission finished", Severity.INFO)
        if plan.current.command not in (MavCmd.NAV_LAND, MavCmd.NAV_RETURN_TO_LAUNCH):
            # Hold at the last waypoint: finish the leg being flown, then loiter there.
            leg = self.leg
            hold = leg.end.copy() if leg is not None else ctx.current_sp_pos()
            self.handover = Handover(FlightMode.AUTO_LOITER, hold_ned_m=hold,
                                     hold_yaw_rad=self.leg_yaw_rad, leg=leg,
                                     leg_yaw_rad=self.leg_yaw_rad)  # fmt: skip

    def _yaw(self) -> float:
        return self.leg_yaw_rad if self.leg_yaw_rad is not None else self.hold_yaw_rad

    def _fly_leg(self, ctx: FlightContext, dt_s: float, z_up: float | None = None) -> Setpoint:
        if self.leg is None:
            return hold_setpoint(ctx, self.hold_ned_m, self.hold_yaw_rad)
        return leg_setpoint(ctx, self.leg, self._yaw(), dt_s, z_up)

    # -- starting items -----------------------------------------------------------------
    def _implicit_takeoff(self, ctx: FlightContext, it: MissionItem) -> None:
        alt = ctx.p.mis_takeoff_alt
        if it.command in NAV_POSITION_CMDS and math.isfinite(it.alt_m):
            alt = max(alt, ctx.home_ned_m[2] - item_down(ctx, it))
        pos = ctx.pos()
        self.leg = Leg(pos, np.array([pos[0], pos[1], ctx.home_ned_m[2] - alt]))
        self.leg_yaw_rad = ctx.yaw()
        self.phase = MissionPhase.TAKEOFF

    def _start_nav_item(self, ctx: FlightContext, it: MissionItem) -> None:
        target = item_target(ctx, it)
        if it.command == MavCmd.NAV_TAKEOFF:
            target = np.array([ctx.pos()[0], ctx.pos()[1], target[2]])
        start = ctx.current_sp_pos()
        self.leg = Leg(start, target, ctx.speed_toward(target - start))
        yaw_deg = it.params[3]
        if it.command in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME) and math.isfinite(yaw_deg):
            self.leg_yaw_rad = wrap_pi(math.radians(yaw_deg))
        elif np.linalg.norm(target[:2] - start[:2]) > 1.0:
            d = target - start
            self.leg_yaw_rad = math.atan2(d[1], d[0])  # PX4 MPC_YAW_MODE 0: face the waypoint
        else:
            self.leg_yaw_rad = self.hold_yaw_rad
        self.phase = MissionPhase.FLY

    def _start_items(self, ctx: FlightContext, t_s: float) -> None:
        """Run through items that take no time (speed changes, skipped DO items)."""
        plan = self.plan
        for _ in range(len(plan.items) + 1):
            if plan.state != MissionState.ACTIVE or self.handover is not None:
                return
            if self.phase is not MissionPhase.START:
                return
            it = plan.current
            if ctx.landed is LandedState.ON_GROUND and it.command != MavCmd.NAV_TAKEOFF:
                self._implicit_takeoff(ctx, it)
                return
            if it.command == MavCmd.DO_CHANGE_SPEED:
                apply_speed_item(ctx, it)
                self._advance(ctx)
            elif it.command == MavCmd.DO_LAND_START:
                self._advance(ctx)  # a marker: where DO_LAND_START jumps to
            elif it.command == MavCmd.NAV_RETURN_TO_LAUNCH:
                self._advance(ctx)
                self.handover = Handover(FlightMode.AUTO_RTL)
            elif it.command == MavCmd.NAV_DELAY:
                self.phase = MissionPhase.HOLD
                self.hold_until_s = t_s + max(0.0, it.params[0])
                self.hold_ned_m = ctx.current_sp_pos()
            elif it.command in NAV_POSITION_CMDS:
                self._start_nav_item(ctx, it)
            else:
                if it.seq not in plan.skip_noted:
                    plan.skip_noted.add(it.seq)
                    ctx.say(f"Mission item {it.seq}: cmd {it.command} skipped", Severity.WARNING)
                self._advance(ctx)

    # -- flying -------------------------------------------------------------------------
    def update(self, ctx: FlightContext, t_s: float, dt_s: float) -> Setpoint:
        self._start_items(ctx, t_s)
        if self.handover is not None:
            # Started on an item that ends the mission: the next mode flies this tick.
            self.handover = dataclasses.replace(self.handover, rerun=True)
            return hold_setpoint(ctx, self.hold_ned_m, self.hold_yaw_rad)
        if self.plan.state != MissionState.ACTIVE:
            if ctx.landed is LandedState.ON_GROUND:
                return idle_setpoint()
            return hold_setpoint(ctx, self.hold_ned_m, self.hold_yaw_rad)
        return self._step(ctx, t_s, dt_s)

    def _step(self, ctx: FlightContext, t_s: float, dt_s: float) -> Setpoint:
        it = self.plan.current
        phase = self.phase
        if phase is MissionPhase.TAKEOFF:
            sp = self._fly_leg(ctx, dt_s, ctx.p.mpc_tko_speed)
            if self.leg is not None and self.leg.done and alt_reached(ctx, self.leg.end):
                self.hold_ned_m = self.leg.end.copy()
                self.leg = None
                self.phase = MissionPhase.START
            return sp
        if phase is MissionPhase.FLY:
            z_up = ctx.p.mpc_tko_speed if it.command == MavCmd.NAV_TAKEOFF else None
            sp = self._fly_leg(ctx, dt_s, z_up)
            leg = self.leg
            if leg is not None and self._item_reached(ctx, it, leg):
                self._item_done(ctx, it, leg, t_s)
            return sp
        if phase is MissionPhase.HOLD:
            if t_s >= self.hold_until_s - 1e-9:
                self._advance(ctx)
            return hold_setpoint(ctx, self.hold_ned_m, self.hold_yaw_rad)
        sp = land_setpoint(ctx, self.hold_ned_m, self.hold_yaw_rad)
        if ctx.landed is LandedState.ON_GROUND and self.plan.state == MissionState.ACTIVE:
            self._advance(ctx)
        return sp

    def _item_done(self, ctx: FlightContext, it: MissionItem, leg: Leg, t_s: float) -> None:
        self.hold_ned_m = leg.end.copy()
        if self.leg_yaw_rad is not None:
            self.hold_yaw_rad = self.leg_yaw_rad
        if it.command == MavCmd.NAV_LAND:
            self.phase = MissionPhase.LAND
            self.leg = None
            return
        self.plan.report_reached(ctx, it.seq)
        hold_s = it.params[0] if math.isfinite(it.params[0]) else 0.0
        if it.command == MavCmd.NAV_TAKEOFF:
            hold_s = 0.0
        if hold_s > 0:
            self.phase = MissionPhase.HOLD
            self.hold_until_s = t_s + hold_s
            self.leg = None
        else:
            self._advance(ctx)

    def _item_reached(self, ctx: FlightContext, it: MissionItem, leg: Leg) -> bool:
        # The setpoint stops at every waypoint (no corner cutting), which keeps the
        # velocity feed-forward continuous and acceleration-limited across legs.
        if not leg.done:
            return False
        if it.command == MavCmd.NAV_TAKEOFF:
            return alt_reached(ctx, leg.end)
        radius = it.params[1] if it.command == MavCmd.NAV_WAYPOINT else math.nan
        if not math.isfinite(radius) or radius <= 0:
            radius = ctx.p.nav_acc_rad
        horizontal = float(np.linalg.norm(ctx.pos()[:2] - leg.end[:2]))
        return horizontal <= radius and alt_reached(ctx, leg.end)
