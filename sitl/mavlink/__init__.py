"""The MAVLink 2 vehicle side of the SITL.

One module per microservice (heartbeat, command, mission, param, telemetry,
offboard, manual, statustext), each a sans-I/O state machine; ``router`` ties
them to datagrams and ``transport`` owns the sockets.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

# pymavlink's mavutil picks the wire version from this variable at import time,
# and the MAVLink 2 extension fields (mission_type, mission_state) vanish from
# v1 frames; setting it here, before any pymavlink import, keeps every module of
# the project (and any mavutil connection created later in the process) on v2.
os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from sitl.mavlink.router import MavlinkVehicle

__all__ = ["MavlinkVehicle", "mavlink2"]


def __getattr__(name: str) -> object:
    # Lazy so that service modules can import ``mavlink2`` from here without a cycle.
    if name == "MavlinkVehicle":
        from sitl.mavlink.router import MavlinkVehicle

        return MavlinkVehicle
    raise AttributeError(name)
