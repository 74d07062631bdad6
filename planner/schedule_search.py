"""Chain search: target exchanges that break the wait chains making the latest drone late.

The greedy scheduler gives each drone, in a fixed order, the first departure that keeps it clear
of the drones before it. A drone is late because it waited for a *blocker*, which may itself have
waited for another: a chain (Schedule.blocker). Where drones queue along nearly the same line
(100-drone helix: drone 4 waited 0.96 s for drone 1, which waited for drone 6, ...), the ordering
rules force that order: scheduling the late drone ahead of a chain member leaves the member no
departure at all, and pushing a member later only delays the chain (both measured on that helix).
Exchanging targets along the chain does help. The search exchanges the targets of the latest
drone and each drone on its chain, then of each two neighbours on the chain, and reschedules:
the paper's target exchange, judged by the schedule it gives rather than by a rule. A new leg may
be longer than the bottleneck as long as it can be flown before the current latest arrival.
A candidate is kept only if it lowers the latest arrival (ties: the summed lateness). The search
stops once the plan is within the goal, when no exchange on the chains of the latest drones
helps, or when its budget of rescheduled drones is spent. It is deterministic: candidates are
tried in a fixed order.

Each reschedule repeats only what an exchange changes: the conflict pairs of the two drones are
found again among the legs that can pass near them, and the drones before the first place where
the new scheduling order differs keep their departures (via ``earliest``), and so does every
later drone that nothing changed for (departure_schedule.Reuse). Candidates that reschedule fewer
drones are tried first; the budget counts the departures actually searched.

Measured (T / bound without -> with the search): benchmark cases at 100 drones helix
1.216 -> 1.107, sphere 1.141 -> 1.063, lattice 1.073 -> 1.064, for 0.10-0.16 s of CPU; 20 random
100-drone pairs (2.8 m spacing) worst 1.209 -> 1.097; 12 random 200-drone pairs worst 1.297 ->
1.089. The 500-drone benchmark plans are unchanged (no affordable exchange within search_drones).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.departure_schedule import (
    LEG_SAMPLE_SPACING_M,
    ConflictPairs,
    Legs,
    Reuse,
    Schedule,
    ScheduleError,
    conflict_pairs,
    point_segment_distance,
    precedence_order,
)
from planner.profiles import rest_to_rest_time

CHAIN_LENGTH = 12  # blockers followed from the latest drone
LEG_PROBE_POINTS = 33  # points per exchanged leg that find the legs that may pass near it

# (legs, pairs, order, earliest (n,) steps, reuse) -> Schedule; raises ScheduleError
Scheduler = Callable[[Legs, ConflictPairs, np.ndarray, "np.ndarray | None", "Reuse | None"], Schedule]


@dataclass
class Scheduled:
    """One candidate plan: assignment (n,) target rows, its legs, conflict pairs, order and schedule."""

    assignment: np.ndarray
    legs: Legs
    pairs: ConflictPairs
    order: np.ndarray
    schedule: Schedule

    def score(self, on_time_step: int) -> tuple[int, int]:
        """(latest arrival step, summed steps of lateness past on_time_step): smaller is better."""
        arrival = self.schedule.arrival
        return int(arrival.max(initial=0)), int(np.maximum(arrival - on_time_step, 0).sum())


def blocker_chain(schedule: Schedule, drone: int, max_length: int = CHAIN_LENGTH) -> list[int]:
    """``drone``, the drone it waited for, the one that one waited for, ... (no repeats)."""
    chain = [int(drone)]
    while len(chain) < max_length:
        blocker = int(schedule.blocker[chain[-1]])
        if blocker < 0 or blocker in chain:
            break
        chain.append(blocker)
    return chain


def pairs_after_exchange(pairs: ConflictPairs, legs: Legs, changed: np.ndarray, radius_m: float) -> ConflictPairs:
    """The conflict pairs of ``legs`` when only the legs of ``changed`` drones differ from those of ``pairs``.

    Equal to conflict_pairs(legs, radius_m), row for row: the pairs of the changed drones are found
    again among the legs that come within radius_m + LEG_SAMPLE_SPACING_M of them (a superset of
    what conflict_pairs' sampled search can find), and all rows are sorted by (i, j) as it sorts them.
    """
    n = len(legs.start)
    fraction = np.linspace(0.0, 1.0, LEG_PROBE_POINTS)[:, None, None]
    probes = legs.start[changed][None] + fraction * (legs.end[changed] - legs.start[changed])[None]  # (K, c, 3)
    distance = point_segment_distance(probes[:, :, None, :], legs.start[None, None], legs.end[None, None])  # (K, c, n)
    half_spacing = legs.length_m[changed][None, :, None] / (2 * (LEG_PROBE_POINTS - 1))
    near = (distance - half_spacing).min(axis=0) <= radius_m + LEG_SAMPLE_SPACING_M
    involved = np.flatnonzero(near.any(axis=0) | np.isin(np.arange(n), changed))
    local = conflict_pairs(Legs(legs.start[involved], legs.end[involved], legs.limits, legs.dt), radius_m)
    i, j = involved[local.i], involved[local.j]
    new = np.isin(i, changed) | np.isin(j, changed)
    kept = ~(np.isin(pairs.i, changed) | np.isin(pairs.j, changed))
    merged = ConflictPairs(
        np.concatenate([pairs.i[kept], i[new]]),
        np.concatenate([pairs.j[kept], j[new]]),
        np.concatenate([pairs.near_i[kept], local.near_i[new]]),
        np.concatenate([pairs.near_j[kept], local.near_j[new]]),
    )
    return merged.subset(np.lexsort((merged.j, merged.i)))


def _fastest_steps(legs: Legs, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Steps (k,) to fly straight legs start -> end (k, 3) at the limits of ``legs``, from departure to arrival."""
    lim = legs.limits
    seconds = rest_to_rest_time(np.linalg.norm(end - start, axis=1), lim.vmax_mps, lim.amax_mps2, lim.jmax_mps3)
    return np.ceil(np.atleast_1d(seconds) / legs.dt - 1e-9).astype(np.int64)


def _kept_prefix(current: Scheduled, order: np.ndarray, changed: np.ndarray) -> int:
    """How many drones at the head of ``order`` leave as in ``current``: those before the first
    difference from current.order and before any changed drone (they would find the same departures)."""
    differs = (order != current.order) | np.isin(order, changed)
    return int(np.argmax(differs)) if differs.any() else len(order)


def _reschedule(current: Scheduled, legs: Legs, pairs: ConflictPairs, order: np.ndarray, assignment: np.ndarray,
                kept: int, changed: np.ndarray, scheduler: Scheduler) -> tuple[Scheduled | None, int]:
    """Schedule ``order``, the first ``kept`` drones at their current departures: (the plan or None if
    it fails, how many departures were searched).

    Only the legs of ``changed`` differ from ``current``'s: the drones nothing changed for keep
    their departures without a search (departure_schedule.Reuse; the same schedule, sooner).
    """
    earliest = np.zeros(len(order), dtype=np.int64)
    prefix = order[:kept]
    earliest[prefix] = current.schedule.delay[prefix]
    try:
        schedule = scheduler(legs, pairs, order, earliest, Reuse(current.schedule, current.order, current.pairs, changed))
    except ScheduleError as exc:
        return None, exc.searched
    schedule.blocker[prefix] = current.schedule.blocker[prefix]  # they waited for these before
    return Scheduled(assignment, legs, pairs, order, schedule), schedule.searched


def _exchange_candidates(current: Scheduled) -> list[np.ndarray]:
    """Drone pairs (2,) whose targets to exchange: each latest drone with each drone on its chain,
    then each two neighbours on the chain. Those that reschedule fewer drones (the later their
    first place in the scheduling order) come first."""
    arrival = current.schedule.arrival
    position = np.empty(len(current.order), dtype=np.int64)
    position[current.order] = np.arange(len(current.order))
    candidates = []
    for late in np.flatnonzero(arrival == arrival.max(initial=0)).tolist():
        chain = blocker_chain(current.schedule, late)
        candidates += [np.array([late, c]) for c in chain[1:]] + [np.array(p) for p in zip(chain[1:], chain[2:])]
    return sorted(candidates, key=lambda drones: -int(position[drones].min()))


def chain_search(
    current: Scheduled,
    start: np.ndarray,
    end: np.ndarray,
    scheduler: Scheduler,
    clearance_m: float,
    drone_budget: int,
    goal_step: int,
    use_rules: bool = True,
) -> tuple[Scheduled, int]:
    """Improve ``current`` by target exchanges along the latest drones' blocker chains.

    start, end: (n, 3) metres (current.assignment indexes the rows of end); clearance_m: the
    scheduled separation; drone_budget: the most drone departures searched in all (a reschedule
    costs the departures it searches: Schedule.searched, those an exchange can reach);
    goal_step: the search stops once the latest arrival (steps) is at most this; use_rules: the
    ordering rules of precedence_order. Returns the best plan found and the number of exchanges
    it made.
    """
    on_time = int(np.ceil(current.legs.fastest_s.max(initial=0.0) / current.legs.dt - 1e-9))
    best_score = current.score(on_time)
    made = 0
    tried: set[bytes] = set()
    while drone_budget > 0 and best_score[0] > goal_step:
        improved = False
        for drones in _exchange_candidates(current):
            if drone_budget <= 0:
                break
            assignment = current.assignment.copy()
            assignment[drones] = assignment[drones[::-1]]
            key = assignment.tobytes()
            too_long = _fastest_steps(current.legs, start[drones], end[assignment[drones]]).max() >= best_score[0]
            if key in tried or too_long:
                continue
            tried.add(key)
            legs = current.legs.to(end[assignment])
            pairs = pairs_after_exchange(current.pairs, legs, drones, clearance_m)
            order = precedence_order(legs, pairs, clearance_m, use_rules)
            kept = _kept_prefix(current, order, drones)
            candidate, searched = _reschedule(current, legs, pairs, order, assignment, kept, drones, scheduler)
            drone_budget -= searched
            if candidate is not None and candidate.score(on_time) < best_score:
                current, best_score, improved = candidate, candidate.score(on_time), True
                made += 1
                break
        if not improved:
            break
    return current, made
