"""``mission``: a survey square flown by the real autopilot, driven over MAVLink, no sockets.

The whole vehicle (``SitlVehicle``: autopilot, flight stack, plant, sensors, MAVLink
services) steps on its own simulation clock; a ground station in the same process
uploads the mission (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT), arms and
starts it with COMMAND_LONGs, sends its heartbeat once a second and reads what the
vehicle sends back, exactly as over UDP but with datagrams handed over in memory. So
the scenario is a pure function of its configuration and can sit in a sweep.

Mission: take off to ``alt_m`` above home, fly the corners of a ``side_m`` square
(north, then clockwise), land at home. Options: ``side_m``, ``alt_m``,
``airframe.*`` (the plant and the controller design: ``VehicleConfig.airframe``) and
``param.<NAME>`` for any vehicle parameter (wind ``SIM_WIND_*``, battery
``SIM_BAT_FIXED_V``, noise ``SIM_NOISE_SCALE``, controller stack ``SIM_RATE_CTRL`` /
``SIM_ATT_CTRL``, cruise speed ``MPC_XY_CRUISE``, ...). ``ScenarioConfig.seed`` seeds
the vehicle's noise. Unlike ``sitl run`` it flies on the true state (``SIM_EST=0``) unless
``param.SIM_EST=1`` is given.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Hashable
from typing import Any

import numpy as np

from mavcommon.dialect import mavlink2 as mav
from sitl.geo import ned_to_geo
from sitl.plant import I_BATT, I_POS, I_QUAT
from sitl.scenarios.base import (
    Scenario,
    ScenarioConfig,
    ScenarioError,
    ScenarioResult,
    airframe_from_options,
    airframe_option_names,
    final_state_dict,
    register,
)

PARAM_OPTION_PREFIX = "param."
MISSION_OPTIONS = ("side_m", "alt_m", *airframe_option_names(), f"{PARAM_OPTION_PREFIX}*")
DEFAULT_SIDE_M = 20.0
DEFAULT_ALT_M = 10.0
_PEER: Hashable = ("gcs", ("127.0.0.1", 14550))
_TICKS_PER_S = 250
_FRAME_REL_ALT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_LANDED_ON_GROUND = mav.MAV_LANDED_STATE_ON_GROUND


class _Gcs:
    """The ground station's side of the link, in memory."""

    def __init__(self, vehicle: Any) -> None:
        self.vehicle = vehicle
        self.enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
        self.dec = mav.MAVLink(None)
        self.armed = False
        self.landed_state = -1
        self.reached: list[int] = []
        self.texts: list[str] = []

    def _absorb(self, frames: list[tuple[bytes, Hashable]]) -> list[Any]:
        out = []
        for data, peer in frames:
            if peer != _PEER:
                continue
            msg: Any
            for msg in self.dec.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                    self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                elif kind == "EXTENDED_SYS_STATE":
                    self.landed_state = msg.landed_state
                elif kind == "MISSION_ITEM_REACHED":
                    self.reached.append(msg.seq)
                elif kind == "STATUSTEXT":
                    self.texts.append(msg.text)
                out.append(msg)
        return out

    def send(self, msg: Any) -> list[Any]:
        return self._absorb(self.vehicle.receive(msg.pack(self.enc), _PEER))

    def step(self) -> None:
        self.vehicle.step()
        self._absorb(self.vehicle.outgoing())

    def heartbeat(self) -> None:
        self.send(
            mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
            )
        )

    def command(self, command: int, *p: float) -> int:
        params = list(p) + [0.0] * (7 - len(p))
        replies = self.send(mav.MAVLink_command_long_message(1, 1, command, 0, *params))
        acks = [m.result for m in replies if m.get_type() == "COMMAND_ACK"]
        return acks[-1] if acks else -1

    def upload(self, items: list[Any]) -> int:
        kind = mav.MAV_MISSION_TYPE_MISSION
        replies = self.send(mav.MAVLink_mission_count_message(1, 1, len(items), kind))
        for _ in range(len(items) + 1):
            reqs = [m.seq for m in replies if m.get_type() == "MISSION_REQUEST_INT"]
            acks = [m.type for m in replies if m.get_type() == "MISSION_ACK"]
            if acks:
                return acks[-1]
            if not reqs:
                return -1
            replies = self.send(items[reqs[-1]])
        return -1


def _option(cfg: ScenarioConfig, key: str, default: float, lo: float, hi: float) -> float:
    raw = cfg.options.get(key, default)
    try:
        value = float(raw)
    except (TypeError, ValueError):
        raise ScenarioError(f"option {key}={raw!r} is not a number") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ScenarioError(f"option {key}={value} must lie in [{lo}, {hi}]")
    return value


def mission_waypoints_ned_m(side_m: float, alt_m: float) -> np.ndarray:
    """Take-off point, the square's corners, landing point (NED, home at the origin)."""
    s = side_m
    return np.array(
        [[0, 0, -alt_m], [s, 0, -alt_m], [s, s, -alt_m], [0, s, -alt_m], [0, 0, -alt_m], [0, 0, 0]],
        dtype=float,
    )


def _items(home: Any, wps: np.ndarray) -> list[Any]:
    items = []
    n = len(wps)
    for seq, wp in enumerate(wps):
        geo = ned_to_geo(wp, home)
        if seq == 0:
            cmd = mav.MAV_CMD_NAV_TAKEOFF
        elif seq == n - 1:
            cmd = mav.MAV_CMD_NAV_LAND
        else:
            cmd = mav.MAV_CMD_NAV_WAYPOINT
        # param2: acceptance radius 1 m; yaw NaN: keep the autopilot's choice.
        items.append(
            mav.MAVLink_mission_item_int_message(
                1,
                1,
                seq,
                _FRAME_REL_ALT,
                cmd,
                1 if seq == 0 else 0,
                1,
                0.0,
                1.0,
                0.0,
                math.nan,
                round(geo.lat_deg * 1e7),
                round(geo.lon_deg * 1e7),
                float(-wp[2]),
                mav.MAV_MISSION_TYPE_MISSION,
            )
        )
    return items


def _distance_to_path_m(p: np.ndarray, wps: np.ndarray) -> float:
    best = math.inf
    for a, b in itertools.pairwise(wps):
        ab = b - a
        t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def run_mission(cfg: ScenarioConfig) -> ScenarioResult:
    from sitl.vehicle import SitlVehicle, VehicleConfig

    unknown = sorted(
        k for k in cfg.options if k not in MISSION_OPTIONS and not k.startswith(PARAM_OPTION_PREFIX)
    )
    if unknown:
        raise ScenarioError(
            f"mission: unknown option {unknown[0]!r}; options: side_m, alt_m, airframe.*, "
            "param.<NAME>"
        )
    side = _option(cfg, "side_m", DEFAULT_SIDE_M, 1.0, 500.0)
    alt = _option(cfg, "alt_m", DEFAULT_ALT_M, 2.0, 100.0)
    # A headless scenario flies on the true state unless asked otherwise, so its figures
    # stay the ones reported; ``param.SIM_EST=1`` flies it on the navigation filter.
    params: dict[str, float] = {"SIM_EST": 0.0}
    for key, raw in cfg.options.items():
        if key.startswith(PARAM_OPTION_PREFIX):
            try:
                params[key[len(PARAM_OPTION_PREFIX) :]] = float(raw)
            except (TypeError, ValueError):
                raise ScenarioError(f"option {key}={raw!r} is not a number") from None
    try:
        vehicle = SitlVehicle(
            VehicleConfig(seed=cfg.seed, params=params, airframe=airframe_from_options(cfg.options))
        )
    except ValueError as exc:  # ConfigError: a parameter the vehicle refuses
        raise ScenarioError(f"mission: {exc}") from None
    gcs = _Gcs(vehicle)
    wps = mission_waypoints_ned_m(side, alt)
    n_ticks = round(cfg.duration_s * _TICKS_PER_S)
    tick = 0

    def run(ticks: int) -> None:
        nonlocal tick
        for _ in range(ticks):
            if tick % _TICKS_PER_S == 0:
                gcs.heartbeat()
            gcs.step()
            tick += 1

    run(_TICKS_PER_S)  # one second for the estimator and the health checks
    if vehicle.nav_loop.fly_on_filter:
        # On the filter, as a ground station waits for "ready to arm" (bounded).
        for _ in range(10 * _TICKS_PER_S):
            if vehicle.nav.filter.status().ready:
                break
            run(1)
    home = vehicle.config.home
    if gcs.upload(_items(home, wps)) != mav.MAV_MISSION_ACCEPTED:
        raise ScenarioError(f"mission: upload refused ({'; '.join(gcs.texts[-2:])})")
    if gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mav.MAV_RESULT_ACCEPTED:
        raise ScenarioError(f"mission: arming refused ({'; '.join(gcs.texts[-2:])})")
    if gcs.command(mav.MAV_CMD_MISSION_START, 0, len(wps) - 1) != mav.MAV_RESULT_ACCEPTED:
        raise ScenarioError(f"mission: start refused ({'; '.join(gcs.texts[-2:])})")
    t_start_s = vehicle.t_s
    charge0_ah = float(vehicle.state[I_BATT])
    positions: list[np.ndarray] = []
    max_tilt_rad = 0.0
    airborne = False
    t_done_s = math.nan
    while tick < n_ticks:
        run(1)
        state = vehicle.state
        pos = state[I_POS].copy()
        positions.append(pos)
        q = state[I_QUAT]
        # Tilt: angle between body z and NED down, from the quaternion's third row.
        cos_tilt = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
        max_tilt_rad = max(max_tilt_rad, math.acos(max(-1.0, min(1.0, cos_tilt))))
        airborne = airborne or -pos[2] > 1.0
        if airborne and not gcs.armed:
            t_done_s = vehicle.t_s
            break
    path = np.array(positions) if positions else np.zeros((1, 3))
    # The flown path starts on the ground at home, below the take-off point.
    planned = np.vstack([np.zeros((1, 3)), wps])
    completed = math.isfinite(t_done_s) and sorted(set(gcs.reached)) == list(range(len(wps)))
    final = vehicle.state
    metrics: dict[str, Any] = {
        "completed": bool(completed),
        "items_reached": len(set(gcs.reached)),
        "mission_time_s": (t_done_s - t_start_s) if math.isfinite(t_done_s) else math.inf,
        "max_path_error_m": max(_distance_to_path_m(p, planned) for p in path),
        "landing_error_m": float(np.linalg.norm(final[I_POS][:2] - wps[-1][:2])),
        "max_tilt_deg": math.degrees(max_tilt_rad),
        "charge_used_mah": (float(final[I_BATT]) - charge0_ah) * 1000.0,
    }
    return ScenarioResult(
        scenario="mission",
        duration_s=vehicle.t_s,
        final_state=final_state_dict(final),
        metrics=metrics,
        series={
            "t_s": t_start_s + np.arange(1, path.shape[0] + 1) / _TICKS_PER_S,
            "pos_ned_m": path,
        },
    )


register(
    Scenario(
        "mission",
        "the real autopilot flies a square survey mission (take-off, 4 corners, land) over "
        "in-memory MAVLink; options side_m, alt_m, airframe.*, param.<NAME>",
        120.0,
        run_mission,
        None,
        options=MISSION_OPTIONS,
    )
)
