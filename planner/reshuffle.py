"""Land drones hovering over a horizontal grid, each on the spot of a given permutation, safely by construction.

Straight legs with delays cannot realise an arbitrary permutation (two drones that must swap
places block each other), so each drone that has to move climbs in its own column to a layer,
flies level to above its destination, and descends in that column to the ground. Drones share a
layer only when their level legs keep the separation everywhere, so no timing is needed:
- while climbing and descending, every drone is in a different column (grid spots are apart);
- while flying level, drones in different layers are ``layer_spacing_m`` apart vertically, and
  drones in the same layer have legs that never come within the separation;
- drones already above their own spot land while the others climb and fly level: they are in
  their own columns, and below the lowest layer.
"""

from __future__ import annotations

import numpy as np

from planner.departure_schedule import near_leg_pairs, point_segment_distance
from planner.limits import Limits
from planner.profiles import rest_to_rest_time, sample_rest_to_rest


def _segments_distance_2d(a0, a1, b0, b1) -> np.ndarray:
    """Distance (m) between horizontal segments a0-a1 and b0-b1 ((P, 3), same altitude), per pair."""

    def cross(o, p, q):
        return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])

    crossing = (np.sign(cross(a0, a1, b0)) * np.sign(cross(a0, a1, b1)) < 0) & (
        np.sign(cross(b0, b1, a0)) * np.sign(cross(b0, b1, a1)) < 0
    )
    ends = np.minimum.reduce(
        [
            point_segment_distance(a0, b0, b1),
            point_segment_distance(a1, b0, b1),
            point_segment_distance(b0, a0, a1),
            point_segment_distance(b1, a0, a1),
        ]
    )
    return np.where(crossing, 0.0, ends)


def layers_for(spots: np.ndarray, destination: np.ndarray, separation_m: float) -> np.ndarray:
    """Layer (0, 1, ...) per drone flying spots[k] -> spots[destination[k]]; -1 for drones that stay."""
    n = len(spots)
    start, end = spots, spots[destination]
    moving = destination != np.arange(n)
    i, j = near_leg_pairs(start, end, separation_m)
    close = _segments_distance_2d(start[i], end[i], start[j], end[j]) < separation_m
    i, j = i[close], j[close]
    neighbours = [[] for _ in range(n)]
    for a, b in zip(i.tolist(), j.tolist()):
        neighbours[a].append(b)
        neighbours[b].append(a)
    layer = np.full(n, -1, dtype=np.int64)
    length = np.linalg.norm(end - start, axis=1)
    for d in np.lexsort((np.arange(n), -length)):
        if not moving[d]:
            continue
        taken = {int(layer[o]) for o in neighbours[d] if layer[o] >= 0}
        layer[d] = next(k for k in range(len(taken) + 1) if k not in taken)
    return layer


def straight_moves(start: np.ndarray, end: np.ndarray, dt: float, limits: Limits) -> np.ndarray:
    """(steps, n, 3) straight simultaneous rest-to-rest moves start -> end on time-optimal profiles."""
    delta = end - start
    length = np.linalg.norm(delta, axis=1)
    direction = np.divide(delta, length[:, None], out=np.zeros_like(delta), where=length[:, None] > 0)
    total = float(np.max(rest_to_rest_time(length, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3), initial=0.0))
    steps = int(np.ceil(total / dt - 1e-9)) + 1
    along, _, _ = sample_rest_to_rest(length, np.arange(steps) * dt, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)
    along[:, -1] = length
    return start[None] + direction[None] * along.T[:, :, None]


CLEARANCE_MARGIN_M = 0.05  # level legs sharing a layer keep at least the separation plus this


def land_on_spots(
    spots: np.ndarray, destination: np.ndarray, altitude_m: float, layer_spacing_m: float, dt: float, limits: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """(reshuffle, landing) trajectories, (steps, n, 3) each: the drone on spots[k] lands below spots[destination[k]].

    spots (n, 3): one altitude, altitude_m above the ground. During the reshuffle the moving
    drones climb and fly level while the others land; during the landing the moving drones
    descend to the ground. layer_spacing_m must be at least the separation; ``limits`` are the
    planning limits.
    """
    layer = layers_for(spots, destination, limits.min_separation_m + CLEARANCE_MARGIN_M)
    moving = (layer >= 0)[:, None]
    down = np.array([0.0, 0.0, altitude_m])
    up = spots + np.column_stack([np.zeros((len(spots), 2)), (layer + 1) * layer_spacing_m])
    up = np.where(moving, up, spots - down)
    across = np.where(moving, up - spots + spots[destination], up)
    climb_and_cross = [straight_moves(spots, up, dt, limits), straight_moves(up, across, dt, limits)]
    reshuffle = np.concatenate([climb_and_cross[0], climb_and_cross[1][1:]])
    return reshuffle, straight_moves(across, spots[destination] - down, dt, limits)
