"""MAVLink 2 over UDP for the ground station, and a fake link for tests.

The link owns one socket and one pymavlink codec. It does no protocol work
beyond framing and the 1 Hz GCS heartbeat; every frame received and sent is
handed to the tlog writer when one is attached. Time is read from an injected
clock so the heartbeat can be tested without sleeping. With a ``GcsSigning``
every frame sent is MAVLink 2 signed, and every frame received is accepted
and counted by what its signature says (``gcs/signing.py``).
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

from gcs.signing import GcsSigning
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.tlog import LINK_RECEIVED, LINK_SENT

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl
HEARTBEAT_INTERVAL_S = 1.0
_RECV_BYTES = 65535

Msg = Any  # a decoded pymavlink message (MAVLink_*_message)


class LinkError(ValueError):
    """A connection string that cannot be used, with the accepted forms."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    mode: str  # "udpin" (bind and learn the peer) or "udpout" (send to the address)
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}://{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``udpin://HOST:PORT``, ``udpout://HOST:PORT`` (``udpin:HOST:PORT`` too)."""
    forms = "use udpin://HOST:PORT or udpout://HOST:PORT, e.g. udpin://127.0.0.1:14550"
    mode, sep, rest = text.partition(":")
    if not sep or mode not in ("udpin", "udpout"):
        raise LinkError(f"unsupported connection {text!r}: {forms}")
    rest = rest.removeprefix("//")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"connection {text!r} lacks HOST:PORT: {forms}")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkError(f"connection {text!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise LinkError(f"connection {text!r}: port {port} out of range")
    return Endpoint(mode, host, port)


class FrameLog(Protocol):
    def write(self, frame: bytes, link_id: int = ...) -> None: ...

    def close(self) -> None: ...


class Link(Protocol):
    description: str
    tlog: FrameLog | None

    def send(self, msg: Msg) -> None: ...

    def poll(self, now_s: float, timeout_s: float = 0.0) -> list[Msg]: ...

    def close(self) -> None: ...


class _Sink:
    """File-like target for pymavlink's ``MAVLink.send``."""

    def __init__(self, write: Callable[[bytes], None]) -> None:
        self.write = write


class _CodecLink:
    """Framing, heartbeat and tlog shared by the UDP and fake links."""

    description = "link"

    def __init__(self, tlog: FrameLog | None = None, signing: GcsSigning | None = None) -> None:
        self.tlog = tlog
        self._mav = mavlink.MAVLink(_Sink(self._write_frame), GCS_SYSID, GCS_COMPID)
        self._mav.robust_parsing = True
        self.signing = signing
        if signing is not None:
            signing.setup(self._mav)
        self._next_heartbeat_s: float | None = None
        self.frames_received = 0
        self.frames_sent = 0
        self.bad_frames = 0

    # Subclasses deliver the bytes.
    def _transmit(self, frame: bytes) -> bool:
        raise NotImplementedError

    def _write_frame(self, frame: bytes) -> None:
        if self._transmit(frame):
            self.frames_sent += 1
            if self.tlog is not None:
                self.tlog.write(frame, LINK_SENT)

    def send(self, msg: Msg) -> None:
        if self.signing is not None:
            self.signing.stamp(self._mav)
        self._mav.send(msg)

    def _decode(self, data: bytes) -> list[Msg]:
        out: list[Msg] = []
        for msg in self._mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            self.frames_received += 1
            if self.signing is not None:
                self.signing.classify(bytes(msg.get_msgbuf()))
            if self.tlog is not None:
                self.tlog.write(bytes(msg.get_msgbuf()), LINK_RECEIVED)
            out.append(msg)
        return out

    def _heartbeat(self, now_s: float) -> None:
        if self._next_heartbeat_s is not None and now_s < self._next_heartbeat_s:
            return
        if not self._can_send():
            return
        self._next_heartbeat_s = now_s + HEARTBEAT_INTERVAL_S
        self.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
        )

    def _can_send(self) -> bool:
        return True

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()


class UdpLink(_CodecLink):
    """One UDP socket. ``udpin`` binds and answers whoever last sent to it (as
    QGroundControl does on 14550); ``udpout`` sends to a fixed address."""

    def __init__(
        self,
        endpoint: Endpoint | str,
        tlog: FrameLog | None = None,
        signing: GcsSigning | None = None,
    ) -> None:
        super().__init__(tlog, signing)
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._peer: tuple[str, int] | None = None
        try:
            if self.endpoint.mode == "udpin":
                self._sock.bind((self.endpoint.host, self.endpoint.port))
            else:
                self._peer = (self.endpoint.host, self.endpoint.port)
        except OSError as exc:
            self._sock.close()
            raise LinkError(f"cannot open {self.endpoint}: {exc.strerror or exc}") from None
        self._sock.setblocking(False)
        if self.endpoint.mode == "udpin":
            self.endpoint = Endpoint("udpin", self.endpoint.host, self.local_port)
        self.description = str(self.endpoint)

    @property
    def local_port(self) -> int:
        return self._sock.getsockname()[1]

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    def _can_send(self) -> bool:
        return self._peer is not None

    def _transmit(self, frame: bytes) -> bool:
        if self._peer is None:
            return False
        try:
            self._sock.sendto(frame, self._peer)
        except OSError:
            # Nobody listening yet (ICMP port unreachable); the next heartbeat retries.
            return False
        return True

    def _datagrams(self, timeout_s: float) -> Iterator[tuple[bytes, tuple[str, int]]]:
        """Every datagram waiting now (after waiting up to ``timeout_s`` for the first)."""
        if timeout_s > 0:
            select.select([self._sock], [], [], timeout_s)
        while True:
            try:
                data, addr = self._sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # Linux reports an earlier ICMP unreachable on the next recv; ignore it.
                continue
            yield data, addr

    def poll(self, now_s: float, timeout_s: float = 0.0) -> list[Msg]:
        out: list[Msg] = []
        for data, addr in self._datagrams(timeout_s):
            if self.endpoint.mode == "udpin":
                self._peer = addr
            out.extend(self._decode(data))
        self._heartbeat(now_s)
        return out

    def close(self) -> None:
        self._sock.close()
        super().close()


class FakeLink(_CodecLink):
    """An in-memory link: tests inject vehicle messages and read what was sent.

    Both directions go through real MAVLink 2 framing, so field types, scaling
    and source ids look exactly as they would on the wire.
    """

    description = "fake://vehicle"

    def __init__(
        self,
        tlog: FrameLog | None = None,
        vehicle_sysid: int = 1,
        signing: GcsSigning | None = None,
    ) -> None:
        super().__init__(tlog, signing)
        self._vehicle = mavlink.MAVLink(_Sink(self._queue_incoming), vehicle_sysid, 1)
        self._sent_parser = mavlink.MAVLink(None)
        self._incoming: list[bytes] = []
        self.sent: list[Msg] = []

    def _queue_incoming(self, frame: bytes) -> None:
        self._incoming.append(frame)

    def inject(self, msg: Msg, sysid: int | None = None, compid: int = 1) -> None:
        """Queue ``msg`` as if the vehicle had sent it."""
        if sysid is not None:
            self._vehicle.srcSystem = sysid
        self._vehicle.srcComponent = compid
        self._vehicle.send(msg)

    def _transmit(self, frame: bytes) -> bool:
        msgs = self._sent_parser.parse_buffer(frame) or []
        self.sent.extend(msgs)
        return True

    def poll(self, now_s: float, timeout_s: float = 0.0) -> list[Msg]:
        data, self._incoming = b"".join(self._incoming), []
        out = self._decode(data) if data else []
        self._heartbeat(now_s)
        return out

    def sent_of_type(self, kind: str) -> list[Msg]:
        return [m for m in self.sent if m.get_type() == kind]

    def clear_sent(self) -> None:
        self.sent.clear()
