"""Does replaying a 5-minute log at 20x keep up?

Writes a 300 s log with ``sitl run --afap --duration 300 --log`` (or takes ``--log FILE``),
then times: decoding the file, opening the replay (time index and model snapshots), the
replay loop at 20x feeding the model and the view (viser on a free port, no browser) at
the view's 25 Hz tick, and seeks back and forth. The loop runs on a fake clock that moves
one view period per tick, so the figure is the speed factor the machine could sustain:
log seconds replayed per wall second, to compare with 20x.

    uv run python benchmarks/bench_replay.py [--log FILE] [--duration 300]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.logtools import load_tlog  # noqa: E402
from gcs.replay import ReplaySource  # noqa: E402
from gcs.view import VIEW_RATE_HZ, GcsView  # noqa: E402

TARGET_SPEED = 20.0


class TickClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def make_log(path: Path, duration_s: float) -> float:
    t = time.perf_counter()
    cmd = [
        sys.executable, "-m", "sitl.cli", "run", "--afap", "--duration", str(duration_s),
        "--log", str(path), "--port-offset", "4700",
    ]  # fmt: skip
    subprocess.run(cmd, cwd=ROOT, check=True, timeout=600, capture_output=True)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description="Replay a 5-minute log at 20x through model and view")
    ap.add_argument("--log", type=Path, help="replay this tlog instead of writing one")
    ap.add_argument("--duration", type=float, default=300.0, help="log length to write (s)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    path = args.log
    if path is None:
        path = tmp / "flight.tlog"
        gen_s = make_log(path, args.duration)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB) in {gen_s:.1f} s")

    t = time.perf_counter()
    log = load_tlog(path)
    load_s = time.perf_counter() - t
    rate = len(log.messages) / max(log.duration_s, 1e-9)
    print(
        f"decoded {len(log.messages)} records, {log.duration_s:.1f} s of log "
        f"({rate:.0f} msg/s) in {load_s:.2f} s; {log.corruption_text}"
    )
    clock = TickClock()
    t = time.perf_counter()
    src = ReplaySource(log, clock)
    open_s = time.perf_counter() - t
    print(f"opened replay (time index, {src.snapshot_count} snapshots) in {open_s:.2f} s")

    view = GcsView(src, host="127.0.0.1", port=0)
    try:
        src.set_speed(TARGET_SPEED)
        src.play()
        period_s = 1.0 / VIEW_RATE_HZ
        ticks = 0
        worst_s = 0.0
        t = time.perf_counter()
        while src.timeline.playing:
            clock.t += period_s
            t_tick = time.perf_counter()
            view.step()
            worst_s = max(worst_s, time.perf_counter() - t_tick)
            ticks += 1
        loop_s = time.perf_counter() - t
        achieved = log.duration_s / loop_s
        print(
            f"replayed {log.duration_s:.1f} s at {TARGET_SPEED:g}x in {ticks} view ticks: "
            f"{loop_s:.2f} s of work -> sustainable {achieved:.1f}x "
            f"({achieved / TARGET_SPEED:.1f} times the 20x target); "
            f"mean tick {1e3 * loop_s / ticks:.2f} ms, worst {1e3 * worst_s:.1f} ms "
            f"(budget {1e3 * period_s:.0f} ms)"
        )
        seeks = []
        for target in (log.duration_s * 0.9, log.duration_s * 0.1, log.duration_s * 0.55, 1.0):
            t = time.perf_counter()
            src.seek(target)
            view.refresh()
            seeks.append(time.perf_counter() - t)
        print("seek 90% -> 10% -> 55% -> 1 s: " + ", ".join(f"{1e3 * s:.0f} ms" for s in seeks))
        verdict = "keeps up" if achieved >= TARGET_SPEED else "does NOT keep up"
        print(f"verdict: replay at {TARGET_SPEED:g}x {verdict}")
    finally:
        view.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
