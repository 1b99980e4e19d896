"""Velocity command sources of the deployment loop: a scripted file, or the keyboard.

A command file is CSV with the header ``time,vx,vy,yaw_rate`` (s from the start of the policy
phase; m/s, m/s, rad/s in the base frame). The command is interpolated linearly between rows and
held after the last one (so a file ending in a zero row stops the robot).
"""

from __future__ import annotations

import csv
import sys
import threading
from pathlib import Path
from typing import ClassVar

import numpy as np

COMMAND_COLUMNS: tuple[str, ...] = ("time", "vx", "vy", "yaw_rate")
KEYBOARD_LIMITS = np.array([1.5, 0.5, 1.0])  # |vx| m/s, |vy| m/s, |yaw rate| rad/s


class CommandFileError(ValueError):
    """A command file that cannot be used; the message names the file and the row."""


class CommandSchedule:
    """Piecewise-linear command ``(3,)`` as a function of time [s]."""

    def __init__(self, times: np.ndarray, commands: np.ndarray, source: str = "<array>") -> None:
        times, commands = np.asarray(times, float), np.asarray(commands, float)
        if times.ndim != 1 or commands.shape != (times.size, 3) or times.size == 0:
            raise CommandFileError(f"{source}: need rows of (time, vx, vy, yaw_rate)")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(commands))):
            raise CommandFileError(f"{source}: non-finite value")
        if np.any(np.diff(times) <= 0.0) or times[0] < 0.0:
            raise CommandFileError(f"{source}: times must start at >= 0 s and increase")
        self.times, self.commands, self.source = times, commands, source

    @classmethod
    def from_csv(cls, path: str | Path) -> CommandSchedule:
        path = Path(path)
        if not path.is_file():
            raise CommandFileError(f"command file not found: {path}")
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            header = tuple(reader.fieldnames or ())
            if header != COMMAND_COLUMNS:
                raise CommandFileError(
                    f"{path}: header must be {','.join(COMMAND_COLUMNS)}, got {','.join(header)}"
                )
            rows = []
            for line, row in enumerate(reader, start=2):
                try:
                    rows.append([float(row[c]) for c in COMMAND_COLUMNS])
                except (TypeError, ValueError) as exc:
                    raise CommandFileError(f"{path}:{line}: not a number ({exc})") from exc
        if not rows:
            raise CommandFileError(f"{path}: no command rows")
        data = np.array(rows)
        return cls(data[:, 0], data[:, 1:], source=str(path))

    def check_ranges(self, ranges: np.ndarray) -> None:
        """Raise :class:`CommandFileError` naming the first row whose command lies outside
        ``ranges`` ``(3, 2)`` (vx, vy, yaw rate x low, high: the policy's training commands,
        ``policy.json`` ``command.ranges``): a policy asked for what it never saw is not run."""
        ranges = np.asarray(ranges, dtype=float)
        outside = (self.commands < ranges[:, 0]) | (self.commands > ranges[:, 1])
        if outside.any():
            row, axis = np.argwhere(outside)[0]
            name = COMMAND_COLUMNS[1 + axis]
            lo, hi = ranges[axis]
            raise CommandFileError(
                f"{self.source}: row {row + 1}: {name} = {self.commands[row, axis]:g} is outside "
                f"the policy's command range [{lo:g}, {hi:g}]"
            )

    @property
    def duration(self) -> float:
        """Time of the last row [s]."""
        return float(self.times[-1])

    def __call__(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.times, self.commands[:, i]) for i in range(3)])


class KeyboardCommands:
    """Keys change the command while a terminal is attached: ``w``/``s`` vx +-0.1 m/s, ``a``/``d``
    vy +-0.1 m/s, ``q``/``e`` yaw rate +-0.2 rad/s, space: stop. Reads stdin in a thread."""

    STEPS: ClassVar[dict[str, tuple[int, float]]] = {
        "w": (0, 0.1),
        "s": (0, -0.1),
        "a": (1, 0.1),
        "d": (1, -0.1),
        "q": (2, 0.2),
        "e": (2, -0.2),
    }

    def __init__(self, read_stdin: bool = True) -> None:
        if read_stdin and not sys.stdin.isatty():
            raise RuntimeError("keyboard commands need a terminal on stdin; pass --commands FILE")
        self.command = np.zeros(3)
        self.limits = KEYBOARD_LIMITS.copy()
        self._lock = threading.Lock()
        if read_stdin:
            threading.Thread(target=self._read, daemon=True).start()

    def press(self, key: str) -> None:
        """Apply one key (also used by the reader thread)."""
        with self._lock:
            if key == " ":
                self.command[:] = 0.0
            elif key in self.STEPS:
                axis, step = self.STEPS[key]
                value = round(self.command[axis] + step, 3)
                self.command[axis] = np.clip(value, -self.limits[axis], self.limits[axis])

    def limit_to(self, ranges: np.ndarray) -> None:
        """Clamp the keys inside ``ranges`` ``(3, 2)`` too (a policy's training commands)."""
        ranges = np.asarray(ranges, dtype=float)
        inner = np.minimum(-ranges[:, 0], ranges[:, 1])
        self.limits = np.clip(np.minimum(self.limits, inner), 0.0, None)

    def _read(self) -> None:
        import termios
        import tty

        fd = sys.stdin.fileno()
        saved = termios.tcgetattr(fd)
        try:
            tty.setcbreak(fd)
            while True:
                key = sys.stdin.read(1)
                if not key:
                    return
                self.press(key.lower())
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)

    def __call__(self, t: float) -> np.ndarray:
        with self._lock:
            return self.command.copy()
