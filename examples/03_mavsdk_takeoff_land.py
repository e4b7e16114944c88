"""03 — Fly the SITL with an unchanged MAVSDK script.

Starts ``sitl run`` as a child process (exactly like PX4 SITL it sends to the
API port 14540 + instance), then a plain MAVSDK v4 script connects, waits for
health, arms, takes off to MIS_TAKEOFF_ALT, lands and waits for disarm.
``--port-offset`` moves every port so this can run beside another vehicle.

    uv run python examples/03_mavsdk_takeoff_land.py [--port-offset 0] [--speed 4]
"""

from __future__ import annotations

import argparse
import asyncio
import subprocess
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def until(predicate, timeout_s: float, period_s: float = 0.1) -> None:
    async def poll() -> None:
        while not await predicate():
            await asyncio.sleep(period_s)

    await asyncio.wait_for(poll(), timeout_s)


async def fly(api_port: int) -> None:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")
        drone = await mavsdk.first_autopilot(timeout_s=30.0)
        if drone is None:
            raise SystemExit("no vehicle appeared")
        action, telemetry = ActionAsync(drone), TelemetryAsync(drone)

        async def healthy() -> bool:
            h = await telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

        await until(healthy, 30.0)
        await action.set_takeoff_altitude(3.0)
        await action.arm()
        await action.takeoff()

        async def at_altitude() -> bool:
            return (await telemetry.position()).relative_altitude_m > 2.7

        await until(at_altitude, 30.0)
        print(f"took off: {(await telemetry.position()).relative_altitude_m:.2f} m")
        await action.land()

        async def disarmed() -> bool:
            return not await telemetry.armed()

        await until(disarmed, 60.0)
        print("landed and disarmed")
        action.destroy()
        telemetry.destroy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--port-offset", type=int, default=0)
    ap.add_argument("--speed", type=float, default=1.0)
    args = ap.parse_args()
    cmd = [sys.executable, "-m", "sitl.cli", "run", "--speed", str(args.speed)]
    vehicle = subprocess.Popen([*cmd, "--port-offset", str(args.port_offset)])
    try:
        asyncio.run(fly(14540 + args.port_offset))
    finally:
        vehicle.terminate()
        try:
            vehicle.wait(10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
            vehicle.wait(5)


if __name__ == "__main__":
    main()
