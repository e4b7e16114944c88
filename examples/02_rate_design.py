"""02 — Rate-controller gains from a specification (paper 000 eq. 18-20).

Paper 000 matches the closed loop to s² + 2ζΩs + Ω² with ζ = 1, Ω = 3 and
claims a 1 s settling time with negligible overshoot. The zero at −k_i/k_p that
its PI adds makes the real response overshoot; setpoint weighting (P acting on
b·r − y) removes it. This example prints both designs on the linear model.

    uv run python examples/02_rate_design.py
"""

from __future__ import annotations

from controllers.airframe import DEFAULT_AIRFRAME
from controllers.design import design_rate_controller_meeting_spec, paper_design


def main() -> None:
    paper = paper_design(DEFAULT_AIRFRAME, axis=0)
    spec = design_rate_controller_meeting_spec(DEFAULT_AIRFRAME, axis=0)
    for name, d in (("paper ζ=1 Ω=3", paper), ("spec ≤1 s ≤2 %", spec)):
        print(
            f"{name:>16}: kp={d.kp:.4f} ki={d.ki:.4f} ki/kp={d.ki_over_kp:.3f} "
            f"overshoot={d.overshoot_pct:.2f}% settling={d.settling_5pct_s:.3f}s "
            f"(with 50 ms motor lag: {d.overshoot_pct_with_lag:.2f}%, "
            f"{d.settling_5pct_s_with_lag:.3f}s) poles={[f'{p:.2f}' for p in d.poles_s]}"
        )


if __name__ == "__main__":
    main()
