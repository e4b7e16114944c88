"""``MavlinkVehicle``: datagrams in, datagrams out, no sockets (sans-I/O).

It frames and parses with pymavlink, drops whatever is malformed (bad CRC,
truncated, unknown message id, addressed to another system) with a debug log
and a counter, dispatches decoded messages to the microservices and encodes
their replies, one MAVLink encoder (sequence counter) and one stream-rate
table per link, as PX4 keeps per MAVLink instance.

A *link* is whatever hashable ``peer`` the transport passes in; the
``UdpTransport`` uses ``(socket_id, (host, port))``. Replies go to the link a
request came from; heartbeats, events and parameter changes go to every link.

Two times come in: the simulation time ``t_s`` and, optionally, the link clock's
``link_t_s`` (``sitl.clock``), the clock the clients send by. Protocol timers that
wait for a client (the mission transfer's retries) run on the link clock; without
a link time it is the simulation clock.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass
from typing import Any

from mavcommon.dialect import mavlink2 as mav
from mavcommon.severity import Severity
from sitl.mavlink.command import CommandService
from sitl.mavlink.heartbeat import HeartbeatService
from sitl.mavlink.logs import LogService
from sitl.mavlink.manual import ManualControlService
from sitl.mavlink.mission import MissionService
from sitl.mavlink.offboard import OffboardService
from sitl.mavlink.param import ParamService
from sitl.mavlink.signing import MavlinkSigning, SigCheck, needs_signature
from sitl.mavlink.statustext import EventService
from sitl.mavlink.telemetry import PROFILE_NORMAL, PROFILE_ONBOARD, TelemetryService
from sitl.mavlink.wire import Outgoing, StatusText, frame_v2, payload_of, targets_us
from sitl.params import ParamStore
from sitl.vehicle_api import AutopilotPort, VehicleStatus

log = logging.getLogger(__name__)

MAX_LINKS = 16
# At most one "signature required" STATUSTEXT per link in this many (simulated) seconds.
UNSIGNED_TEXT_INTERVAL_S = 5.0


@dataclass(slots=True)
class LinkStats:
    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad: int = 0  # bad CRC, truncated, unknown id, parser errors
    rx_foreign: int = 0  # our own sysid echoed back, or not for us
    tx_messages: int = 0


class _Link:
    __slots__ = ("encoder", "learned", "profile", "stats")

    def __init__(self, sysid: int, compid: int, profile: str, learned: bool) -> None:
        self.encoder = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.profile = profile
        self.learned = learned
        self.stats = LinkStats()


def _wants(observer: Callable[[VehicleStatus], None], t_s: float) -> bool:
    wants = getattr(observer, "wants", None)
    return True if wants is None else bool(wants(t_s))


def default_profile(peer: Hashable) -> str:
    """Stream set for a peer first heard from: the API socket gets PX4's onboard set."""
    if isinstance(peer, tuple) and peer and peer[0] == "api":
        return PROFILE_ONBOARD
    return PROFILE_NORMAL


class MavlinkVehicle:
    """The vehicle's MAVLink side: ``receive``/``tick`` return ``[(bytes, peer), ...]``."""

    def __init__(
        self,
        autopilot: AutopilotPort,
        sysid: int = 1,
        params: ParamStore | None = None,
        clock_fn: Callable[[], float] | None = None,
        *,
        compid: int = 1,
        links: Iterable[tuple[Hashable, str]] = (),
        mission_retry_s: float = 0.25,
        mission_max_retries: int = 5,
        signing: MavlinkSigning | None = None,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid {sysid} must be in 1..255")
        self.autopilot = autopilot
        self.sysid = sysid
        self.compid = compid
        self.params = params if params is not None else ParamStore()
        self._clock_fn = clock_fn
        self.text = StatusText()
        self.heartbeat = HeartbeatService(autopilot, sysid)
        self.telemetry = TelemetryService(autopilot, sysid, compid)
        self.command = CommandService(autopilot, self.params, self.telemetry, self.text, sysid,
                                      compid)  # fmt: skip
        self.mission = MissionService(autopilot, self.text, sysid, compid,
                                      retry_s=mission_retry_s,
                                      max_retries=mission_max_retries)  # fmt: skip
        self.param = ParamService(self.params, autopilot, self.text, sysid, compid)
        self.offboard = OffboardService(autopilot, self.text, sysid, compid)
        self.manual = ManualControlService(autopilot, sysid)
        self.events = EventService(autopilot, self.text)
        self.logs = LogService(self.text, sysid, compid)
        # Called with each tick's status snapshot (the flight log reads the vehicle here,
        # without a second status() call). An observer with a ``wants(t_s)`` method is
        # called only on the ticks it wants, so it does not force a snapshot on the others.
        self.status_observers: list[Callable[[VehicleStatus], None]] = []
        self._links: dict[Hashable, _Link] = {}
        self.stats = LinkStats()
        self.signing = signing
        self._unsigned_text_t: dict[Hashable, float] = {}
        handlers = {
            "HEARTBEAT": self.heartbeat.handle,
            "PING": self.telemetry.handle,
            "TIMESYNC": self.telemetry.handle,
            "COMMAND_LONG": self.command.handle,
            "COMMAND_INT": self.command.handle,
            "PARAM_REQUEST_LIST": self.param.handle,
            "PARAM_REQUEST_READ": self.param.handle,
            "PARAM_SET": self.param.handle,
            "SET_POSITION_TARGET_LOCAL_NED": self.offboard.handle,
            "SET_POSITION_TARGET_GLOBAL_INT": self.offboard.handle,
            "SET_ATTITUDE_TARGET": self.offboard.handle,
            "MANUAL_CONTROL": self.manual.handle,
            "FOLLOW_TARGET": self.command.handle_follow_target,
        }
        self._link_timed = frozenset(("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                                      "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
                                      "MISSION_REQUEST", "MISSION_CLEAR_ALL",
                                      "MISSION_SET_CURRENT"))  # fmt: skip
        for kind in self._link_timed:
            handlers[kind] = self.mission.handle
        for kind in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"):
            handlers[kind] = self.logs.handle
        self._handlers: dict[str, Callable[[mav.MAVLink_message, float, Hashable], list[Outgoing]]]
        self._handlers = handlers
        t0 = clock_fn() if clock_fn is not None else 0.0
        for peer, profile in links:
            self.add_link(peer, profile, t0)

    # -- links --------------------------------------------------------------------------

    @property
    def links(self) -> list[Hashable]:
        return list(self._links)

    def link_stats(self, peer: Hashable) -> LinkStats:
        return self._links[peer].stats

    def add_link(self, peer: Hashable, profile: str = PROFILE_NORMAL, t_s: float = 0.0,
                 *, learned: bool = False) -> None:  # fmt: skip
        """A link streams telemetry from now on (default links exist before any reply)."""
        if peer in self._links:
            return
        if learned and len(self._links) >= MAX_LINKS:
            oldest = next((p for p, lk in self._links.items() if lk.learned), None)
            if oldest is None:
                return
            self.remove_link(oldest)
        self.telemetry.add_link(peer, profile, t_s)
        link = _Link(self.sysid, self.compid, profile, learned)
        if self.signing is not None:
            self.signing.setup_encoder(link.encoder)
        self._links[peer] = link

    def remove_link(self, peer: Hashable) -> None:
        self._links.pop(peer, None)
        self._unsigned_text_t.pop(peer, None)
        self.telemetry.remove_link(peer)

    # -- time ---------------------------------------------------------------------------

    def _now(self, t_s: float | None) -> float:
        if t_s is not None:
            return t_s
        if self._clock_fn is None:
            raise ValueError("pass t_s, or give MavlinkVehicle a clock_fn")
        return self._clock_fn()

    # -- datagrams ----------------------------------------------------------------------

    def parse(self, datagram: bytes) -> tuple[list[mav.MAVLink_message], int]:
        """(decoded messages, count of bad frames) of one datagram; never raises."""
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        try:
            decoded = parser.parse_buffer(bytes(datagram)) or []
        except Exception as exc:
            log.debug("unparseable datagram (%d bytes): %s", len(datagram), exc)
            return [], 1
        # MAVLink_unknown: a message id outside the dialect, so its CRC cannot be checked.
        good = [m for m in decoded if not isinstance(m, mav.MAVLink_bad_data | mav.MAVLink_unknown)]
        truncated = 1 if parser.buf_len() > 0 else 0  # a frame cut short by the datagram end
        return good, len(decoded) - len(good) + truncated

    def receive(
        self,
        datagram: bytes,
        peer: Hashable,
        t_s: float | None = None,
        link_t_s: float | None = None,
    ) -> list[tuple[bytes, Hashable]]:
        t = self._now(t_s)
        link_t = t if link_t_s is None else link_t_s
        if peer not in self._links:
            self.add_link(peer, default_profile(peer), t, learned=True)
        link = self._links.get(peer)
        messages, bad = self.parse(datagram)
        out: list[Outgoing] = []
        if link is not None:
            link.stats.rx_datagrams += 1
            link.stats.rx_bad += bad
        self.stats.rx_datagrams += 1
        self.stats.rx_bad += bad
        for msg in messages:
            if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
                self.stats.rx_foreign += 1  # our own frames looped back
                continue
            handler = self._handlers.get(msg.get_type())
            self.stats.rx_messages += 1
            if handler is None:
                continue
            if self.signing is not None:
                check = self.signing.verify(msg)
                if check is not SigCheck.GOOD and needs_signature(msg.get_type()):
                    out += self._refuse_unsigned(msg, check, t, peer)
                    continue
            try:
                out += handler(msg, link_t if msg.get_type() in self._link_timed else t, peer)
            except Exception:
                self.stats.rx_bad += 1
                log.debug("message %s could not be handled", msg.get_type(), exc_info=True)
        # Arm or mode changes caused by a command show in a heartbeat right after its ACK.
        out += self.heartbeat.tick_on_change(t)
        return self._encode(out)

    def _refuse_unsigned(
        self, msg: mav.MAVLink_message, check: SigCheck, t_s: float, peer: Hashable
    ) -> list[Outgoing]:
        """A state-changing message without a good signature: never applied, said why."""
        assert self.signing is not None
        self.signing.stats.rejected += 1
        kind = msg.get_type()
        log.debug("%s from %d/%d refused: %s", kind, msg.get_srcSystem(),
                  msg.get_srcComponent(), check.value)  # fmt: skip
        out: list[Outgoing] = []
        m: Any = msg
        if kind in ("COMMAND_LONG", "COMMAND_INT") and targets_us(
            m.target_system, m.target_component, self.sysid, self.compid
        ):
            out.append(Outgoing(mav.MAVLink_command_ack_message(
                m.command, mav.MAV_RESULT_DENIED, 0, 0, msg.get_srcSystem(),
                msg.get_srcComponent()), peer))  # fmt: skip
        last = self._unsigned_text_t.get(peer)
        if last is None or t_s - last >= UNSIGNED_TEXT_INTERVAL_S or t_s < last:
            self._unsigned_text_t[peer] = t_s
            out += self.text.outgoing(Severity.WARNING, f"{kind} refused: {check.value}", peer)
        return out

    def tick(
        self, t_s: float | None = None, link_t_s: float | None = None
    ) -> list[tuple[bytes, Hashable]]:
        t = self._now(t_s)
        # The snapshot is built only on ticks where something reads it: a stream or the
        # heartbeat falls due, arming or the mode changed, or an observer wants this tick.
        # On a 250 Hz tick with 10-100 Hz streams that is about half of them.
        observers = [o for o in self.status_observers if _wants(o, t)]
        key = getattr(self.autopilot, "state_key", None)
        status = None
        if (
            observers
            or key is None
            or self.telemetry.due(t)
            or self.heartbeat.due(t, key[0], key[1])
        ):
            status = self.autopilot.status()
        out = self.heartbeat.tick(t, status) if status is not None else []
        out += self.events.tick(t)
        out += self.mission.tick(t if link_t_s is None else link_t_s)
        if status is not None:
            out += self.telemetry.tick(t, status)
        out += self.logs.tick(t)
        if status is not None:
            for observe in observers:
                observe(status)
        if not out:
            return []
        return self._encode(out)

    def broadcast_text(self, severity: int, text: str) -> list[tuple[bytes, Hashable]]:
        """A STATUSTEXT to every link from outside the autopilot (the swarm's collision
        check), recorded in the flight log like the autopilot's own."""
        return self._encode(self.text.outgoing(severity, text))

    def _encode(self, out: list[Outgoing]) -> list[tuple[bytes, Hashable]]:
        frames: list[tuple[bytes, Hashable]] = []
        # A message for several links (telemetry built once, broadcasts) is packed once;
        # each link adds its own header and CRC.
        payloads: dict[int, bytes] = {}
        signing = self.signing
        sysid, compid = self.sysid, self.compid
        links = self._links
        append = frames.append
        for item in out:
            msg = item.msg
            if item.link is None:
                targets: Iterable[tuple[Hashable, _Link]] = list(links.items())
            else:
                link = links.get(item.link)
                if link is None:
                    continue
                targets = ((item.link, link),)
            for peer, link in targets:
                encoder = link.encoder
                try:
                    if signing is not None:
                        signing.stamp_encoder(encoder)
                        frame = msg.pack(encoder)
                    else:
                        payload = payloads.get(id(msg))
                        if payload is None:
                            payload = payloads[id(msg)] = payload_of(msg)
                        frame = frame_v2(msg, payload, encoder.seq, sysid, compid)
                except Exception:
                    log.exception("could not encode %s", msg.get_type())
                    continue
                append((frame, peer))
                # pymavlink advances the sequence in MAVLink.send(), never in pack(): without
                # this every frame left with seq 0 and receivers counted ~100 % loss.
                encoder.seq = (encoder.seq + 1) % 256
                link.stats.tx_messages += 1
        return frames
