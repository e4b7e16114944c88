"""``sitl run --count N``: a swarm of complete vehicles in one lockstep loop.

Each member is the same ``SitlVehicle`` that ``sitl run`` flies, with its own
autopilot, parameters, missions, failsafes, tlog, ULog and MAVLink identity, on the
UDP sockets ``sitl run --instance i`` would open. The members share one pacer and are
stepped one after another each tick, so at any instant they all sit at the same
simulated time; a datagram for one is applied to that one only.

Ports follow PX4's multi-vehicle SITL (``px4-rc.mavlink``): instance i has system id
i + 1, binds 18570+i (ground-station link) and 14580+i (API link), sends its
ground-station link to the shared 14550 and its API link to 14540+i, except that
instances past 9 all send their API link to 14549, which keeps the API links off the
ground station's 14550 as PX4 does.

``--workers W`` splits the members into W contiguous slices, each run by a process of
its own with exactly the ports and identities it would have in one process; only the
collision check stays within a slice.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import multiprocessing as mp
import queue
import selectors
import signal
import threading
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavcommon.severity import Severity
from sitl.clock import Clock, Pacer, default_link_clock, link_clock
from sitl.downwash import DownwashModel
from sitl.geo import ned_to_geo
from sitl.mavlink.tlog import LinkTlogs
from sitl.mavlink.transport import SOCKET_API, SOCKET_GCS, UdpPorts, UdpTransport
from sitl.plant import I_POS
from sitl.vehicle import DEFAULT_HOME, SitlVehicle, VehicleConfig
from sitl.vehicle_api import GeoPoint

log = logging.getLogger(__name__)

MAX_INSTANCE = 253  # system id 1..254; 255 is the ground station's by convention
SPAWN_PATTERNS = ("line", "grid", "circle")
# PX4's sitl_multiple_run.sh spawns Gazebo model N at y = 3 N m.
DEFAULT_SPACING_M = 3.0
# The default airframe spans ~0.62 m tip to tip (0.185 m arms, 0.127 m propellers), so
# two of them touch rotors below that; one metre leaves the margin a swarm keeps.
COLLISION_DISTANCE_M = 1.0
# A pair is reported again only after it has separated past this factor of the distance.
COLLISION_REARM_FACTOR = 1.5
COLLISION_CHECK_PERIOD_TICKS = 25  # 10 Hz at the 250 Hz control tick
READY_TIMEOUT_S = 120.0


class SwarmError(ValueError):
    """A swarm setting the vehicle refuses, with a message a user can act on."""


# --- spawn patterns ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Spawn:
    """Where member k stands relative to the swarm's home, in metres north and east."""

    pattern: str = "line"
    spacing_m: float = DEFAULT_SPACING_M

    @classmethod
    def parse(cls, text: str) -> Spawn:
        name, sep, spacing = text.partition(":")
        if name not in SPAWN_PATTERNS:
            raise SwarmError(
                f"spawn pattern {name!r} is not one of {', '.join(SPAWN_PATTERNS)} "
                "(as PATTERN or PATTERN:SPACING_M)"
            )
        if not sep:
            return cls(name)
        try:
            spacing_m = float(spacing)
        except ValueError:
            raise SwarmError(f"spawn spacing {spacing!r} is not a number of metres") from None
        if not (math.isfinite(spacing_m) and spacing_m > 0):
            raise SwarmError(f"spawn spacing must be a positive number of metres, got {spacing}")
        return cls(name, spacing_m)

    def offsets_ne_m(self, count: int) -> np.ndarray:
        """``(count, 2)`` north/east offsets; neighbours are ``spacing_m`` apart."""
        k = np.arange(count, dtype=float)
        s = self.spacing_m
        if self.pattern == "line":
            # Along north, as PX4's script lines its models up along the world's y (north).
            return np.column_stack([k * s, np.zeros(count)])
        if self.pattern == "grid":
            cols = max(1, math.ceil(math.sqrt(count)))
            return np.column_stack([(k // cols) * s, (k % cols) * s])
        if count == 1:
            return np.zeros((1, 2))
        # Circle around home, radius chosen so that the chord between neighbours is s.
        radius_m = s / (2.0 * math.sin(math.pi / count))
        angle = 2.0 * math.pi * k / count
        return np.column_stack([radius_m * np.cos(angle), radius_m * np.sin(angle)])

    def __str__(self) -> str:
        return f"{self.pattern}:{self.spacing_m:g}"


def spawn_homes(home: GeoPoint, spawn: Spawn, count: int) -> list[GeoPoint]:
    """Each member's home: the swarm's home moved by its spawn offset."""
    return [ned_to_geo((float(n), float(e), 0.0), home) for n, e in spawn.offsets_ne_m(count)]


# --- ports ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PortPlan:
    """The base ports of ``sitl run`` (PX4's), before the instance and offset are added."""

    port_offset: int = 0
    gcs_remote_port: int = 14550
    gcs_local_base: int = 18570
    api_remote_base: int = 14540
    api_local_base: int = 14580

    def for_instance(self, instance: int) -> UdpPorts:
        # UdpPorts applies PX4's rule for the API link past instance 9.
        return UdpPorts(
            instance=instance,
            port_offset=self.port_offset,
            gcs_remote_port=self.gcs_remote_port,
            gcs_local_base=self.gcs_local_base,
            api_remote_base=self.api_remote_base,
            api_local_base=self.api_local_base,
        )


# --- configuration -------------------------------------------------------------------------


@dataclass(frozen=True)
class SwarmConfig:
    """Everything a worker process needs to build its members (plain, picklable data)."""

    count: int
    instance_base: int = 0
    spawn: Spawn = Spawn()
    home: GeoPoint = DEFAULT_HOME
    seed: int = 0
    params: Mapping[str, float] = field(default_factory=dict)
    airframe: str | None = None
    speed: float | None = 1.0
    link_clock: str | None = None
    duration_s: float | None = None
    ports: PortPlan = PortPlan()
    log: Path | None = None
    log_links: str = "gcs"
    ulog_dir: Path | None = None
    ulog: bool = True
    signing_key: Path | None = None
    workers: int = 1
    collision_m: float = COLLISION_DISTANCE_M
    downwash: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.count <= MAX_INSTANCE + 1:
            raise SwarmError(f"--count must be 1..{MAX_INSTANCE + 1}, got {self.count}")
        last = self.instance_base + self.count - 1
        if self.instance_base < 0 or last > MAX_INSTANCE:
            raise SwarmError(
                f"instances {self.instance_base}..{last} do not fit system ids 1..254: "
                f"lower --instance-base or --count (at most {MAX_INSTANCE + 1 - self.count} "
                f"for --count {self.count})"
            )
        if not 1 <= self.workers <= self.count:
            raise SwarmError(f"--workers must be 1..{self.count} (one vehicle at least each)")
        if self.log is None and self.log_links != "gcs":
            raise SwarmError("--log-links needs --log FILE.tlog")
        # Each member binds ports on top of its instance: check them all before binding one.
        for i in (self.instance_base, last):
            try:
                self.ports.for_instance(i)
            except ValueError as exc:
                raise SwarmError(str(exc)) from None

    @property
    def instances(self) -> range:
        return range(self.instance_base, self.instance_base + self.count)

    def slices(self) -> list[range]:
        """Member indices of each worker: contiguous, sizes differing by one at most."""
        base, extra = divmod(self.count, self.workers)
        out, start = [], 0
        for w in range(self.workers):
            size = base + (1 if w < extra else 0)
            out.append(range(start, start + size))
            start += size
        return out

    def member_log(self, sysid: int) -> Path | None:
        """``swarm.tlog`` -> ``swarm.sys3.tlog``: one ground-station tlog per vehicle."""
        if self.log is None:
            return None
        return self.log.with_name(f"{self.log.stem}.sys{sysid}{self.log.suffix or '.tlog'}")

    def member_ulog_dir(self, sysid: int) -> Path:
        root = self.ulog_dir if self.ulog_dir is not None else Path("logs")
        return root / f"sys{sysid}"


# --- one member ----------------------------------------------------------------------------


@dataclass
class SwarmMember:
    """One vehicle of the swarm, its sockets and logs."""

    index: int
    vehicle: SitlVehicle
    transport: UdpTransport
    offset_ned_m: np.ndarray
    tlog: LinkTlogs | None = None
    recorder: object | None = None
    link_clock: Clock | None = None
    datagrams_in: int = 0

    @property
    def sysid(self) -> int:
        return self.vehicle.config.sysid

    def send(self, frames: list[tuple[bytes, Hashable]]) -> None:
        t_s = self.vehicle.t_s
        for data, peer in frames:
            sid, addr = peer  # type: ignore[misc]
            self.transport.send(data, sid, addr)
            if self.tlog is not None:
                self.tlog.sent(data, peer, t_s)

    def close(self) -> None:
        self.transport.close()
        if self.tlog is not None:
            self.tlog.close()
        close = getattr(self.recorder, "close", None)
        if close is not None:
            close()


def build_members(config: SwarmConfig, indices: Sequence[int]) -> list[SwarmMember]:
    """Build and bind the members ``indices``; on any failure close what was opened."""
    from controllers.airframe import DEFAULT_AIRFRAME, load_airframe

    airframe = DEFAULT_AIRFRAME if config.airframe is None else load_airframe(config.airframe)
    homes = spawn_homes(config.home, config.spawn, config.count)
    offsets = config.spawn.offsets_ne_m(config.count)
    key = None
    if config.signing_key is not None:
        from sitl.mavlink.signing import load_key

        key = load_key(config.signing_key)
    members: list[SwarmMember] = []
    try:
        for k in indices:
            instance = config.instance_base + k
            cfg = VehicleConfig(
                instance=instance,
                home=homes[k],
                # Distinct noise per vehicle, still fixed by the one --seed.
                seed=config.seed + instance,
                params=config.params,
                airframe=airframe,
            )
            signing = None
            if key is not None:
                from sitl.mavlink.signing import MavlinkSigning, unix_to_timestamp

                # Signing timestamps are wall time by the MAVLink spec, as in ``sitl run``.
                signing = MavlinkSigning(key, lambda: unix_to_timestamp(time.time()))
            vehicle = SitlVehicle(cfg, signing=signing)
            transport = UdpTransport(config.ports.for_instance(instance))
            member = SwarmMember(
                k, vehicle, transport, np.array([offsets[k][0], offsets[k][1], 0.0])
            )
            members.append(member)
            transport.open()
            log_path = config.member_log(cfg.sysid)
            if log_path is not None:
                try:
                    member.tlog = LinkTlogs(
                        log_path,
                        transport.gcs_link,
                        all_links=config.log_links == "all",
                        names={transport.api_link: "api"},
                    )
                except OSError as exc:
                    raise SwarmError(f"cannot open log {log_path}: {exc.strerror or exc}") from None
            if config.ulog:
                from sitl.ulog.recorder import FlightRecorder

                member.recorder = FlightRecorder(vehicle, config.member_ulog_dir(cfg.sysid))
    except BaseException:
        for m in members:
            m.close()
        raise
    return members


# --- the lockstep loop -------------------------------------------------------------------


@dataclass
class RunStats:
    vehicles: int
    sim_s: float
    wall_s: float
    cpu_s: float
    ticks: int

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


class CollisionMonitor:
    """Reports each pair of members that comes closer than ``distance_m`` (truth positions).

    A pair already that close when the check starts is taken as parked together and
    reported only after it has separated and closed in again.
    """

    def __init__(self, offsets_ned_m: np.ndarray, distance_m: float) -> None:
        self.offsets_ned_m = offsets_ned_m
        self.distance_m = distance_m
        n = len(offsets_ned_m)
        self._upper = np.triu(np.ones((n, n), dtype=bool), k=1)
        self._close: np.ndarray | None = None

    def check(self, pos_local_ned_m: np.ndarray) -> list[tuple[int, int, float]]:
        """Pairs (i, j, distance_m) that have just closed in, for positions ``(n, 3)``."""
        p = pos_local_ned_m + self.offsets_ned_m
        d_m = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1))
        close = (d_m < self.distance_m) & self._upper
        if self._close is None:
            self._close = close
            return []
        apart = d_m > self.distance_m * COLLISION_REARM_FACTOR
        new = close & ~self._close
        self._close = (self._close & ~apart) | close
        return [(int(i), int(j), float(d_m[i, j])) for i, j in zip(*np.nonzero(new), strict=True)]


class _WithDownwash:
    """A vehicle's environment plus the downwash force the swarm set for this tick."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.force_ned_n = np.zeros(3)

    def wrench(self, t_s: float, state: np.ndarray, **kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
        force, torque = self.inner.wrench(t_s, state, **kwargs)
        return force + self.force_ned_n, torque

    def air_velocity_ned_m_s(self, t_s: float) -> np.ndarray:
        return self.inner.air_velocity_ned_m_s(t_s)


class SwarmRunner:
    """Steps every member once per control tick, serving all their sockets in between."""

    def __init__(
        self,
        members: Sequence[SwarmMember],
        pacer: Pacer,
        link_clock_kind: str | None = None,
        collision_m: float | None = COLLISION_DISTANCE_M,
        downwash: DownwashModel | None = None,
    ) -> None:
        if not members:
            raise SwarmError("a swarm needs at least one vehicle")
        self.members = list(members)
        self.pacer = pacer
        self.link_clock_kind = link_clock_kind or default_link_clock(pacer.speed)
        for m in self.members:
            m.link_clock = link_clock(self.link_clock_kind, pacer, m.vehicle.clock)
        self.collisions = (
            None
            if collision_m is None or len(self.members) < 2
            else CollisionMonitor(np.array([m.offset_ned_m for m in self.members]), collision_m)
        )
        self.downwash = downwash if len(self.members) > 1 else None
        self._offsets_ned_m = np.array([m.offset_ned_m for m in self.members])
        self.downwash_ned_n = np.zeros((len(self.members), 3))
        self.ticks = 0
        self._links_open = False

    @property
    def t_s(self) -> float:
        return self.members[0].vehicle.t_s

    def _open_selector(self) -> selectors.BaseSelector:
        sel = selectors.DefaultSelector()
        for m in self.members:
            for sid in (SOCKET_GCS, SOCKET_API):
                sel.register(m.transport.fileno(sid), selectors.EVENT_READ, m)
        return sel

    def _serve(self, sel: selectors.BaseSelector, timeout_s: float) -> None:
        ready = {id(key.data): key.data for key, _ in sel.select(max(0.0, timeout_s))}
        for m in ready.values():
            v = m.vehicle
            clock = m.link_clock
            assert clock is not None
            for data, addr, sid, arrival_s in m.transport.poll_stamped(0.0, clock.now_s):
                m.datagrams_in += 1
                peer = (sid, addr)
                if m.tlog is not None:
                    m.tlog.received(data, peer, v.t_s)
                m.send(v.receive(data, peer, arrival_s))

    def positions_ned_m(self) -> np.ndarray:
        """True positions of all members in the swarm's frame (NED about the swarm home)."""
        return np.array([m.vehicle.state[I_POS] for m in self.members]) + self._offsets_ned_m

    def _apply_downwash(self) -> None:
        """Each member's downwash force for the coming tick, held by its environment."""
        model = self.downwash
        if model is None:
            return
        self.downwash_ned_n = model.forces_ned_n(self.positions_ned_m())
        for m, force in zip(self.members, self.downwash_ned_n, strict=True):
            sim = m.vehicle.sim
            env = sim.environment
            # A parameter change rebuilds the vehicle's environment: wrap the new one.
            if not isinstance(env, _WithDownwash) or env.inner is not m.vehicle.environment:
                env = _WithDownwash(m.vehicle.environment)
                sim.environment = env
            env.force_ned_n = force

    def _check_collisions(self) -> None:
        mon = self.collisions
        if mon is None:
            return
        pos = np.array([m.vehicle.state[I_POS] for m in self.members])
        for i, j, d_m in mon.check(pos):
            a, b = self.members[i], self.members[j]
            log.warning("collision: systems %d and %d %.2f m apart", a.sysid, b.sysid, d_m)
            for me, other in ((a, b), (b, a)):
                text = f"Collision warning: system {other.sysid} {d_m:.1f} m away"
                me.send(me.vehicle.mavlink.broadcast_text(Severity.WARNING, text))

    def open_links(self) -> None:
        """The links every member streams on before anyone talks to it (once)."""
        if self._links_open:
            return
        self._links_open = True
        epoch_us = int(time.time() * 1e6) - int(self.t_s * 1e6)
        for m in self.members:
            v = m.vehicle
            for peer, profile in m.transport.default_links():
                v.mavlink.add_link(peer, profile, v.t_s)
            # As in ``sitl run``: SYSTEM_TIME and the tlog stamps share one origin.
            v.mavlink.telemetry.unix_epoch_us = m.tlog.epoch_us if m.tlog is not None else epoch_us

    def run(
        self,
        duration_s: float | None = None,
        stop: threading.Event | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> RunStats:
        self.open_links()
        sel = self._open_selector()
        t0_s, wall0_s, cpu0_s = self.t_s, wall(), time.process_time()
        t_end = None if duration_s is None else t0_s + duration_s
        self.pacer.start(t0_s)
        try:
            while (stop is None or not stop.is_set()) and (t_end is None or self.t_s < t_end):
                wait = self.pacer.wait_s(self.t_s)
                deadline = wall() + wait
                self._serve(sel, wait)
                while (remaining := deadline - wall()) > 0:
                    self._serve(sel, remaining)
                self._apply_downwash()
                for m in self.members:
                    clock = m.link_clock
                    assert clock is not None
                    m.vehicle.step(clock.now_s())
                    m.send(m.vehicle.outgoing(clock.now_s()))
                self.ticks += 1
                if self.ticks % COLLISION_CHECK_PERIOD_TICKS == 0:
                    self._check_collisions()
        finally:
            sel.close()
        return RunStats(
            len(self.members),
            self.t_s - t0_s,
            wall() - wall0_s,
            time.process_time() - cpu0_s,
            self.ticks,
        )


# --- processes -----------------------------------------------------------------------------


def run_slice(
    config: SwarmConfig,
    indices: Sequence[int],
    stop: threading.Event,
    ready: Callable[[], None] = lambda: None,
) -> RunStats:
    """Build, bind and fly the members ``indices`` until ``stop`` or the duration ends."""
    members = build_members(config, indices)
    try:
        downwash = None
        if config.downwash:
            downwash = DownwashModel.for_airframe(members[0].vehicle.config.airframe)
        runner = SwarmRunner(
            members, Pacer(config.speed), config.link_clock, config.collision_m, downwash
        )
        ready()
        return runner.run(duration_s=config.duration_s, stop=stop)
    finally:
        for m in members:
            m.close()


def _worker_main(config: SwarmConfig, indices: Sequence[int], stop, reports) -> None:
    # The parent owns the terminal and forwards SIGINT/SIGTERM as the shared stop event.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stats = run_slice(config, indices, stop, lambda: reports.put(("ready", None)))
        reports.put(("done", dataclasses.astuple(stats)))
    except Exception as exc:  # reported to the parent as one line
        reports.put(("error", str(getattr(exc, "strerror", None) or exc)))


def run_swarm(
    config: SwarmConfig,
    stop: threading.Event,
    on_ready: Callable[[], None] = lambda: None,
) -> RunStats:
    """Fly the whole swarm, in this process or over ``config.workers`` processes."""
    if config.workers == 1:
        try:
            return run_slice(config, range(config.count), stop, on_ready)
        except OSError as exc:
            raise SwarmError(str(exc.strerror or exc)) from None
    ctx = mp.get_context("spawn")
    mp_stop = ctx.Event()
    reports = ctx.Queue()
    procs = [
        ctx.Process(
            target=_worker_main,
            args=(config, list(s), mp_stop, reports),
            name=f"sitl-swarm-{w}",
            daemon=True,
        )
        for w, s in enumerate(config.slices())
    ]
    for p in procs:
        p.start()
    results: list[tuple] = []
    try:
        ready = 0
        deadline = time.monotonic() + READY_TIMEOUT_S
        while ready < len(procs):
            kind, value = _next_report(reports, deadline, procs, stop, mp_stop)
            if kind == "error":
                raise SwarmError(value)
            if kind == "ready":
                ready += 1
            else:
                results.append(value)
        on_ready()
        while len(results) < len(procs):
            if stop.is_set():
                mp_stop.set()
            try:
                kind, value = reports.get(timeout=0.2)
            except queue.Empty:
                if not any(p.is_alive() for p in procs):
                    raise SwarmError("a swarm worker ended without a report") from None
                continue
            if kind == "error":
                raise SwarmError(value)
            results.append(value)
    finally:
        mp_stop.set()
        for p in procs:
            p.join(timeout=10.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5.0)
        reports.close()
    stats = [RunStats(*r) for r in results]
    # The workers' own loop figures: start-up (imports, binding) is not the swarm's speed.
    return RunStats(
        sum(s.vehicles for s in stats),
        min(s.sim_s for s in stats),
        max(s.wall_s for s in stats),
        sum(s.cpu_s for s in stats),
        min(s.ticks for s in stats),
    )


def _next_report(reports, deadline: float, procs, stop, mp_stop) -> tuple[str, Any]:
    while True:
        if stop.is_set():
            # Stopped while starting: the workers end their loops at once and report.
            mp_stop.set()
        left = deadline - time.monotonic()
        if left <= 0:
            raise SwarmError(f"swarm workers not ready within {READY_TIMEOUT_S:g} s")
        try:
            return reports.get(timeout=min(left, 0.2))
        except queue.Empty:
            if not any(p.is_alive() for p in procs):
                raise SwarmError("swarm workers ended before they were ready") from None


def describe(config: SwarmConfig) -> str:
    """The start-up line: identities and ports, first and last."""
    first, last = config.instances[0], config.instances[-1]
    p0, p1 = config.ports.for_instance(first), config.ports.for_instance(last)
    pace = "as fast as possible" if config.speed is None else f"x{config.speed:g}"
    workers = f" in {config.workers} processes" if config.workers > 1 else ""
    return (
        f"sitl: swarm of {config.count} vehicles{workers}, instances {first}..{last} "
        f"(sysid {first + 1}..{last + 1}) {pace}, spawn {config.spawn}; "
        f"GCS links {p0.gcs_local[1]}..{p1.gcs_local[1]} -> {p0.gcs_remote[1]}, "
        f"API links {p0.api_local[1]}..{p1.api_local[1]} -> {p0.api_remote[1]}..{p1.api_remote[1]}"
    )


__all__ = [
    "COLLISION_DISTANCE_M",
    "DEFAULT_SPACING_M",
    "SPAWN_PATTERNS",
    "CollisionMonitor",
    "PortPlan",
    "RunStats",
    "Spawn",
    "SwarmConfig",
    "SwarmError",
    "SwarmMember",
    "SwarmRunner",
    "build_members",
    "describe",
    "run_swarm",
    "spawn_homes",
]
