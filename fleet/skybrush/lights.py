"""Skybrush's light program: a bytecode of colour commands, encoded from planned colours and played back.

Durations are unsigned varints (7 bits a byte, least significant first, high bit = more) in
units of 20 ms. A "set" command shows its colour at once and holds it for its duration; a
"fade" command moves linearly from the current colour to its own over its duration; the
colour channels of a fade are truncated to integers, as the firmware does. The player here
runs the commands a show needs (colours, greys, black and white, sleeps, waits, loops, clock
resets, unconditional jumps); pyro commands are skipped, and commands that read live channels
or triggers are refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

UNIT_MS = 20


class Command(IntEnum):
    END = 0x00
    NOP = 0x01
    SLEEP = 0x02
    WAIT_UNTIL = 0x03
    SET_COLOR = 0x04
    SET_GRAY = 0x05
    SET_BLACK = 0x06
    SET_WHITE = 0x07
    FADE_TO_COLOR = 0x08
    FADE_TO_GRAY = 0x09
    FADE_TO_BLACK = 0x0A
    FADE_TO_WHITE = 0x0B
    LOOP_BEGIN = 0x0C
    LOOP_END = 0x0D
    RESET_CLOCK = 0x0E
    SET_COLOR_FROM_CHANNELS = 0x10
    FADE_TO_COLOR_FROM_CHANNELS = 0x11
    JUMP = 0x12
    TRIGGERED_JUMP = 0x13
    SET_PYRO = 0x14
    SET_PYRO_ALL = 0x15


class LightProgramError(ValueError):
    """A light program that cannot be played; the message says where and why."""


def varint(value: int) -> bytes:
    """``value`` >= 0 as an unsigned varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


FADE_BELOW = 0.9
FADE_ABOVE = 1.5
"""A fade's line may pass this far below and above a sample's channel value: the firmware truncates
the line to an integer, so the shown value stays within one step (a margin of 0.1 and 0.5 steps
for single-precision arithmetic), and a planned fade rounded per sample stays one command."""


def encode(colors: np.ndarray, dt: float) -> bytes:
    """The program that shows ``colors`` (steps, 3) uint8, one row every ``dt`` s from time 0.

    Sample k is at round(k dt / 20 ms) units. From each sample the longest straight fade whose line
    stays within FADE_BELOW and FADE_ABOVE of every sample it spans becomes one command: a
    set-and-hold where its ends are equal, else a fade.
    """
    colors = np.asarray(colors, dtype=np.int64)
    steps = colors.shape[0]
    units = np.rint(np.arange(steps) * dt * 1000 / UNIT_MS).astype(np.int64)
    out = bytearray()
    i, current = 0, None
    while i < steps - 1:
        j = _longest_fade(colors, units, i)
        duration = varint(int(units[j] - units[i]))
        if (colors[i : j + 1] == colors[i]).all():
            out += bytes([Command.SET_COLOR, *colors[i].tolist()]) + duration
        else:
            if current is None or (current != colors[i]).any():
                out += bytes([Command.SET_COLOR, *colors[i].tolist()]) + varint(0)
            out += bytes([Command.FADE_TO_COLOR, *colors[j].tolist()]) + duration
        current, i = colors[j], j
    out += bytes([Command.SET_COLOR, *colors[-1].tolist()]) + varint(0) + bytes([Command.END])
    return bytes(out)


def _longest_fade(colors: np.ndarray, units: np.ndarray, i: int) -> int:
    """The last sample j > i such that the fade from sample i to j fits: by doubling, then bisection."""
    last = colors.shape[0] - 1
    good, step = i + 1, 1
    while good + step <= last and _fade_fits(colors, units, i, good + step):
        good += step
        step *= 2
    bad = min(good + step, last + 1)
    while bad - good > 1:
        middle = (good + bad) // 2
        if _fade_fits(colors, units, i, middle):
            good = middle
        else:
            bad = middle
    return good


def _fade_fits(colors: np.ndarray, units: np.ndarray, i: int, j: int) -> bool:
    span = units[j] - units[i]
    if span <= 0:
        return False
    ratio = (units[i : j + 1] - units[i]) / span
    offset = colors[i] + ratio[:, None] * (colors[j] - colors[i]) - colors[i : j + 1]
    return bool(offset.min() >= -FADE_BELOW and offset.max() <= FADE_ABOVE)


@dataclass(frozen=True)
class Step:
    """From ``start_ms`` for ``duration_ms``: ``start`` colour, fading to ``end`` (equal for a hold)."""

    start_ms: int
    duration_ms: int
    start: tuple[int, int, int]
    end: tuple[int, int, int]


class Program:
    """A decoded light program, played up to a time horizon."""

    def __init__(self, bytecode: bytes, horizon_ms: int) -> None:
        self.steps: list[Step] = []
        self.stopped = _play(bytes(bytecode), horizon_ms, self.steps)
        """None, or why the program stopped before its end."""

    def color_at(self, t_s) -> np.ndarray:
        """Colours (N, 3) uint8 at times ``t_s`` (N,) seconds; black before the first command."""
        t_ms = np.atleast_1d(np.asarray(t_s, dtype=np.float64)) * 1000.0
        result = np.zeros((t_ms.size, 3), dtype=np.uint8)
        if not self.steps:
            return result
        starts = np.array([s.start_ms for s in self.steps], dtype=np.float64)
        durations = np.array([s.duration_ms for s in self.steps], dtype=np.float64)
        first = np.array([s.start for s in self.steps], dtype=np.float64)
        last = np.array([s.end for s in self.steps], dtype=np.float64)
        index = np.searchsorted(starts, t_ms, side="right") - 1  # a command shows from its start on
        valid = index >= 0
        k = np.clip(index, 0, len(starts) - 1)
        ratio = np.where(durations[k] > 0, np.clip((t_ms - starts[k]) / np.where(durations[k] > 0, durations[k], 1), 0, 1), 1.0)
        value = np.floor(first[k] + (last[k] - first[k]) * ratio[:, None] + 1e-9)
        result[valid] = np.clip(value[valid], 0, 255).astype(np.uint8)
        return result


_GREY = {Command.SET_BLACK: 0, Command.SET_WHITE: 255, Command.FADE_TO_BLACK: 0, Command.FADE_TO_WHITE: 255}
_MAX_INSTRUCTIONS = 10_000_000


def _play(code: bytes, horizon_ms: int, steps: list[Step]) -> str | None:
    """Append the program's colour steps from time 0 until ``horizon_ms`` or its end to ``steps``;
    None, or why it stopped early."""
    pos, now, clock_origin, color = 0, 0, 0, (0, 0, 0)
    loops: list[list[int]] = []  # [body start, iterations left (0: forever)]

    def byte() -> int:
        nonlocal pos
        if pos >= len(code):
            raise LightProgramError(f"light program truncated at byte {pos}")
        pos += 1
        return code[pos - 1]

    def number() -> int:
        value, shift = 0, 0
        while True:
            b = byte()
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value
            if shift > 35:
                raise LightProgramError(f"light program: varint too long at byte {pos}")

    for _ in range(_MAX_INSTRUCTIONS):
        if pos >= len(code) or now >= horizon_ms:
            return None
        at = pos
        op = byte()
        if op == Command.END:
            return None
        if op == Command.NOP:
            continue
        if op in (Command.SET_COLOR, Command.FADE_TO_COLOR):
            target = (byte(), byte(), byte())
        elif op in (Command.SET_GRAY, Command.FADE_TO_GRAY):
            grey = byte()
            target = (grey, grey, grey)
        elif op in _GREY:
            target = (_GREY[op],) * 3
        elif op == Command.SLEEP:
            target = None
        elif op == Command.WAIT_UNTIL:
            deadline = clock_origin + number() * UNIT_MS
            if deadline > now:
                steps.append(Step(now, deadline - now, color, color))
                now = deadline
            continue
        elif op == Command.LOOP_BEGIN:
            iterations = byte()
            loops.append([pos, iterations])
            continue
        elif op == Command.LOOP_END:
            if not loops:
                continue
            loop = loops[-1]
            if loop[1] == 0:
                pos = loop[0]
            elif loop[1] > 1:
                loop[1] -= 1
                pos = loop[0]
            else:
                loops.pop()
            continue
        elif op == Command.RESET_CLOCK:
            clock_origin = now
            continue
        elif op == Command.JUMP:
            address = number()
            if address >= len(code):
                raise LightProgramError(f"light program: jump at byte {at} to {address}, past its end ({len(code)} bytes)")
            pos = address
            loops.clear()
            continue
        elif op in (Command.SET_PYRO, Command.SET_PYRO_ALL):
            byte()
            continue
        else:
            name = Command(op).name if op in Command._value2member_map_ else f"unknown command 0x{op:02x}"
            return f"{name} at byte {at}"
        duration = number() * UNIT_MS
        is_fade = op in (Command.FADE_TO_COLOR, Command.FADE_TO_GRAY, Command.FADE_TO_BLACK, Command.FADE_TO_WHITE)
        if target is not None and not is_fade:
            color = target
        end = target if (is_fade and target is not None) else color
        steps.append(Step(now, duration, color, end))
        color, now = end, now + duration
    raise LightProgramError(f"light program: more than {_MAX_INSTRUCTIONS} instructions before {horizon_ms} ms (an endless loop?)")
