"""Parameters over MAVLink: PX4's types for real clients, and explicit refusals.

The first tests feed PARAM_SET frames to the sans-I/O vehicle; the last one is a
system test: the real ``sitl run`` process and the real MAVSDK v4 client over UDP,
``set_param_int`` / ``set_param_float`` on parameters of each of PX4's types.
"""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from conftest import SitlFactory
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError

from mavcommon.dialect import mavlink2 as mav
from mavcommon.params import float_bits_as_int32, int32_bits_as_float
from sitl.mavlink.param import MAV_PARAM_ERROR_TYPE_MISMATCH
from sitl.vehicle import SitlVehicle

PORT_OFFSET_BASE = 23400
GCS = ("gcs", ("127.0.0.1", 14550))
REAL32, INT32 = mav.MAV_PARAM_TYPE_REAL32, mav.MAV_PARAM_TYPE_INT32


def _set(v: SitlVehicle, name: str, value: float, kind: int = REAL32) -> list[Any]:
    enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
    wire = int32_bits_as_float(int(value)) if kind == INT32 else value
    frames = v.receive(enc.param_set_encode(1, 1, name.encode(), wire, kind).pack(enc), GCS)
    parser = mav.MAVLink(None)
    return [m for data, _ in frames for m in (parser.parse_buffer(data) or [])]


def _of(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


@pytest.mark.parametrize(
    ("name", "value", "kind", "code", "why"),
    [
        # Start-up only since the sensors it scales fly in the loop (was: drives nothing).
        ("SIM_NOISE_SCALE", 2.0, REAL32, mav.MAV_PARAM_ERROR_PERMISSION_DENIED, "start-up"),
        ("MPC_XY_P", 0.5, REAL32, mav.MAV_PARAM_ERROR_PERMISSION_DENIED, "unsupported"),
        ("BAT1_CAPACITY", 2000.0, REAL32, mav.MAV_PARAM_ERROR_PERMISSION_DENIED, "start-up"),
        ("COM_DL_LOSS_T", 1, INT32, mav.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, "outside"),
        ("COM_DL_LOSS_T", 20.0, REAL32, MAV_PARAM_ERROR_TYPE_MISMATCH, "INT32"),
        ("NAV_DLL_ACT", 4, INT32, mav.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, "not one of"),
    ],
)
def test_a_refused_write_answers_unchanged_value_statustext_and_param_error(
    name: str, value: float, kind: int, code: int, why: str
) -> None:
    v = SitlVehicle()
    before = v.params.get(name)
    replies = _set(v, name, value, kind)
    (echo,) = _of(replies, "PARAM_VALUE")
    d = v.params.definition(name)
    got = float_bits_as_int32(echo.param_value) if d.type == INT32 else echo.param_value
    assert got == pytest.approx(before) and v.params.get(name) == before
    assert any(why in m.text for m in _of(replies, "STATUSTEXT"))
    (err,) = _of(replies, "PARAM_ERROR")
    assert err.param_id == name and err.error == code
    assert (err.target_system, err.target_component) == (245, 190)
    assert err.param_index == v.params.index_of(name)


def test_an_unknown_name_gets_param_error_does_not_exist() -> None:
    replies = _set(SitlVehicle(), "NO_SUCH_PARAM", 1.0)
    (err,) = _of(replies, "PARAM_ERROR")
    assert err.error == mav.MAV_PARAM_ERROR_DOES_NOT_EXIST and err.param_index == -1
    assert not _of(replies, "PARAM_VALUE")


def test_an_accepted_write_reaches_the_autopilot_through_the_store() -> None:
    v = SitlVehicle()
    replies = _set(v, "MIS_TAKEOFF_ALT", 6.0)
    assert _of(replies, "PARAM_VALUE")[0].param_value == pytest.approx(6.0)
    assert not _of(replies, "PARAM_ERROR")
    v.step()
    v.autopilot.gcs_heartbeat(v.t_s)
    for _ in range(250 * 10):  # ready to arm once the navigation filter has converged
        if v.autopilot.status().prearm_ok:
            break
        v.step()
    assert v.autopilot.arm(v.t_s).ok and v.autopilot.takeoff(v.t_s).ok
    for _ in range(2500):
        v.step()
    assert -v.state[2] == pytest.approx(6.0, abs=0.3)


@pytest.mark.system
@pytest.mark.timeout(90)
def test_mavsdk_sets_int_and_float_parameters_with_px4s_types(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=2.0)

    async def scenario() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{sp.api_port}")
            system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
            assert system is not None
            param = ParamAsync(system)
            try:
                # INT32 in PX4: set_param_int works, set_param_float is the wrong type.
                for name, value in (("COM_DL_LOSS_T", 20), ("NAV_DLL_ACT", 3),
                                    ("SIM_RATE_CTRL", 1)):  # fmt: skip
                    await asyncio.wait_for(param.set_param_int(name, value), 10.0)
                    assert await asyncio.wait_for(param.get_param_int(name), 10.0) == value
                with pytest.raises(ParamError) as wrong:
                    await asyncio.wait_for(param.set_param_float("COM_DL_LOSS_T", 30.0), 10.0)
                assert any(t in str(wrong.value) for t in ("WRONG_TYPE", "TYPE_MISMATCH"))
                # FLOAT in PX4.
                for name, value in (("MIS_TAKEOFF_ALT", 4.5), ("MPC_TILTMAX_AIR", 25.0),
                                    ("COM_RC_LOSS_T", 1.5)):  # fmt: skip
                    await asyncio.wait_for(param.set_param_float(name, value), 10.0)
                    got = await asyncio.wait_for(param.get_param_float(name), 10.0)
                    assert got == pytest.approx(value)
                with pytest.raises(ParamError):
                    await asyncio.wait_for(param.set_param_int("MIS_TAKEOFF_ALT", 4), 10.0)
                # Refused: the client is told, and the value stays.
                with pytest.raises(ParamError) as refused:
                    await asyncio.wait_for(param.set_param_float("SIM_NOISE_SCALE", 2.0), 20.0)
                assert "PERMISSION_DENIED" in str(refused.value)
                assert await asyncio.wait_for(
                    param.get_param_float("SIM_NOISE_SCALE"), 10.0
                ) == pytest.approx(1.0)
            finally:
                param.destroy()

    asyncio.run(asyncio.wait_for(scenario(), 80.0))
