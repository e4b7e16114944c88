"""Downwash between swarm members: the model's properties, and the force reaching the plant.

Offsets 27500-27599 (the in-process swarm's sockets) belong to this module.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import OffsetAllocator
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.airframe import DEFAULT_AIRFRAME
from sitl.clock import Pacer
from sitl.downwash import DownwashModel
from sitl.plant import I_POS, I_VEL
from sitl.swarm import PortPlan, SwarmConfig, SwarmRunner, build_members

MODEL = DownwashModel.for_airframe(DEFAULT_AIRFRAME)
WEIGHT_N = MODEL.thrust_n

coord = st.floats(-20.0, 20.0, allow_nan=False)
positions = st.lists(st.tuples(coord, coord, coord), min_size=2, max_size=8).map(np.array)


@given(positions)
def test_downwash_only_pushes_down_never_more_than_the_weight_and_spares_the_top_vehicle(p):
    f = MODEL.forces_ned_n(p)
    assert np.all(f[:, :2] == 0.0)
    assert np.all((f[:, 2] >= 0.0) & (f[:, 2] < WEIGHT_N))
    top = np.flatnonzero(p[:, 2] == p[:, 2].min())
    assert np.all(f[top, 2] == 0.0)


@given(positions, st.randoms(use_true_random=False))
def test_downwash_does_not_depend_on_the_vehicles_order(p, rnd):
    order = list(range(len(p)))
    rnd.shuffle(order)
    np.testing.assert_allclose(MODEL.forces_ned_n(p[order]), MODEL.forces_ned_n(p)[order])


@given(positions, st.floats(0.0, 2 * math.pi), coord, coord)
def test_downwash_is_the_same_turned_about_the_vertical_or_moved_sideways(p, yaw, dn, de):
    c, s = math.cos(yaw), math.sin(yaw)
    q = p.copy()
    q[:, 0] = c * p[:, 0] - s * p[:, 1] + dn
    q[:, 1] = s * p[:, 0] + c * p[:, 1] + de
    np.testing.assert_allclose(MODEL.forces_ned_n(q), MODEL.forces_ned_n(p), atol=1e-9)


@settings(max_examples=50)
@given(st.floats(0.3, 10.0), st.floats(0.0, 3.0), st.floats(0.01, 1.0))
def test_the_wake_weakens_aside_and_further_below(below_m, aside_m, step_m):
    u = MODEL.wake_speed_m_s
    assert u(np.array(below_m), np.array(aside_m + step_m)) < u(
        np.array(below_m), np.array(aside_m)
    )
    # Below the first metre, where the wake is still contracting at its far-wake speed.
    deep = below_m + 1.0
    assert u(np.array(deep + step_m), np.array(0.0)) < u(np.array(deep), np.array(0.0))


def test_a_vehicle_straight_below_another_loses_a_sizeable_share_of_its_thrust_side_by_side_none():
    stacked = MODEL.forces_ned_n(np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -3.0]]))
    # One metre under a hovering 1.2 kg quad its wake descends at several m/s.
    assert 0.2 * WEIGHT_N < stacked[0, 2] < 0.8 * WEIGHT_N
    assert stacked[1, 2] == 0.0
    level = MODEL.forces_ned_n(np.array([[0.0, 0.0, -2.0], [0.5, 0.0, -2.0]]))
    assert np.all(level == 0.0)
    far_aside = MODEL.forces_ned_n(np.array([[0.0, 0.0, -2.0], [5.0, 0.0, -3.0]]))
    assert far_aside[0, 2] < 1e-6 * WEIGHT_N


@pytest.mark.parametrize("bad", [{"mass_kg": 0.0}, {"prop_radius_m": math.nan}, {"rotors": 0}])
def test_a_downwash_model_that_cannot_be_is_refused(bad):
    kwargs = {"mass_kg": 1.0, "prop_radius_m": 0.1, **bad}
    with pytest.raises(ValueError, match="downwash"):
        DownwashModel(**kwargs)


_alloc = OffsetAllocator(27500, width=100)
FALL_S = 0.2


def _fall(downwash: bool) -> tuple[float, float, np.ndarray]:
    """Vehicle 2 (home 3 m north) held 1.5 m straight above vehicle 1, both let fall for
    FALL_S: (vehicle 1's and 2's vertical speed, vehicle 1's downwash force)."""
    offset = _alloc.next(instances=2)
    cfg = SwarmConfig(count=2, speed=None, ulog=False, ports=PortPlan(port_offset=offset))
    members = build_members(cfg, range(2))
    try:
        model = DownwashModel.for_airframe(DEFAULT_AIRFRAME) if downwash else None
        runner = SwarmRunner(members, Pacer(None), collision_m=None, downwash=model)
        members[0].vehicle.state[I_POS] = (0.0, 0.0, -20.0)
        members[1].vehicle.state[I_POS] = (-3.0, 0.0, -21.5)
        runner.run(duration_s=FALL_S)
        vz = [float(m.vehicle.state[I_VEL][2]) for m in members]
        return vz[0], vz[1], runner.downwash_ned_n[0].copy()
    finally:
        for m in members:
            m.close()


def test_downwash_switched_on_speeds_the_lower_vehicles_fall_by_its_force_and_spares_the_upper():
    low_off, up_off, _ = _fall(downwash=False)
    low_on, up_on, force = _fall(downwash=True)
    assert force[2] > 0.1 * WEIGHT_N
    # Disarmed, both fall; the one below falls faster by about F / m over the interval
    # (its wake inflow changes little over centimetres).
    extra_m_s = low_on - low_off
    expected_m_s = force[2] / DEFAULT_AIRFRAME.mass_kg * FALL_S
    assert extra_m_s == pytest.approx(expected_m_s, rel=0.15)
    assert up_on == pytest.approx(up_off, abs=1e-9)
