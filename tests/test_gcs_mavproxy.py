"""A .tlog that MAVProxy writes while it is the ground station of our SITL replays.

MAVProxy stamps its own frames (link ids in the low timestamp bits, its own
flush pattern), so this checks the reader against a real third-party writer,
not just pymavlink's file writer.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.logtools import load_tlog, summarize
from gcs.replay import ReplaySource
from tests.conftest import SitlFactory, _child_env

PORT_OFFSET_BASE = 22200
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_a_mavproxy_tlog_of_our_vehicle_replays(sitl_factory: SitlFactory, tmp_path: Path) -> None:
    sp = sitl_factory(speed=2.0)
    log_path = tmp_path / "mavproxy.tlog"
    proxy = subprocess.Popen(
        [MAVPROXY, f"--master=udpin:127.0.0.1:{sp.gcs_port}", f"--logfile={log_path}",
         "--daemon", "--non-interactive", "--default-modules=link,log",
         f"--state-basedir={tmp_path}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        env=_child_env(), cwd=tmp_path,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if log_path.exists() and log_path.stat().st_size > 100_000:
                break
            time.sleep(0.2)
    finally:
        proxy.terminate()
        try:
            proxy.wait(10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait(5)
    assert log_path.exists() and log_path.stat().st_size > 100_000, "MAVProxy wrote no tlog"

    log = load_tlog(log_path)
    assert log.vehicle_sysid == sp.sysid
    assert log.bad_frames == 0
    kinds = {m.msg.get_type() for m in log.messages}
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS"} <= kinds

    replay = ReplaySource(log, clock=lambda: 0.0)
    middle = 0.5 * log.duration_s
    replay.seek(middle)
    model = replay.model
    assert model.connected
    assert model.mode == "AUTO.LOITER"
    assert np.all(np.isfinite(model.pos_ned_m))
    assert summarize(log).messages["HEARTBEAT"].count > 1
