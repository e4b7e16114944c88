"""The instrument panel above the tabs: an artificial horizon and the flight numbers.

One HTML widget, redrawn at ``INSTRUMENT_RATE_HZ`` and only when what it shows (rounded
as displayed) changed, so a vehicle sitting on the ground costs nothing on the wire.
"""

from __future__ import annotations

import math

import viser

from gcs.instruments import Instruments, Level, read
from gcs.vehicle_model import VehicleModel
from gcs.view.source import Snapshot

INSTRUMENT_RATE_HZ = 5.0
HORIZON_PX = 110
PITCH_PX_PER_DEG = 1.5
LEVEL_COLOURS = {
    Level.OK: "#2e7d32",
    Level.LOW: "#e6a100",
    Level.CRITICAL: "#d32f2f",
    Level.UNKNOWN: "#777",
}


def _num(x: float, digits: int = 1, unit: str = "") -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}{unit}"


def horizon_svg(roll_deg: float, pitch_deg: float) -> str:
    """Sky over ground, rolled by the vehicle's roll and moved by its pitch, under a
    fixed aircraft symbol (nose up moves the horizon down)."""
    r = HORIZON_PX / 2
    roll = roll_deg if math.isfinite(roll_deg) else 0.0
    shift = (pitch_deg if math.isfinite(pitch_deg) else 0.0) * PITCH_PX_PER_DEG
    ladder = "".join(
        f'<line x1="{r - 12}" x2="{r + 12}" y1="{r + shift - d * PITCH_PX_PER_DEG:.1f}" '
        f'y2="{r + shift - d * PITCH_PX_PER_DEG:.1f}" stroke="white" stroke-width="1"/>'
        for d in (-20, -10, 10, 20)
    )
    return (
        f'<svg width="{HORIZON_PX}" height="{HORIZON_PX}" viewBox="0 0 {HORIZON_PX} {HORIZON_PX}">'
        f'<clipPath id="hc"><circle cx="{r}" cy="{r}" r="{r - 1}"/></clipPath>'
        f'<g clip-path="url(#hc)"><g transform="rotate({-roll:.1f} {r} {r})">'
        f'<rect x="-{r}" y="-{HORIZON_PX}" width="{HORIZON_PX * 2}" '
        f'height="{HORIZON_PX + r + shift:.1f}" fill="#3b8ed8"/>'
        f'<rect x="-{r}" y="{r + shift:.1f}" width="{HORIZON_PX * 2}" height="{HORIZON_PX * 2}" '
        f'fill="#8a5a2b"/>{ladder}</g></g>'
        f'<circle cx="{r}" cy="{r}" r="{r - 1}" fill="none" stroke="#333" stroke-width="2"/>'
        f'<path d="M{r - 30} {r} h20 l10 8 l10 -8 h20" fill="none" stroke="#ff0" '
        f'stroke-width="3"/></svg>'
    )


def render(i: Instruments) -> str:
    bat_colour = LEVEL_COLOURS[i.battery_level]
    ready_colour = "#2e7d32" if i.ready else "#d32f2f"
    mins, secs = divmod(int(max(0.0, i.flight_time_s)), 60)
    cell = 'style="padding:0 6px 0 0;white-space:nowrap"'
    rows = [
        ("Roll / pitch", f"{_num(i.roll_deg, 0, '°')} / {_num(i.pitch_deg, 0, '°')}"),
        ("Heading", _num(i.heading_deg, 0, "°")),
        ("Altitude", _num(i.alt_rel_m, 1, " m")),
        ("Climb", f"{i.climb_m_s:+.1f} m/s" if math.isfinite(i.climb_m_s) else "–"),
        ("Ground speed", _num(i.ground_speed_m_s, 1, " m/s")),
        ("Home", f"{_num(i.home_distance_m, 1, ' m')} at {_num(i.home_bearing_deg, 0, '°')}"),
        ("Flight time", f"{mins}:{secs:02d}"),
        (
            "Battery",
            f'<span style="color:{bat_colour};font-weight:bold">'
            f"{_num(i.battery_v, 2, ' V')} {_num(i.battery_pct, 0, ' %')}</span>",
        ),
        ("GPS", f"{i.gps_fix} · {i.gps_sats} sats · HDOP {_num(i.gps_hdop, 1)}"),
        (
            "Estimator",
            f'<span style="color:{LEVEL_COLOURS[i.estimator_level]}">{i.estimator}</span>',
        ),
        (
            "Link",
            f"{_num(i.link_quality_pct, 1, ' %')} ({i.packets_received} rx, {i.packets_lost} lost)",
        ),
    ]
    table = "".join(f"<tr><td {cell}>{k}</td><td {cell}><b>{v}</b></td></tr>" for k, v in rows)
    return (
        f'<div style="font-size:12px;font-family:sans-serif">'
        f'<div style="color:{ready_colour};font-weight:bold;margin-bottom:4px" '
        f'id="gcs-readiness">{i.readiness}</div>'
        f'<div style="display:flex;gap:8px;align-items:flex-start">'
        f"{horizon_svg(i.roll_deg, i.pitch_deg)}<table>{table}</table></div></div>"
    )


class InstrumentPanel:
    def __init__(self, gui: viser.GuiApi) -> None:
        self.html = gui.add_html(render(read(VehicleModel())))
        self._next_s = -math.inf
        self.last: Instruments | None = None

    def refresh(self, snap: Snapshot) -> None:
        # The snapshot's clock: live, the GCS's; in a replay, the log's (a seek back redraws).
        period_s = 1.0 / INSTRUMENT_RATE_HZ
        if 0.0 < self._next_s - snap.t_s <= period_s:
            return
        self._next_s = snap.t_s + period_s
        self.last = read(snap.model)
        text = render(self.last)
        if text != self.html.content:
            self.html.content = text


def build(gui: viser.GuiApi) -> InstrumentPanel:
    return InstrumentPanel(gui)
