"""Synchronised legs: every drone on one shared time profile, bent off its straight leg where a pair would meet.

Drone i flies p_i(s) = a_i + s d_i + beta(s) h_i (d_i = b_i - a_i, from its start a_i to its goal b_i),
s from 0 to 1 on one jerk-limited S-curve s(t) shared by every drone, with beta(s) = 4 s (1 - s)
(0 at both ends, 1 half way): a straight leg (h_i = 0) or a parabola through the point h_i off its
middle. Flown in step, two drones meet only where their relative position
(a_i - a_j) + s (d_i - d_j) + beta(s) (h_i - h_j), a polynomial of degree 2 in s, comes near zero;
it is measured on GRID values of s (the 25 Hz plan is then verified by planner.verify). With the
assignment that minimises the sum of squared legs (CAPT), no pair gains by swapping targets, so
(a_i - a_j) . (b_i - b_j) >= 0 and drones of formations spaced D keep at least D / sqrt(2) apart
on straight legs (CAPT's bound). Dense formations (2.6-3 m against a 2.5 m separation) need more:
``bend_offsets`` pushes the middles of the pairs that come too close apart, at most STEP_M per
round (a relaxation over every such pair at once), each drone taking a share that grows with the
speed allowance it has left, until no pair comes within the clearance at any s of the grid.

There are no departure delays, so nothing waits: the duration is the longest path's S-curve,
stretched until every drone's sampled speed, acceleration and jerk are within the limits.
Dense formations that block every departure order of straight legs (a drone sits on another's
leg and has its target on a third's) fly this way, all moving at once.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from planner.limits import Limits
from planner.profiles import rest_to_rest_time, sample_rest_to_rest, shared_profile

GRID = 65  # points of s on which pairs are measured (odd: s = 1/2 is one of them)
MARGIN_M = 0.06  # the relaxation pushes pairs to this far over the clearance ...
ACCEPT_M = 0.01  # ... and stops once every pair keeps this far over it
ROUNDS = 60  # relaxation rounds per try at most
SPEED_ROOMS = (1.0, 1.03, 1.06, 1.1, 1.15, 1.25, 1.5)  # the tries: how much faster than the longest straight leg a bent leg may be
STEP_M = 0.25  # largest change of one drone's offset per round
NEAR_EVERY = 8  # candidate pairs are found again every this many rounds
NEAR_SLACK_M = 1.0  # ... among pairs this much beyond the clearance at some s


class NoBendError(Exception):
    """The relaxation left pairs within the clearance; the message says how many and how close.

    ``offset``: the offsets it got to (a start for a try with more speed allowance), if any.
    """

    def __init__(self, message: str, offset: np.ndarray | None = None):
        super().__init__(message)
        self.offset = offset


def bump(s: np.ndarray) -> np.ndarray:
    """beta(s) = 4 s (1 - s): the weight of the offset along the leg."""
    return 4.0 * s * (1.0 - s)


def _bump_slope(s: np.ndarray) -> np.ndarray:
    """beta'(s) = 4 - 8 s."""
    return 4.0 - 8.0 * s


def _positions(start: np.ndarray, delta: np.ndarray, offset: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(len(s), n, 3) the drones at each s."""
    return start[None] + s[:, None, None] * delta[None] + bump(s)[:, None, None] * offset[None]


def _near_pairs(start, delta, offset, radius_m: float) -> np.ndarray:
    """(P, 2) pairs i < j within radius_m of each other at some s of the grid (plus the motion between grid points)."""
    s = np.linspace(0.0, 1.0, GRID)
    points = _positions(start, delta, offset, s)
    step_m = float(np.linalg.norm(np.diff(points, axis=0), axis=2).max(initial=0.0))
    n = points.shape[1]
    keys = np.unique(np.concatenate([cKDTree(p).query_pairs(radius_m + step_m, output_type="ndarray") @ [n, 1]
                                     for p in points]))
    return np.column_stack([keys // n, keys % n]).astype(np.int64)


def _closest(start, delta, offset, pairs: np.ndarray, s: np.ndarray):
    """(distance (P,), the s of it (P,), unit vector from j to i there (P, 3)) of each pair's closest approach on s."""
    i, j = pairs[:, 0], pairs[:, 1]
    rel = ((start[i] - start[j])[:, None] + s[None, :, None] * (delta[i] - delta[j])[:, None]
           + bump(s)[None, :, None] * (offset[i] - offset[j])[:, None])
    k = np.argmin(np.einsum("pki,pki->pk", rel, rel), axis=1)
    rows = np.arange(len(pairs))
    distance = np.linalg.norm(rel[rows, k], axis=1)
    direction = rel[rows, k] / np.maximum(distance, 1e-9)[:, None]
    return distance, s[k], direction


def bend_offsets(start: np.ndarray, goal: np.ndarray, clearance_m: float, limits: Limits, speed_room: float,
                 offset: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) offsets h so that drones flown in step from start to goal (n, 3) keep clearance_m apart; NoBendError if none found.

    Each round, every pair that comes closer than clearance_m + MARGIN_M at some s on the grid is
    pushed apart along its relative position there, by its shortfall over beta(s); a push is shared
    between the two drones in proportion to the speed allowance each has left, and a drone's pushes
    are averaged. Then each offset is shortened, if need be, so that the drone is never faster on
    the shared profile than ``speed_room`` times the longest straight leg (``_speed_room``), which
    bounds what bends add to the duration. ``offset`` (n, 3), optional: where the relaxation starts
    (straight legs by default).
    """
    n = len(start)
    delta = goal - start
    length = np.linalg.norm(delta, axis=1)
    longest = float(length.max(initial=0.0))
    offset = np.zeros((n, 3)) if offset is None else offset.copy()
    s = np.linspace(0.0, 1.0, GRID)
    pace = _pace(longest, limits, s)
    aim = clearance_m + MARGIN_M
    pairs = np.zeros((0, 2), dtype=np.int64)
    distance = np.zeros(0)
    for round_ in range(ROUNDS):
        if round_ % NEAR_EVERY == 0:
            pairs = _near_pairs(start, delta, offset, aim + NEAR_SLACK_M)
        if not len(pairs):
            return offset
        distance, at, direction = _closest(start, delta, offset, pairs, s)
        if distance.min() >= clearance_m + ACCEPT_M:
            if round_ % NEAR_EVERY == 0:
                return offset
            pairs = _near_pairs(start, delta, offset, aim + NEAR_SLACK_M)  # confirm against a fresh candidate set
            distance, at, direction = _closest(start, delta, offset, pairs, s)
            if distance.min() >= clearance_m + ACCEPT_M:
                return offset
        short = distance < aim
        i, j = pairs[short, 0], pairs[short, 1]
        push = ((aim - distance[short]) / np.maximum(bump(at[short]), 0.05))[:, None] * direction[short]
        speed = np.linalg.norm(delta[None] + _bump_slope(s)[:, None, None] * offset[None], axis=2) * pace[:, None]
        spare = np.maximum(speed_room * longest - speed.max(axis=0), 0.02 * longest)
        share_i = (spare[i] / (spare[i] + spare[j]))[:, None]
        total = np.zeros((n, 3))
        count = np.zeros(n)
        np.add.at(total, i, push * share_i)
        np.add.at(total, j, -push * (1.0 - share_i))
        np.add.at(count, i, 1.0)
        np.add.at(count, j, 1.0)
        moved = np.flatnonzero(count)
        change = total[moved] / count[moved, None]
        size = np.linalg.norm(change, axis=1)
        change *= np.minimum(1.0, STEP_M / np.maximum(size, 1e-12))[:, None]
        offset[moved] += change
        offset[moved] *= _speed_room(delta[moved], offset[moved], speed_room * longest, s, pace)[:, None]
    distance, _, _ = _closest(start, delta, offset, pairs, s)
    raise NoBendError(f"{int((distance < clearance_m).sum())} pair(s) still within {clearance_m:.2f} m, "
                      f"down to {distance.min(initial=clearance_m):.2f} m, after {ROUNDS} rounds", offset)


def _pace(longest_m: float, limits: Limits, s: np.ndarray) -> np.ndarray:
    """(len(s),) ds/dt of the shared S-curve at each s, over its peak (the longest straight leg's profile)."""
    if longest_m <= 0:
        return np.ones_like(s)
    total = float(rest_to_rest_time(longest_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
    along, speed, _ = sample_rest_to_rest([longest_m], np.linspace(0.0, total, 4 * GRID), limits.vmax_mps,
                                          limits.amax_mps2, limits.jmax_mps3)
    return np.interp(s, along[0] / longest_m, speed[0] / speed[0].max())


def _speed_room(delta: np.ndarray, offset: np.ndarray, fastest_m: float, s: np.ndarray, pace: np.ndarray) -> np.ndarray:
    """(m,) the largest c in [0, 1] with |delta + c beta'(s) offset| pace(s) <= fastest_m at every s: the drone, bent by
    c offset, is never faster on the shared profile than a straight leg of fastest_m metres."""
    slope = _bump_slope(s)[None, :]
    w2 = (pace**2)[None, :]
    a = slope**2 * (offset**2).sum(axis=1)[:, None] * w2
    b = 2.0 * slope * (delta * offset).sum(axis=1)[:, None] * w2
    c = (delta**2).sum(axis=1)[:, None] * w2 - fastest_m**2  # <= 0: the straight leg is within
    root = np.divide(-b + np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0)), 2.0 * a, out=np.ones_like(a), where=a > 1e-12)
    return np.clip(root.min(axis=1), 0.0, 1.0)


def bent_legs(start: np.ndarray, goal: np.ndarray, clearance_m: float, limits: Limits, dt: float,
              up_to: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """((steps, n, 3) positions, (n, 3) offsets) of the first of SPEED_ROOMS whose relaxation keeps clearance_m; NoBendError if none.

    ``up_to``: the allowances tried end with the first one at least this (a straight plan's
    duration over the bound, to be beaten: a bent plan has come out at least the allowance before
    the one that converged, over the bound).
    """
    rooms = [room for k, room in enumerate(SPEED_ROOMS) if k == 0 or SPEED_ROOMS[k - 1] < up_to]
    reasons = []
    offset = None
    for room in rooms:  # each try starts where the last one stopped
        try:
            offset = bend_offsets(start, goal, clearance_m, limits, room, offset)
        except NoBendError as exc:
            reasons.append(f"x{room:g}: {exc}")
            offset = exc.offset
            continue
        return synchronised_legs(start, goal, offset, limits, dt), offset
    raise NoBendError(f"no bend within {len(rooms)} speed allowances ({'; '.join(reasons)})")


def synchronised_legs(start: np.ndarray, goal: np.ndarray, offset: np.ndarray, limits: Limits, dt: float) -> np.ndarray:
    """(steps, n, 3) metres: every drone from start to goal (n, 3) bent by offset (n, 3), on one shared S-curve within ``limits``.

    The last row is exactly ``goal``.
    """
    delta = goal - start
    s = np.linspace(0.0, 1.0, GRID)
    points = _positions(start, delta, offset, s)
    reach_m = float(np.linalg.norm(np.diff(points, axis=0), axis=2).sum(axis=0).max(initial=0.0))
    positions = shared_profile(lambda along: _positions(start, delta, offset, along), reach_m, limits, dt)
    positions[-1] = goal
    return positions
