"""Plots tab: body rates, attitude, position, motors, battery, the navigation estimate's
error against a simulator's truth (and the ghost's offset).

uPlot charts fed from the model's ring buffers at ``PLOT_RATE_HZ``. The time axis is
seconds before now (the cursor, in a replay), not uPlot's default epoch dates. A
series that is missing (setpoints stored as NaN while nothing commands them) leaves
a gap: uPlot's own y auto-range turns to NaN when any sample is NaN and blanks the
whole chart, so the y range is computed here from the finite samples and sent only
when its rounded bounds change (a new range rebuilds the chart in the browser).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import viser
from viser import uplot

from gcs.vehicle_model import TimeSeries
from gcs.view.source import Snapshot

PLOT_RATE_HZ = 4.0
# Points per series sent to the browser: a chart is a few hundred pixels wide, and the
# whole series is resent on each redraw, so this bounds the tab's bandwidth.
PLOT_POINTS = 240
# Room for labels like "-2,000" or "16.25" on the y axis (uPlot's default clips them).
Y_AXIS_PX = 60
AXES = (uplot.Axis(), uplot.Axis(size=Y_AXIS_PX))
PLOT_WINDOWS_S = {"10 s": 10.0, "30 s": 30.0, "60 s": 60.0}
COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b")
RAD_TO_DEG = 180.0 / math.pi


def y_range(
    columns: list[np.ndarray], min_span: float, current: tuple[float, float] | None = None
) -> tuple[float, float] | None:
    """Bounds that hold every finite sample; None when there is none.

    The current bounds are kept while they hold the data and the data fill at least a
    quarter of them, so a chart is rebuilt only when its data move out (or shrink a
    lot); new bounds are rounded out to half a decade, at least ``min_span`` apart (a
    hovering vehicle's noise does not fill the chart)."""
    finite = [c[np.isfinite(c)] for c in columns]
    finite = [c for c in finite if len(c)]
    if not finite:
        return None
    lo = min(float(c.min()) for c in finite)
    hi = max(float(c.max()) for c in finite)
    if current is not None:
        c_lo, c_hi = current
        if c_lo <= lo and hi <= c_hi and (hi - lo) >= 0.25 * (c_hi - c_lo):
            return current
        if c_lo <= lo and hi <= c_hi and c_hi - c_lo <= min_span * 1.5:
            return current
    span = max(hi - lo, min_span)
    mid = 0.5 * (lo + hi)
    lo, hi = min(lo, mid - span / 2), max(hi, mid + span / 2)
    step = 10.0 ** math.floor(math.log10(span)) / 2.0
    return math.floor((lo - 0.05 * span) / step) * step, math.ceil((hi + 0.05 * span) / step) * step


def decimate(
    t_s: np.ndarray, columns: list[np.ndarray], points: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """At most ``points`` samples (every k-th, always the newest), as float32."""
    n = len(t_s)
    idx = np.arange(n)
    if n > points:
        stride = -(-n // points)
        idx = np.arange(n - 1, -1, -stride)[::-1]
    return t_s[idx].astype(np.float32), [c[idx].astype(np.float32) for c in columns]


class PlotsPanel:
    def __init__(self, gui: viser.GuiApi, has_ghost: bool) -> None:
        self._gui = gui
        self._next_s = 0.0
        self._ranges: dict[int, tuple[float, float]] = {}
        self._min_span: dict[int, float] = {}
        self.plot_window = gui.add_dropdown("Window", tuple(PLOT_WINDOWS_S), initial_value="30 s")
        rates = ("p", "q", "r", "p sp", "q sp", "r sp")
        self.p_rates = self._plot("Body rates (rad/s)", rates, min_span=0.2)
        self.p_att = self._plot("Attitude (deg)", ("roll", "pitch", "yaw"), min_span=5.0)
        position = ("n", "e", "d", "n ref", "e ref", "d ref")
        self.p_pos = self._plot("Position NED (m)", position, min_span=1.0)
        self.p_motors = self._plot("Motor commands", ("m1", "m2", "m3", "m4"), min_span=0.1)
        self.p_batt = self._plot("Battery (V)", ("V",), min_span=0.5)
        # From a simulator that sends its truth (SIM_STATE); empty otherwise.
        est = ("|Δ|", "Δn", "Δe", "Δd")
        self.p_est = self._plot("Estimate − truth (m)", est, min_span=0.2)
        ghost = ("|Δ|", "Δn", "Δe", "Δd")
        self.p_ghost = self._plot("Position − ghost (m)", ghost, 0.2) if has_ghost else None

    def _plot(self, title: str, labels: tuple[str, ...], min_span: float) -> Any:
        series = [uplot.Series(label="t (s)")]
        for i, lab in enumerate(labels):
            if lab.endswith(("ref", "sp")):
                series.append(
                    uplot.Series(label=lab, stroke=COLOURS[i % 6], width=1.0, dash=(6.0, 4.0))
                )
            else:
                series.append(uplot.Series(label=lab, stroke=COLOURS[i % 6], width=1.5))
        data = (np.zeros(1), *(np.zeros(1) for _ in labels))
        handle = self._gui.add_uplot(
            data,
            tuple(series),
            title=title,
            aspect=2.0,
            scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(-1.0, 1.0))},
            axes=AXES,
            # Room above the top tick label, which uPlot would draw under the title.
            padding=(10, 24, 0, 0),
        )
        self._min_span[id(handle)] = min_span
        return handle

    def _show(self, handle: Any, t_s: np.ndarray, columns: list[np.ndarray]) -> None:
        current = self._ranges.get(id(handle))
        rng = y_range(columns, self._min_span[id(handle)], current)
        if rng is not None and rng != current:
            self._ranges[id(handle)] = rng
            handle.scales = {"x": uplot.Scale(time=False), "y": uplot.Scale(range=rng)}
        t_s, columns = decimate(t_s, columns, PLOT_POINTS)
        handle.data = (t_s, *columns)

    @property
    def window_s(self) -> float:
        return PLOT_WINDOWS_S.get(str(self.plot_window.value), 30.0)

    def refresh(self, snap: Snapshot) -> None:
        now = time.monotonic()
        if now < self._next_s:
            return
        self._next_s = now + 1.0 / PLOT_RATE_HZ
        self.redraw(snap)

    def redraw(self, snap: Snapshot) -> None:
        m = snap.model
        w = self.window_s
        t_now = snap.t_s

        def put(
            handle: Any, series: TimeSeries, scale: float = 1.0, cols: int | None = None
        ) -> None:
            t, v = series.arrays(w)
            if len(t) < 2:
                return
            v = v if cols is None else v[:, :cols]
            self._show(handle, t - t_now, [v[:, i] * scale for i in range(v.shape[1])])

        put(self.p_rates, m.series_rates)
        put(self.p_att, m.series_attitude, RAD_TO_DEG)
        put(self.p_pos, m.series_position)
        put(self.p_motors, m.series_motors)
        put(self.p_batt, m.series_battery, cols=1)
        put(self.p_est, m.series_est_error)
        g = snap.ghost
        if self.p_ghost is not None and g is not None:
            t, d = g.diff_t_s, g.diff_ned_m
            keep = (t <= t_now) & (t >= t_now - w)
            if np.count_nonzero(keep) >= 2:
                d = d[keep]
                norm = np.linalg.norm(d, axis=1)
                self._show(self.p_ghost, t[keep] - t_now, [norm, d[:, 0], d[:, 1], d[:, 2]])


def build(gui: viser.GuiApi, has_ghost: bool) -> PlotsPanel:
    return PlotsPanel(gui, has_ghost)
