"""Commands, parameters and mission upload, each with an explicit answer.

Every request becomes a ``Request`` that ends ACCEPTED, DENIED (with the
STATUSTEXT reason the vehicle sent with its refusal), UNSUPPORTED, FAILED or
TIMED_OUT. Retries follow MAVSDK: 0.5 s per try, 3 retries for commands and
parameters, 5 for mission steps. Pure state machines: ``handle(msg, t_s)``
and ``tick(t_s)`` are called by the app loop; ``send`` is the link's.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from gcs.link import GCS_COMPID, GCS_SYSID
from gcs.vehicle_model import (
    PARAM_TYPE_INT32,
    PARAM_TYPE_REAL32,
    VehicleModel,
    encode_px4_mode,
    param_to_wire,
    same_param_value,
)

COMMAND_TIMEOUT_S = 0.5
COMMAND_RETRIES = 3
MISSION_RETRIES = 5
# A STATUSTEXT this close before (or after) a refusal is taken as its reason.
REASON_WINDOW_S = 1.0
# Commands whose IN_PROGRESS answers extend the wait (MAVSDK: 3 s per update).
IN_PROGRESS_TIMEOUT_S = 3.0
NAN = math.nan

Send = Callable[[Any], None]


def recent_warning(model: VehicleModel, t_s: float) -> str:
    """The latest warning-or-worse STATUSTEXT of the last second: a refusal's reason."""
    for st in reversed(model.statustexts):
        if t_s - st.t_s > REASON_WINDOW_S:
            break
        if st.severity <= mavlink.MAV_SEVERITY_WARNING:
            return st.text
    return ""


class Outcome(enum.Enum):
    PENDING = "pending"
    ACCEPTED = "accepted"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"
    TIMED_OUT = "timed out"


_ACK_OUTCOME = {
    mavlink.MAV_RESULT_ACCEPTED: Outcome.ACCEPTED,
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: Outcome.DENIED,
    mavlink.MAV_RESULT_DENIED: Outcome.DENIED,
    mavlink.MAV_RESULT_UNSUPPORTED: Outcome.UNSUPPORTED,
    mavlink.MAV_RESULT_FAILED: Outcome.FAILED,
    6: Outcome.FAILED,  # MAV_RESULT_CANCELLED (newer dialects)
}


@dataclass
class Request:
    """One operation in flight or finished; the view polls it or subscribes."""

    label: str
    t_start_s: float
    outcome: Outcome = Outcome.PENDING
    reason: str = ""
    sends: int = 0
    t_done_s: float = math.nan
    callbacks: list[Callable[[Request], None]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.outcome is not Outcome.PENDING

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.ACCEPTED

    def finish(self, outcome: Outcome, t_s: float, reason: str = "") -> None:
        if self.done:
            return
        self.outcome, self.reason, self.t_done_s = outcome, reason, t_s
        for cb in self.callbacks:
            cb(self)

    def on_done(self, cb: Callable[[Request], None]) -> None:
        if self.done:
            cb(self)
        else:
            self.callbacks.append(cb)

    def summary(self) -> str:
        text = f"{self.label}: {self.outcome.value}"
        return f"{text} ({self.reason})" if self.reason else text

    @classmethod
    def refused(cls, label: str, t_s: float, reason: str) -> Request:
        """A request the GCS itself refused before sending anything."""
        r = cls(label, t_s)
        r.finish(Outcome.DENIED, t_s, reason)
        return r


@dataclass
class _PendingCommand:
    request: Request
    msg: Any
    command: int
    deadline_s: float
    retries_left: int


class CommandSender:
    """COMMAND_LONG / COMMAND_INT with ACK matching and retries."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._send = send
        self._model = model
        self._pending: dict[int, _PendingCommand] = {}
        self._recent_refusals: list[tuple[float, Request]] = []

    def _target(self) -> int:
        return self._model.sysid or 1

    def command_long(
        self, label: str, command: int, params: Sequence[float], t_s: float
    ) -> Request:
        p = [*params, *([NAN] * (7 - len(params)))]
        if len(p) != 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        msg = mavlink.MAVLink_command_long_message(
            self._target(), 1, command, 0, p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        )
        return self._start(label, command, msg, t_s)

    def command_int(
        self, label: str, command: int, frame: int, params: Sequence[float],
        x: int, y: int, z: float, t_s: float,
    ) -> Request:  # fmt: skip
        p = [*params, *([NAN] * (4 - len(params)))]
        msg = mavlink.MAVLink_command_int_message(
            self._target(), 1, frame, command, 0, 0, p[0], p[1], p[2], p[3], x, y, z
        )
        return self._start(label, command, msg, t_s)

    def _start(self, label: str, command: int, msg: Any, t_s: float) -> Request:
        req = Request(label, t_s)
        if command in self._pending:
            # One command per id in flight, as MAVSDK: the ACK could not be told apart.
            req.finish(Outcome.DENIED, t_s, f"command {command} is already waiting for an answer")
            return req
        self._pending[command] = _PendingCommand(
            req, msg, command, t_s + COMMAND_TIMEOUT_S, COMMAND_RETRIES
        )
        self._transmit(self._pending[command], t_s)
        return req

    def _transmit(self, p: _PendingCommand, t_s: float) -> None:
        if p.msg.get_type() == "COMMAND_LONG":
            p.msg.confirmation = min(p.request.sends, 255)
        self._send(p.msg)
        p.request.sends += 1
        p.deadline_s = t_s + COMMAND_TIMEOUT_S

    def handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self._attach_late_reason(msg, t_s)
            return
        if kind != "COMMAND_ACK" or msg.get_srcSystem() != self._target():
            return
        if msg.target_system not in (0, GCS_SYSID) or msg.target_component not in (0, GCS_COMPID):
            return
        p = self._pending.get(msg.command)
        if p is None:
            return
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            p.deadline_s = t_s + IN_PROGRESS_TIMEOUT_S
            return
        del self._pending[msg.command]
        outcome = _ACK_OUTCOME.get(msg.result, Outcome.FAILED)
        reason = ""
        if outcome is not Outcome.ACCEPTED:
            reason = self._reason_before(t_s)
            self._recent_refusals.append((t_s, p.request))
        p.request.finish(outcome, t_s, reason)

    def _reason_before(self, t_s: float) -> str:
        return recent_warning(self._model, t_s)

    def _attach_late_reason(self, msg: Any, t_s: float) -> None:
        # Some vehicles send the reason just after the ACK; add it to a bare refusal.
        if msg.severity > mavlink.MAV_SEVERITY_WARNING:
            return
        self._recent_refusals = [(t, r) for t, r in self._recent_refusals if t_s - t <= 0.2]
        for _, req in self._recent_refusals:
            if not req.reason:
                req.reason = str(msg.text).rstrip("\x00")

    def tick(self, t_s: float) -> None:
        for command, p in list(self._pending.items()):
            if t_s < p.deadline_s:
                continue
            if p.retries_left > 0:
                p.retries_left -= 1
                self._transmit(p, t_s)
            else:
                del self._pending[command]
                p.request.finish(Outcome.TIMED_OUT, t_s, f"no answer after {p.request.sends} tries")

    @property
    def in_flight(self) -> int:
        return len(self._pending)


# -- parameters -----------------------------------------------------------------------


@dataclass
class _PendingParam:
    request: Request
    msg: Any
    name: str
    value: float | int | None  # None for a read
    param_type: int
    deadline_s: float
    retries_left: int


class ParamClient:
    """PARAM_REQUEST_LIST / READ / SET; a set is accepted only when the echo matches."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._send = send
        self._model = model
        self._pending: dict[str, _PendingParam] = {}

    def _target(self) -> int:
        return self._model.sysid or 1

    def request_list(self) -> None:
        self._send(mavlink.MAVLink_param_request_list_message(self._target(), 1))

    def get(self, name: str, t_s: float) -> Request:
        _check_name(name)
        msg = mavlink.MAVLink_param_request_read_message(self._target(), 1, name.encode(), -1)
        return self._start(f"read {name}", name, None, 0, msg, t_s)

    def set(
        self, name: str, value: float | int, t_s: float, param_type: int | None = None
    ) -> Request:
        _check_name(name)
        if param_type is None:
            entry = self._model.params.get(name)
            param_type = entry.param_type if entry else PARAM_TYPE_REAL32
        if param_type not in (PARAM_TYPE_INT32, PARAM_TYPE_REAL32):
            raise ValueError(f"{name}: only INT32 (6) and REAL32 (9) are supported")
        if not math.isfinite(float(value)):
            raise ValueError(f"{name}: value must be finite, got {value}")
        wire = param_to_wire(param_type, value)
        msg = mavlink.MAVLink_param_set_message(self._target(), 1, name.encode(), wire, param_type)
        return self._start(f"set {name}={value}", name, value, param_type, msg, t_s)

    def _start(self, label, name, value, param_type, msg, t_s) -> Request:
        req = Request(label, t_s)
        if name in self._pending:
            req.finish(Outcome.DENIED, t_s, f"{name} is already being read or written")
            return req
        p = _PendingParam(req, msg, name, value, param_type, 0.0, COMMAND_RETRIES)
        self._pending[name] = p
        self._transmit(p, t_s)
        return req

    def _transmit(self, p: _PendingParam, t_s: float) -> None:
        self._send(p.msg)
        p.request.sends += 1
        p.deadline_s = t_s + COMMAND_TIMEOUT_S

    def handle(self, msg: Any, t_s: float) -> None:
        if msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self._target():
            return
        name = str(msg.param_id).rstrip("\x00")
        p = self._pending.pop(name, None)
        if p is None:
            return
        entry = self._model.params.get(name)
        echoed = entry.value if entry else None
        if p.value is None or echoed is None or same_param_value(p.param_type, p.value, echoed):
            p.request.finish(Outcome.ACCEPTED, t_s, "")
        else:
            said = recent_warning(self._model, t_s)
            p.request.finish(
                Outcome.DENIED,
                t_s,
                said or f"vehicle kept {name}={echoed} (out of range or refused)",
            )

    def tick(self, t_s: float) -> None:
        for name, p in list(self._pending.items()):
            if t_s < p.deadline_s:
                continue
            if p.retries_left > 0:
                p.retries_left -= 1
                self._transmit(p, t_s)
            else:
                del self._pending[name]
                p.request.finish(
                    Outcome.TIMED_OUT, t_s, f"no PARAM_VALUE after {p.request.sends} tries"
                )


def _check_name(name: str) -> None:
    if not name or len(name) > 16 or not name.isascii():
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters")


# -- mission upload -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT: ``command`` 16 waypoint, 22 takeoff, 21 land, 20 RTL..."""

    command: int
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, NAN)
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def to_msg(self, target: int, seq: int) -> Any:
        return mavlink.MAVLink_mission_item_int_message(
            target, 1, seq, self.frame, self.command, 1 if seq == 0 else 0, 1,
            *self.params, round(self.lat_deg * 1e7), round(self.lon_deg * 1e7),
            float(self.rel_alt_m), mavlink.MAV_MISSION_TYPE_MISSION,
        )  # fmt: skip


class MissionUploader:
    """MISSION_COUNT → answer each MISSION_REQUEST_INT → MISSION_ACK, with retries."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._send = send
        self._model = model
        self._items: list[MissionItem] = []
        self._request: Request | None = None
        self._last: Any = None
        self._deadline_s = math.inf
        self._retries_left = 0
        self.items_sent = 0

    def _target(self) -> int:
        return self._model.sysid or 1

    @property
    def busy(self) -> bool:
        return self._request is not None and not self._request.done

    def upload(self, items: Sequence[MissionItem], t_s: float) -> Request:
        if self.busy:
            return Request.refused("mission upload", t_s, "an upload is already in progress")
        if not items:
            raise ValueError("a mission needs at least one item")
        self._items = list(items)
        self._request = Request(f"upload {len(items)} mission items", t_s)
        self.items_sent = 0
        self._emit(
            mavlink.MAVLink_mission_count_message(
                self._target(), 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION
            ),
            t_s,
        )
        return self._request

    def _emit(self, msg: Any, t_s: float) -> None:
        self._last = msg
        self._retries_left = MISSION_RETRIES
        self._send(msg)
        assert self._request is not None
        self._request.sends += 1
        self._deadline_s = t_s + COMMAND_TIMEOUT_S

    def handle(self, msg: Any, t_s: float) -> None:
        if not self.busy or msg.get_srcSystem() != self._target():
            return
        assert self._request is not None
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                return
            if not 0 <= msg.seq < len(self._items):
                self._request.finish(Outcome.FAILED, t_s, f"vehicle asked for item {msg.seq}")
                return
            self._emit(self._items[msg.seq].to_msg(self._target(), msg.seq), t_s)
            self.items_sent = max(self.items_sent, msg.seq + 1)
        elif kind == "MISSION_ACK":
            if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                return
            self._deadline_s = math.inf
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self.items_sent < len(self._items):
                    self._request.finish(Outcome.FAILED, t_s, "ACK before all items were sent")
                else:
                    self._request.finish(Outcome.ACCEPTED, t_s)
            else:
                name = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
                label = name.name if name is not None else str(msg.type)
                reason = self._model_reason(t_s) or label
                self._request.finish(Outcome.DENIED, t_s, reason)

    def _model_reason(self, t_s: float) -> str:
        return recent_warning(self._model, t_s)

    def tick(self, t_s: float) -> None:
        if not self.busy or t_s < self._deadline_s:
            return
        assert self._request is not None
        if self._retries_left > 0:
            self._retries_left -= 1
            self._send(self._last)
            self._request.sends += 1
            self._deadline_s = t_s + COMMAND_TIMEOUT_S
        else:
            self._request.finish(Outcome.TIMED_OUT, t_s, "mission transfer got no answer")


# -- actions --------------------------------------------------------------------------


class Actions:
    """The Fly-view buttons, encoded as PX4 (and MAVSDK) expect them."""

    def __init__(self, commands: CommandSender, params: ParamClient, model: VehicleModel):
        self._cmd = commands
        self._params = params
        self._model = model

    def arm(self, t_s: float) -> Request:
        return self._cmd.command_long("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0], t_s)

    def disarm(self, t_s: float) -> Request:
        return self._cmd.command_long("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0], t_s)

    def kill(self, t_s: float) -> Request:
        return self._cmd.command_long(
            "kill", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0], t_s
        )

    def takeoff(self, t_s: float, altitude_m: float | None = None) -> Request:
        """PX4 style: write MIS_TAKEOFF_ALT first (if given), then NAV_TAKEOFF with NaNs."""
        if altitude_m is None:
            return self._cmd.command_long("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, [], t_s)
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise ValueError(
                f"takeoff altitude must be a positive number of metres, got {altitude_m}"
            )
        outer = Request(f"takeoff to {altitude_m:g} m", t_s)

        def after_param(r: Request) -> None:
            if not r.ok:
                outer.finish(
                    r.outcome, r.t_done_s, f"MIS_TAKEOFF_ALT: {r.reason or r.outcome.value}"
                )
                return
            inner = self._cmd.command_long("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, [], r.t_done_s)
            inner.on_done(lambda i: outer.finish(i.outcome, i.t_done_s, i.reason))

        self._params.set("MIS_TAKEOFF_ALT", altitude_m, t_s, PARAM_TYPE_REAL32).on_done(after_param)
        return outer

    def land(self, t_s: float) -> Request:
        return self._cmd.command_long("land", mavlink.MAV_CMD_NAV_LAND, [], t_s)

    def rtl(self, t_s: float) -> Request:
        return self.set_mode("AUTO.RTL", t_s, label="return to launch")

    def hold(self, t_s: float) -> Request:
        return self.set_mode("AUTO.LOITER", t_s, label="hold")

    def set_mode(self, name: str, t_s: float, label: str | None = None) -> Request:
        main, sub = encode_px4_mode(name)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self._model.armed else 0
        )
        return self._cmd.command_long(
            label or f"mode {name}", mavlink.MAV_CMD_DO_SET_MODE,
            [float(base), float(main), float(sub)], t_s,
        )  # fmt: skip

    def start_mission(self, t_s: float) -> Request:
        return self.set_mode("AUTO.MISSION", t_s, label="start mission")
