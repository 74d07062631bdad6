"""Drone-to-target assignment capped at the bottleneck length, minimising the sum of L^p (p > 2).

Capping every leg at the bottleneck length keeps the plan's duration at the lower bound;
minimising sum L^p with p > 2 (rather than sum L) evens the legs out, so that two drones
rarely need to overtake or cross each other (the CAPT argument, for p = 2, is that no pair
would gain by swapping targets, and such pairs keep apart when they fly in step).
"""

from __future__ import annotations

import numpy as np
from ortools.graph.python.linear_sum_assignment import SimpleLinearSumAssignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching
from scipy.spatial.distance import cdist

from planner.assignment import bottleneck_matching
from planner.departure_schedule import near_leg_pairs

DENSE_SOLVER_MAX_DRONES = 6000  # every allowed leg is an arc up to here (3 s at 5,000); above, the nearest targets only
NEAREST_TARGETS = 40  # candidate targets per drone for the sparse solver (plus the bottleneck matching)
# Costs (L / cap)^p <= 1 become integers of this resolution for the integer cost-scaling solver,
# so two assignments whose float costs differ by less than n / COST_SCALE may rank as equal.
COST_SCALE = 1e9


def _allowed(distances: np.ndarray, cap_m: float, capped: bool) -> np.ndarray:
    """(n, n) bool: the legs within cap_m (every leg, if not capped)."""
    return distances <= cap_m * (1 + 1e-12) if capped else np.ones(distances.shape, dtype=bool)


def _min_cost_matching(distances: np.ndarray, rows: np.ndarray, cols: np.ndarray, cap_m: float, exponent: float) -> np.ndarray | None:
    """Exact minimum of sum (L / cap_m)^p over the perfect matchings that use only the arcs rows[k] -> cols[k].

    Returns (n,) column per row, or None if the arcs hold no perfect matching. OR-Tools'
    cost-scaling assignment (Goldberg-Kennedy) solves it on integer costs. It replaced scipy's
    dense linear_sum_assignment, which gives the same assignments but took 47 s on the
    5,000-drone torus where this takes 3.5 s (benchmarks/assignment.py: 4.9-13.5x at 5,000 drones).
    """
    cost = (distances[rows, cols] / max(cap_m, 1e-9)) ** exponent
    solver = SimpleLinearSumAssignment()
    solver.add_arcs_with_cost(rows, cols, np.rint(cost * COST_SCALE).astype(np.int64))
    if solver.solve() != SimpleLinearSumAssignment.Status.OPTIMAL:
        return None
    return np.array([solver.right_mate(row) for row in range(len(distances))], dtype=np.intp)


def _capped_optimum(distances: np.ndarray, cap_m: float, exponent: float, capped: bool) -> np.ndarray | None:
    """Exact minimum of sum (L / cap_m)^p over the assignments with every L <= cap_m (all, if not capped).

    Returns (n,) target per drone, or None if no assignment keeps every leg within cap_m.
    """
    rows, cols = np.nonzero(_allowed(distances, cap_m, capped))
    return _min_cost_matching(distances, rows, cols, cap_m, exponent)


def capped_assignment(start: np.ndarray, end: np.ndarray, exponent: float, capped: bool = True, exact: bool = True):
    """Assign drones (rows of start) to targets (rows of end) minimising sum (L / L*)^p with every L <= L*.

    Returns ((n,) target per drone, bottleneck length L* in metres). ``capped=False`` drops the
    cap (plain min-sum of L^p), for the ablation. Up to DENSE_SOLVER_MAX_DRONES drones (and with
    ``exact``) the optimum is exact; otherwise a sparse graph of near targets is solved and then
    made stable against swaps between near legs (a different assignment, for scheduled-lines
    to fall back on).
    """
    distances = cdist(start, end)
    n = len(start)
    rows = np.arange(n)
    dense = exact and n <= DENSE_SOLVER_MAX_DRONES
    # exact, and quick: a greedy start and a few augmenting paths (the cost-scaling solver,
    # by contrast, takes seconds to find that a cap below the bottleneck admits no assignment)
    bottleneck, cap_m = bottleneck_matching(distances)
    if dense:
        return _capped_optimum(distances, cap_m, exponent, capped), cap_m
    # the sparse graph keeps a perfect matching within the cap. Up to DENSE_SOLVER_MAX_DRONES (the
    # swap-stable fallback) it is Hopcroft-Karp's, the one the fallback was measured with; above,
    # the bottleneck search's own: Hopcroft-Karp's graph holds every leg within the cap, most of
    # the n^2 legs on a long move
    if n <= DENSE_SOLVER_MAX_DRONES:
        bottleneck = maximum_bipartite_matching(csr_matrix(distances <= cap_m * (1 + 1e-12)), perm_type="column")
    k = min(NEAREST_TARGETS, n)
    nearest = _nearest_allowed(distances, cap_m, capped, k)
    rows = np.concatenate([np.repeat(rows, k), rows])
    cols = np.concatenate([nearest.ravel(), bottleneck])
    keep = _allowed(distances[rows, cols], cap_m, capped)
    rows, cols = rows[keep], cols[keep]
    pairs = np.unique(rows * n + cols)
    rows, cols = pairs // n, pairs % n
    # the bottleneck matching's legs are among the arcs, so a perfect matching exists
    assignment = _min_cost_matching(distances, rows, cols, cap_m, exponent)
    # the sparse graph misses some optimal edges; make the result stable against pairwise swaps
    return improve_by_swaps(start, end, assignment, exponent, cap_m if capped else np.inf), cap_m


NEAREST_CHUNK_ROWS = 512  # rows per pass, so that the temporaries stay a few MB instead of n^2 doubles


def _nearest_allowed(distances: np.ndarray, cap_m: float, capped: bool, k: int) -> np.ndarray:
    """(n, k) for each drone the k nearest targets within cap_m (padded with farther ones when fewer are allowed)."""
    parts = []
    for first in range(0, len(distances), NEAREST_CHUNK_ROWS):
        block = distances[first : first + NEAREST_CHUNK_ROWS]
        parts.append(np.argpartition(np.where(_allowed(block, cap_m, capped), block, np.inf), k - 1, axis=1)[:, :k])
    return np.concatenate(parts)


SWAP_PASSES = 6  # times the near-leg pairs are found again
SWAP_ROUNDS = 30  # swap rounds over one set of near-leg pairs
SWAP_RADIUS_M = 6.0  # legs closer than this are tried as swap partners


def _swap_gains(start, target, i, j, exponent: float, scale: float, cap_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(gain in sum (L / scale)^p of swapping the targets of drones i[k] and j[k], whether both new legs stay within cap_m)."""
    now = (np.linalg.norm(target[i] - start[i], axis=1) / scale) ** exponent + (
        np.linalg.norm(target[j] - start[j], axis=1) / scale
    ) ** exponent
    li, lj = np.linalg.norm(target[j] - start[i], axis=1), np.linalg.norm(target[i] - start[j], axis=1)
    return now - (li / scale) ** exponent - (lj / scale) ** exponent, np.maximum(li, lj) <= cap_m * (1 + 1e-12)


def improve_by_swaps(start, end, assignment, exponent: float, cap_m: float) -> np.ndarray:
    """Swap targets between drones with nearby legs while that lowers sum L^p and keeps every leg <= cap_m.

    The result is stable against the swaps that matter for collisions: those between legs that pass
    near each other (for p = 2 such stability is what keeps CAPT's drones apart). Finding the near
    pairs is the costly part, so each set of pairs is swapped over until it gains nothing, and the
    pairs are found again only after that. After a round of swaps only the pairs with a drone that
    swapped get their gains computed again (the others' legs are as they were).
    """
    assignment = assignment.copy()
    scale = max(cap_m if np.isfinite(cap_m) else 1.0, 1e-9)
    for _ in range(SWAP_PASSES):
        i, j = near_leg_pairs(start, end[assignment], SWAP_RADIUS_M)
        gain, within = _swap_gains(start, end[assignment], i, j, exponent, scale, cap_m)
        swapped = False
        for _ in range(SWAP_ROUNDS):
            good = (gain > 1e-12) & within
            if not good.any():
                break
            swapped = True
            used = np.zeros(len(assignment), dtype=bool)
            for k in np.flatnonzero(good)[np.argsort(-gain[good], kind="stable")]:
                a, b = i[k], j[k]
                if not (used[a] or used[b]):
                    assignment[a], assignment[b] = assignment[b], assignment[a]
                    used[a] = used[b] = True
            again = np.flatnonzero(used[i] | used[j])
            gain[again], within[again] = _swap_gains(start, end[assignment], i[again], j[again], exponent, scale, cap_m)
        if not swapped:
            break
    return assignment


def exchange_targets(start, end, assignment, drones, partners, cap_m: float, clearance_m: float) -> int:
    """Swap the targets of drones[k] and partners[k] (in place in ``assignment``) where that untangles them.

    This is the paper's target exchange turned into a repair: a swap is made when both new legs
    stay within cap_m and keep clearance_m from each other everywhere. Returns the number of swaps.
    """
    used = np.zeros(len(assignment), dtype=bool)
    swaps = 0
    samples = np.linspace(0.0, 1.0, 49)[:, None]
    for d, b in zip(np.asarray(drones).tolist(), np.asarray(partners).tolist()):
        if b < 0 or used[d] or used[b]:
            continue
        new_d, new_b = end[assignment[b]], end[assignment[d]]
        if max(np.linalg.norm(new_d - start[d]), np.linalg.norm(new_b - start[b])) > cap_m:
            continue
        leg_d = start[d] + samples * (new_d - start[d])
        leg_b = start[b] + samples * (new_b - start[b])
        spacing = max(np.linalg.norm(new_d - start[d]), np.linalg.norm(new_b - start[b])) / 48
        if cdist(leg_d, leg_b).min() < clearance_m + spacing:
            continue
        assignment[d], assignment[b] = assignment[b], assignment[d]
        used[d] = used[b] = True
        swaps += 1
    return swaps
