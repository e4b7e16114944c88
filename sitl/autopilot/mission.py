"""The uploaded mission: its validation and its progress (seq, MISSION_STATE, reports).

The plan outlives the mission task: leaving AUTO.MISSION pauses it, re-entering resumes
it, and the telemetry reads its progress whatever the mode.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.autopilot.context import FlightContext
from sitl.autopilot.events import MavCmd, MissionItemReached, MissionState
from sitl.geo import GeoError, validate_geo
from sitl.vehicle_api import GeoPoint, MissionItem

MAX_MISSION_ALT_M = 10_000.0
NAV_POSITION_CMDS = {MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LAND,
                     MavCmd.NAV_TAKEOFF}  # fmt: skip
_SUPPORTED_CMDS = NAV_POSITION_CMDS | {MavCmd.NAV_RETURN_TO_LAUNCH, MavCmd.NAV_DELAY,
                                       MavCmd.DO_CHANGE_SPEED, MavCmd.DO_LAND_START}  # fmt: skip


def land_start_index(items: list[MissionItem]) -> int | None:
    """Where the mission's landing sequence starts, as PX4's navigator finds it: the
    first DO_LAND_START marker, else the last NAV_LAND item; None when there is none."""
    for it in items:
        if it.command == MavCmd.DO_LAND_START:
            return it.seq
    for it in reversed(items):
        if it.command == MavCmd.NAV_LAND:
            return it.seq
    return None


def apply_speed_item(ctx: FlightContext, it: MissionItem) -> None:
    """DO_CHANGE_SPEED: param2 m/s becomes the cruise speed (-1: back to MPC_XY_CRUISE)."""
    speed = it.params[1]
    ctx.speed_override_m_s = None if speed == -1.0 else min(speed, ctx.p.mpc_xy_vel_max)


def is_skippable(cmd: int) -> bool:
    """DO_/CONDITION_ items with no effect on the flight path: skipped with a notice."""
    return 112 <= cmd <= 252 or 400 <= cmd <= 3999 or 30000 <= cmd <= 31999


def latlon_is_here(it: MissionItem) -> bool:
    lat, lon = it.lat_deg, it.lon_deg
    return not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0)


def item_down(ctx: FlightContext, it: MissionItem) -> float:
    if it.alt_relative:
        return float(ctx.home_ned_m[2] - it.alt_m)
    return float(ctx.ltp.origin.alt_amsl_m - it.alt_m)


def item_target(ctx: FlightContext, it: MissionItem) -> np.ndarray:
    pos = ctx.current_sp_pos()
    if it.command in (MavCmd.NAV_LAND, MavCmd.NAV_TAKEOFF) and latlon_is_here(it):
        ne = pos[:2]
    else:
        ne = ctx.ltp.to_ned(GeoPoint(it.lat_deg, it.lon_deg, 0.0))[:2]
    if it.command == MavCmd.NAV_LAND or not math.isfinite(it.alt_m):
        down = float(pos[2])  # fly to the landing point at the current altitude
    else:
        down = item_down(ctx, it)
    return np.array([ne[0], ne[1], down])


def _position_item_problem(ctx: FlightContext, i: int, it: MissionItem) -> str:
    cmd = it.command
    p1, p2, _p3, p4 = it.params
    here_ok = cmd in (MavCmd.NAV_LAND, MavCmd.NAV_TAKEOFF) and latlon_is_here(it)
    if not here_ok:
        try:
            validate_geo(GeoPoint(it.lat_deg, it.lon_deg, 0.0), f"item {i}")
        except GeoError as exc:
            return str(exc)
    if not math.isfinite(it.alt_m) and cmd != MavCmd.NAV_LAND:
        return f"item {i}: altitude is not finite"
    if cmd != MavCmd.NAV_LAND:
        height = ctx.ground_down_m - item_down(ctx, it)
        if height < 0.0 or (cmd == MavCmd.NAV_TAKEOFF and height <= 0.0):
            return f"item {i}: altitude {it.alt_m:.1f} m is below ground"
        if height > MAX_MISSION_ALT_M:
            return f"item {i}: altitude above {MAX_MISSION_ALT_M:.0f} m"
    if cmd in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME):
        if math.isfinite(p1) and p1 < 0:
            return f"item {i}: hold time {p1} s is negative"
        if cmd == MavCmd.NAV_WAYPOINT and math.isfinite(p2) and p2 < 0:
            return f"item {i}: acceptance radius {p2} m is negative"
        if math.isinf(p4):
            return f"item {i}: yaw is infinite"
    return ""


def mission_problem(ctx: FlightContext, items: list[MissionItem]) -> str:
    """Why ``items`` cannot be flown ("" when they can)."""
    prev_ne: np.ndarray | None = None
    first_nav = True
    for i, it in enumerate(items):
        if it.seq != i:
            return f"item {i} has seq {it.seq}"
        cmd = it.command
        if cmd not in _SUPPORTED_CMDS and not is_skippable(cmd):
            return f"item {i}: command {cmd} not supported"
        p1, p2 = it.params[0], it.params[1]
        if cmd in NAV_POSITION_CMDS:
            reason = _position_item_problem(ctx, i, it)
            if reason:
                return reason
            if not (cmd in (MavCmd.NAV_LAND, MavCmd.NAV_TAKEOFF) and latlon_is_here(it)):
                ne = ctx.ltp.to_ned(GeoPoint(it.lat_deg, it.lon_deg, 0.0))[:2]
                limit = ctx.p.mis_dist_1wp
                ref = ctx.home_ned_m[:2] if prev_ne is None else prev_ne
                dist = float(np.linalg.norm(ne - ref))
                if first_nav and limit > 0 and dist > limit:
                    return f"item {i}: {dist:.0f} m from home (MIS_DIST_1WP {limit:.0f})"
                if dist > 100_000.0:
                    return f"item {i}: {dist / 1000:.0f} km from the previous waypoint"
                prev_ne = ne
                first_nav = False
        elif cmd == MavCmd.NAV_DELAY:
            if not math.isfinite(p1) or p1 > 86_400.0:
                return f"item {i}: delay {p1} s is not a usable duration"
        elif cmd == MavCmd.DO_CHANGE_SPEED and (
            not math.isfinite(p2) or (p2 <= 0 and p2 != -1.0) or p2 > 100.0
        ):
            return f"item {i}: speed {p2} m/s must be in (0, 100]"
    return ""


class MissionPlan:
    """The items, the current one, MISSION_STATE and which items were reported."""

    __slots__ = ("items", "reached", "seq", "skip_noted", "state")

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.seq = 0
        self.state = MissionState.NO_MISSION
        self.reached: set[int] = set()
        self.skip_noted: set[int] = set()

    def replace(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.seq = 0
        self.reached.clear()
        self.skip_noted.clear()
        self.state = MissionState.NOT_STARTED if self.items else MissionState.NO_MISSION

    def set_current(self, seq: int) -> None:
        self.seq = seq
        self.reached = {s for s in self.reached if s < seq}
        if self.state == MissionState.COMPLETE:
            self.state = MissionState.PAUSED

    def start(self, ctx: FlightContext) -> None:
        if self.state == MissionState.COMPLETE or self.seq >= len(self.items):
            self.seq = 0
            self.reached.clear()
        self.state = MissionState.ACTIVE
        ctx.speed_override_m_s = None
        # A speed change is valid for the rest of the mission, not one leg: resuming at a
        # later item (after a pause, a set-current or a land start) replays the last one
        # before it, as PX4's navigator replays its cached DO_CHANGE_SPEED on activation.
        for it in reversed(self.items[: self.seq]):
            if it.command == MavCmd.DO_CHANGE_SPEED:
                apply_speed_item(ctx, it)
                break
        ctx.say(f"Mission started at item {self.seq}")

    def pause(self) -> None:
        if self.state == MissionState.ACTIVE:
            self.state = MissionState.PAUSED

    def report_reached(self, ctx: FlightContext, seq: int) -> None:
        if seq not in self.reached:
            self.reached.add(seq)
            ctx.emit(MissionItemReached(seq))

    @property
    def current(self) -> MissionItem:
        return self.items[self.seq]

    @property
    def on_last(self) -> bool:
        return self.seq + 1 >= len(self.items)
