"""A gamepad or joystick on the ground station's host, as virtual sticks' input.

QGroundControl reads joysticks through SDL2 and shapes each axis with a deadband and an
exponential curve before it sends MANUAL_CONTROL; this does the same over an injected
``InputBackend``: ``PygameBackend`` (SDL2 through pygame) or ``EvdevBackend`` (Linux
``/dev/input``) when installed, or any object with ``poll()`` (the tests' scripted one).

Axes follow SDL's convention (each in [-1, 1], a stick pushed up or left is negative);
``AxisMap`` says which axis is which stick (mode 2 by default: left stick throttle and
yaw, right stick pitch and roll, as QGroundControl's default calibration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol


class GamepadError(RuntimeError):
    """No usable device or backend; the message says which and what to install."""


@dataclass(frozen=True)
class GamepadFrame:
    """One reading of the device: its axes, raw, in [-1, 1]."""

    axes: tuple[float, ...]


class InputBackend(Protocol):
    name: str

    def poll(self) -> GamepadFrame | None:
        """The device's axes now, or None when it is gone."""
        ...


@dataclass(frozen=True)
class AxisMap:
    throttle: int = 1  # left stick, vertical
    yaw: int = 0  # left stick, horizontal
    pitch: int = 3  # right stick, vertical
    roll: int = 2  # right stick, horizontal
    invert_throttle: bool = True  # SDL: up is negative; throttle up is more
    invert_yaw: bool = False
    invert_pitch: bool = True  # stick forward (up) is pitch forward (MANUAL_CONTROL x > 0)
    invert_roll: bool = False
    deadband: float = 0.05
    expo: float = 0.3

    def __post_init__(self) -> None:
        if not 0.0 <= self.deadband < 0.5:
            raise ValueError(f"deadband must be in [0, 0.5), got {self.deadband}")
        if not 0.0 <= self.expo <= 1.0:
            raise ValueError(f"expo must be in [0, 1], got {self.expo}")
        for name in ("throttle", "yaw", "pitch", "roll"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} axis index must be >= 0")


def shape(value: float, deadband: float, expo: float) -> float:
    """A centred axis through a deadband (rescaled so full travel still gives ±1) and
    the RC expo curve (1 − e)·v + e·v³: fine control near centre, full authority at
    the ends, monotonic and odd."""
    if not math.isfinite(value):
        return 0.0
    v = max(-1.0, min(1.0, value))
    mag = abs(v)
    if mag <= deadband:
        return 0.0
    v = math.copysign((mag - deadband) / (1.0 - deadband), v)
    return (1.0 - expo) * v + expo * v**3


@dataclass(frozen=True)
class StickCommand:
    throttle: float  # 0..1, 0.5 centre (PX4's centred throttle)
    yaw: float
    pitch: float
    roll: float


class Gamepad:
    """A backend read through an ``AxisMap``: ``read()`` gives shaped stick positions,
    or None when the device is gone (the sticks then spring back)."""

    def __init__(self, backend: InputBackend, mapping: AxisMap | None = None) -> None:
        self.backend = backend
        self.mapping = mapping or AxisMap()

    def _axis(self, axes: Sequence[float], index: int, invert: bool) -> float:
        if index >= len(axes):
            raise GamepadError(
                f"{self.backend.name}: axis {index} asked for, the device has {len(axes)}"
            )
        v = float(axes[index])
        return -v if invert else v

    def read(self) -> StickCommand | None:
        frame = self.backend.poll()
        if frame is None:
            return None
        m, a = self.mapping, frame.axes
        db, ex = m.deadband, m.expo
        throttle_c = shape(self._axis(a, m.throttle, m.invert_throttle), db, ex)
        return StickCommand(
            throttle=(throttle_c + 1.0) / 2.0,
            yaw=shape(self._axis(a, m.yaw, m.invert_yaw), db, ex),
            pitch=shape(self._axis(a, m.pitch, m.invert_pitch), db, ex),
            roll=shape(self._axis(a, m.roll, m.invert_roll), db, ex),
        )


class ScriptedBackend:
    """A device whose axes a test (or a script) sets: ``axes = (...)``, ``None`` = gone."""

    name = "scripted gamepad"

    def __init__(self, n_axes: int = 4) -> None:
        self.axes: tuple[float, ...] | None = (0.0,) * n_axes

    def poll(self) -> GamepadFrame | None:
        return None if self.axes is None else GamepadFrame(tuple(self.axes))


class PygameBackend:
    """The first joystick SDL2 sees, through pygame (as QGroundControl reads joysticks)."""

    def __init__(self, index: int = 0) -> None:
        try:
            import pygame  # pyright: ignore[reportMissingImports]
        except ImportError:
            raise GamepadError("gamepad: pygame is not installed (pip install pygame)") from None
        self._pg: Any = pygame
        pygame.display.init()  # SDL's event pump, needed for joystick state
        pygame.joystick.init()
        if pygame.joystick.get_count() <= index:
            raise GamepadError(
                f"gamepad: no joystick {index} (SDL sees {pygame.joystick.get_count()})"
            )
        self._js = pygame.joystick.Joystick(index)
        self._js.init()
        self.name = str(self._js.get_name())

    def poll(self) -> GamepadFrame | None:
        pg = self._pg
        pg.event.pump()
        if not self._js.get_init():
            return None
        return GamepadFrame(
            tuple(float(self._js.get_axis(i)) for i in range(self._js.get_numaxes()))
        )


class EvdevBackend:
    """A Linux input device (``/dev/input/eventN``) through python-evdev; absolute axes
    are scaled from their reported range to [-1, 1]."""

    def __init__(self, path: str) -> None:
        try:
            import evdev  # pyright: ignore[reportMissingImports]
        except ImportError:
            raise GamepadError("gamepad: evdev is not installed (pip install evdev)") from None
        try:
            self._dev: Any = evdev.InputDevice(path)
        except OSError as exc:
            raise GamepadError(f"gamepad: {path}: {exc.strerror or exc}") from None
        self.name = str(self._dev.name)
        abs_caps = self._dev.capabilities().get(evdev.ecodes.EV_ABS, [])
        self._codes = [code for code, _info in abs_caps]
        self._ranges = {code: (info.min, info.max) for code, info in abs_caps}

    def poll(self) -> GamepadFrame | None:
        axes = []
        try:
            for code in self._codes:
                lo, hi = self._ranges[code]
                raw = self._dev.absinfo(code).value
                axes.append(2.0 * (raw - lo) / (hi - lo) - 1.0 if hi > lo else 0.0)
        except OSError:
            return None  # unplugged
        return GamepadFrame(tuple(axes))
