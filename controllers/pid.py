"""Discrete PI/PID by Tustin emulation, with paper 000's conditional-integration anti-windup.

Continuous law (paper 000 eq. 15, extended with a filtered derivative and setpoint
weighting for the classical baseline and paper 001's PIDs)::

    u_p = kp·(b·r − y) + ki·∫ g dt + kd·s/(T_f·s + 1)·(x),   u = sat(u_p)

where ``x`` is ``−y`` (derivative on measurement) or ``e`` and ``g`` is the gated
integrator input of eq. 16-17: ``g = e`` while ``u_p`` is inside (u_min, u_max), or
while saturated if ``e`` drives ``u_p`` back inside; otherwise ``g = 0``.

Every continuous term is emulated with the bilinear (Tustin) map s = 2/Ts·(z−1)/(z+1):

    integrator   I_k = I_{k−1} + ki·Ts/2·(g_k + g_{k−1})
    derivative   D_k = a·D_{k−1} + c·(x_k − x_{k−1}),  a = (2T_f − Ts)/(2T_f + Ts),
                                                       c = 2·kd/(2T_f + Ts)

When the gate closes, the integrator advances only as far as brings the output onto
the limit (the sampled image of eq. 17, where the continuous integrator runs until the
output touches u_max) and then holds; the stored g_{k−1} is zeroed so the frozen
integrator does not creep half a step later.

The hot call :meth:`Pid.update` works on plain Python floats only: the rate loop
runs at 250 Hz inside a simulator that must run ≥ 100× real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class GainError(ValueError):
    """A gain set that cannot define a stable, well-posed controller."""


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise GainError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains of one discrete PID channel.

    ``u_max`` is the symmetric output limit (paper 000's u_i,max); ``u_min`` defaults
    to ``−u_max`` and may be set for a one-sided limit (e.g. paper 001 eq. 30,
    F_d,min/max). ``e_max`` clips the error before use (paper 001 eq. 29, 35).
    ``d_filter_tau_s`` is T_f of the derivative filter; it must be > 0 when
    ``kd > 0`` because a pure Tustin differentiator oscillates at Nyquist.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    ts_s: float = 0.004
    u_max: float = math.inf
    u_min: float | None = None
    setpoint_weight: float = 1.0
    d_filter_tau_s: float = 0.0
    derivative_on_measurement: bool = True
    anti_windup: bool = True
    e_max: float = math.inf

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "ts_s", "setpoint_weight", "d_filter_tau_s"):
            _check_finite(name, getattr(self, name))
        if self.kp < 0 or self.ki < 0 or self.kd < 0:
            raise GainError(
                f"PID gains must be non-negative (kp={self.kp}, ki={self.ki}, kd={self.kd}); "
                "flip the sign of the error instead of the gains"
            )
        if self.ts_s <= 0:
            raise GainError(f"sample time ts_s must be > 0 s, got {self.ts_s}")
        if math.isnan(self.u_max) or self.u_max <= 0:
            raise GainError(f"u_max must be > 0 (use math.inf for no limit), got {self.u_max}")
        if self.u_min is not None and (math.isnan(self.u_min) or self.u_min >= self.u_max):
            raise GainError(f"u_min ({self.u_min}) must be below u_max ({self.u_max})")
        if math.isnan(self.e_max) or self.e_max <= 0:
            raise GainError(f"e_max must be > 0 (use math.inf for no clip), got {self.e_max}")
        if not 0.0 <= self.setpoint_weight <= 1.0:
            raise GainError(f"setpoint_weight b must be in [0, 1], got {self.setpoint_weight}")
        if self.d_filter_tau_s < 0:
            raise GainError(f"d_filter_tau_s must be >= 0 s, got {self.d_filter_tau_s}")
        if self.kd > 0 and self.d_filter_tau_s <= 0:
            raise GainError(
                "kd > 0 needs a derivative filter: set d_filter_tau_s > 0 "
                f"(e.g. {5 * self.ts_s:g} s = 5·Ts)"
            )

    @property
    def lower_limit(self) -> float:
        return -self.u_max if self.u_min is None else self.u_min


class Pid:
    """One discrete PID channel; ``update`` costs a few µs of plain float arithmetic."""

    __slots__ = (
        "_a_d",
        "_b",
        "_c_d",
        "_d",
        "_dmeas",
        "_e_max",
        "_g_prev",
        "_gains",
        "_hi",
        "_i",
        "_ki_half_ts",
        "_kp",
        "_lo",
        "_use_aw",
        "_x_prev",
        "integrator_frozen",
        "saturated",
        "u_unsat",
    )

    def __init__(self, gains: PidGains) -> None:
        self._gains = gains
        self._i = 0.0
        self._d = 0.0
        self._g_prev = 0.0
        self._x_prev: float | None = None
        self.u_unsat = 0.0
        self.saturated = False
        self.integrator_frozen = False
        self._load(gains)

    def _load(self, g: PidGains) -> None:
        self._kp = g.kp
        self._b = g.setpoint_weight
        self._ki_half_ts = 0.5 * g.ki * g.ts_s
        if g.kd > 0.0:
            den = 2.0 * g.d_filter_tau_s + g.ts_s
            self._a_d = (2.0 * g.d_filter_tau_s - g.ts_s) / den
            self._c_d = 2.0 * g.kd / den
        else:
            self._a_d = 0.0
            self._c_d = 0.0
        self._hi = g.u_max
        self._lo = g.lower_limit
        self._e_max = g.e_max
        self._dmeas = g.derivative_on_measurement
        self._use_aw = g.anti_windup

    @property
    def gains(self) -> PidGains:
        return self._gains

    @property
    def integrator(self) -> float:
        return self._i

    def set_gains(self, gains: PidGains) -> None:
        """Swap gains keeping the integrator state (bumpless for equal outputs)."""
        self._gains = gains
        self._load(gains)

    def reset(self, integrator: float = 0.0) -> None:
        self._i = integrator
        self._d = 0.0
        self._g_prev = 0.0
        self._x_prev = None
        self.u_unsat = 0.0
        self.saturated = False
        self.integrator_frozen = False

    def update(self, ref: float, meas: float) -> float:
        """One sample: reference and measurement in, saturated output out."""
        e = ref - meas
        em = self._e_max
        if e > em:
            e = em
        elif e < -em:
            e = -em
        p = self._kp * (self._b * ref - meas) if self._b != 1.0 else self._kp * e

        d = 0.0
        if self._c_d != 0.0:
            x = -meas if self._dmeas else e
            xp = self._x_prev
            # First sample: no history, so no derivative kick.
            d = self._a_d * self._d + self._c_d * (x - (x if xp is None else xp))
            self._x_prev = x
            self._d = d

        i_new = self._i + self._ki_half_ts * (e + self._g_prev)
        u = p + i_new + d
        hi = self._hi
        lo = self._lo
        frozen = False
        # Eq. 16-17: integrate only inside the limits, or when e pushes back inside.
        if self._use_aw and u >= hi and e > 0.0:
            # Integrate only up to the limit, then hold: the continuous eq. 17 runs the
            # integrator until the output touches u_max, never past it.
            frozen = True
            i_lim = hi - p - d
            if i_lim > self._i:
                self._i = i_lim
            u = p + self._i + d
            self._g_prev = 0.0
        elif self._use_aw and u <= lo and e < 0.0:
            frozen = True
            i_lim = lo - p - d
            if i_lim < self._i:
                self._i = i_lim
            u = p + self._i + d
            self._g_prev = 0.0
        else:
            self._i = i_new
            self._g_prev = e
        self.integrator_frozen = frozen
        self.u_unsat = u
        if u > hi:
            self.saturated = True
            return hi
        if u < lo:
            self.saturated = True
            return lo
        self.saturated = False
        return u
