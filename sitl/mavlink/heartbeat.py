"""HEARTBEAT: 1 Hz like PX4, again at once on arm or mode change; GCS heartbeat tracking."""

from __future__ import annotations

import logging
from collections.abc import Hashable

from mavcommon.dialect import mavlink2 as mav
from sitl.mavlink.wire import Msg, Outgoing
from sitl.vehicle_api import AutopilotPort, FlightMode, VehicleStatus

log = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0

_MANUAL = mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STAB = mav.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mav.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = mav.MAV_MODE_FLAG_AUTO_ENABLED

# The standard base_mode flags PX4 (commander's get_mavlink_mode_state) adds per
# mode, so ground stations that read only base_mode still show something sane.
_MODE_FLAGS: dict[FlightMode, int] = {
    FlightMode.MANUAL: _MANUAL | _STAB,
    FlightMode.STABILIZED: _MANUAL | _STAB,
    FlightMode.ACRO: _MANUAL,
    FlightMode.ALTCTL: _MANUAL | _STAB,
    FlightMode.POSCTL: _MANUAL | _STAB | _GUIDED,
    FlightMode.ORBIT: _MANUAL | _STAB | _GUIDED,
    FlightMode.OFFBOARD: _AUTO | _STAB | _GUIDED,
}


def base_mode(armed: bool, mode: FlightMode) -> int:
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    flags |= _MODE_FLAGS.get(mode, _AUTO | _STAB | _GUIDED)
    if armed:
        flags |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def system_state(status: VehicleStatus) -> int:
    # PX4 reports CRITICAL while a failsafe is active, so a ground station can flag it.
    if status.failsafe:
        return mav.MAV_STATE_CRITICAL
    return mav.MAV_STATE_ACTIVE if status.armed else mav.MAV_STATE_STANDBY


def heartbeat_message(status: VehicleStatus) -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR,
        mav.MAV_AUTOPILOT_PX4,
        base_mode(status.armed, status.mode),
        status.mode.custom_mode,
        system_state(status),
        3,  # mavlink_version field: 3 for MAVLink 1.0+ (both wire versions)
    )


class HeartbeatService:
    def __init__(self, autopilot: AutopilotPort, sysid: int) -> None:
        self._autopilot = autopilot
        self._sysid = sysid
        self._next_s: float | None = None
        self._last_state: tuple[bool, FlightMode] | None = None
        self.last_gcs_heartbeat_s: float | None = None

    def handle(self, msg: Msg, t_s: float, link: Hashable) -> list[Outgoing]:
        if msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() == self._sysid:
            return []
        if msg.type == mav.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = t_s
            self._autopilot.gcs_heartbeat(t_s)
        return []

    def tick_on_change(self, t_s: float) -> list[Outgoing]:
        """A heartbeat only if armed state or mode changed since the last one."""
        if self._last_state is None:
            return []  # nothing sent yet: the periodic tick sends the first one
        status = self._autopilot.status()
        if (status.armed, status.mode) == self._last_state:
            return []
        return self.tick(t_s, status)

    def due(self, t_s: float, armed: bool, mode: FlightMode) -> bool:
        """Whether ``tick`` would send now: the period is up, or arming or mode changed."""
        return self._next_s is None or t_s >= self._next_s or (armed, mode) != self._last_state

    def tick(self, t_s: float, status: VehicleStatus | None = None) -> list[Outgoing]:
        """The periodic heartbeat, or one at once when armed state or mode changed."""
        status = status if status is not None else self._autopilot.status()
        state = (status.armed, status.mode)
        due = self._next_s is None or t_s >= self._next_s
        if not due and state == self._last_state:
            return []
        self._last_state = state
        if self._next_s is None or t_s >= self._next_s:
            self._next_s = t_s + HEARTBEAT_PERIOD_S
        return [Outgoing(heartbeat_message(status))]
