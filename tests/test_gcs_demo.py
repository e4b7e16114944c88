"""``gcs demo``: one vehicle and the page; Ctrl-C stops both, with no traceback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from tests.conftest import _child_env

ROOT = Path(__file__).resolve().parent.parent


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out.update(int(c) for c in text)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_ctrl_c_stops_the_page_and_the_vehicle_cleanly(tmp_path: Path) -> None:
    port = _free_tcp_port()
    demo = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "demo", "--port", str(port), "--logs", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_child_env(),
    )  # fmt: skip
    vehicle_pids: set[int] = set()
    try:
        assert demo.stdout is not None
        deadline = time.monotonic() + 90.0
        url_line = ""
        while time.monotonic() < deadline and not url_line:
            line = demo.stdout.readline()
            if not line:
                break
            if line.startswith("gcs: http://"):
                url_line = line
        assert url_line.startswith(f"gcs: http://127.0.0.1:{port}"), url_line
        vehicle_pids = _children(demo.pid)
        assert vehicle_pids, "the demo started no vehicle"
        time.sleep(2.0)
        demo.send_signal(signal.SIGINT)
        _, err = demo.communicate(timeout=30)
        assert demo.returncode == 0, err[-2000:]
        assert "Traceback" not in err
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(p) for p in vehicle_pids):
            time.sleep(0.1)
        assert not any(_alive(p) for p in vehicle_pids), "the vehicle outlived the demo"
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
        for pid in vehicle_pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
