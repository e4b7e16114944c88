"""Many vehicles on one ground-station link: a ``GcsClient`` per system id.

A PX4 swarm sends every vehicle's ground-station traffic to one port (14550), each
vehicle from a socket of its own. ``FleetLink`` is that port: it remembers the address
each system id speaks from and sends a message carrying a ``target_system`` to that
address alone (a message for everyone, such as the ground station's heartbeat, goes to
all). ``Fleet`` reads the link, hands each system's messages to that system's own
``GcsClient`` (model, command and parameter services, missions, trajectories: all the
single-vehicle ground station does), keeps one of them selected, and sends commands to
the selected vehicle or to all.

Positions are put in one frame, the selected vehicle's local NED frame: each vehicle's
local position is taken relative to its own home, and the homes are placed by their
latitude and longitude about the selected vehicle's home. A trajectory flown by every
vehicle is flown in each vehicle's own local frame, so the fleet flies it in formation,
each copy offset by that vehicle's spawn position.

Pure of viser; thread-safe as ``GcsClient`` is (one lock for the fleet's bookkeeping,
each client's own for its state).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs.client import EARTH_RADIUS_M, GcsClient
from gcs.commands import Request
from gcs.link import GCS_SYSID, Endpoint, FrameLog, Link, UdpLink
from gcs.param_meta import ParamMetadata
from gcs.tlog import ConnectionLog
from gcs.vehicle_model import VehicleModel
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.tlog import LINK_RECEIVED, LINK_SENT

Msg = Any
# Beyond system id 254 there is nothing to address (255 is the ground station's).
MAX_SYSTEMS = 254


class FleetError(ValueError):
    """A fleet request that names no vehicle it knows, with the ones it does."""


class FleetLink(UdpLink):
    """One UDP socket shared by many vehicles, each answered on its own address.

    ``UdpLink`` answers whoever spoke last, which on a shared port is a different
    vehicle every datagram; a command addressed to system 3 sent to system 1's socket
    is (rightly) ignored there. Here every source system id keeps its own address.
    """

    def __init__(self, endpoint: Endpoint | str, tlog: FrameLog | None = None) -> None:
        super().__init__(endpoint, tlog)
        self.peers: dict[int, tuple[str, int]] = {}
        # Each vehicle's own tlog, by system id: gets the frames sent to that vehicle
        # (and those sent to all).
        self.system_logs: dict[int, FrameLog] = {}
        self._route: int = 0

    def send(self, msg: Msg) -> None:
        self._route = int(getattr(msg, "target_system", 0) or 0)
        try:
            super().send(msg)
        finally:
            self._route = 0

    def _can_send(self) -> bool:
        return bool(self.peers) or self.peer is not None

    def _write_frame(self, frame: bytes) -> None:
        sent_before = self.frames_sent
        super()._write_frame(frame)
        if self.frames_sent == sent_before:
            return
        log = self.system_logs.get(self._route)
        for target in [log] if log is not None else self.system_logs.values():
            target.write(frame, LINK_SENT)

    def _transmit(self, frame: bytes) -> bool:
        addr = self.peers.get(self._route)
        if addr is not None:
            targets = [addr]
        elif self.peers:
            # Broadcast, or a system not heard yet: every vehicle filters by target itself.
            targets = list(dict.fromkeys(self.peers.values()))
        elif self.peer is not None:
            targets = [self.peer]
        else:
            return False
        sent = False
        for a in targets:
            try:
                self._sock.sendto(frame, a)
                sent = True
            except OSError:
                continue  # that vehicle is gone (ICMP unreachable); the others still get it
        return sent

    def poll(self, now_s: float, timeout_s: float = 0.0) -> list[Msg]:
        out: list[Msg] = []
        for data, addr in self._datagrams(timeout_s):
            msgs = self._decode(data)
            for m in msgs:
                src = m.get_srcSystem()
                if src != GCS_SYSID:
                    self.peers[src] = addr
            out.extend(msgs)
        self._heartbeat(now_s)
        return out


class _SystemLink:
    """One vehicle's view of the shared link: sends go out on it, reads come from the
    fleet, which has already sorted the link's messages by system id."""

    def __init__(self, parent: Link, sysid: int | None) -> None:
        self._parent = parent
        self.sysid = sysid
        self.description = (
            parent.description if sysid is None else f"{parent.description} system {sysid}"
        )
        self.tlog: FrameLog | None = None
        self.inbox: list[Msg] = []

    def send(self, msg: Msg) -> None:
        self._parent.send(msg)

    def poll(self, now_s: float, timeout_s: float = 0.0) -> list[Msg]:
        out, self.inbox = self.inbox, []
        return out

    def close(self) -> None:
        self.inbox.clear()


def _is_autopilot_heartbeat(m: Msg) -> bool:
    return (
        m.get_type() == "HEARTBEAT"
        and m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
        and m.type != mavlink.MAV_TYPE_GCS
        and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        and 1 <= m.get_srcSystem() <= MAX_SYSTEMS
    )


@dataclass(frozen=True, slots=True)
class FleetRow:
    """One line of the compact list."""

    sysid: int
    mode: str
    armed: bool
    battery_pct: float
    rel_alt_m: float
    connected: bool
    link_quality_pct: float
    selected: bool

    @property
    def link_text(self) -> str:
        if not self.connected:
            return "lost"
        q = self.link_quality_pct
        return "ok" if math.isnan(q) else f"{q:.0f}%"


@dataclass(frozen=True, slots=True)
class FleetPoses:
    """Every vehicle at once, in the fleet frame (the selected vehicle's local NED)."""

    sysids: np.ndarray  # (n,) int
    pos_ned_m: np.ndarray  # (n, 3), NaN rows for vehicles without a position yet
    q_wxyz: np.ndarray  # (n, 4), FRD body to NED
    selected: np.ndarray  # (n,) bool


Target = int | str  # a system id, "selected" or "all"


class Fleet:
    """Every vehicle seen on one link, each with its own ``GcsClient``."""

    def __init__(
        self,
        link: Link,
        clock: Callable[[], float] = time.monotonic,
        plot_window_s: float = 60.0,
        param_meta: ParamMetadata | None = None,
        log_folder: Path | None = None,
        wall_clock_s: Callable[[], float] = time.time,
    ) -> None:
        self.link = link
        self.clock = clock
        self.log_folder = log_folder
        self.wall_clock_s = wall_clock_s
        self.plot_window_s = plot_window_s
        self.param_meta = param_meta
        self.lock = threading.RLock()
        self.clients: dict[int, GcsClient] = {}
        self._links: dict[int, _SystemLink] = {}
        self._selected: int | None = None
        self._params_asked: set[int] = set()
        # What the page shows before any vehicle is heard: a client nothing reaches.
        self.placeholder = GcsClient(_SystemLink(link, None), clock, plot_window_s=plot_window_s)
        self.listeners: list[Callable[[int], None]] = []  # called with each new system id
        self.selection_serial = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # -- loop --------------------------------------------------------------------------

    def step(self, timeout_s: float = 0.0) -> list[Msg]:
        msgs = self.link.poll(self.clock(), timeout_s)
        with self.lock:
            for m in msgs:
                sub = self._links.get(m.get_srcSystem())
                if sub is None:
                    if not _is_autopilot_heartbeat(m):
                        continue
                    sub = self._add(m.get_srcSystem())
                sub.inbox.append(m)
                if sub.tlog is not None:
                    sub.tlog.write(bytes(m.get_msgbuf()), LINK_RECEIVED)
            clients = list(self.clients.values())
        for c in clients:
            c.step()
        return msgs

    def _add(self, sysid: int) -> _SystemLink:
        sub = _SystemLink(self.link, sysid)
        # One tlog per vehicle, named by its system id as a single vehicle's is.
        log = None if self.log_folder is None else ConnectionLog(self.log_folder, self.wall_clock_s)
        client = GcsClient(
            sub,
            self.clock,
            log=log,
            sysid=sysid,
            plot_window_s=self.plot_window_s,
            param_meta=self.param_meta,
        )
        if log is not None and isinstance(self.link, FleetLink):
            self.link.system_logs[sysid] = log
        # The parameter table (hundreds of values) is read for the selected vehicle only,
        # when it is selected: a hundred vehicles' tables at once would swamp the link.
        client._params_requested = True
        self._links[sysid] = sub
        self.clients = dict(sorted({**self.clients, sysid: client}.items()))
        if self._selected is None and self._select(sysid):
            client.refresh_params()  # nobody else holds the new client's lock yet
        for cb in self.listeners:
            cb(sysid)
        return sub

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gcs-fleet", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.step(timeout_s=0.01)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for c in self.clients.values():
            c.close()  # its tlog
        self.link.close()

    def log_paths(self) -> dict[int, Path]:
        """Each vehicle's tlog, once it has one."""
        with self.lock:
            logs = {s: c.log for s, c in self.clients.items()}
        return {s: log.path for s, log in logs.items() if log is not None and log.path is not None}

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

    # -- selection -----------------------------------------------------------------------

    @property
    def sysids(self) -> list[int]:
        with self.lock:
            return list(self.clients)

    @property
    def selected_sysid(self) -> int | None:
        return self._selected

    @property
    def selected(self) -> GcsClient:
        """The selected vehicle's client (the placeholder before any vehicle is heard)."""
        with self.lock:
            return self.placeholder if self._selected is None else self.clients[self._selected]

    def select(self, sysid: int) -> GcsClient:
        with self.lock:
            if sysid not in self.clients:
                raise FleetError(f"no vehicle with system id {sysid}; {self._known()}")
            ask = self._select(sysid)
            client = self.clients[sysid]
        # Outside the fleet's lock: the view takes a client's lock, then the fleet's.
        if ask:
            client.refresh_params()
        return client

    def _select(self, sysid: int) -> bool:
        """Select ``sysid``; True when its parameter table is still to be asked for."""
        if sysid == self._selected:
            return False
        self._selected = sysid
        self.selection_serial += 1
        if sysid in self._params_asked:
            return False
        self._params_asked.add(sysid)
        return True

    def _known(self) -> str:
        if not self.clients:
            return "no vehicle has been heard yet"
        return "known: " + ", ".join(str(s) for s in self.clients)

    def client(self, sysid: int) -> GcsClient:
        with self.lock:
            c = self.clients.get(sysid)
            if c is None:
                raise FleetError(f"no vehicle with system id {sysid}; {self._known()}")
            return c

    def targets(self, target: Target = "selected") -> list[GcsClient]:
        """The clients a command goes to: one system id, the selected one, or all."""
        with self.lock:
            if target == "all":
                return list(self.clients.values())
            if target == "selected":
                if self._selected is None:
                    raise FleetError("no vehicle selected: no vehicle has been heard yet")
                return [self.clients[self._selected]]
            if isinstance(target, int) and not isinstance(target, bool):
                return [self.client(target)]
            raise FleetError(f"send to a system id, 'selected' or 'all', not {target!r}")

    # -- commands ------------------------------------------------------------------------

    def command(
        self, run: Callable[[GcsClient], Request], target: Target = "selected"
    ) -> dict[int, Request]:
        """Run ``run`` on each target's client; the requests by system id."""
        clients = self.targets(target)
        return {c.model.sysid or 0: run(c) for c in clients}

    def do(self, action: str, target: Target = "selected", **kwargs: Any) -> dict[int, Request]:
        """An action by name (``GcsClient.do``: arm, disarm, kill, takeoff, land, rtl,
        hold) for the selected vehicle, one system id, or all."""
        return self.command(lambda c: c.do(action, **kwargs), target)

    # -- what the view shows -------------------------------------------------------------

    def rows(self) -> list[FleetRow]:
        with self.lock:
            clients = list(self.clients.items())
            selected = self._selected
        return [_row(sid, c.model, sid == selected) for sid, c in clients]

    def reference_home(self) -> tuple[float, float] | None:
        """The latitude and longitude of the fleet frame's origin: the selected vehicle's
        home, else the first home known."""
        with self.lock:
            order = list(self.clients.values())
            sel = self.clients.get(self._selected) if self._selected is not None else None
        for c in [sel, *order]:
            if c is not None and math.isfinite(c.model.home_lat_deg):
                return c.model.home_lat_deg, c.model.home_lon_deg
        return None

    def poses(self) -> FleetPoses:
        with self.lock:
            clients = list(self.clients.items())
            selected = self._selected
        ref = self.reference_home()
        # The selected vehicle's local frame, where the single-vehicle scene draws it: its
        # home need not sit at its local origin.
        sel = dict(clients).get(selected) if selected is not None else None
        origin_ned_m = np.zeros(3)
        if sel is not None and sel.model.home_ned_m is not None:
            origin_ned_m = np.asarray(sel.model.home_ned_m, dtype=float)
        n = len(clients)
        pos = np.full((n, 3), np.nan)
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        for i, (_, c) in enumerate(clients):
            m = c.model
            pos[i] = world_ned_m(m, ref) + origin_ned_m
            q[i] = m.q_wxyz
        return FleetPoses(
            np.array([s for s, _ in clients], dtype=int),
            pos,
            q,
            np.array([s == selected for s, _ in clients], dtype=bool),
        )


def world_ned_m(model: VehicleModel, ref_lat_lon_deg: tuple[float, float] | None) -> np.ndarray:
    """The vehicle's position in the fleet frame: its home placed by latitude and
    longitude about the reference (a flat earth: centimetres over a swarm's extent),
    plus its local position relative to that home."""
    local = np.asarray(model.pos_ned_m, dtype=float)
    home_local = model.home_ned_m if model.home_ned_m is not None else np.zeros(3)
    if ref_lat_lon_deg is None or not math.isfinite(model.home_lat_deg):
        return local - home_local
    lat0, lon0 = ref_lat_lon_deg
    d_n = math.radians(model.home_lat_deg - lat0) * EARTH_RADIUS_M
    d_e = math.radians(model.home_lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return local - home_local + np.array([d_n, d_e, 0.0])


def _row(sysid: int, m: VehicleModel, selected: bool) -> FleetRow:
    alt = m.rel_alt_m
    if not math.isfinite(alt) and math.isfinite(float(m.pos_ned_m[2])):
        alt = -float(m.pos_ned_m[2])
    return FleetRow(
        sysid, m.mode, m.armed, m.battery_pct, alt, m.connected, m.link_quality_pct, selected
    )


__all__ = [
    "Fleet",
    "FleetError",
    "FleetLink",
    "FleetPoses",
    "FleetRow",
    "world_ned_m",
]
