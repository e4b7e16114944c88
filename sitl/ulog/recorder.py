"""``FlightRecorder``: a ``SitlVehicle``'s flight logs, written and served.

It hooks the pieces together without the vehicle knowing: the MAVLink side's status
observer feeds the ``FlightLogger`` each tick, the STATUSTEXT observer feeds it the
vehicle's messages, the flight stack's last outputs give the setpoint topics, and the
log protocol service reads the same ``ULogDirectory`` the logger writes to.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

from controllers.frames import euler_to_quat
from controllers.stack import AttitudeLaw, FlightStack
from sitl.mavlink.telemetry import FIRMWARE_VERSION_TYPE_OFFICIAL, PX4_COMPAT_VERSION
from sitl.mavlink.telemetry import encode_sw_version as _encode_sw_version
from sitl.ulog.logger import ControlSample, FlightLogger, LogInfo
from sitl.ulog.store import ULogDirectory
from sitl.vehicle import SitlVehicle
from sitl.vehicle_api import VehicleStatus

SW_VERSION = "quadsim-0.1.0"


class StackOutputs:
    """The flight stack's last tick as a ``ControlSample``: a stage that did not run
    (the attitude stage in rate modes, the rate stage under a torque law) gives None.

    A stage ran since the previous call when the object it leaves behind is a new one.
    """

    def __init__(self, stack: FlightStack) -> None:
        self._stack = stack
        self._last_target: object = None
        self._last_ppm: object = None

    def __call__(self) -> ControlSample:
        st = self._stack
        target = st.last_attitude_target
        ppm = st.last_ppm
        attitude_ran = target is not None and target is not self._last_target
        stack_ran = ppm is not self._last_ppm
        self._last_target, self._last_ppm = target, ppm
        q_d = None
        yaw_rate = 0.0
        if attitude_ran and target is not None:
            w, x, y, z = euler_to_quat(target.roll_rad, target.pitch_rad, target.yaw_rad).tolist()
            q_d = (w, x, y, z)
            yaw_rate = float(target.yaw_rate_rad_s)
        rate_loop = st.config.attitude_law is AttitudeLaw.P_RATE or not attitude_ran
        rates = None
        if stack_ran and rate_loop:
            r = st.last_rate_sp_frd_rad_s.tolist()
            rates = (r[0], r[1], r[2])
        return ControlSample(q_d, yaw_rate, rates, float(st.last_thrust_01))


class _StatusFeed:
    """The logger's status observer: called only on the ticks the logger wants."""

    def __init__(self, logger: FlightLogger, vehicle: SitlVehicle) -> None:
        self._logger = logger
        self._autopilot = vehicle.autopilot

    def wants(self, t_s: float) -> bool:
        armed, mode, landed = self._autopilot.state_key
        return self._logger.wants(round(t_s * 1e6), armed, mode, landed)

    def __call__(self, status: VehicleStatus) -> None:
        self._logger.update(status)


class FlightRecorder:
    """One ULog per flight of ``vehicle`` in ``root``, listed and served over MAVLink."""

    def __init__(
        self,
        vehicle: SitlVehicle,
        root: str | Path,
        *,
        utc_at_sim_zero_s: float | None = None,
        boot_lines: tuple[str, ...] = (),
    ) -> None:
        self.vehicle = vehicle
        self.store = ULogDirectory(root)
        if utc_at_sim_zero_s is None:
            # Log times are the wall clock at start plus simulated time, as in the tlog.
            utc_at_sim_zero_s = time.time() - vehicle.t_s
        info = LogInfo(
            sysid=vehicle.config.sysid,
            compid=vehicle.mavlink.compid,
            local_origin=vehicle.config.home,
            utc_at_sim_zero_us=round(utc_at_sim_zero_s * 1e6),
            ver_sw=SW_VERSION,
            ver_sw_release=_encode_sw_version(*PX4_COMPAT_VERSION, FIRMWARE_VERSION_TYPE_OFFICIAL),
            sys_toolchain=platform.python_implementation(),
            sys_toolchain_ver=platform.python_version(),
            boot_lines=boot_lines,
        )
        self.logger = FlightLogger(info, vehicle.params, self.store, StackOutputs(vehicle.stack))
        self.store.flush_active = self.logger.flush
        mav = vehicle.mavlink
        mav.status_observers.append(_StatusFeed(self.logger, vehicle))
        mav.text.observers.append(self._on_text)
        mav.logs.store = self.store

    def _on_text(self, severity: int, text: str) -> None:
        self.logger.text(severity, text, self.vehicle.clock.now_us())

    def close(self) -> None:
        self.logger.close()
