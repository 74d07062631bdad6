"""Synchronised legs: every drone on one shared profile, legs bent apart where a pair would meet; checked by brute force."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from scipy.spatial.transform import Rotation
from test_phased import brute_force_violations, turned_lattice

from planner.assignment import bottleneck_matching
from planner.capped_assignment import capped_assignment
from planner.config import PlannerConfig
from planner.formations import cube_lattice, sphere
from planner.limits import Limits
from planner.profiles import rest_to_rest_time
from planner.scheduled import NoValidPlanError, build_scheduled_plan, plan_scheduled
from planner.synchronised_legs import NoBendError, bend_offsets, bent_legs, bump

CONFIG = PlannerConfig()
DATA = Path(__file__).parent / "data"
LIMITS = Limits()


def bound_s(start, end) -> float:
    """The duration bound: the bottleneck leg flown rest to rest, from the bottleneck matching alone."""
    longest = bottleneck_matching(cdist(start, end))[1]
    return float(rest_to_rest_time(longest, LIMITS.vmax_mps, LIMITS.amax_mps2, LIMITS.jmax_mps3))


def test_a_dense_lattice_into_a_denser_turned_one_flies_in_step_within_the_target():
    start, end = turned_lattice(64, 37.0, (3.0, 2.0, 41.0))
    with pytest.raises(NoValidPlanError):  # straight legs with departure delays cannot keep 2.5 m here
        build_scheduled_plan(start, end, CONFIG)
    plan = plan_scheduled(start, end, CONFIG)
    assert brute_force_violations(plan.positions, plan.dt, start, end, LIMITS) == []
    assert plan.stats["bent_legs"] > 0
    assert plan.duration_s <= 1.15 * bound_s(start, end)  # the body turn took 1.22x here


def test_bent_legs_keep_every_pair_apart_at_every_point_of_the_shared_profile():
    start = cube_lattice(125, 2.7, center=(0, 0, 40))
    turn = Rotation.from_euler("xz", [20, 30], degrees=True).as_matrix()
    goal = (start - start.mean(axis=0)) @ turn.T * (2.62 / 2.7) + [1.0, 2.0, 41.0]
    goal = goal[capped_assignment(start, goal, 2.0)[0]]
    s = np.linspace(0, 1, 2001)
    straight = np.array([pdist(start + k * (goal - start)).min() for k in s])
    assert straight.min() < 2.5  # in step on straight legs, some pair meets
    offset = bend_offsets(start, goal, 2.52, LIMITS, 1.05)
    bent = start[None] + s[:, None, None] * (goal - start)[None] + bump(s)[:, None, None] * offset[None]
    assert min(pdist(row).min() for row in bent) >= 2.52


def test_targets_closer_than_the_separation_cannot_be_bent_apart():
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    goal = np.array([[0.0, 20.0, 10.0], [2.0, 20.0, 10.0]])
    with pytest.raises(NoBendError, match="still within"):
        bend_offsets(start, goal, 2.52, LIMITS, 1.05)


def test_a_queued_straight_plan_over_the_target_gives_way_to_shorter_synchronised_legs():
    # benchmarks/formation_pairs.py formation_pair(100, 57): a 2.66 m lattice into a 2.91 m one 38 m away
    rows = np.loadtxt(DATA / "lattices_100_seed57.csv", delimiter=",", skiprows=1)
    start, end = rows[:, :3], rows[:, 3:]
    quick = replace(CONFIG, scheduled={"search_drones_late": 0, "search_drones": 0})  # no chain search: faster
    straight = build_scheduled_plan(start, end, quick)
    assert straight.duration_s > 1.15 * bound_s(start, end)  # the straight legs queue
    plan = plan_scheduled(start, end, quick)
    assert brute_force_violations(plan.positions, plan.dt, start, end, LIMITS) == []
    assert plan.stats["bent_legs"] > 0
    assert plan.duration_s < straight.duration_s


def test_a_straight_plan_within_the_target_but_over_bend_above_gives_way_to_shorter_synchronised_legs():
    start, end = cube_lattice(100, 3.0, center=(0, 0, 40)), sphere(100, 2.9, center=(5, 0, 45))  # the fixed case "sphere"
    straight = plan_scheduled(start, end, replace(CONFIG, scheduled={"bend_above": 0.15}))
    assert "bent_legs" not in straight.stats
    assert 1.03 * bound_s(start, end) < straight.duration_s <= 1.15 * bound_s(start, end)
    plan = plan_scheduled(start, end, CONFIG)  # bend_above 0.03
    assert brute_force_violations(plan.positions, plan.dt, start, end, LIMITS) == []
    assert plan.stats["bent_legs"] > 0
    assert plan.duration_s < straight.duration_s
    larger = plan_scheduled(start, end, replace(CONFIG, scheduled={"bend_above_drones": 99}))  # 100 drones: more than that
    assert "bent_legs" not in larger.stats and larger.duration_s == straight.duration_s


def test_bent_legs_try_the_speed_allowances_only_up_to_the_first_at_least_up_to():
    rows = np.loadtxt(DATA / "lattices_100_seed57.csv", delimiter=",", skiprows=1)  # bends need more than 1.06 here
    start, end = rows[:, :3], rows[:, 3:]
    goal = end[capped_assignment(start, end, 2.0)[0]]
    with pytest.raises(NoBendError, match=r"within 1 speed allowances \(x1: "):
        bent_legs(start, goal, 2.52, LIMITS, 0.04, up_to=1.0)
    with pytest.raises(NoBendError, match=r"within 3 speed allowances \(x1: .*; x1.03: .*; x1.06: "):
        bent_legs(start, goal, 2.52, LIMITS, 0.04, up_to=1.04)
    positions, offset = bent_legs(start, goal, 2.52, LIMITS, 0.04)  # every allowance
    assert brute_force_violations(positions, 0.04, start, goal, LIMITS) == []
