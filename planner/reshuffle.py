"""Land drones hovering over a horizontal grid, each on the spot of a given permutation, safely by construction.

Straight legs with delays cannot realise an arbitrary permutation (two drones that must swap
places block each other), so each drone that has to move climbs in its own column to a layer,
flies level to above its destination, and descends in that column to the ground. Drones share a
layer only when their level legs keep the separation everywhere:
- while climbing and descending, every drone is in a different column (grid spots are apart);
- while flying level, drones in different layers are ``layer_spacing_m`` apart vertically, and
  drones in the same layer have legs that never come within the separation; a layer waits for
  the drones climbing through it, and a drone descends through a lower layer only once that
  layer's level legs are over (see land_on_spots);
- drones already above their own spot land while the others climb and fly level: they are in
  their own columns, and below the lowest layer.
land_when_clear lands drones that end any flight above their own spots, each as soon as no other
drone can cross its column below it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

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


CLEARANCE_MARGIN_M = 0.05  # level legs sharing a layer keep at least the separation plus this


def _steps(duration_s, dt: float) -> np.ndarray:
    return np.ceil(np.asarray(duration_s) / dt - 1e-9).astype(np.int64)


def _profile(length_m: float, dt: float, limits: Limits) -> np.ndarray:
    """Metres along a rest-to-rest move of length_m at every sample until (and including) arrival."""
    steps = int(_steps(rest_to_rest_time(length_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3), dt)) + 1
    return sample_rest_to_rest(np.array([length_m]), np.arange(steps) * dt, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)[0][0]


def straight_moves(start: np.ndarray, end: np.ndarray, dt: float, limits: Limits, first_step: np.ndarray | None = None,
                   steps: int | None = None) -> np.ndarray:
    """(steps, n, 3) straight rest-to-rest moves start -> end on time-optimal profiles, exactly on ``end`` on arrival.

    Drone k leaves at step first_step[k] (default: all at once); by default the moves end with the last arrival.
    """
    first_step = np.zeros(len(start), dtype=np.int64) if first_step is None else first_step
    delta = end - start
    length = np.linalg.norm(delta, axis=1)
    direction = np.divide(delta, length[:, None], out=np.zeros_like(delta), where=length[:, None] > 0)
    duration_s = np.atleast_1d(rest_to_rest_time(length, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
    if steps is None:
        steps = int((first_step + _steps(duration_s, dt)).max(initial=0)) + 1
    t = (np.arange(steps)[None, :] - first_step[:, None]) * dt
    along, _, _ = sample_rest_to_rest(length, t, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)
    arrived = t >= duration_s[:, None]
    return np.where(arrived.T[:, :, None], end[None], start[None] + direction[None] * along.T[:, :, None])


def land_on_spots(
    spots: np.ndarray, destination: np.ndarray, altitude_m: float, layer_spacing_m: float, dt: float, limits: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """(reshuffle, landing) trajectories, (steps, n, 3) each: the drone on spots[k] lands below spots[destination[k]].

    spots (n, 3): one altitude, altitude_m above the ground; layer_spacing_m >= the separation;
    ``limits``: the planning limits. The reshuffle ends when the last level leg ends; from then on
    every drone only descends in its own column. Layers are timed one by one, not all at once:
    - a layer flies level once every climber bound higher is above it (by the separation);
    - a drone descends from its layer once it has arrived and it cannot be below a lower layer
      (plus the separation) before that layer's last level leg has ended;
    - drones above their own spot land at once.
    """
    n = len(spots)
    clearance = limits.min_separation_m + CLEARANCE_MARGIN_M
    layer = layers_for(spots, destination, clearance)
    layers = int(layer.max(initial=-1)) + 1
    moving = layer >= 0
    level = np.maximum(layer, 0)  # the layer of the moving drones
    rise = (np.arange(max(layers, 1)) + 1) * layer_spacing_m  # metres above the spots (one layer at least)
    climb = [_profile(r, dt, limits) for r in rise]
    descent = [_profile(r + altitude_m, dt, limits) for r in rise]
    length = np.linalg.norm(spots[destination] - spots, axis=1)
    level_steps = _steps(rest_to_rest_time(length, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3), dt)
    level_start = np.zeros(len(rise), dtype=np.int64)  # per layer
    level_end = np.zeros(len(rise), dtype=np.int64)
    for low in range(layers):
        above = [int(np.searchsorted(climb[high], rise[low] + clearance)) for high in range(low + 1, layers)]
        level_start[low] = max([len(climb[low]) - 1] + above)
        level_end[low] = level_start[low] + level_steps[layer == low].max(initial=0)
    descent_start = np.where(moving, level_start[level] + level_steps, 0)
    for high in range(1, layers):
        # steps of the descent from layer ``high`` spent above each lower layer plus the clearance
        above = np.array([np.searchsorted(descent[high], rise[high] - rise[low] - clearance, side="right") - 1 for low in range(high)])
        wait = (level_end[:high] - above).max()
        descent_start[layer == high] = np.maximum(descent_start[layer == high], wait)
    drop = np.where(moving, rise[level], 0.0) + altitude_m
    steps = int((descent_start + _steps(rest_to_rest_time(drop, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3), dt)).max()) + 1
    lift = np.column_stack([np.zeros((n, 2)), np.where(moving, rise[level], 0.0)])
    up, across, ground = spots + lift, spots[destination] + lift, spots[destination] - [0.0, 0.0, altitude_m]
    positions = np.where(
        (np.arange(steps)[:, None] < descent_start)[:, :, None],
        np.where(
            (np.arange(steps)[:, None] < level_start[level])[:, :, None],
            straight_moves(spots, up, dt, limits, steps=steps),
            straight_moves(up, across, dt, limits, level_start[level], steps),
        ),
        straight_moves(np.where(moving[:, None], across, spots), ground, dt, limits, descent_start, steps),
    )
    split = int(level_end.max(initial=0))
    return positions[: split + 1], positions[split:]


COLUMN_SAMPLE_MARGIN_M = 0.25  # two drones at 3 m/s close by at most this between samples 0.04 s apart


def land_when_clear(positions: np.ndarray, ground: np.ndarray, dt: float, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """positions (steps, n, 3) extended by vertical descents onto ground (n, 3), split where ``positions`` ends.

    Every drone ends ``positions`` above its ground spot. It descends once it is there and no
    other drone comes within the separation (horizontally) of its column below it any more, so
    drones descend while others still fly, safely by construction (the columns are apart).
    """
    final = positions[-1]
    radius = limits.min_separation_m + CLEARANCE_MARGIN_M + COLUMN_SAMPLE_MARGIN_M
    # a disk of this radius holds at most 3 x 3 spots of a grid at least the separation apart
    distance, column = cKDTree(final[:, :2]).query(positions[:, :, :2].reshape(-1, 2), k=9, distance_upper_bound=radius)
    step, drone = np.divmod(np.repeat(np.arange(positions[:, :, 0].size), 9), positions.shape[1])
    column = column.ravel()
    found = column < len(final)
    column_safe = np.where(found, column, 0)
    intrudes = found & (column_safe != drone) & (positions[step, drone, 2] < final[column_safe, 2] + radius)
    free = np.zeros(len(final), dtype=np.int64)
    np.maximum.at(free, column_safe[intrudes], step[intrudes] + 1)
    away = np.any(positions != final[None], axis=2)
    arrived = len(positions) - np.argmax(away[::-1], axis=0)
    arrived = np.where(away.any(axis=0), arrived, 0)
    descent = straight_moves(final, ground, dt, limits, np.maximum(free, arrived))
    steps = max(len(descent), len(positions))
    now = np.arange(steps)
    before = positions[np.minimum(now, len(positions) - 1)]
    both = np.where((now[:, None] < np.maximum(free, arrived)[None])[:, :, None], before, descent[np.minimum(now, len(descent) - 1)])
    return both[: len(positions)], both[len(positions) - 1 :]
