"""The default transition planner, "scheduled-lines": straight legs, S-curve profiles, departure delays.

1. Assign drones to targets with every leg capped at the bottleneck length, minimising sum L^p
   (planner.capped_assignment), so the longest leg sets the duration and legs rarely cross.
2. Fly every leg straight on its own jerk-limited time-optimal rest-to-rest profile
   (planner.profiles) at slightly reduced limits (``limit_margin``) so that sampled finite
   differences stay inside the true limits.
3. Give each drone a departure delay, greedily, so that no pair of legs comes within the
   separation (planner.departure_schedule), in an order set by the ordering rules.
4. While the plan is more than ``repair_above`` over the bound: reschedule with the late drones
   first or after target exchanges (``repair_rounds``), then exchange targets along the latest
   drones' wait chains (planner.schedule_search): at most ``search_drones_late`` departures
   searched while the plan is more than ``late_above`` over the bound, then ``search_drones``
   (a reschedule searches only the departures an exchange can reach: departure_schedule.Reuse).
5. If no schedule is found (a turned dense lattice, a dense formation into another that blocks
   itself), fly every drone at once on one shared profile, on the capped assignment of least
   sum L^2, the legs bent apart where pairs would meet (planner.synchronised_legs); the same is
   tried when the straight plan is more than ``bend_above`` over the bound, and the shorter plan
   kept. If that finds no plan, move the start formation as one body first (planner.phased:
   turned onto the end, shifted onto its centroid, expanded; no two drones ever come closer) and
   schedule from there, within the search budget of planner.phased.ATTEMPTS.
6. Verify the sampled plan (planner.verify) and return it, or raise NoValidPlanError naming
   the drones, where they are and which limit fails (one line, every attempt of the budget).

Options (``config.scheduled``, all optional; see docs/planner.md): exponent, limit_margin,
separation_margin_m, delay_step_s, max_delay_factor, capped, delays, ordering_rules, jerk_limited,
exchange_slack, repair_rounds, repair_above, in_step, search_drones, late_above, search_drones_late, bend_above, bend_above_drones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from planner.capped_assignment import capped_assignment, exchange_targets
from planner.departure_schedule import (
    ConflictPairs,
    Legs,
    Reuse,
    Schedule,
    ScheduleError,
    conflict_pairs,
    precedence_order,
    schedule_departures,
)
from planner.errors import InputError
from planner.limits import Limits
from planner.phased import PhasedError, phased_plan
from planner.plan import Plan
from planner.profiles import rest_to_rest_time
from planner.schedule_search import Scheduled, chain_search
from planner.synchronised_legs import NoBendError, bent_legs
from planner.verify import verify_plan

SYNCHRONISED_EXPONENT = 2.0  # synchronised legs take the capped assignment of least sum L^2 (CAPT's: no pair gains by a swap)


class NoValidPlanError(InputError):
    """scheduled-lines found no plan that holds every limit; the message names drones, place and limit.

    ``bottleneck_m``: the bottleneck leg of the pair (metres), when the assignment was free.
    """

    def __init__(self, message: str, bottleneck_m: float | None = None):
        super().__init__(message)
        self.bottleneck_m = bottleneck_m


@dataclass(frozen=True)
class ScheduledParams:
    """Options of scheduled-lines (the ``scheduled:`` section of config/planner.yaml)."""

    exponent: float = 3.0  # p of the sum L^p the assignment minimises
    limit_margin: float = 0.995  # legs are planned at this fraction of vmax, amax and jmax
    separation_margin_m: float = 0.02  # scheduled clearance above min_separation_m
    delay_step_s: float = 0.04  # departure delays are multiples of this (rounded to whole samples)
    max_delay_factor: float = 1.0  # longest delay allowed, as a multiple of the duration bound
    capped: bool = True  # cap legs at the bottleneck length (ablation: False)
    delays: bool = True  # schedule departure delays (ablation: False, everyone leaves at once)
    ordering_rules: bool = True  # precedence rules for the scheduling order (ablation: False)
    jerk_limited: bool = True  # plan S-curves (ablation: False plans trapezoids, ignoring jmax)
    exchange_slack: float = 0.05  # a target exchange may lengthen a leg to (1 + this) x the bottleneck
    repair_rounds: int = 2  # reschedules with the late drones first (0: none)
    repair_above: float = 0.05  # repair only while the duration exceeds the bound by more than this fraction
    in_step: bool = False  # stretch legs to arrive together (measured slower: off by default)
    search_drones: int = 300  # drone departures the chain search may search in all, after the repair rounds
    late_above: float = 0.15  # a plan longer than (1 + this) x the bound misses the target: it gets search_drones_late
    search_drones_late: int = 2000  # the chain search's budget while the plan is over late_above (both 0: no search)
    bend_above: float = 0.03  # a straight plan longer than (1 + this) x the bound is also tried on synchronised legs
    bend_above_drones: int = 1000  # with more drones, only one over late_above is (at 2,000: +11-15 s CPU, none shorter)


def scheduled_params(raw: dict | None, where: str = "planner config") -> ScheduledParams:
    """Validate the ``scheduled:`` mapping; unknown keys and bad values raise InputError naming the key."""
    raw = raw or {}
    known = {f.name: f for f in fields(ScheduledParams)}
    values = {}
    for key, value in raw.items():
        if key not in known:
            raise InputError(f"{where}: scheduled.{key}: unknown key (known: {', '.join(known)})")
        default = known[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise InputError(f"{where}: scheduled.{key}: must be true or false, got {value!r}")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise InputError(f"{where}: scheduled.{key}: must be a whole number >= 0, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise InputError(f"{where}: scheduled.{key}: must be a positive number, got {value!r}")
        values[key] = value
    params = ScheduledParams(**values)
    if params.limit_margin > 1:
        raise InputError(f"{where}: scheduled.limit_margin: must be at most 1, got {params.limit_margin!r}")
    return params


def verify_tracks(positions, dt, start, end, limits):
    """planner.verify's report on a plan, without the (slow, here unneeded) min-sum path figure."""
    return verify_plan(positions, dt, start, end, limits, path_ratio=False)


def plan_scheduled(start: np.ndarray, end: np.ndarray, config, assignment: np.ndarray | None = None) -> Plan:
    """Plan start (n,3) -> end (n,3) (metres, ENU) with scheduled-lines; verified before it is returned.

    ``assignment`` (n,) fixes the target row of every drone (e.g. each drone back to its own
    takeoff spot); by default the capped assignment chooses it. ``stats["verify_report"]`` is the
    verification it passed (planner.verify.VerifyReport, without the path ratio).
    """
    began = time.perf_counter()
    try:
        plan = build_scheduled_plan(start, end, config, assignment)
    except NoValidPlanError as exc:
        if assignment is not None:
            raise
        try:
            plan = _synchronised(start, end, config, began)
        except NoBendError as bend:
            plan = _phased(start, end, config, exc, f"synchronised legs: {bend}", began)
    else:
        bound_s, params = plan.stats["bound_s"], scheduled_params(config.scheduled)
        bend_above = params.bend_above if len(start) <= params.bend_above_drones else params.late_above
        if assignment is None and plan.duration_s > (1 + bend_above) * bound_s:
            try:  # all moving at once may be sooner
                synchronised = _synchronised(start, end, config, began, up_to=plan.duration_s / max(bound_s, 1e-9))
            except NoBendError:
                synchronised = plan
            plan = min(plan, synchronised, key=lambda p: p.duration_s)
    report = verify_plan(
        plan.positions, plan.dt, start, end, config.limits, path_ratio=False, bottleneck_m=plan.stats["bottleneck_m"]
    )
    if not report.ok:
        raise NoValidPlanError(f"scheduled-lines: the plan fails verification: {'; '.join(report.violations[:3])}")
    plan.stats["verify_report"] = report
    return plan


def _synchronised(start, end, config, began: float, up_to: float = math.inf) -> Plan:
    """planner.synchronised_legs' plan (every drone on one shared profile, legs bent apart), verified; NoBendError if none.

    ``up_to``: the straight plan's duration over the bound, if any (planner.synchronised_legs.bent_legs).
    """
    params = scheduled_params(config.scheduled)
    clearance = config.limits.min_separation_m + params.separation_margin_m
    assignment, bottleneck_m = capped_assignment(start, end, SYNCHRONISED_EXPONENT)
    goal = end[assignment]
    positions, offset = bent_legs(start, goal, clearance, planning_limits(config), float(config.dt_s), up_to)
    report = verify_tracks(positions, float(config.dt_s), start, end, config.limits)
    if not report.ok:
        raise NoBendError(f"the bent legs fail verification: {report.violations[0]}")
    limits = config.limits
    stats = {
        "iterations": 0,
        "exchanges": 0,
        "wall_time_s": time.perf_counter() - began,
        "bound_s": float(rest_to_rest_time(bottleneck_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)),
        "bottleneck_m": bottleneck_m,
        "bent_legs": int(np.count_nonzero(np.linalg.norm(offset, axis=1) > 0)),
        "max_bend_m": float(np.linalg.norm(offset, axis=1).max(initial=0.0)),
    }
    return Plan(positions=positions, dt=float(config.dt_s), assignment=assignment.astype(np.int64), stats=stats)


def _phased(start, end, config, straight_failure: NoValidPlanError, synchronised_failure: str, began: float) -> Plan:
    """planner.phased's body motion then scheduled-lines, or NoValidPlanError naming why every attempt failed."""
    try:
        plan = phased_plan(start, end, planning_limits(config), float(config.dt_s),
                           lambda moved, target: build_scheduled_plan(moved, target, config), NoValidPlanError)
    except PhasedError as exc:
        raise NoValidPlanError(
            f"scheduled-lines: no valid plan within the search budget (straight legs, synchronised legs, then "
            f"{len(exc.reasons)} body motions): straight legs: {str(straight_failure).split('no valid plan: ', 1)[-1]}; "
            f"{synchronised_failure}; " + "; ".join(exc.reasons)
        ) from None
    plan.stats["wall_time_s"] = time.perf_counter() - began
    plan.stats["bottleneck_m"] = straight_failure.bottleneck_m
    return plan


def planning_limits(config) -> Limits:
    """The limits legs are planned at: ``limit_margin`` below the true ones, so that samples stay inside."""
    params = scheduled_params(config.scheduled)
    limits: Limits = config.limits
    margin = params.limit_margin
    return Limits(
        min_separation_m=limits.min_separation_m,
        vmax_mps=limits.vmax_mps * margin,
        amax_mps2=limits.amax_mps2 * margin,
        jmax_mps3=limits.jmax_mps3 * margin if (limits.jmax_mps3 is not None and params.jerk_limited) else None,
    )


def build_scheduled_plan(start: np.ndarray, end: np.ndarray, config, assignment: np.ndarray | None = None) -> Plan:
    """The scheduled-lines plan before verification (the ablation benchmark measures its variants).

    With a free assignment, the exact capped optimum is scheduled first; if no schedule is found
    for it, the swap-stable sparse assignment (a different one) is tried before giving up.
    """
    began = time.perf_counter()
    if assignment is not None:
        return _build(start, end, config, assignment, began)
    try:
        return _build(start, end, config, None, began, exact=True)
    except NoValidPlanError:
        return _build(start, end, config, None, began, exact=False)


def _build(start, end, config, assignment, began: float, exact: bool = True) -> Plan:
    params = scheduled_params(config.scheduled)
    limits: Limits = config.limits
    dt = float(config.dt_s)
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    fixed = assignment is not None
    if not fixed:
        assignment, bottleneck_m = capped_assignment(start, end, params.exponent, capped=params.capped, exact=exact)
    else:
        assignment = np.asarray(assignment, dtype=np.int64)
        bottleneck_m = float(np.linalg.norm(end[assignment] - start, axis=1).max(initial=0.0))
    bound_s = float(rest_to_rest_time(bottleneck_m, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3))
    clearance = limits.min_separation_m + params.separation_margin_m
    delay_step = max(1, round(params.delay_step_s / dt))
    max_delay = int(params.max_delay_factor * bound_s / dt)
    planned = planning_limits(config)

    def scheduler(legs: Legs, pairs: ConflictPairs, order: np.ndarray, earliest: np.ndarray | None = None,
                  reuse: Reuse | None = None) -> Schedule:
        checked = pairs if params.delays else pairs.subset(np.zeros(len(pairs.i), dtype=bool))
        reuse = reuse if params.delays else None
        target_s = float(legs.fastest_s.max(initial=0.0)) if params.in_step else 0.0
        return schedule_departures(legs, checked, order, clearance, target_s, delay_step, max_delay, earliest, reuse)

    goal_step = _latest_step_within(params.repair_above, bound_s, dt)
    best = failure = order = legs = reuse = None
    exchanges = 0
    for _ in range(params.repair_rounds + 1):
        legs = Legs(start, end[assignment], planned, dt) if legs is None else legs.to(end[assignment])
        if order is None:  # new legs: find their conflicts and the scheduling order
            pairs = conflict_pairs(legs, clearance)
            order = precedence_order(legs, pairs, clearance, use_rules=params.ordering_rules)
        fastest_s = float(legs.fastest_s.max(initial=0.0))
        try:
            schedule = scheduler(legs, pairs, order, None, reuse)
        except ScheduleError as exc:
            schedule, failure = None, failure or (exc, legs)
            late, blockers = np.array([exc.drone]), np.array([exc.other])
        else:
            if best is None or schedule.arrival.max() < best.schedule.arrival.max():
                best = Scheduled(assignment.copy(), legs, pairs, order, schedule)
            lateness = schedule.arrival - int(np.ceil(fastest_s / dt - 1e-9))
            late = np.flatnonzero(lateness > 1)
            late = late[np.argsort(-lateness[late], kind="stable")]
            blockers = schedule.blocker[late]
            if not len(late) or best.schedule.arrival.max() <= goal_step:
                break
        before = assignment.copy()
        swaps = 0 if fixed else exchange_targets(start, end, assignment, late, blockers, bottleneck_m * (1 + params.exchange_slack), clearance)
        exchanges += swaps
        # the next round keeps the departures its changes cannot reach (the same schedule, sooner)
        reuse = None if schedule is None else Reuse(schedule, order, pairs, np.flatnonzero(assignment != before))
        # late drones go first next time; after an exchange the legs change, so the order is rebuilt
        order = None if swaps else np.concatenate([late, order[~np.isin(order, late)]])
    if best is None:
        raise NoValidPlanError(_schedule_failure(*failure, limits), None if fixed else bottleneck_m)
    # a plan over the target gets the larger budget until it is within it, then the smaller one
    late_step = _latest_step_within(params.late_above, bound_s, dt)
    for budget, goal in ((params.search_drones_late, late_step), (params.search_drones, goal_step)):
        if fixed or not params.delays or best.schedule.arrival.max() <= goal:
            continue
        best, searched = chain_search(best, start, end, scheduler, clearance, budget, goal, use_rules=params.ordering_rules)
        exchanges += searched
        if best.schedule.arrival.max() > goal:
            break  # the search stalled or ran out: the smaller budget would retry the same exchanges
    schedule, legs, assignment = best.schedule, best.legs, best.assignment
    conflict_count = len(best.pairs.i)
    steps = int(schedule.arrival.max(initial=0)) + 2  # one sample at rest on the target closes the plan
    positions = schedule.positions(legs, np.arange(len(start)), np.arange(steps))
    delays = schedule.delay
    stats = {
        "iterations": 0,
        "exchanges": exchanges,
        "wall_time_s": time.perf_counter() - began,
        "bound_s": bound_s,
        "bottleneck_m": None if fixed else bottleneck_m,  # the exact bottleneck leg, when the assignment was free
        "conflict_pairs": conflict_count,
        "delayed_drones": int(np.count_nonzero(delays)),
        "max_delay_s": float(delays.max() * dt) if len(delays) else 0.0,
    }
    return Plan(positions=positions, dt=dt, assignment=assignment.astype(np.int64), stats=stats)


def _latest_step_within(fraction: float, bound_s: float, dt: float) -> int:
    """The latest arrival step of a plan that lasts at most (1 + fraction) x bound_s (one sample closes it)."""
    return int(np.floor((1 + fraction) * bound_s / dt + 1e-9)) - 1


def _schedule_failure(exc: ScheduleError, legs: Legs, limits: Limits) -> str:
    d, o = exc.drone, exc.other
    where = ", ".join(f"{v:.1f}" for v in legs.start[d])
    other = f"drone {o} (start {', '.join(f'{v:.1f}' for v in legs.start[o])})" if o >= 0 else "another drone"
    return (
        f"scheduled-lines: no valid plan: drone {d} (start {where}) cannot keep "
        f"min_separation_m={limits.min_separation_m} from {other} with any departure delay "
        f"up to {exc.delay_s:.1f} s"
    )
