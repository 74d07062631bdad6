"""scheduled-lines: every plan it returns holds every limit, checked here independently of planner.verify."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import PlannerConfig
from planner.errors import InputError
from planner.formations import cube_lattice, helix, sphere, takeoff_grid
from planner.limits import Limits
from planner.profiles import rest_to_rest_time
from planner.scheduled import NoValidPlanError, build_scheduled_plan, scheduled_params

CONFIG = PlannerConfig()


def violations(positions: np.ndarray, dt: float, start: np.ndarray, end: np.ndarray, limits: Limits) -> list[str]:
    """Brute-force check (small n): continuous separation, speed, acceleration, jerk, start, arrival at rest."""
    found = []
    a, b = positions[:-1], positions[1:]
    i, j = np.triu_indices(positions.shape[1], 1)
    rel0, rel1 = a[:, i] - a[:, j], b[:, i] - b[:, j]
    step = rel1 - rel0
    denom = (step * step).sum(-1)
    t = np.clip(np.divide(-(rel0 * step).sum(-1), denom, out=np.zeros_like(denom), where=denom > 0), 0, 1)
    closest = np.linalg.norm(rel0 + t[..., None] * step, axis=-1).min(initial=np.inf)
    if closest < limits.min_separation_m:
        found.append(f"separation {closest:.3f}")
    derivatives = [positions]
    for name, limit in (("speed", limits.vmax_mps), ("acceleration", limits.amax_mps2), ("jerk", limits.jmax_mps3)):
        derivatives.append(np.diff(derivatives[-1], axis=0) / dt)
        peak = np.linalg.norm(derivatives[-1], axis=-1).max(initial=0.0)
        if peak > limit * (1 + 1e-9):
            found.append(f"{name} {peak:.4f}")
    if not np.array_equal(positions[0], start):
        found.append("does not start at the start")
    distance_to_targets = np.linalg.norm(positions[-1][:, None] - end[None], axis=-1)
    if not (np.all(distance_to_targets.min(axis=1) < 1e-9) and len(set(distance_to_targets.argmin(axis=1))) == len(end)):
        found.append("does not end one-to-one on the targets")
    if len(positions) > 1 and not np.array_equal(positions[-1], positions[-2]):
        found.append("not at rest at the end")
    return found


def bound_s(start, end, limits=Limits()):
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    distances = cdist(start, end)
    lo, hi = 0.0, distances.max()
    for _ in range(60):  # bisect the bottleneck: smallest threshold with a perfect assignment
        mid = (lo + hi) / 2
        rows, cols = linear_sum_assignment(distances > mid)
        lo, hi = (mid, hi) if (distances[rows, cols] > mid).any() else (lo, mid)
    return rest_to_rest_time(hi, limits.vmax_mps, limits.amax_mps2, limits.jmax_mps3)


def spread_points(seed: int, n: int, spacing_m: float, box_m: float, center) -> np.ndarray:
    """n random points at least spacing_m apart in a cube of side box_m (rejection sampling)."""
    rng = np.random.default_rng(seed)
    points = []
    while len(points) < n:
        p = rng.uniform(-box_m / 2, box_m / 2, 3) + center
        if all(np.linalg.norm(p - q) >= spacing_m for q in points):
            points.append(p)
    return np.array(points)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(2, 14), offset=st.floats(0.0, 25.0))
def test_every_returned_plan_holds_every_limit(seed, n, offset):
    start = spread_points(seed, n, 2.75, 14.0, (0.0, 0.0, 20.0))
    end = spread_points(seed + 1, n, 2.75, 12.0, (offset, 0.0, 24.0))
    try:
        plan = build_scheduled_plan(start, end, CONFIG)
    except NoValidPlanError as exc:
        assert "drone" in str(exc)
        return
    assert violations(plan.positions, plan.dt, start, end, CONFIG.limits) == []
    np.testing.assert_array_equal(plan.positions[-1], end[plan.assignment])
    assert sorted(plan.assignment.tolist()) == list(range(n))


def test_dense_convergence_into_a_lattice_is_valid_and_close_to_the_bound():
    start = cube_lattice(64, 6.0, center=(0, 0, 30))
    end = cube_lattice(64, 2.75, center=(0, 0, 30))
    plan = build_scheduled_plan(start, end, CONFIG)
    assert violations(plan.positions, plan.dt, start, end, CONFIG.limits) == []
    assert plan.duration_s <= 1.15 * bound_s(start, end)


def test_crossing_legs_are_separated_by_a_departure_delay():
    start = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    end = np.array([[20.0, 20.0, 10.0], [0.0, 20.0, 10.0]])
    plan = build_scheduled_plan(start, end, CONFIG, assignment=np.array([0, 1]))  # legs cross at (10, 10)
    assert violations(plan.positions, plan.dt, start, end, CONFIG.limits) == []
    straight = rest_to_rest_time(np.hypot(20, 20), 3.0 * 0.995, 3.0 * 0.995, 5.0 * 0.995)
    assert plan.stats["delayed_drones"] == 1
    assert plan.duration_s > straight + 0.5  # one of them waited for the other to pass
    np.testing.assert_array_equal(plan.assignment, [0, 1])  # a given assignment is never exchanged


def test_takeoff_grid_to_sphere_is_valid():
    start = takeoff_grid(49, 3.0)
    end = sphere(49, 3.0, center=(0, 0, 25))
    plan = build_scheduled_plan(start, end, CONFIG)
    assert violations(plan.positions, plan.dt, start, end, CONFIG.limits) == []
    assert plan.duration_s <= 1.15 * bound_s(start, end)


def test_too_dense_a_target_fails_naming_drones_and_the_limit():
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    end = np.array([[0.0, 20.0, 10.0], [2.0, 20.0, 10.0]])  # 2 m apart: no plan can keep 2.5 m
    with pytest.raises(NoValidPlanError, match=r"drone \d .*min_separation_m=2.5.*drone \d"):
        build_scheduled_plan(start, end, CONFIG)


def test_head_on_swap_with_fixed_targets_fails_clearly():
    start = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    with pytest.raises(NoValidPlanError, match="cannot keep min_separation_m"):
        build_scheduled_plan(start, start[::-1].copy(), CONFIG, assignment=np.array([0, 1]))


def test_plans_are_byte_identical_across_runs():
    start = sphere(60, 3.0, center=(0, 0, 30))
    end = cube_lattice(60, 2.8, center=(4, 0, 32))
    first = build_scheduled_plan(start, end, CONFIG)
    second = build_scheduled_plan(start, end, CONFIG)
    assert first.positions.tobytes() == second.positions.tobytes()
    assert first.assignment.tobytes() == second.assignment.tobytes()


def test_without_delays_crossing_legs_collide():
    start = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    end = np.array([[20.0, 20.0, 10.0], [0.0, 20.0, 10.0]])
    config = PlannerConfig(scheduled={"delays": False})
    plan = build_scheduled_plan(start, end, config, assignment=np.array([0, 1]))
    assert any(v.startswith("separation") for v in violations(plan.positions, plan.dt, start, end, config.limits))


@pytest.mark.parametrize(
    "raw, key",
    [({"exponent": -1}, "scheduled.exponent"), ({"delays": "yes"}, "scheduled.delays"), ({"speed": 1}, "scheduled.speed"),
     ({"limit_margin": 1.5}, "scheduled.limit_margin"), ({"search_drones": -1}, "scheduled.search_drones"),
     ({"search_drones": 2.5}, "scheduled.search_drones"), ({"late_above": 0}, "scheduled.late_above")],
)
def test_bad_options_name_the_key(raw, key):
    with pytest.raises(InputError, match=key):
        scheduled_params(raw)


def test_plan_scheduled_returns_a_plan_that_planner_verify_passes():
    from planner.scheduled import plan_scheduled
    from planner.verify import verify_plan

    start = sphere(40, 3.0, center=(0, 0, 30))
    end = takeoff_grid(40, 3.0, center=(0, 0, 15))
    plan = plan_scheduled(start, end, CONFIG)
    assert verify_plan(plan.positions, plan.dt, start, end, CONFIG.limits).ok


def test_chain_search_shortens_the_queued_helix_and_the_plan_still_holds_every_limit():
    # the benchmark's 100-drone helix: drones queue on nearly the same line, the ordering rules
    # force who leaves first, and the wait chain makes the plan long without the search
    start = sphere(100, 3.0, center=(0, 0, 40))
    end = helix(100, 2.8, center=(0, 5, 40))
    without = build_scheduled_plan(start, end, PlannerConfig(scheduled={"search_drones": 0, "search_drones_late": 0}))
    searched = build_scheduled_plan(start, end, CONFIG)
    bound = bound_s(start, end)
    assert without.duration_s > 1.15 * bound  # the case needs the search
    assert searched.duration_s <= 1.15 * bound
    assert violations(searched.positions, searched.dt, start, end, CONFIG.limits) == []
    assert searched.positions.tobytes() == build_scheduled_plan(start, end, CONFIG).positions.tobytes()


def test_chain_search_plan_is_what_the_scheduler_gives_from_scratch():
    # the search reschedules only what an exchange changes (pairs, order prefix, departures it cannot
    # reach); the result must be the full answer
    from planner.capped_assignment import capped_assignment
    from planner.departure_schedule import Legs, conflict_pairs, precedence_order, schedule_departures
    from planner.scheduled import planning_limits
    from planner.schedule_search import Scheduled, chain_search

    start = helix(70, 3.1, center=(0, 0, 40))
    end = cube_lattice(70, 2.75, center=(0, 0, 45))
    assignment, _ = capped_assignment(start, end, 3.0)
    legs = Legs(start, end[assignment], planning_limits(CONFIG), CONFIG.dt_s)
    pairs = conflict_pairs(legs, 2.52)
    order = precedence_order(legs, pairs, 2.52)

    def scheduler(legs, pairs, order, earliest=None, reuse=None):
        return schedule_departures(legs, pairs, order, 2.52, 0.0, 2, 200, earliest, reuse)

    first = Scheduled(assignment, legs, pairs, order, scheduler(legs, pairs, order))
    best, exchanges = chain_search(first, start, end, scheduler, 2.52, 10_000, goal_step=0)
    assert exchanges >= 1 and best.schedule.arrival.max() < first.schedule.arrival.max()
    fresh_pairs = conflict_pairs(best.legs, 2.52)
    for field in ("i", "j", "near_i", "near_j"):
        np.testing.assert_array_equal(getattr(best.pairs, field), getattr(fresh_pairs, field))
    np.testing.assert_array_equal(best.order, precedence_order(best.legs, fresh_pairs, 2.52))
    np.testing.assert_array_equal(best.schedule.profile, scheduler(best.legs, fresh_pairs, best.order).profile)
