"""Which target each drone flies to: index order, minimum total distance, or minimum longest leg.

Every function takes ``start`` and ``end`` as (n, 3) float64 arrays in metres and returns
``(assignment, leg_lengths_m)``: ``assignment`` is (n,) int, drone i flies to ``end[assignment[i]]``,
and ``leg_lengths_m`` is (n,) float64, the straight-line distance of each drone's leg.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching
from scipy.spatial.distance import cdist

from planner.errors import InputError

# Growth factor of the threshold while looking for a feasible bottleneck from below.
_THRESHOLD_GROWTH = 1.25
# Once the bracket holds at most this many distances, bisect over them exactly.
_EXACT_WINDOW = 4096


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


def _matching_under(distances: np.ndarray, threshold_m: float) -> np.ndarray | None:
    """A perfect matching (Hopcroft-Karp) that uses only legs <= threshold_m: (n,) target per drone, or None."""
    match = maximum_bipartite_matching(csr_matrix(distances <= threshold_m), perm_type="column")
    return None if np.any(match < 0) else match


def bottleneck_lower_bound(distances: np.ndarray) -> float:
    """A lower bound (m) of the bottleneck: every drone needs some target and every target some drone."""
    return float(max(distances.min(axis=1).max(), distances.min(axis=0).max()))


def bottleneck_matching(distances: np.ndarray) -> tuple[np.ndarray, float]:
    """The assignment whose longest leg is shortest, for an (n, n) distance matrix (metres).

    Returns ((n,) target per drone, that longest leg in metres). Exact: the answer is one of the
    entries. From bottleneck_lower_bound, the threshold grows until a perfect matching exists,
    the bracket is bisected by value until few entries are left in it, and then over those entries.
    """
    lower = bottleneck_lower_bound(distances)
    match = _matching_under(distances, lower)
    if match is not None:
        return match, lower
    upper = lower * _THRESHOLD_GROWTH
    while (match := _matching_under(distances, upper)) is None:
        lower, upper = upper, upper * _THRESHOLD_GROWTH
    while np.count_nonzero((distances > lower) & (distances <= upper)) > _EXACT_WINDOW:
        middle = 0.5 * (lower + upper)
        if (found := _matching_under(distances, middle)) is None:
            lower = middle
        else:
            upper, match = middle, found
    values = np.unique(distances[(distances > lower) & (distances <= upper)])
    lo, hi = 0, len(values) - 1  # values[hi] is feasible
    while lo < hi:
        mid = (lo + hi) // 2
        if (found := _matching_under(distances, values[mid])) is None:
            lo = mid + 1
        else:
            hi, match = mid, found
    return match, float(values[hi])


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
