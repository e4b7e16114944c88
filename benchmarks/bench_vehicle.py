"""The whole MAVLink vehicle against the headless simulation, and start-up times. Prints
figures, asserts nothing.

    uv run python benchmarks/bench_vehicle.py [--sim-seconds 120] [--starts 3]

In one run:

- ``sitl run --afap`` real-time factor with both links streaming at their default rates:
  a pymavlink client listens on the GCS port (14550+offset) and one on the API port
  (14540+offset). The factor is simulated time (the ``time_boot_ms`` / ``time_usec`` of
  the frames the clients decode) over wall time between the first and the last decoded
  frame, so start-up is not in it. The vehicle runs with its defaults (flight logs on,
  into a temporary directory). The clients read every datagram and decode one in
  ``--decode-every`` with pymavlink: decoding all of them (~64,000 messages a second at
  100x) would take the vehicle's core.
- The headless hover scenario's factor (``benchmarks/bench_realtime.py``'s measure) and
  the ratio of the two.
- Time to the first HEARTBEAT: ``sitl run`` started ``--starts`` times, wall time from
  ``Popen`` to the first HEARTBEAT at the GCS client; the first start may compile
  bytecode, the later ones are the warm figure. The environment is this process's
  (with ``PYTHONDONTWRITEBYTECODE=1`` as on these machines, only bytecode compiled at
  install is used).
- ``gcs demo`` time to page served: ``Popen`` to the first HTTP 200 of its page.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_mavlink import free_offset  # noqa: E402
from bench_realtime import ours as headless_factor  # noqa: E402

from mavcommon.dialect import mavlink2 as mav  # noqa: E402


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10.0)


class _Client(threading.Thread):
    """A pymavlink client on a UDP port: reads every datagram, decodes one in ``every``."""

    def __init__(self, port: int, every: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.every = every
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.datagrams = 0
        self.first_heartbeat_wall_s: float | None = None
        # (wall s, simulated s) of the first and the last stamped frame decoded
        self.first: tuple[float, float] | None = None
        self.last: tuple[float, float] | None = None
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams += 1
            if self.first_heartbeat_wall_s is not None and self.datagrams % self.every:
                continue
            now = time.perf_counter()
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and self.first_heartbeat_wall_s is None:
                    self.first_heartbeat_wall_s = now
                sim_s = _sim_time_s(msg)
                if sim_s is not None:
                    if self.first is None:
                        self.first = (now, sim_s)
                    self.last = (now, sim_s)

    def close(self) -> None:
        self.running = False
        self.join(timeout=2.0)
        self.sock.close()

    def factor(self) -> float:
        if self.first is None or self.last is None or self.last[0] <= self.first[0]:
            return float("nan")
        return (self.last[1] - self.first[1]) / (self.last[0] - self.first[0])


def _sim_time_s(msg: mav.MAVLink_message) -> float | None:
    fields = msg.get_fieldnames()
    if "time_boot_ms" in fields:
        return msg.time_boot_ms * 1e-3  # type: ignore[attr-defined]
    if "time_usec" in fields and msg.get_type() != "SYSTEM_TIME":
        return msg.time_usec * 1e-6  # type: ignore[attr-defined]
    return None


def _sitl(offset: int, *extra: str, logs: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--port-offset", str(offset),
         "--ulog-dir", logs, *extra],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None
    # After the ")" the fields start at index 3 (state); utime is 14 and stime 15 (1-based).
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def vehicle_factor(sim_s: float, every: int) -> tuple[float, float, float, int, float]:
    """(factor seen on the GCS link, on the API link, simulated s per CPU s of the vehicle
    process, datagrams read, wall s of the run).

    The CPU figure is what the vehicle would run at with a core to itself: on a shared
    machine the wall factor measures the machine as much as the vehicle.
    """
    offset = free_offset(31000, 11)
    gcs, api = _Client(14550 + offset, every), _Client(14540 + offset, every)
    gcs.start()
    api.start()
    first: tuple[float, float] | None = None  # (CPU s, simulated s) once frames arrive
    last: tuple[float, float] | None = None
    with tempfile.TemporaryDirectory() as logs:
        t0 = time.perf_counter()
        proc = _sitl(offset, "--afap", "--duration", f"{sim_s:g}", logs=logs)
        try:
            deadline = t0 + 60.0 + sim_s
            while proc.poll() is None and time.perf_counter() < deadline:
                cpu = _cpu_s(proc.pid)
                seen = gcs.last
                if cpu is not None and seen is not None:
                    if first is None:
                        first = (cpu, seen[1])
                    last = (cpu, seen[1])
                time.sleep(0.1)
        finally:
            _stop(proc)
        wall_s = time.perf_counter() - t0
    time.sleep(0.3)  # the last datagrams in flight
    gcs.close()
    api.close()
    cpu_x = float("nan")
    if first is not None and last is not None and last[0] > first[0]:
        cpu_x = (last[1] - first[1]) / (last[0] - first[0])
    return gcs.factor(), api.factor(), cpu_x, gcs.datagrams + api.datagrams, wall_s


def first_heartbeat_s(starts: int) -> list[float]:
    times: list[float] = []
    for _ in range(starts):
        offset = free_offset(32000, 11)
        client = _Client(14550 + offset, 1)
        client.start()
        with tempfile.TemporaryDirectory() as logs:
            t0 = time.perf_counter()
            proc = _sitl(offset, logs=logs)
            try:
                deadline = t0 + 60.0
                while client.first_heartbeat_wall_s is None and time.perf_counter() < deadline:
                    if proc.poll() is not None:
                        break
                    time.sleep(0.005)
            finally:
                _stop(proc)
        hb = client.first_heartbeat_wall_s
        times.append(float("nan") if hb is None else hb - t0)
        client.close()
    return times


def demo_page_s() -> float:
    port = _free_tcp_port()
    url = f"http://127.0.0.1:{port}/"
    with tempfile.TemporaryDirectory() as logs:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", "demo", "--port", str(port), "--logs", logs],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            deadline = t0 + 90.0
            while time.perf_counter() < deadline and proc.poll() is None:
                try:
                    with urllib.request.urlopen(url, timeout=1.0) as reply:
                        if reply.status == 200:
                            return time.perf_counter() - t0
                except OSError:
                    time.sleep(0.02)
            return float("nan")
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--sim-seconds", type=float, default=120.0, help="simulated s of sitl run")
    ap.add_argument("--decode-every", type=int, default=50, help="clients decode 1 in N")
    ap.add_argument("--starts", type=int, default=3, help="sitl starts for the heartbeat time")
    ap.add_argument("--headless-seconds", type=float, default=20.0)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")

    gcs_x, api_x, cpu_x, datagrams, wall_s = vehicle_factor(args.sim_seconds, args.decode_every)
    vehicle_x = min(gcs_x, api_x)
    tick_us = 4000.0 / vehicle_x
    print(f"sitl run --afap, both links streaming: {vehicle_x:7.1f}x real time "
          f"(GCS link {gcs_x:.1f}x, API link {api_x:.1f}x; {tick_us:.0f} us of wall time "
          f"per 4 ms tick; {datagrams} datagrams read; {wall_s:.1f} s wall for "
          f"{args.sim_seconds:g} s simulated, start-up included; target >= 100x)")  # fmt: skip
    print(f"  per CPU second of the vehicle:     {cpu_x:7.1f}x "
          f"({4000.0 / cpu_x:.0f} us of CPU a 4 ms tick, all in; target <= 40 us)")  # fmt: skip
    headless_x = headless_factor(args.headless_seconds, 3, "hover")
    print(f"headless hover scenario:             {headless_x:7.1f}x real time")
    print(f"ratio headless / vehicle:            {headless_x / vehicle_x:7.2f}")
    hb = first_heartbeat_s(args.starts)
    warm = hb[1:] if len(hb) > 1 else hb
    print(f"time to first HEARTBEAT:             {statistics.median(warm):7.2f} s warm "
          f"(median of starts 2..{len(hb)}; all starts: "
          f"{', '.join(f'{t:.2f}' for t in hb)} s; target <= 1.5 s)")  # fmt: skip
    print(f"gcs demo, time to page served:       {demo_page_s():7.2f} s (target <= 3 s)")
    print(f"machine: load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()
