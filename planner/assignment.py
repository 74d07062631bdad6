"""Which target each drone flies to: index order, minimum total distance, or minimum longest leg.

Every function takes ``start`` and ``end`` as (n, 3) float64 arrays in metres and returns
``(assignment, leg_lengths_m)``: ``assignment`` is (n,) int, drone i flies to ``end[assignment[i]]``,
and ``leg_lengths_m`` is (n,) float64, the straight-line distance of each drone's leg.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from planner.errors import InputError


def _legs(start: np.ndarray, end: np.ndarray, assignment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return assignment, np.linalg.norm(end[assignment] - start, axis=1)


def reduced_assignment(cost: np.ndarray) -> np.ndarray:
    """linear_sum_assignment's columns (n,) for an (n, n) cost, after subtracting each column's and then each row's minimum.

    The reduction changes no assignment's ranking, but the dense solver finishes several times
    sooner on geometric costs (2,000 drones from a takeoff grid: 6.6 s -> 1.1 s). The benchmark's
    min-sum reference and its CAPT and ORCA baselines use it; the planner's capped assignment
    uses OR-Tools instead (planner.capped_assignment). ``cost`` is reduced in place.
    """
    cost -= cost.min(axis=0, keepdims=True)
    cost -= cost.min(axis=1, keepdims=True)
    return linear_sum_assignment(cost)[1]


def index_assignment(start: np.ndarray, end: np.ndarray):
    """Drone i flies to target i (the paper's order)."""
    return _legs(start, end, np.arange(start.shape[0]))


def min_sum_assignment(start: np.ndarray, end: np.ndarray):
    """The assignment with the smallest total distance (scipy's linear_sum_assignment, exact)."""
    _, columns = linear_sum_assignment(cdist(start, end))
    return _legs(start, end, columns)


def _greedy_matching_under(distances: np.ndarray, threshold_m: float) -> np.ndarray:
    """(n,) target per drone, -1 where unmatched: each drone, those with the fewest legs <= threshold_m
    first, takes its nearest free target within threshold_m.

    On a long move most legs are within the threshold, and scipy's Hopcroft-Karp took 91 s to
    find the maximum matching of 2,000 drones there (57 % of all legs); this takes 0.03 s and
    leaves a few drones to the augmenting paths of bottleneck_matching.
    """
    allowed = distances <= threshold_m
    match = np.full(distances.shape[0], -1, dtype=np.int64)
    taken = np.zeros(distances.shape[1], dtype=bool)
    for row in np.argsort(allowed.sum(axis=1), kind="stable").tolist():
        free = np.flatnonzero(allowed[row] & ~taken)
        if len(free):
            column = int(free[np.argmin(distances[row, free])])
            match[row], taken[column] = column, True
    return match


def bottleneck_lower_bound(distances: np.ndarray) -> float:
    """A lower bound (m) of the bottleneck: every drone needs some target and every target some drone."""
    return float(max(distances.min(axis=1).max(), distances.min(axis=0).max()))


RELAX_CHUNK_ROWS = 256  # rows of distances relaxed at once by _augment_within (keeps the temporaries to a few MB)
FIRST_BLOCK_ROWS = 16  # its first block; each next one is twice as large, up to RELAX_CHUNK_ROWS


def _augment_within(distances: np.ndarray, match: np.ndarray, owner: np.ndarray, free_row: int, bound_m: float) -> float:
    """Augment ``match`` (row -> column) and ``owner`` (column -> row) in place along an alternating path
    from free_row to a free column whose longest new leg is at most ``bound_m`` if there is one, else
    as short as possible; returns the bound the path keeps (m): ``bound_m`` or that longest leg.

    A Dijkstra over columns with the label "longest leg on the way" (matched legs cost nothing to
    walk back along), in buckets: the columns whose label is within the bound are settled a block at
    a time, nearest first, and the rows that own them relax the others together (vectorised, not one column at a
    time) until a free column is within the bound; only when no unsettled column is within the bound
    does the bound rise, to the smallest label left (the next column plain Dijkstra would settle:
    every path from the settled columns to another leaves them along a leg longer than the bound).
    """
    n = distances.shape[1]
    label = distances[free_row].copy()
    parent = np.full(n, free_row, dtype=np.int64)  # the row from which each column is reached
    settled = np.zeros(n, dtype=bool)
    while True:
        reach = ~settled & (label <= bound_m)
        if not reach.any():
            bound_m = float(label[~settled].min())
            reach = ~settled & (label <= bound_m)
        free = np.flatnonzero(reach & (owner < 0))
        if len(free):
            column = int(free[np.argmin(label[free])])
            break
        columns = np.flatnonzero(reach)
        columns = columns[np.argsort(label[columns], kind="stable")]  # nearest first, as Dijkstra would
        first, size = 0, FIRST_BLOCK_ROWS
        while first < len(columns):
            block = columns[first : first + size]
            first, size = first + size, min(2 * size, RELAX_CHUNK_ROWS)
            settled[block] = True
            rows = owner[block]
            through = np.maximum(distances[rows], label[block][:, None])  # (block, n)
            best = np.argmin(through, axis=0)
            shortest = through[best, np.arange(n)]
            better = (shortest < label) & ~settled
            label[better] = shortest[better]
            parent[better] = rows[best[better]]
            if (better & (owner < 0) & (label <= bound_m)).any():
                break  # a free column within the bound: the rest of the bucket is not needed
    while column >= 0:  # flip the path: each row on it takes the column it was reached by
        row = int(parent[column])
        previous = int(match[row])
        match[row], owner[column] = column, row
        column = previous
    return bound_m


def bottleneck_matching(distances: np.ndarray) -> tuple[np.ndarray, float]:
    """The assignment whose longest leg is shortest, for an (n, n) distance matrix (metres).

    Returns ((n,) target per drone, that longest leg in metres). Exact: the answer is one of the
    entries. A greedy matching within bottleneck_lower_bound (``_greedy_matching_under``) leaves a
    few drones unmatched; each is then matched along an alternating path within the longest leg so
    far, or, where there is none, along the one whose longest new leg is shortest (``_augment_within``).
    The answer is the longest leg so far at the end: when a drone has no augmenting path within a
    threshold that all matched legs are within, no perfect matching exists there (the symmetric
    difference with one would hold such a path). On a long move (most legs alike) this replaces the
    twenty Hopcroft-Karp runs of a bisection over thresholds, each of seconds to minutes. Settling
    the columns within the bound in blocks rather than one at a time gives the same answer, mostly
    sooner (2,000 drones, the demo's cube into the takeoff grid 4.02 -> 0.42 s, but the benchmark's
    sphere case 0.72 -> 1.41 s, where the bound rises often: benchmarks/bottleneck.py).
    """
    lower = bottleneck_lower_bound(distances)
    match = _greedy_matching_under(distances, lower)
    owner = np.full(distances.shape[1], -1, dtype=np.int64)
    matched = np.flatnonzero(match >= 0)
    owner[match[matched]] = matched
    bottleneck_m = lower
    for row in np.flatnonzero(match < 0).tolist():
        bottleneck_m = _augment_within(distances, match, owner, row, bottleneck_m)
    return match.astype(np.intp), bottleneck_m


def bottleneck_assignment(start: np.ndarray, end: np.ndarray):
    """Minimise the longest leg exactly; among those assignments, minimise the total distance.

    The second stage is linear_sum_assignment with every leg longer than the bottleneck made
    dearer than any whole assignment of allowed legs, so the optimum never uses one.
    Measured on this machine (sphere -> helix, 3 m): 0.4 s at 2,000 drones, 7.5 s at 5,000; pairs
    whose legs are all alike (a sphere -> a lattice beside it) take several times longer.
    """
    distances = cdist(start, end)
    _, bottleneck_m = bottleneck_matching(distances)
    penalty = distances.shape[0] * distances.max() + 1.0
    _, columns = linear_sum_assignment(np.where(distances <= bottleneck_m, distances, distances + penalty))
    return _legs(start, end, columns)


ASSIGNERS = {"index": index_assignment, "min-sum": min_sum_assignment, "bottleneck": bottleneck_assignment}


def assign(start: np.ndarray, end: np.ndarray, method: str):
    """Dispatch on ``method`` (index | min-sum | bottleneck); returns (assignment, leg_lengths_m)."""
    if method not in ASSIGNERS:
        raise InputError(f"assignment: must be one of {', '.join(ASSIGNERS)}, got {method!r}")
    if start.shape != end.shape:
        raise InputError(f"assignment: start has {start.shape[0]} points but end has {end.shape[0]}")
    return ASSIGNERS[method](start, end)
