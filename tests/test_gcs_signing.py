"""Ground-station MAVLink 2 signing: key files, what the GCS sends, what it accepts,
and a real signed ``sitl run`` over UDP (same key flies; no key or another key is
refused with the vehicle's reason while telemetry still shows)."""

from __future__ import annotations

import hashlib
import itertools
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.client import GcsClient
from gcs.commands import Outcome
from gcs.link import FakeLink, UdpLink
from gcs.signing import GcsSigning
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.signing import (
    SIGNING_EPOCH_UNIX_S,
    SigningKeyError,
    load_key,
    parse_key,
    unix_to_timestamp,
)
from tests.conftest import SitlFactory

PORT_OFFSET_BASE = 23000
ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))
OTHER_KEY = bytes(range(100, 132))
T0_UNIX_S = 1_700_000_000.0


def _heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
    )


def _signature_block(frame: bytes) -> tuple[int, int, bytes]:
    lo, hi = struct.unpack("<IH", frame[-12:-6])
    return frame[-13], lo | (hi << 32), frame[-6:]


# -- key files ---------------------------------------------------------------------------


@given(key=st.binary(min_size=32, max_size=32), tail=st.sampled_from(["", "\n", "  \r\n"]))
@settings(max_examples=25, deadline=None)
def test_raw_and_hex_key_files_give_the_same_key(key: bytes, tail: str) -> None:
    assert parse_key(key) == key
    assert parse_key((key.hex() + tail).encode()) == key
    assert parse_key((key.hex().upper() + tail).encode()) == key


@given(size=st.integers(0, 200).filter(lambda n: n not in (32, 64)))
@settings(max_examples=25, deadline=None)
def test_key_of_another_size_is_refused_with_its_size(size: int) -> None:
    with pytest.raises(SigningKeyError, match=f"got {size} bytes"):
        parse_key(b"a" * size)


def test_missing_key_file_names_the_path(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match=r"nope\.key"):
        load_key(tmp_path / "nope.key")


def test_timestamp_epoch_is_2015_in_10_us_units() -> None:
    assert unix_to_timestamp(SIGNING_EPOCH_UNIX_S) == 0
    assert unix_to_timestamp(SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    assert unix_to_timestamp(0.0) == 0  # before the epoch: clamped, not negative


# -- what the GCS sends ------------------------------------------------------------------


def test_every_sent_frame_is_signed_with_the_key_and_link_id() -> None:
    link = FakeLink(signing=GcsSigning(KEY, link_id=7, now_unix_s=lambda: T0_UNIX_S))
    frames: list[bytes] = []
    link.tlog = _FrameList(frames)
    link.poll(0.0)  # heartbeat
    link.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert len(frames) == 2
    for frame in frames:
        assert frame[0] == 0xFD and frame[2] & 0x01, "MAVLink 2 with the signed flag"
        link_id, _, sig = _signature_block(frame)
        assert link_id == 7
        # Checked independently of gcs.signing: SHA-256(key + frame up to the signature).
        assert hashlib.sha256(KEY + frame[:-6]).digest()[:6] == sig


class _FrameList:
    def __init__(self, frames: list[bytes]) -> None:
        self.frames = frames

    def write(self, frame: bytes, link_id: int = 0) -> None:
        if link_id == 3:  # sent
            self.frames.append(frame)

    def close(self) -> None:
        pass


@given(steps_s=st.lists(st.floats(-3600.0, 3600.0), min_size=1, max_size=30))
@settings(max_examples=30, deadline=None)
def test_timestamps_increase_strictly_and_never_fall_behind_the_clock(steps_s) -> None:
    clock = [T0_UNIX_S]
    link = FakeLink(signing=GcsSigning(KEY, now_unix_s=lambda: clock[0]))
    frames: list[bytes] = []
    link.tlog = _FrameList(frames)
    stamps: list[int] = []
    for step in steps_s:
        clock[0] += step  # the wall clock may step back (NTP)
        for _ in range(3):
            link.send(_heartbeat())
            stamps.append(_signature_block(frames[-1])[1])
        assert stamps[-1] >= unix_to_timestamp(clock[0])
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_the_vehicle_side_verifier_accepts_the_gcs_frames() -> None:
    # Cross-check with the vehicle's own verifier (tests may use sitl; gcs/ does not).
    from sitl.mavlink.signing import MavlinkSigning, SigCheck

    clock = [T0_UNIX_S]
    link = FakeLink(signing=GcsSigning(KEY, now_unix_s=lambda: clock[0]))
    vehicle = MavlinkSigning(KEY, lambda: unix_to_timestamp(clock[0]))
    wrong = MavlinkSigning(OTHER_KEY, lambda: unix_to_timestamp(clock[0]))
    parser = mavlink.MAVLink(None)
    frames: list[bytes] = []
    link.tlog = _FrameList(frames)
    for _ in range(5):
        clock[0] += 3600.0  # an hour between commands
        link.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        msg = parser.parse_char(frames[-1])
        assert vehicle.verify(msg) is SigCheck.GOOD
        assert wrong.verify(msg) is SigCheck.BAD_SIGNATURE
        # A vehicle restarted just now takes it as a new stream: near its clock, not stale.
        restarted = MavlinkSigning(KEY, lambda: unix_to_timestamp(clock[0]))
        assert restarted.verify(msg) is SigCheck.GOOD


# -- what the GCS accepts ----------------------------------------------------------------


@pytest.mark.parametrize("vehicle_key", [None, KEY, OTHER_KEY])
def test_telemetry_is_accepted_signed_unsigned_or_with_another_key(vehicle_key) -> None:
    signing = GcsSigning(KEY, now_unix_s=lambda: T0_UNIX_S)
    link = FakeLink(signing=signing)
    if vehicle_key is not None:
        link._vehicle.signing.secret_key = vehicle_key  # the fake vehicle's codec
        link._vehicle.signing.sign_outgoing = True
        link._vehicle.signing.timestamp = unix_to_timestamp(T0_UNIX_S)
    for _ in range(3):
        link.inject(_heartbeat())
    msgs = link.poll(0.0)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 3
    s = signing.stats
    expected = {None: (0, 3, 0), KEY: (3, 0, 0), OTHER_KEY: (0, 0, 3)}[vehicle_key]
    assert (s.good, s.unsigned, s.other_key) == expected
    if vehicle_key == OTHER_KEY:
        assert "another key" in s.describe()


def test_bad_link_id_is_refused() -> None:
    with pytest.raises(ValueError, match=r"0\.\.255"):
        GcsSigning(KEY, link_id=256)


# -- command line ------------------------------------------------------------------------


def test_gcs_refuses_a_bad_key_file_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "short.key"
    bad.write_bytes(os.urandom(16))
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "--signing-key", str(bad), "--no-log"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    err = proc.stderr.strip()
    assert proc.returncode == 2, proc.stderr
    assert err.count("\n") == 0 and err.startswith("gcs: error:") and "16 bytes" in err


# -- over UDP with a real signed vehicle -------------------------------------------------

CONNECT_S = 60.0


def _key_file(tmp_path: Path) -> Path:
    path = tmp_path / "mavlink.key"
    path.write_text(KEY.hex() + "\n")
    return path


def _client(port: int, key: bytes | None) -> GcsClient:
    signing = None if key is None else GcsSigning(key)
    client = GcsClient(UdpLink(f"udpin://127.0.0.1:{port}", signing=signing))
    client.start()
    return client


def _ready(c: GcsClient) -> None:
    m = c.model
    assert c.wait_for(lambda: m.connected, CONNECT_S), "no heartbeat from the vehicle"
    assert c.wait_for(lambda: m.has_home and m.gps_fix == "3D", 20), "no home / GPS fix"
    # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit.
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert c.wait_for(lambda: bool(m.sensors_health & prearm), 20), "not ready to arm"


def _answer(c: GcsClient, r, timeout_s: float = 5.0):
    assert c.wait_for(lambda: r.done, timeout_s), f"{r.label} got no answer"
    return r


@pytest.mark.system
def test_same_key_arms_and_takes_off(sitl_factory: SitlFactory, tmp_path: Path) -> None:
    sp = sitl_factory(speed=4.0, extra=["--signing-key", str(_key_file(tmp_path))])
    c = _client(sp.gcs_port, KEY)
    try:
        _ready(c)
        r = _answer(c, c.do("arm"))
        assert r.outcome is Outcome.ACCEPTED, r.summary()
        r = _answer(c, c.do("takeoff", altitude_m=3.0))
        assert r.outcome is Outcome.ACCEPTED, r.summary()
        assert c.wait_for(lambda: c.model.rel_alt_m > 2.0, 20), "never climbed"
        signing = c.link.signing  # type: ignore[attr-defined]
        assert signing.stats.good > 0 and signing.stats.other_key == 0
    finally:
        c.close()


@pytest.mark.system
@pytest.mark.parametrize("gcs_key, reason", [(None, "no signature"), (OTHER_KEY, "bad signature")])
def test_no_key_or_another_key_is_refused_with_the_reason_and_telemetry_still_shows(
    sitl_factory: SitlFactory, tmp_path: Path, gcs_key: bytes | None, reason: str
) -> None:
    sp = sitl_factory(speed=4.0, extra=["--signing-key", str(_key_file(tmp_path))])
    c = _client(sp.gcs_port, gcs_key)
    try:
        _ready(c)
        r = _answer(c, c.do("arm"))
        assert r.outcome is Outcome.DENIED and reason in r.reason, r.summary()
        assert reason in r.summary()  # what the page shows
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            assert not c.model.armed
            time.sleep(0.05)
        # Telemetry keeps arriving: position updates and heartbeats after the refusal.
        with c.lock:
            n0 = c.link.frames_received  # type: ignore[attr-defined]
        assert c.wait_for(lambda: c.link.frames_received > n0 + 20, 5)  # type: ignore[attr-defined]
        assert c.model.connected
    finally:
        c.close()
