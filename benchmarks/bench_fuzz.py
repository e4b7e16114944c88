"""Long fuzz run: up to 10^6 hostile datagrams at a hovering ``sitl run`` over UDP.

Uses the generator and checks of ``tests/test_fuzz.py`` (``safe=True``: absurd values
only, from a foreign system id), prints datagrams per second, the largest position
deviation from the hover point, replies, and whether the vehicle is alive, free of
tracebacks and still answering. No asserts.

    uv run python benchmarks/bench_fuzz.py --datagrams 1000000 [--seed 1] [--unsafe]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests import test_fuzz as fz
from tests.conftest import OffsetAllocator, start_sitl


def main() -> None:
    ap = argparse.ArgumentParser(description="long MAVLink fuzz run against sitl run")
    ap.add_argument("--datagrams", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--unsafe", action="store_true", help="absurd commands of every kind")
    args = ap.parse_args()
    offset = OffsetAllocator(23900).next()
    sp = start_sitl(offset, speed=4.0, params={"MIS_TAKEOFF_ALT": fz.TAKEOFF_ALT_M})
    tm = fz.Telemetry(sp)
    try:
        fz.take_off(tm)
        time.sleep(2.0)
        with tm.lock:
            p0 = np.array(tm.positions[-1][1:])
            n0 = len(tm.positions)
        src = fz.FuzzSource(np.random.default_rng(args.seed), safe=not args.unsafe)
        res = fz.storm(sp, src, args.datagrams)
        with tm.lock:
            during = np.array([p[1:] for p in tm.positions[n0:]])
        dev = float(np.max(np.linalg.norm(during - p0, axis=1))) if len(during) else float("nan")
        print(
            f"{res.sent} datagrams in {res.wall_s:.1f} s ({res.sent / res.wall_s:.0f}/s), "
            f"{res.replies} replies to the fuzzer"
        )
        print(f"kinds: {res.kinds}")
        print(f"hover: max deviation {dev:.4f} m over {len(during)} LOCAL_POSITION_NED")
        alive = sp.alive()
        tracebacks = sum("Traceback" in ln for ln in sp.output)
        try:
            fz.assert_still_answers(tm)
            answers = True
        except AssertionError:
            answers = False
        print(f"alive {alive}; tracebacks {tracebacks}; still answers {answers}")
    finally:
        tm.close()
        sp.stop()


if __name__ == "__main__":
    main()
