"""The dependency direction of DESIGN.md, checked on the source: controllers import
nothing of the project but themselves; gcs reaches sitl only over MAVLink."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def imported_modules(package: str) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module)
        out[str(path.relative_to(ROOT))] = names
    return out


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("controllers", ("sitl", "gcs", "pymavlink", "mavsdk", "viser", "socket", "time")),
        ("gcs", ("sitl",)),
    ],
)
def test_dependencies_point_one_way(package: str, forbidden: tuple[str, ...]) -> None:
    offenders = {
        path: sorted(m for m in mods if m.split(".")[0] in forbidden)
        for path, mods in imported_modules(package).items()
    }
    offenders = {p: m for p, m in offenders.items() if m}
    assert not offenders, offenders


def test_the_physics_never_sees_mavlink() -> None:
    for module in ("plant", "environment", "sensors", "sim", "clock"):
        mods = imported_modules("sitl")[f"sitl/{module}.py"]
        assert not {m for m in mods if m.startswith(("pymavlink", "sitl.mavlink", "socket"))}
