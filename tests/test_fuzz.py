"""Fuzzing the running vehicle: hostile datagrams on every socket while it hovers and flies.

``FuzzSource`` makes datagrams from a seeded ``numpy.random.Generator``: random bytes;
valid frames with bit flips; truncated, oversized and wrong-CRC frames; frames with a
forged signature block; and valid but absurd messages (NaN/inf/huge setpoints, random
COMMAND_LONGs, PARAM_SETs with random names and values, mission protocol out of order).
Everything comes from system id ``FUZZ_SYSID``, never the ground station's.

``safe=True`` (the hover case) keeps state-changing absurd messages to values the
vehicle must refuse (NaN/inf/out of range, unknown names and commands, other target
systems), so the position can be held to 0.5 m; ``safe=False`` (the mission case)
sends anything, including disarm and mode changes, and only no crash and a vehicle that
still answers are asserted. ``benchmarks/bench_fuzz.py`` runs the same source at 10^6.
Port offsets 23100-23199.
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavcommon.dialect import mavlink2 as mav
from sitl.params import PARAM_TABLE
from tests.conftest import SitlFactory, SitlProcess

PORT_OFFSET_BASE = 23100
FUZZ_SYSID = 77
GCS_SYSID = 245
WAIT_S = 30.0
HOLD_TOLERANCE_M = 0.5
TAKEOFF_ALT_M = 3.0

_BIG = (1e38, -1e38, 3.4e38, 1e9, -1e9)
_PARAM_NAMES = [p.name for p in PARAM_TABLE]


def _absurd(rng: np.random.Generator) -> float:
    """NaN, ±inf or a huge finite value: never acceptable as a setpoint."""
    return float(rng.choice([math.nan, math.inf, -math.inf, *_BIG]))


def _any_float(rng: np.random.Generator) -> float:
    k = rng.integers(4)
    if k == 0:
        return _absurd(rng)
    if k == 1:
        return float(rng.integers(-3, 300))
    return float(rng.normal(0.0, 1e3))


@dataclass
class FuzzSource:
    """Seeded hostile datagrams. ``next()`` returns one datagram; ``kinds`` counts them."""

    rng: np.random.Generator
    safe: bool = True
    target_sysid: int = 1
    kinds: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.enc = mav.MAVLink(None, srcSystem=FUZZ_SYSID, srcComponent=190)
        self._makers: list[tuple[str, Callable[[], bytes]]] = [
            ("random_bytes", self._random_bytes),
            ("bit_flips", self._bit_flips),
            ("truncated", self._truncated),
            ("oversized", self._oversized),
            ("wrong_crc", self._wrong_crc),
            ("forged_signature", self._forged_signature),
            ("absurd_setpoint", lambda: self._frame(self._absurd_setpoint())),
            ("random_command", lambda: self._frame(self._random_command())),
            ("random_param_set", lambda: self._frame(self._random_param_set())),
            ("mission_out_of_order", lambda: self._frame(self._mission_message())),
            ("bad_manual", lambda: self._frame(self._manual())),
        ]

    def next(self) -> bytes:
        name, make = self._makers[int(self.rng.integers(len(self._makers)))]
        self.kinds[name] = self.kinds.get(name, 0) + 1
        return make()

    # -- raw damage ----------------------------------------------------------------------

    def _frame(self, msg: Any) -> bytes:
        self.enc.seq = int(self.rng.integers(256))
        return msg.pack(self.enc)

    def _valid(self) -> bytes:
        msg = [
            self._absurd_setpoint,
            self._random_command,
            self._random_param_set,
            self._mission_message,
            self._manual,
            self._harmless,
        ][int(self.rng.integers(6))]()
        return self._frame(msg)

    def _random_bytes(self) -> bytes:
        n = int(self.rng.integers(0, 300))
        data = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        if n and self.rng.random() < 0.5:
            data[0] = int(self.rng.choice([0xFD, 0xFE]))  # looks like a frame start
        return bytes(data)

    def _bit_flips(self) -> bytes:
        data = bytearray(self._valid())
        for _ in range(int(self.rng.integers(1, 9))):
            i = int(self.rng.integers(len(data)))
            data[i] ^= 1 << int(self.rng.integers(8))
        return bytes(data)

    def _truncated(self) -> bytes:
        data = self._valid()
        return data[: int(self.rng.integers(0, len(data)))]

    def _oversized(self) -> bytes:
        k = int(self.rng.integers(3))
        if k == 0:  # many frames and junk in one datagram
            parts = [self._valid() for _ in range(int(self.rng.integers(2, 40)))]
            return b"".join(parts) + self._random_bytes()
        if k == 1:  # the length byte claims more payload than there is
            data = bytearray(self._valid())
            data[1] = int(self.rng.integers(data[1], 256))
            return bytes(data)
        return bytes(self.rng.integers(0, 256, int(self.rng.integers(2000, 9000)), dtype=np.uint8))

    def _wrong_crc(self) -> bytes:
        data = bytearray(self._valid())
        data[-1] ^= int(self.rng.integers(1, 256))
        return bytes(data)

    def _forged_signature(self) -> bytes:
        data = bytearray(self._valid())
        data[2] |= 0x01  # incompat flag SIGNED, then 13 random bytes as the block
        return bytes(data) + self.rng.integers(0, 256, 13, dtype=np.uint8).tobytes()

    # -- valid but absurd ----------------------------------------------------------------

    def _harmless(self) -> Any:
        return [
            mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
            mav.MAVLink_param_request_read_message(self.target_sysid, 1, b"NOPE", -1),
            mav.MAVLink_ping_message(int(self.rng.integers(2**32)), 0, 0, 0),
            mav.MAVLink_mission_request_list_message(self.target_sysid, 1, 0),
        ][int(self.rng.integers(4))]

    def _absurd_setpoint(self) -> Any:
        r = self.rng
        f = [_absurd(r) if r.random() < 0.7 else float(r.normal()) for _ in range(12)]
        tgt = self.target_sysid
        k = int(r.integers(3))
        if k == 0:
            mask = int(r.choice([2552, 2503, 2496, 2048, 3135, 1479, int(r.integers(65536))]))
            frame = int(r.choice([1, 7, 8, 9, 12, int(r.integers(256))]))
            return mav.MAVLink_set_position_target_local_ned_message(
                0, tgt, 1, frame, mask, *f[:11]
            )
        if k == 1:
            lat, lon = (int(r.integers(-(2**31), 2**31)) for _ in range(2))
            return mav.MAVLink_set_position_target_global_int_message(
                0, tgt, 1, int(r.choice([5, 6, 11, 0])), int(r.integers(65536)), lat, lon, *f[:9]
            )
        q = [_absurd(r) if r.random() < 0.5 else float(r.normal()) for _ in range(4)]
        if self.safe and all(math.isfinite(v) and abs(v) < 1e6 for v in q):
            q[0] = math.nan
        return mav.MAVLink_set_attitude_target_message(
            0,
            tgt,
            1,
            int(r.choice([7, 128, int(r.integers(256))])),
            q,
            f[0],
            f[1],
            f[2],
            _absurd(r),
        )

    def _random_command(self) -> Any:
        r = self.rng
        cmd = int(
            r.choice(
                [
                    400,
                    22,
                    21,
                    20,
                    176,
                    192,
                    178,
                    185,
                    300,
                    224,
                    511,
                    512,
                    520,
                    410,
                    int(r.integers(65536)),
                ]
            )
        )
        params = [_any_float(r) for _ in range(7)]
        target = int(r.choice([0, self.target_sysid, int(r.integers(256))]))
        if self.safe:
            # Only what must be refused: other systems, unknown commands, or NaN/inf/huge
            # in the first parameter (every state-changing command reads p1 or refuses it).
            k = int(r.integers(3))
            if k == 0:
                target = int(r.integers(2, 256)) if self.target_sysid == 1 else 1
            elif k == 1:
                cmd = int(r.integers(40_000, 50_000))  # no MAV_CMD lives there
            else:
                cmd = int(r.choice([511, 512, 520, 410]))  # requests: read only
        if r.random() < 0.5:
            return mav.MAVLink_command_long_message(
                target,
                int(r.integers(256)) if r.random() < 0.2 else 1,
                cmd,
                int(r.integers(256)),
                *params,
            )
        x, y = (int(r.integers(-(2**31), 2**31)) for _ in range(2))
        return mav.MAVLink_command_int_message(
            target,
            1,
            int(r.integers(20)),
            cmd,
            0,
            0,
            params[0],
            params[1],
            params[2],
            params[3],
            x,
            y,
            params[6],
        )

    def _random_param_set(self) -> Any:
        r = self.rng
        if r.random() < 0.5:
            name = bytes(r.integers(33, 127, int(r.integers(1, 17)), dtype=np.uint8))
            value = _any_float(r)
        else:
            name = str(r.choice(_PARAM_NAMES)).encode()
            value = _absurd(r) if self.safe else _any_float(r)
        ptype = int(
            r.choice([mav.MAV_PARAM_TYPE_REAL32, mav.MAV_PARAM_TYPE_INT32, int(r.integers(12))])
        )
        return mav.MAVLink_param_set_message(self.target_sysid, 1, name, value, ptype)

    def _mission_message(self) -> Any:
        r = self.rng
        tgt = self.target_sysid
        seq = int(r.integers(0, 70_000)) & 0xFFFF
        k = int(r.integers(6 if not self.safe else 5))
        if k == 0:
            cmd = int(r.choice([16, 22, 21, 20, 178, 93, int(r.integers(65536))]))
            return mav.MAVLink_mission_item_int_message(
                tgt,
                1,
                seq,
                int(r.integers(20)),
                cmd,
                0,
                int(r.integers(3)),
                _any_float(r),
                _any_float(r),
                _any_float(r),
                _any_float(r),
                int(r.integers(-(2**31), 2**31)),
                int(r.integers(-(2**31), 2**31)),
                _any_float(r),
                int(r.integers(3)),
            )
        if k == 1:
            return mav.MAVLink_mission_ack_message(tgt, 1, int(r.integers(256)), int(r.integers(3)))
        if k == 2:
            return mav.MAVLink_mission_request_int_message(tgt, 1, seq, int(r.integers(3)))
        if k == 3:
            return mav.MAVLink_mission_count_message(
                tgt, 1, int(r.integers(0, 65536)), int(r.integers(256))
            )
        if k == 4:
            return mav.MAVLink_mission_set_current_message(tgt, 1, seq)
        return mav.MAVLink_mission_clear_all_message(tgt, 1, int(r.integers(256)))

    def _manual(self) -> Any:
        r = self.rng
        vals = [int(r.integers(-32768, 32768)) for _ in range(4)]
        if self.safe:
            vals[int(r.integers(4))] = int(r.choice([-32768, 32767, 1500, -1500]))
        return mav.MAVLink_manual_control_message(
            int(r.choice([0, self.target_sysid])),
            vals[0],
            vals[1],
            vals[2],
            vals[3],
            int(r.integers(65536)),
        )


# -- the vehicle side of the test ----------------------------------------------------------


class Telemetry:
    """Reads the vehicle's GCS stream in a thread: positions, heartbeats, and a request queue."""

    def __init__(self, sp: SitlProcess) -> None:
        if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", None) != "2.0":
            mavutil.set_dialect("common")
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{sp.gcs_port}", source_system=GCS_SYSID, source_component=190
        )
        self.lock = threading.Lock()
        self.positions: list[tuple[float, float, float, float]] = []  # wall t, x, y, z
        self.heartbeat: Any = None
        self.prearm_ok = False  # SYS_STATUS's pre-arm bit: ready to arm
        self.seen: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != 1:
                continue
            kind = m.get_type()
            with self.lock:
                if kind == "LOCAL_POSITION_NED":
                    self.positions.append((time.monotonic(), m.x, m.y, m.z))
                elif kind == "HEARTBEAT":
                    self.heartbeat = m
                elif kind == "SYS_STATUS":
                    health = m.onboard_control_sensors_health
                    self.prearm_ok = bool(health & mav.MAV_SYS_STATUS_PREARM_CHECK)
                elif kind in (
                    "COMMAND_ACK",
                    "PARAM_VALUE",
                    "MISSION_ACK",
                    "MISSION_REQUEST_INT",
                    "STATUSTEXT",
                    "MISSION_CURRENT",
                ):
                    self.seen.append(m)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()

    def wait_for(self, pred: Callable[[Any], bool], timeout_s: float = WAIT_S) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                for m in self.seen:
                    if pred(m):
                        self.seen.remove(m)
                        return m
            time.sleep(0.02)
        return None

    def wait_position(
        self,
        pred: Callable[[tuple[float, float, float]], bool],
        what: str,
        timeout_s: float = WAIT_S,
    ) -> None:
        deadline = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < deadline:
            with self.lock:
                last = self.positions[-1][1:] if self.positions else None
            if last is not None and pred(last):
                return
            time.sleep(0.05)
        raise AssertionError(f"{what} not reached within {timeout_s} s (last {last})")

    def command(self, cmd: int, *p: float) -> Any:
        params = list(p) + [0.0] * (7 - len(p))
        with self.lock:
            self.seen = [m for m in self.seen if m.get_type() != "COMMAND_ACK"]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *params)
        return self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 10.0)


@dataclass
class StormResult:
    sent: int
    wall_s: float
    kinds: dict[str, int]
    replies: int  # datagrams the vehicle sent back to the fuzzer: proof it read them


def storm(
    sp: SitlProcess, source: FuzzSource, datagrams: int, burst: int = 40, pause_s: float = 0.004
) -> StormResult:
    """Send ``datagrams`` to both vehicle sockets, in bursts so the socket buffers keep up."""
    targets = [("127.0.0.1", sp.gcs_listen_port), ("127.0.0.1", sp.api_listen_port)]
    t0 = time.monotonic()
    sent = replies = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while sent < datagrams:
            for _ in range(min(burst, datagrams - sent)):
                data = source.next()
                # OSError: a datagram over the loopback MTU, or ICMP from a previous send.
                with contextlib.suppress(OSError):
                    s.sendto(data, targets[sent % 2])
                sent += 1
            time.sleep(pause_s)
            replies += _drain(s)
        wall_s = time.monotonic() - t0
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            replies += _drain(s)
            time.sleep(0.02)
    return StormResult(sent, wall_s, dict(source.kinds), replies)


def _drain(s: socket.socket) -> int:
    n = 0
    s.setblocking(False)
    while True:
        try:
            s.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return n
        except OSError:  # ICMP port unreachable surfaced on this socket
            continue
        n += 1


def assert_no_crash(sp: SitlProcess) -> None:
    assert sp.alive(), "\n".join(sp.output[-30:])
    bad = [ln for ln in sp.output if "Traceback" in ln or " ERROR " in ln or " CRITICAL " in ln]
    assert not bad, "\n".join(sp.output[-40:])


def assert_still_answers(tm: Telemetry) -> None:
    tm.conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    pv = tm.wait_for(
        lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 10.0
    )
    assert pv is not None, "PARAM_REQUEST_READ not answered after the storm"
    ack = tm.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def take_off(tm: Telemetry) -> None:
    tm.wait_position(lambda p: True, "telemetry")
    # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit (the navigation
    # filter has converged).
    deadline = time.monotonic() + WAIT_S
    while not tm.prearm_ok:
        assert time.monotonic() < deadline, "never ready to arm"
        time.sleep(0.05)
    ack = tm.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    ack = tm.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, ack
    tm.wait_position(lambda p: p[2] < -(TAKEOFF_ALT_M - 0.1), "take-off altitude")


@pytest.fixture
def vehicle(sitl_factory: SitlFactory) -> Iterator[tuple[SitlProcess, Telemetry]]:
    sp = sitl_factory(speed=4.0, params={"MIS_TAKEOFF_ALT": TAKEOFF_ALT_M})
    tm = Telemetry(sp)
    try:
        yield sp, tm
    finally:
        tm.close()


def test_fuzz_during_hover_holds_position_and_keeps_answering(vehicle):
    sp, tm = vehicle
    take_off(tm)
    time.sleep(2.0)  # settle: 8 s simulated at x4
    with tm.lock:
        p0 = np.array(tm.positions[-1][1:])
        n0 = len(tm.positions)
    result = storm(sp, FuzzSource(np.random.default_rng(1), safe=True), 6000)
    time.sleep(0.5)
    with tm.lock:
        during = np.array([p[1:] for p in tm.positions[n0:]])
        hb = tm.heartbeat
    assert len(during) > 100, "telemetry kept flowing during the storm"
    assert result.replies > 0, "the vehicle answered some of the fuzz (so it read it)"
    deviation_m = float(np.max(np.linalg.norm(during - p0, axis=1)))
    print(
        f"hover fuzz: {result.sent} datagrams in {result.wall_s:.1f} s, max deviation "
        f"{deviation_m:.4f} m over {len(during)} positions, {result.replies} replies"
    )
    assert deviation_m < HOLD_TOLERANCE_M, f"drifted {deviation_m:.3f} m ({result.kinds})"
    assert hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert_no_crash(sp)
    assert_still_answers(tm)


def _upload_square_mission(tm: Telemetry, side_m: float = 8.0) -> None:
    lat0, lon0 = 47.397742, 8.545594
    dlat = side_m / 111_320.0
    dlon = side_m / (111_320.0 * math.cos(math.radians(lat0)))
    corners = [(dlat, 0.0), (dlat, dlon), (0.0, dlon), (0.0, 0.0)]
    c = tm.conn.mav
    c.mission_count_send(1, 1, len(corners), 0)
    for seq, (a, b) in enumerate(corners):
        req = tm.wait_for(lambda m, s=seq: m.get_type() == "MISSION_REQUEST_INT" and m.seq == s, 10)
        assert req is not None, f"mission item {seq} not requested"
        c.mission_item_int_send(
            1,
            1,
            seq,
            6,
            16,
            int(seq == 0),
            1,
            0,
            0.5,
            0,
            math.nan,
            int((lat0 + a) * 1e7),
            int((lon0 + b) * 1e7),
            TAKEOFF_ALT_M,
            0,
        )
    ack = tm.wait_for(lambda m: m.get_type() == "MISSION_ACK", 10)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED


def test_unrestricted_fuzz_during_a_mission_never_crashes_the_vehicle(vehicle):
    sp, tm = vehicle
    take_off(tm)
    _upload_square_mission(tm)
    ack = tm.command(mav.MAV_CMD_MISSION_START, 0, 0)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    result = storm(sp, FuzzSource(np.random.default_rng(2), safe=False), 6000)
    assert result.sent == 6000 and result.replies > 0
    time.sleep(0.5)
    assert_no_crash(sp)
    assert_still_answers(tm)


def test_source_is_deterministic_and_covers_every_kind():
    a = FuzzSource(np.random.default_rng(5))
    b = FuzzSource(np.random.default_rng(5))
    assert [a.next() for _ in range(500)] == [b.next() for _ in range(500)]
    assert len(a.kinds) == 11
