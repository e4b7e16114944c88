"""Commands, parameters and mission upload, each with an explicit answer.

Every request becomes a ``Request`` that ends ACCEPTED, DENIED (with the
STATUSTEXT reason the vehicle sent with its refusal), UNSUPPORTED, FAILED or
TIMED_OUT. The request/retry logic is written once (``Retrier``): a message in
flight is sent again after 0.5 s of silence, 3 retries for commands and
parameters, 5 for each mission step (MAVSDK's numbers), then the request times
out. The three clients only say what answers what. Pure state machines:
``handle(msg, t_s)`` and ``tick(t_s)`` are called by the app loop; ``send`` is
the link's.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from gcs.link import GCS_COMPID, GCS_SYSID
from gcs.param_meta import fits_float32
from gcs.vehicle_model import VehicleModel
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.modes import Px4Mode
from mavcommon.params import ParamType, encode_param, same_param_value
from mavcommon.severity import Severity
from mavcommon.units import deg_to_e7

COMMAND_TIMEOUT_S = 0.5
COMMAND_RETRIES = 3
MISSION_RETRIES = 5
# A STATUSTEXT this close before (or after) a refusal is taken as its reason.
REASON_WINDOW_S = 1.0
# Commands whose IN_PROGRESS answers extend the wait (MAVSDK: 3 s per update).
IN_PROGRESS_TIMEOUT_S = 3.0
# PX4's magic number in COMMAND_LONG param2 that disarms even in the air.
FORCE_DISARM = 21196.0
NAN = math.nan

Send = Callable[[Any], None]


def recent_warning(model: VehicleModel, t_s: float, since_s: float = -math.inf) -> str:
    """The latest warning-or-worse STATUSTEXT of the last second, and not older than
    ``since_s`` (when the request was first sent: a text from before it answers something
    else, such as the previous refusal), as a refusal's reason."""
    for st in reversed(model.statustexts):
        if t_s - st.t_s > REASON_WINDOW_S or st.t_s < since_s:
            break
        if st.severity <= Severity.WARNING:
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

    def follow(self, inner: Request, prefix: str = "") -> None:
        """End as ``inner`` ends (its reason prefixed on failure)."""

        def done(r: Request) -> None:
            reason = r.reason
            if not r.ok and prefix:
                reason = f"{prefix}: {r.reason or r.outcome.value}"
            self.finish(r.outcome, r.t_done_s, reason)

        inner.on_done(done)

    def summary(self) -> str:
        text = f"{self.label}: {self.outcome.value}"
        return f"{text} ({self.reason})" if self.reason else text

    @classmethod
    def refused(cls, label: str, t_s: float, reason: str) -> Request:
        """A request the GCS itself refused before sending anything."""
        r = cls(label, t_s)
        r.finish(Outcome.DENIED, t_s, reason)
        return r


# -- the retry loop, once ----------------------------------------------------------------

K = TypeVar("K", bound=Hashable)


@dataclass
class _InFlight:
    request: Request
    msg: Any
    retries_left: int
    deadline_s: float
    awaited: str  # what silence means, for the timeout reason


class Retrier(Generic[K]):
    """Messages in flight by key: sent, sent again on silence, timed out when out of tries.

    One key is one exchange the vehicle could not tell apart from another (a command id,
    a parameter name, a mission type), so a second request on a busy key is refused by
    the caller before it reaches here. ``stamp`` may edit a message before each send
    (COMMAND_LONG counts its sends in ``confirmation``).
    """

    def __init__(self, send: Send, stamp: Callable[[Any, int], None] | None = None) -> None:
        self._send = send
        self._stamp = stamp
        self._in_flight: dict[K, _InFlight] = {}

    def __contains__(self, key: K) -> bool:
        return key in self._in_flight

    def __len__(self) -> int:
        return len(self._in_flight)

    def start(
        self, key: K, request: Request, msg: Any, t_s: float, retries: int, awaited: str
    ) -> Request:
        if key in self._in_flight:
            raise RuntimeError(f"{key!r} is already in flight")  # callers check first
        f = _InFlight(request, msg, retries, t_s, awaited)
        self._in_flight[key] = f
        self._transmit(f, t_s)
        return request

    def advance(self, key: K, msg: Any, t_s: float, retries: int) -> None:
        """The next step of a multi-message exchange: a new message, fresh retries."""
        f = self._in_flight[key]
        f.msg, f.retries_left = msg, retries
        self._transmit(f, t_s)

    def wait_longer(self, key: K, until_s: float) -> None:
        self._in_flight[key].deadline_s = until_s

    def request(self, key: K) -> Request | None:
        f = self._in_flight.get(key)
        return None if f is None else f.request

    def pop(self, key: K) -> Request | None:
        f = self._in_flight.pop(key, None)
        return None if f is None else f.request

    def _transmit(self, f: _InFlight, t_s: float) -> None:
        if self._stamp is not None:
            self._stamp(f.msg, f.request.sends)
        self._send(f.msg)
        f.request.sends += 1
        f.deadline_s = t_s + COMMAND_TIMEOUT_S

    def tick(self, t_s: float) -> None:
        for key, f in list(self._in_flight.items()):
            if t_s < f.deadline_s:
                continue
            if f.retries_left > 0:
                f.retries_left -= 1
                self._transmit(f, t_s)
            else:
                del self._in_flight[key]
                reason = f"no {f.awaited} after {f.request.sends} tries"
                f.request.finish(Outcome.TIMED_OUT, t_s, reason)


# -- commands -------------------------------------------------------------------------


def _stamp_confirmation(msg: Any, sends: int) -> None:
    if msg.get_type() == "COMMAND_LONG":
        msg.confirmation = min(sends, 255)


class CommandSender:
    """COMMAND_LONG / COMMAND_INT with ACK matching and retries."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._model = model
        self._flight: Retrier[int] = Retrier(send, _stamp_confirmation)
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
        if command in self._flight:
            # One command per id in flight, as MAVSDK: the ACK could not be told apart.
            return Request.refused(
                label, t_s, f"command {command} is already waiting for an answer"
            )
        return self._flight.start(
            command, Request(label, t_s), msg, t_s, COMMAND_RETRIES, "COMMAND_ACK"
        )

    def handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self._attach_late_reason(msg, t_s)
            return
        if kind != "COMMAND_ACK" or msg.get_srcSystem() != self._target():
            return
        if msg.target_system not in (0, GCS_SYSID) or msg.target_component not in (0, GCS_COMPID):
            return
        if msg.command not in self._flight:
            return
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._flight.wait_longer(msg.command, t_s + IN_PROGRESS_TIMEOUT_S)
            return
        req = self._flight.pop(msg.command)
        assert req is not None
        outcome = _ACK_OUTCOME.get(msg.result, Outcome.FAILED)
        reason = ""
        if outcome is not Outcome.ACCEPTED:
            reason = recent_warning(self._model, t_s, req.t_start_s)
            self._recent_refusals.append((t_s, req))
        req.finish(outcome, t_s, reason)

    def _attach_late_reason(self, msg: Any, t_s: float) -> None:
        # Some vehicles send the reason just after the ACK; add it to a bare refusal.
        if msg.severity > Severity.WARNING:
            return
        self._recent_refusals = [(t, r) for t, r in self._recent_refusals if t_s - t <= 0.2]
        for _, req in self._recent_refusals:
            if not req.reason:
                req.reason = str(msg.text).rstrip("\x00")

    def tick(self, t_s: float) -> None:
        self._flight.tick(t_s)

    @property
    def in_flight(self) -> int:
        return len(self._flight)


# -- parameters -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _ParamExchange:
    value: float | int | None  # None for a read
    param_type: int


class ParamClient:
    """PARAM_REQUEST_LIST / READ / SET; a set is accepted only when the echo matches."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._send = send
        self._model = model
        self._flight: Retrier[str] = Retrier(send)
        self._exchanges: dict[str, _ParamExchange] = {}

    def _target(self) -> int:
        return self._model.sysid or 1

    def request_list(self) -> None:
        self._send(mavlink.MAVLink_param_request_list_message(self._target(), 1))

    def get(self, name: str, t_s: float) -> Request:
        _check_name(name)
        msg = mavlink.MAVLink_param_request_read_message(self._target(), 1, name.encode(), -1)
        return self._start(f"read {name}", name, _ParamExchange(None, 0), msg, t_s)

    def set(
        self, name: str, value: float | int, t_s: float, param_type: int | None = None
    ) -> Request:
        _check_name(name)
        if param_type is None:
            entry = self._model.params.get(name)
            param_type = entry.param_type if entry else ParamType.REAL32
        if param_type not in (ParamType.INT32, ParamType.REAL32):
            raise ValueError(f"{name}: only INT32 (6) and REAL32 (9) are supported")
        if not math.isfinite(float(value)):
            raise ValueError(f"{name}: value must be finite, got {value}")
        if param_type == ParamType.REAL32 and not fits_float32(float(value)):
            raise ValueError(f"{name}: {value} is beyond a 32-bit float")
        wire = encode_param(param_type, value)
        msg = mavlink.MAVLink_param_set_message(self._target(), 1, name.encode(), wire, param_type)
        exchange = _ParamExchange(value, param_type)
        return self._start(f"set {name}={value}", name, exchange, msg, t_s)

    def _start(self, label: str, name: str, ex: _ParamExchange, msg: Any, t_s: float) -> Request:
        if name in self._flight:
            return Request.refused(label, t_s, f"{name} is already being read or written")
        self._exchanges[name] = ex
        return self._flight.start(
            name, Request(label, t_s), msg, t_s, COMMAND_RETRIES, "PARAM_VALUE"
        )

    def handle(self, msg: Any, t_s: float) -> None:
        if msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self._target():
            return
        name = str(msg.param_id).rstrip("\x00")
        req = self._flight.pop(name)
        if req is None:
            return
        ex = self._exchanges.pop(name)
        entry = self._model.params.get(name)
        echoed = entry.value if entry else None
        if ex.value is None or echoed is None or same_param_value(ex.param_type, ex.value, echoed):
            req.finish(Outcome.ACCEPTED, t_s, "")
        else:
            said = recent_warning(self._model, t_s, req.t_start_s)
            req.finish(
                Outcome.DENIED,
                t_s,
                said or f"vehicle kept {name}={echoed} (out of range or refused)",
            )

    def tick(self, t_s: float) -> None:
        self._flight.tick(t_s)
        for name in [n for n in self._exchanges if n not in self._flight]:
            del self._exchanges[name]


def _check_name(name: str) -> None:
    if not name or len(name) > 16 or not name.isascii():
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters")


# -- mission upload -------------------------------------------------------------------


MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
PLAN_NAMES = {MISSION: "mission", FENCE: "geofence", RALLY: "rally points"}


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT: ``command`` 16 waypoint, 22 takeoff, 21 land, 20 RTL..."""

    command: int
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, NAN)
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def to_msg(self, target: int, seq: int, mission_type: int = MISSION) -> Any:
        current = 1 if seq == 0 and mission_type == MISSION else 0
        return mavlink.MAVLink_mission_item_int_message(
            target, 1, seq, self.frame, self.command, current, 1,
            *self.params, deg_to_e7(self.lat_deg), deg_to_e7(self.lon_deg),
            float(self.rel_alt_m), mission_type,
        )  # fmt: skip

    @classmethod
    def from_msg(cls, msg: Any) -> MissionItem:
        """A MISSION_ITEM_INT as received (degE7 to degrees; NaN params kept)."""
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        return cls(int(msg.command), msg.x / 1e7, msg.y / 1e7, float(msg.z), params,
                   int(msg.frame))  # fmt: skip


def _mission_type(msg: Any) -> int:
    return int(getattr(msg, "mission_type", 0))


def _ack_failure(model: VehicleModel, msg: Any, t_s: float) -> str:
    name = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
    label = name.name if name is not None else str(msg.type)
    return recent_warning(model, t_s) or label


class MissionUploader:
    """MISSION_COUNT → answer each MISSION_REQUEST_INT → MISSION_ACK, with retries; one
    exchange per plan type (mission, geofence, rally points), as the vehicle keeps them."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._model = model
        self._flight: Retrier[int] = Retrier(send)
        self._items: dict[int, list[MissionItem]] = {}
        self._sent: dict[int, int] = {}

    def _target(self) -> int:
        return self._model.sysid or 1

    @property
    def busy(self) -> bool:
        return MISSION in self._flight

    @property
    def items_sent(self) -> int:
        return self._sent.get(MISSION, 0)

    def upload(
        self, items: Sequence[MissionItem], t_s: float, mission_type: int = MISSION
    ) -> Request:
        what = PLAN_NAMES[mission_type]
        if mission_type in self._flight:
            return Request.refused(f"{what} upload", t_s, "an upload is already in progress")
        if not items and mission_type == MISSION:
            raise ValueError("a mission needs at least one item")
        self._items[mission_type] = list(items)
        self._sent[mission_type] = 0
        count = mavlink.MAVLink_mission_count_message(self._target(), 1, len(items), mission_type)
        if mission_type == MISSION:
            label = f"upload {len(items)} mission items"
        else:
            label = f"upload {what} ({len(items)} items)"
        req = Request(label, t_s)
        return self._flight.start(mission_type, req, count, t_s, MISSION_RETRIES, f"{what} answer")

    def handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            return
        mtype = _mission_type(msg)
        req = self._flight.request(mtype)
        if req is None or msg.get_srcSystem() != self._target():
            return
        items = self._items[mtype]
        if kind == "MISSION_ACK":
            self._flight.pop(mtype)
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                req.finish(Outcome.DENIED, t_s, _ack_failure(self._model, msg, t_s))
            elif self._sent[mtype] < len(items):
                req.finish(Outcome.FAILED, t_s, "ACK before all items were sent")
            else:
                req.finish(Outcome.ACCEPTED, t_s)
            return
        if not 0 <= msg.seq < len(items):
            self._flight.pop(mtype)
            req.finish(Outcome.FAILED, t_s, f"vehicle asked for item {msg.seq}")
            return
        item = items[msg.seq].to_msg(self._target(), msg.seq, mtype)
        self._flight.advance(mtype, item, t_s, MISSION_RETRIES)
        self._sent[mtype] = max(self._sent[mtype], msg.seq + 1)

    def tick(self, t_s: float) -> None:
        self._flight.tick(t_s)


class MissionDownloader:
    """MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT per item → MISSION_ITEM_INT,
    then our MISSION_ACK; ``items[type]`` holds what the vehicle has once the request is ok."""

    def __init__(self, send: Send, model: VehicleModel) -> None:
        self._send = send
        self._model = model
        self._flight: Retrier[int] = Retrier(send)
        self._partial: dict[int, list[MissionItem | None]] = {}
        self.items: dict[int, list[MissionItem]] = {}

    def _target(self) -> int:
        return self._model.sysid or 1

    def download(self, t_s: float, mission_type: int = MISSION) -> Request:
        what = PLAN_NAMES[mission_type]
        if mission_type in self._flight:
            return Request.refused(f"{what} download", t_s, "a download is already in progress")
        ask = mavlink.MAVLink_mission_request_list_message(self._target(), 1, mission_type)
        req = Request(f"download {what}", t_s)
        self._partial.pop(mission_type, None)
        return self._flight.start(mission_type, req, ask, t_s, MISSION_RETRIES, f"{what} count")

    def _ask(self, mtype: int, t_s: float) -> None:
        slots = self._partial[mtype]
        seq = next(i for i, it in enumerate(slots) if it is None)
        msg = mavlink.MAVLink_mission_request_int_message(self._target(), 1, seq, mtype)
        self._flight.advance(mtype, msg, t_s, MISSION_RETRIES)

    def _finish(self, mtype: int, items: list[MissionItem], t_s: float) -> None:
        req = self._flight.pop(mtype)
        self.items[mtype] = items
        ack = mavlink.MAVLink_mission_ack_message(
            self._target(), 1, mavlink.MAV_MISSION_ACCEPTED, mtype
        )
        self._send(ack)
        if req is not None:
            req.finish(Outcome.ACCEPTED, t_s)

    def handle(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind not in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"):
            return
        mtype = _mission_type(msg)
        req = self._flight.request(mtype)
        if req is None or msg.get_srcSystem() != self._target():
            return
        if kind == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                self._flight.pop(mtype)
                req.finish(Outcome.DENIED, t_s, _ack_failure(self._model, msg, t_s))
            return
        if kind == "MISSION_COUNT":
            if mtype in self._partial:
                return  # a repeated answer to a resent request
            self._partial[mtype] = [None] * int(msg.count)
            if msg.count == 0:
                self._finish(mtype, [], t_s)
            else:
                self._ask(mtype, t_s)
            return
        slots = self._partial.get(mtype)
        if slots is None or not 0 <= msg.seq < len(slots):
            return
        slots[msg.seq] = MissionItem.from_msg(msg)
        if all(it is not None for it in slots):
            self._finish(mtype, [it for it in slots if it is not None], t_s)
        else:
            self._ask(mtype, t_s)

    def tick(self, t_s: float) -> None:
        self._flight.tick(t_s)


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
            "kill", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0, FORCE_DISARM], t_s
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
                outer.follow(r, "MIS_TAKEOFF_ALT")
                return
            outer.follow(
                self._cmd.command_long("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, [], r.t_done_s)
            )

        self._params.set("MIS_TAKEOFF_ALT", altitude_m, t_s, ParamType.REAL32).on_done(after_param)
        return outer

    def land(self, t_s: float) -> Request:
        return self._cmd.command_long("land", mavlink.MAV_CMD_NAV_LAND, [], t_s)

    def return_to_launch(self, t_s: float) -> Request:
        return self.set_mode(Px4Mode.AUTO_RTL, t_s, label="return to launch")

    def hold(self, t_s: float) -> Request:
        return self.set_mode(Px4Mode.AUTO_LOITER, t_s, label="hold")

    def set_mode(self, mode: Px4Mode, t_s: float, label: str | None = None) -> Request:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self._model.armed else 0
        )
        return self._cmd.command_long(
            label or f"mode {mode.label}", mavlink.MAV_CMD_DO_SET_MODE,
            [float(base), float(mode.main_mode), float(mode.sub_mode)], t_s,
        )  # fmt: skip

    def start_mission(self, t_s: float) -> Request:
        return self.set_mode(Px4Mode.AUTO_MISSION, t_s, label="start mission")
