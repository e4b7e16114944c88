"""Clock and pacing: simulated time is exact; pacing never changes the simulation."""

from __future__ import annotations

import pytest

from sitl.clock import Pacer, SimClock


class FakeWall:
    def __init__(self) -> None:
        self.t = 0.0

    def now_s(self) -> float:
        return self.t


def test_sim_clock_accumulates_exactly_over_a_million_ticks() -> None:
    clock = SimClock()
    for _ in range(1_000_000):
        clock.advance_us(4000)
    assert clock.now_s() == 4000.0


def test_sim_clock_refuses_to_go_backwards() -> None:
    with pytest.raises(ValueError, match="backwards"):
        SimClock().advance_us(-1)


@pytest.mark.parametrize("speed", [1.0, 10.0, 0.5])
def test_pacer_schedules_simulated_time_at_the_speed_factor(speed: float) -> None:
    wall = FakeWall()
    pacer = Pacer(speed, wall)
    pacer.start(0.0)
    assert pacer.wait_s(1.0) == pytest.approx(1.0 / speed)
    wall.t = 0.25 / speed
    assert pacer.wait_s(1.0) == pytest.approx(0.75 / speed)
    wall.t = 2.0 / speed
    assert pacer.wait_s(1.0) == 0.0
    assert pacer.lag_s(1.0) == pytest.approx(1.0 / speed)


def test_pacer_as_fast_as_possible_never_waits() -> None:
    pacer = Pacer(None, FakeWall())
    assert pacer.wait_s(1e6) == 0.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_pacer_rejects_bad_speed(bad: float) -> None:
    with pytest.raises(ValueError, match="speed factor"):
        Pacer(bad, FakeWall())
