"""Input decoupling L_I (paper 000 eq. 10-11) and a saturating wrench mixer.

L_I maps the four controller outputs (u_r0 collective, u_r1..u_r3 per axis) to per-motor
signals u_s = G·[u_r1, u_r2, u_r3] + H·u_r0 such that (eq. 12)

    τx = 2l·u_r1,   τy = 2l·u_r2,   τz = 4κ·u_r3,   T = 4·u_r0,   κ = θb/θa

for the plus frame with the paper's G, H. For any frame, G is derived from the
allocation matrix A (rows T, τx, τy, τz): G = pinv(A)[:, 1:]·diag(2l, 2l, 4κ),
H = 4·pinv(A)[:, 0]; for plus this is exactly the paper's integer G and H = 1.

:class:`WrenchMixer` is paper 001's "command conversion": collective thrust [N] and
body torque [N·m] to per-motor thrust [N] within the rotors' range, keeping attitude
authority first (roll/pitch, then yaw, then collective).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.airframe import Airframe

PAPER_G_PLUS = np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [0.0, -1.0, -1.0], [1.0, 0.0, 1.0]])
"""Paper 000 eq. 11, G for the plus frame (motor 1 front, 2 right, 3 back, 4 left)."""

PAPER_H = np.ones((4, 1))
"""Paper 000 eq. 11, H."""


def decoupling_gains_n_m(airframe: Airframe) -> tuple[float, float, float]:
    """Torque per unit of u_r1, u_r2, u_r3 under L_I (eq. 12): (2l, 2l, 4κ)."""
    kappa = airframe.theta_b_nm_per_unit2 / airframe.theta_a_n_per_unit2
    return (2.0 * airframe.arm_length_m, 2.0 * airframe.arm_length_m, 4.0 * kappa)


def decoupling_matrices(airframe: Airframe) -> tuple[np.ndarray, np.ndarray]:
    """(G (4×3), H (4×1)) of L_I for the airframe's frame, so that eq. 12 holds."""
    pinv = np.linalg.pinv(airframe.allocation_matrix())
    g = pinv[:, 1:] @ np.diag(decoupling_gains_n_m(airframe))
    h = 4.0 * pinv[:, :1]
    # Strip pinv round-off so the plus frame yields the paper's integers bit for bit.
    for m in (g, h):
        near = np.abs(m - np.round(m)) < 1e-12
        m[near] = np.round(m[near])
    return g, h


class InputDecoupling:
    """L_I: (u_r0, u_r1, u_r2, u_r3) → u_s (4,), plain floats on the hot path."""

    __slots__ = ("_g", "_h", "g_matrix", "h_matrix")

    def __init__(self, airframe: Airframe) -> None:
        g, h = decoupling_matrices(airframe)
        self.g_matrix = g
        self.h_matrix = h
        self._g = [tuple(float(v) for v in row) for row in g]
        self._h = [float(v) for v in h[:, 0]]

    def apply(self, u_r0: float, u_r1: float, u_r2: float, u_r3: float) -> list[float]:
        return [
            gi[0] * u_r1 + gi[1] * u_r2 + gi[2] * u_r3 + hi * u_r0
            for gi, hi in zip(self._g, self._h, strict=True)
        ]


class WrenchMixer:
    """Collective thrust + body torque → per-motor thrust with torque priority.

    Saturation strategy: (1) if the roll/pitch differential alone spans more than a
    motor's range it is scaled down (direction kept) and yaw is dropped; (2) yaw is
    scaled down until roll/pitch + yaw fits the range; (3) the collective is shifted
    (not the torque) to bring every motor inside [0, f_max]. Thrust is thus the first
    thing given up, yaw the second, the roll/pitch ratio never.
    """

    __slots__ = ("_alloc", "_b_rp", "_b_y", "_h", "airframe")

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe
        alloc = airframe.allocation_matrix()
        pinv = np.linalg.pinv(alloc)
        self._alloc = alloc
        self._h = [float(v) for v in pinv[:, 0]]
        self._b_rp = [(float(r[1]), float(r[2])) for r in pinv]
        self._b_y = [float(r[3]) for r in pinv]

    def max_motor_thrust_n(self, battery_v: float | None = None) -> float:
        return self.airframe.max_thrust_n(battery_v) / 4.0

    def mix(
        self,
        thrust_n: float,
        torque_frd_nm: np.ndarray | list[float] | tuple[float, float, float],
        max_motor_thrust_n: float | None = None,
    ) -> np.ndarray:
        """Per-motor thrust [N], shape (4,), each in [0, max_motor_thrust_n]."""
        f_max = self.max_motor_thrust_n() if max_motor_thrust_n is None else max_motor_thrust_n
        tx = float(torque_frd_nm[0])
        ty = float(torque_frd_nm[1])
        tz = float(torque_frd_nm[2])
        if not (math.isfinite(thrust_n) and math.isfinite(tx + ty + tz)):
            raise ValueError(f"wrench must be finite, got T={thrust_n}, τ=({tx}, {ty}, {tz})")
        if not f_max > 0.0:
            raise ValueError(f"max_motor_thrust_n must be > 0 N, got {f_max}")
        d_rp = [bx * tx + by * ty for bx, by in self._b_rp]
        d_y = [b * tz for b in self._b_y]
        span_rp = max(d_rp) - min(d_rp)
        if span_rp > f_max:
            s = f_max / span_rp
            d_rp = [v * s for v in d_rp]
            d_y = [0.0, 0.0, 0.0, 0.0]
        # Largest yaw scale k ∈ [0, 1] such that span(d_rp + k·d_y) ≤ f_max: every pair
        # (i, j) bounds k linearly, and k = 0 is feasible after step (1).
        k = 1.0
        full = [a + b for a, b in zip(d_rp, d_y, strict=True)]
        pairs = zip(d_y, d_rp, strict=True) if max(full) - min(full) > f_max else ()
        for yi, ri in pairs:
            for yj, rj in zip(d_y, d_rp, strict=True):
                slope = yi - yj
                if slope > 0.0:
                    bound = (f_max - (ri - rj)) / slope
                    if bound < k:
                        k = bound
        if k < 0.0:
            k = 0.0
        d = [a + k * b for a, b in zip(d_rp, d_y, strict=True)]
        c = thrust_n / 4.0
        c_lo = -min(d)
        c_hi = f_max - max(d)
        c = min(max(c, c_lo), c_hi) if c_lo <= c_hi else 0.5 * (c_lo + c_hi)
        out = []
        for h, di in zip(self._h, d, strict=True):
            f = c * 4.0 * h + di
            # Round-off guard only: the steps above already keep f inside the range.
            out.append(0.0 if f < 0.0 else (f_max if f > f_max else f))
        return np.array(out)

    def wrench(self, motor_thrust_n: np.ndarray) -> np.ndarray:
        """[T, τx, τy, τz] that per-motor thrusts produce (T positive up, τ FRD)."""
        return self._alloc @ np.asarray(motor_thrust_n, dtype=float)
