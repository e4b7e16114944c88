"""What the ground station's fleet view costs per frame as the fleet grows.

    uv run python benchmarks/bench_gcs_fleet.py [--counts 1,10,100,254] [--frames 100]

Each row fills a ``Fleet`` (over the in-memory ``FakeLink``) with N vehicles, each
sending one frame's worth of telemetry (heartbeat, local position, attitude, global
position, battery) before every page frame, and times the two halves of the work on the
CPU: the fleet folding those messages into N vehicle models (``Fleet.step``), and the
page's fleet layer building one scene update for all of them (``FleetScene.refresh``,
one batched mesh). Printed per row: CPU ms per frame for each, the messages the scene
queues for the browser per frame (the batching: it should not grow with N) and their
payload bytes (the positions, attitudes, scales and colours of all N).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from gcs.fleet import Fleet
from gcs.link import FakeLink
from gcs.view.fleet import FleetScene
from mavcommon.dialect import mavlink2 as mav


def _telemetry(link: FakeLink, n: int, k: int) -> None:
    for sysid in range(1, n + 1):
        hb = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24, mav.MAV_STATE_STANDBY, 3,
        )  # fmt: skip
        link.inject(hb, sysid=sysid)
        x = 0.01 * k
        link.inject(mav.MAVLink_local_position_ned_message(k, x, sysid, -2.0, 0, 0, 0), sysid=sysid)
        link.inject(mav.MAVLink_attitude_quaternion_message(k, 1, 0, 0, 0, 0, 0, 0), sysid=sysid)
        link.inject(
            mav.MAVLink_global_position_int_message(
                k, 473977420, 85455940, 490000, 2000, 0, 0, 0, 0
            ),
            sysid=sysid,
        )
        link.inject(
            mav.MAVLink_sys_status_message(0, 0, 0, 500, 12600, -1, 90, 0, 0, 0, 0, 0, 0),
            sysid=sysid,
        )


class _Server:
    """The parts of a viser server the scene uses, counting what it would send."""

    def __init__(self) -> None:
        import viser

        self.real = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.scene = self.real.scene
        self.messages = 0
        self.bytes = 0
        ws: Any = self.real.scene._websock_interface
        original = ws.queue_message

        def counting(message: Any) -> None:
            import msgspec

            self.messages += 1
            buffers: list[memoryview] = []
            head = msgspec.msgpack.encode(message.as_serializable_dict(buffers))
            self.bytes += len(head) + sum(b.nbytes for b in buffers)
            original(message)

        ws.queue_message = counting

    def atomic(self) -> Any:
        return self.real.atomic()


def bench(n: int, frames: int) -> tuple[float, float, float, float]:
    link = FakeLink()
    fleet = Fleet(link, clock=time.monotonic)
    server = _Server()
    try:
        scene = FleetScene(server, fleet)  # type: ignore[arg-type]
        _telemetry(link, n, 0)
        fleet.step()
        scene.refresh()
        step_s = scene_s = 0.0
        messages = payload = 0
        for k in range(1, frames + 1):
            _telemetry(link, n, k)
            t0 = time.process_time()
            fleet.step()
            t1 = time.process_time()
            server.messages = server.bytes = 0
            scene.refresh()
            t2 = time.process_time()
            step_s += t1 - t0
            scene_s += t2 - t1
            messages += server.messages
            payload += server.bytes
        return 1e3 * step_s / frames, 1e3 * scene_s / frames, messages / frames, payload / frames
    finally:
        server.real.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description="The fleet view's cost per frame vs N")
    ap.add_argument("--counts", default="1,10,100,254")
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    head = f"{'N':>5} {'ingest ms/frame':>16} {'scene ms/frame':>15}"
    print(f"{head} {'msgs/frame':>11} {'bytes/frame':>12}")
    for n in (int(c) for c in args.counts.split(",")):
        ingest_ms, scene_ms, msgs, payload = bench(n, args.frames)
        print(f"{n:>5} {ingest_ms:>16.2f} {scene_ms:>15.2f} {msgs:>11.1f} {payload:>12.0f}")


if __name__ == "__main__":
    main()
