"""01 — A headless scenario from Python.

Scenarios are pure functions of their configuration: they return plain data
(metrics, final state, time series), so you can run many of them, compare them,
or fan them out to a process pool. This one holds hover through paper 000's
IVA-PI rate loop and prints how far the vehicle moved.

    uv run python examples/01_headless_hover.py
"""

from __future__ import annotations

from sitl.scenarios import SCENARIOS, ScenarioConfig, get_scenario


def main() -> None:
    print("scenarios:", ", ".join(sorted(SCENARIOS)))
    result = get_scenario("hover").run(ScenarioConfig(duration_s=5.0, seed=1))
    print(f"final position NED [m]: {result.final_state['pos_ned_m']}")
    print(f"max deviation [m]: {result.metrics['max_position_deviation_m']:.3g}")


if __name__ == "__main__":
    main()
