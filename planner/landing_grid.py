"""The landing grid: the show times from which a landing is planned before the flight.

A landing commanded while the show flies pauses it so that it comes to rest exactly on one of these
show times (gcs.show_pause); the landing from there is then the one planned, verified and encoded
beforehand (gcs.stored_landings), so nothing is planned at landing time. The grid is every
``grid_s`` of show time, on the plan's own samples; show times with the same formation (a hold, the
ground before the takeoff, the end) share one landing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import InputError
from planner.yaml_input import read_yaml

DEFAULT_GRID_S = 0.5
"""Show time between two grid points when ``landings:`` names no ``grid_s`` (on 25 Hz samples: 0.48 s). A landing
from a flying show waits at most this long (in show time) for the next one to come to rest on; at 0.5 s the 100-drone
demo has 98 distinct landings, planned in 4-7 minutes on 2 shared cores (``python -m benchmarks.landing --grid-only
--drones 100``). A show YAML without ``landings:`` stores none: that cost is asked for, not imposed."""


def validate_landings(where: str, raw) -> float:
    """The show YAML's ``landings:`` section as its grid step in seconds (0: no stored landings).

    ``landings: {grid_s: 0.5}`` (``landings: {}``: DEFAULT_GRID_S); absent, ``landings: off`` or ``grid_s: 0``: none."""
    if raw is None:
        return 0.0
    if raw is False or raw == "off":
        return 0.0
    if not isinstance(raw, dict):
        raise InputError(f"{where}: landings: must be a mapping such as {{grid_s: 0.5}}, or off, got {raw!r}")
    unknown = sorted(set(raw) - {"grid_s"})
    if unknown:
        raise InputError(f"{where}: landings.{unknown[0]}: unknown key (known: grid_s)")
    grid_s = raw.get("grid_s", DEFAULT_GRID_S)
    if isinstance(grid_s, bool) or not isinstance(grid_s, (int, float)) or not 0 <= grid_s <= 60:
        raise InputError(f"{where}: landings.grid_s: must be a number of seconds 0..60 (0: off), got {grid_s!r}")
    return float(grid_s)


def landing_grid_s(show_yaml) -> float:
    """The grid step (s; 0: none) of the show YAML ``show_yaml`` (its ``landings:``, :func:`validate_landings`)."""
    raw = read_yaml(Path(show_yaml), InputError)
    return validate_landings(str(show_yaml), raw.get("landings") if isinstance(raw, dict) else None)


@dataclass(frozen=True)
class LandingGrid:
    """Grid show times ``times_s`` (g,) (ascending, on samples ``samples`` (g,) of the plan) and, for each, the
    index of its landing in ``formations`` (the distinct formations (m,) sample indices, in order)."""

    samples: np.ndarray
    landing: np.ndarray
    formations: np.ndarray
    dt: float

    @property
    def times_s(self) -> np.ndarray:
        return self.samples * self.dt


def landing_grid(positions: np.ndarray, dt: float, grid_s: float, within: list[tuple[float, float]] | None = None) -> LandingGrid:
    """The grid of a plan ``positions`` (steps, n, 3) every ``dt`` s: every round(grid_s / dt) samples from
    0 to the end, the last sample included (``within``: only those in these show-time windows, s); grid
    points with identical formations share one landing."""
    if grid_s <= 0:
        raise ValueError(f"a landing grid needs a step > 0 s, got {grid_s}")
    step = max(1, round(grid_s / dt))
    samples = np.arange(0, positions.shape[0], step, dtype=np.int64)
    if samples[-1] != positions.shape[0] - 1:
        samples = np.append(samples, positions.shape[0] - 1)
    if within is not None:
        t_s = samples * dt
        samples = samples[np.any([(t_s >= a) & (t_s <= b) for a, b in within], axis=0)]
    seen: dict[bytes, int] = {}
    landing = np.empty(len(samples), dtype=np.int64)
    formations = []
    for i, k in enumerate(samples.tolist()):
        key = np.ascontiguousarray(positions[k]).tobytes()
        if key not in seen:
            seen[key] = len(formations)
            formations.append(k)
        landing[i] = seen[key]
    return LandingGrid(samples, landing, np.array(formations, dtype=np.int64), float(dt))
