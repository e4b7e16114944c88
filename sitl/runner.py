"""``sitl run``: the vehicle on UDP, paced against wall time.

The loop alternates between waiting for the next tick's wall deadline while
serving incoming datagrams, and one lockstep control tick followed by the
telemetry that fell due. Datagrams are applied at tick boundaries, on the
simulation clock.

Each datagram is also stamped with the *link clock* when it is read, and each tick
told the link clock's time, so client inputs age on the clock the clients send by
(``sitl.clock.default_link_clock``: wall time when paced, simulated time as fast as
possible). The vehicle never reads a clock itself.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Hashable

from sitl.clock import Pacer, default_link_clock, link_clock
from sitl.mavlink.tlog import LinkTlogs
from sitl.mavlink.transport import UdpTransport
from sitl.vehicle import SitlVehicle

log = logging.getLogger(__name__)

# Frames for one link leave together, several to a datagram: MAVSDK, pymavlink,
# QGroundControl and MAVProxy parse every frame of a datagram (they read UDP as a byte
# stream), and one sendto a link per tick instead of one per message is most of the
# transport's cost. 1400 bytes stays under a 1500-byte Ethernet MTU, so a datagram is
# never fragmented and a lost fragment never costs a whole batch.
MAX_DATAGRAM_BYTES = 1400


# When the loop does not wait between ticks (as fast as possible, or paced and behind
# schedule) a tick's 2-3 frames are ~100 bytes, and a sendto costs more than the rest of
# the tick: frames of consecutive ticks then share a datagram until it is full or the
# oldest frame has waited this long on the wall clock. A loop that is about to wait
# sends what it holds first, so a paced run still sends every tick's frames at once.
MAX_HOLD_WALL_S = 0.002


class _LinkBuffer:
    """Frames held for one link: whole frames, never split across datagrams."""

    __slots__ = ("addr", "data", "sid")

    def __init__(self, sid: str, addr: object) -> None:
        self.sid = sid
        self.addr = addr
        self.data = b""


class VehicleRunner:
    def __init__(
        self,
        vehicle: SitlVehicle,
        transport: UdpTransport,
        pacer: Pacer,
        tlog: LinkTlogs | None = None,
        link_clock_kind: str | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.transport = transport
        self.pacer = pacer
        self.tlog = tlog
        self.link_clock_kind = link_clock_kind or default_link_clock(pacer.speed)
        self.link_clock = link_clock(self.link_clock_kind, pacer, vehicle.clock)
        self.ticks = 0
        self.datagrams_in = 0
        self.datagrams_out = 0
        self._held: dict[Hashable, _LinkBuffer] = {}
        self._held_since_s: float | None = None  # wall time of the oldest frame held

    def _hold(self, frames: list[tuple[bytes, Hashable]], now_s: float) -> None:
        """Queue frames per link, in order; a datagram leaves when the next frame would
        not fit in it."""
        if not frames:
            return
        t_s = self.vehicle.t_s
        tlog = self.tlog
        held = self._held
        for data, peer in frames:
            if tlog is not None:
                tlog.sent(data, peer, t_s)  # a tlog record holds one frame
            buf = held.get(peer)
            if buf is None:
                sid, addr = peer  # type: ignore[misc]
                buf = held[peer] = _LinkBuffer(sid, addr)
            if len(buf.data) + len(data) > MAX_DATAGRAM_BYTES:
                self.transport.send(buf.data, buf.sid, buf.addr)  # type: ignore[arg-type]
                self.datagrams_out += 1
                buf.data = data
            else:
                buf.data += data
        if self._held_since_s is None:
            self._held_since_s = now_s

    def _flush(self) -> None:
        """Send everything held, one datagram per link."""
        if self._held_since_s is None:
            return
        send = self.transport.send
        for buf in self._held.values():
            if buf.data:
                send(buf.data, buf.sid, buf.addr)  # type: ignore[arg-type]
                self.datagrams_out += 1
                buf.data = b""
        self._held_since_s = None

    def _send(self, frames: list[tuple[bytes, Hashable]]) -> None:
        """Frames that leave now (replies), behind whatever was held for their links."""
        if frames:
            self._hold(frames, 0.0)
            self._flush()

    def _serve(self, timeout_s: float) -> None:
        for data, addr, sid, arrival_s in self.transport.poll_stamped(
            timeout_s, self.link_clock.now_s
        ):
            self.datagrams_in += 1
            peer = (sid, addr)
            if self.tlog is not None:
                self.tlog.received(data, peer, self.vehicle.t_s)
            self._send(self.vehicle.receive(data, peer, arrival_s))

    def run(
        self,
        duration_s: float | None = None,
        stop: threading.Event | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        v = self.vehicle
        for peer, profile in self.transport.default_links():
            v.mavlink.add_link(peer, profile, v.t_s)
        # SYSTEM_TIME's Unix time and the tlog stamps share one origin: the wall time at
        # which simulation time was what it is now.
        epoch_us = (
            self.tlog.epoch_us
            if self.tlog is not None
            else int(time.time() * 1e6) - int(v.t_s * 1e6)
        )
        v.mavlink.telemetry.unix_epoch_us = epoch_us
        t_end = None if duration_s is None else v.t_s + duration_s
        self.pacer.start(v.t_s)
        link_now = self.link_clock.now_s
        try:
            while (stop is None or not stop.is_set()) and (t_end is None or v.t_s < t_end):
                wait = self.pacer.wait_s(v.t_s)
                now = wall()
                if wait > 0.0 or (
                    self._held_since_s is not None and now - self._held_since_s >= MAX_HOLD_WALL_S
                ):
                    self._flush()
                deadline = now + wait
                self._serve(wait)
                while (remaining := deadline - wall()) > 0:
                    self._serve(remaining)
                v.step(link_now())
                self.ticks += 1
                self._hold(v.outgoing(link_now()), now)
        finally:
            self._flush()
