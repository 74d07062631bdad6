"""Every breach of the limits in a show, drone by drone and moment by moment.

:func:`planner.verify.verify_plan` judges a plan by its worst moment; a show designed elsewhere
needs the whole list: each drone's stretches over the speed, acceleration and jerk limits, and
each pair's stretches under the separation. Kinematics are the same finite differences as the
verifier's (the samples padded with two copies of the first and last position, so a show that
starts or stops abruptly is caught); separation is the continuous closest approach between
samples, over the same candidate pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.limits import Limits
from planner.verify import _chunks_by_travel, _segment_closest

_SLACK = 1e-9
_DRONE_BLOCK = 64  # drones per block of kinematics, to bound memory on long shows
_STENCILS = {"speed": np.array([-1.0, 1.0]), "accel": np.array([1.0, -2.0, 1.0]), "jerk": np.array([-1.0, 3.0, -3.0, 1.0])}
UNITS = {"speed": "m/s", "accel": "m/s^2", "jerk": "m/s^3", "separation": "m"}


@dataclass(frozen=True)
class Breach:
    """One stretch of time in which ``drones`` (one drone, or a pair for separation) break ``limit``.

    ``start_s``..``end_s``: the stretch; ``worst``: the peak (speed, accel, jerk) or the closest
    distance (separation), reached at ``worst_s``; ``limit_value`` the limit broken."""

    limit: str
    drones: tuple[int, ...]
    start_s: float
    end_s: float
    worst: float
    worst_s: float
    limit_value: float

    def line(self) -> str:
        who = f"drone {self.drones[0]}" if len(self.drones) == 1 else f"drones {self.drones[0]} and {self.drones[1]}"
        what = "closest" if self.limit == "separation" else "peak"
        return (
            f"{self.limit:<10}  {who:<20} {self.start_s:8.2f} - {self.end_s:8.2f} s  {what} {self.worst:.2f} {UNITS[self.limit]} "
            f"at {self.worst_s:.2f} s (limit {self.limit_value:.2f})"
        )


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] index pairs of the True runs in a 1-D bool array."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def kinematic_breaches(positions: np.ndarray, dt: float, limits: Limits) -> list[Breach]:
    """Stretches over the speed, acceleration and jerk limits, per drone. positions (steps, n, 3) m."""
    steps, n, _ = positions.shape
    limit_of = {"speed": limits.vmax_mps, "accel": limits.amax_mps2, "jerk": limits.jmax_mps3}
    padded_index = np.clip(np.arange(steps + 4) - 2, 0, steps - 1)
    breaches = []
    for d0 in range(0, n, _DRONE_BLOCK):
        padded = positions[padded_index, d0 : d0 + _DRONE_BLOCK]
        for name, stencil in _STENCILS.items():
            limit = limit_of[name]
            if limit is None:
                continue
            count = padded.shape[0] - stencil.size + 1
            diff = sum(c * padded[i : i + count] for i, c in enumerate(stencil)) / dt ** (stencil.size - 1)
            value = np.linalg.norm(diff, axis=2)  # (count, block); row m centred near sample m - 2 + (size - 1) // 2
            offset = -2 + (stencil.size - 1) // 2
            over = value > limit * (1 + _SLACK)
            seconds = np.clip(np.arange(count) + offset, 0, steps - 1) * dt  # the sample each row is centred on
            for drone in np.flatnonzero(over.any(axis=0)):
                for first, last in _runs(over[:, drone]):
                    peak = first + int(np.argmax(value[first : last + 1, drone]))
                    breaches.append(
                        Breach(name, (int(d0 + drone),), seconds[first], seconds[last], float(value[peak, drone]), seconds[peak], float(limit))
                    )
    return breaches


def separation_breaches(positions: np.ndarray, dt: float, min_separation_m: float) -> list[Breach]:
    """Stretches in which a pair comes closer than ``min_separation_m`` (continuous between samples)."""
    steps, n, _ = positions.shape
    if n < 2 or steps < 2:
        return []
    under: dict[tuple[int, int], list[tuple[int, float, float]]] = {}  # pair -> [(interval, distance, s)]
    for k0, k1 in _chunks_by_travel(positions):
        window = positions[k0 : k1 + 1]
        travel = np.linalg.norm(window - window[0], axis=2).max()
        pairs = cKDTree(window[0]).query_pairs(min_separation_m + 2.0 * travel, output_type="ndarray")
        if pairs.size == 0:
            continue
        distance, s = _segment_closest(window[:, pairs[:, 0]] - window[:, pairs[:, 1]])
        for seg, p in zip(*np.nonzero(distance < min_separation_m * (1 - _SLACK))):
            under.setdefault((int(pairs[p, 0]), int(pairs[p, 1])), []).append((k0 + int(seg), float(distance[seg, p]), float(s[seg, p])))
    breaches = []
    for pair, hits in under.items():
        hits.sort()
        intervals = np.array([h[0] for h in hits])
        for first, last in _runs(np.isin(np.arange(intervals.min(), intervals.max() + 1), intervals)):
            members = [h for h in hits if intervals.min() + first <= h[0] <= intervals.min() + last]
            closest = min(members, key=lambda h: h[1])
            breaches.append(
                Breach(
                    "separation", pair, members[0][0] * dt, (members[-1][0] + 1) * dt, closest[1], (closest[0] + closest[2]) * dt,
                    float(min_separation_m),
                )
            )
    return breaches


def find_breaches(positions: np.ndarray, dt: float, limits: Limits) -> list[Breach]:
    """Every breach in ``positions`` (steps, n, 3) float64 m sampled every ``dt`` s, in time order."""
    positions = np.asarray(positions, dtype=np.float64)
    found = kinematic_breaches(positions, dt, limits) + separation_breaches(positions, dt, limits.min_separation_m)
    return sorted(found, key=lambda b: (b.start_s, b.limit, b.drones))
