"""Every numbered example runs to completion (they are part of the product)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("[0-9][0-9]_*.py"))
# Extra arguments so examples that start a vehicle stay off the default ports.
ARGS = {"03_mavsdk_takeoff_land.py": ["--port-offset", "4100", "--speed", "4"]}


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 3


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(path: Path) -> None:
    doc = path.read_text().split('"""')[1]
    assert doc.strip(), f"{path.name} must open with a tutorial docstring"
    out = subprocess.run(
        [sys.executable, str(path), *ARGS.get(path.name, [])],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
