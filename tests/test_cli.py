"""The ``sitl scenario`` command line.

Two tests run it as a user would, in a subprocess (exit status, nothing but one
line on stderr); the rest call ``main(argv)`` in-process to keep the suite fast.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.cli import main

SITL = [sys.executable, "-m", "sitl.cli"]


def run(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*SITL, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def run_in_process(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_list_names_the_basic_scenarios(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, _ = run_in_process(capsys, "scenario", "--list")
    assert code == 0
    names = {line.split()[0] for line in stdout.splitlines() if line.strip()}
    assert {"hover", "free-fall", "rate-step-open-loop"} <= names


def test_hover_json_stays_within_a_centimetre_for_ten_seconds() -> None:
    out = run("scenario", "hover", "--json", "--duration", "10")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["scenario"] == "hover"
    assert doc["duration_s"] == 10.0
    assert doc["real_time_factor"] > 0
    assert set(doc["final_state"]) == {"pos_ned_m", "vel_ned_m_s", "q_wxyz", "rate_frd_rad_s"}
    assert doc["metrics"]["max_position_deviation_m"] < 0.01


def test_free_fall_json_matches_half_g_t_squared(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, _ = run_in_process(capsys, "scenario", "free-fall", "--json", "--duration", "2")
    assert code == 0
    m = json.loads(stdout)["metrics"]
    assert m["fallen_m"] == pytest.approx(0.5 * 9.81 * 2.0**2, rel=1e-6)


def test_plot_writes_png_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, _ = run_in_process(
        capsys, "scenario", "rate-step-open-loop", "--plot", str(tmp_path), "--json"
    )
    assert code == 0
    pngs = list(tmp_path.glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("scenario", "no-such-scenario"), "unknown scenario"),
        (("scenario", "hover", "--duration", "-3"), "positive"),
        (("scenario", "hover", "--duration", "abc"), "number"),
        (("scenario", "hover", "--seed", "x"), "integer"),
        (("scenario",), "--list"),
        (("bogus",), "invalid choice"),
    ],
)
def test_bad_input_gives_one_line_and_nonzero_exit(
    args: tuple[str, ...], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, stderr = run_in_process(capsys, *args)
    assert code != 0
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert needle in lines[0]


def test_bad_input_in_a_real_process_prints_no_traceback() -> None:
    out = run("scenario", "no-such-scenario")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "unknown scenario" in out.stderr
    assert "Traceback" not in out.stderr
