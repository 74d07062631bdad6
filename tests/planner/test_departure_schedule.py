"""The scheduler's shortcuts change no plan; the ordering rules hold wherever they can."""

import numpy as np
import pytest

from planner.capped_assignment import capped_assignment
from planner.departure_schedule import (
    Legs,
    Reuse,
    ScheduleError,
    _clashing_owners,
    _window_samples,
    conflict_pairs,
    point_segment_distance,
    precedence_order,
    schedule_departures,
)
from planner.formations import cube_lattice, sphere
from planner.limits import Limits

LIMITS = Limits(min_separation_m=2.5, vmax_mps=2.985, amax_mps2=2.985, jmax_mps3=4.975)
DT = 0.04


def _schedule(start, end, target_s):
    assignment, _ = capped_assignment(start, end, 3.0)
    legs = Legs(start, end[assignment], LIMITS, DT)
    pairs = conflict_pairs(legs, 2.52)
    order = precedence_order(legs, pairs, 2.52)
    return schedule_departures(legs, pairs, order, 2.52, target_s, delay_step=2, max_delay=400)


def test_skipping_blocked_departures_gives_the_same_schedule_as_trying_each():
    start, end = sphere(80, 3.0, center=(0, 0, 30)), cube_lattice(80, 2.75, center=(0, 0, 34))
    skipping = _schedule(start, end, target_s=0.0)
    # a positive target shorter than every leg leaves every profile as it is but turns the skipping off
    one_by_one = _schedule(start, end, target_s=1e-9)
    assert np.count_nonzero(skipping.delay) >= 5  # the case makes drones wait, so the shortcut is exercised
    np.testing.assert_array_equal(skipping.delay, one_by_one.delay)
    np.testing.assert_array_equal(skipping.blocker, one_by_one.blocker)
    np.testing.assert_array_equal(skipping.profile, one_by_one.profile)


def test_an_incremental_reschedule_is_the_same_as_a_full_one():
    start, end = sphere(80, 3.0, center=(0, 0, 30)), cube_lattice(80, 2.75, center=(0, 0, 34))
    assignment, _ = capped_assignment(start, end, 3.0)
    legs = Legs(start, end[assignment], LIMITS, DT)
    pairs = conflict_pairs(legs, 2.52)
    order = precedence_order(legs, pairs, 2.52)
    first = schedule_departures(legs, pairs, order, 2.52, 0.0, delay_step=2, max_delay=400)
    waiting = np.flatnonzero(first.delay)
    assert len(waiting) >= 5
    rng = np.random.default_rng(3)
    kept_somewhere = False
    for _ in range(10):
        # exchange the targets of a drone that waited and the one it waited for, or of two at random
        a = int(rng.choice(waiting))
        b = int(first.blocker[a]) if rng.random() < 0.5 and first.blocker[a] >= 0 else int(rng.integers(80))
        if a == b:
            continue
        exchanged = assignment.copy()
        exchanged[[a, b]] = exchanged[[b, a]]
        new_legs = legs.to(end[exchanged])
        new_pairs = conflict_pairs(new_legs, 2.52)
        new_order = precedence_order(new_legs, new_pairs, 2.52)
        reuse = Reuse(first, order, pairs, np.array([a, b]))
        try:
            full = schedule_departures(new_legs, new_pairs, new_order, 2.52, 0.0, 2, 400)
        except ScheduleError as exc:  # the exchange leaves no plan: the incremental one finds none either
            with pytest.raises(ScheduleError) as incremental_error:
                schedule_departures(new_legs, new_pairs, new_order, 2.52, 0.0, 2, 400, reuse=reuse)
            assert incremental_error.value.args == exc.args
            continue
        incremental = schedule_departures(new_legs, new_pairs, new_order, 2.52, 0.0, 2, 400, reuse=reuse)
        np.testing.assert_array_equal(incremental.delay, full.delay)
        np.testing.assert_array_equal(incremental.blocker, full.blocker)
        np.testing.assert_array_equal(incremental.profile, full.profile)
        kept_somewhere |= bool(reuse.untouched(new_pairs, 80).any())
    assert kept_somewhere  # some drones were far from every exchange, so departures were kept


def test_only_segments_too_far_to_clash_are_skipped():
    # relative tracks that fly straight past at 2.45-2.60 m, the closest point falling between samples
    rng = np.random.default_rng(7)
    max_step_m = 0.12  # per drone and sample, so the relative track moves at most twice that
    passes, samples = 200, 12
    miss = rng.uniform(2.45, 2.6, passes)
    step = rng.uniform(0.05, 2 * max_step_m, passes)
    along = (np.arange(samples) - samples / 2 + rng.random((passes, 1))) * step[:, None]
    rel = np.stack([miss[:, None] + 0 * along, along, 0 * along], axis=2).reshape(-1, 3)
    owner = np.repeat(np.arange(passes), samples)
    approach = point_segment_distance(np.zeros((len(rel) - 1, 3)), rel[:-1], rel[1:])
    expected = owner[:-1][(owner[:-1] == owner[1:]) & (approach < 2.52)]
    assert 0 < len(np.unique(expected)) < passes  # some passes clash and some do not
    reach = np.hypot(2.52, max_step_m)
    steps = np.tile(np.arange(samples), passes)
    np.testing.assert_array_equal(_clashing_owners(rel, owner, steps, 2.52, reach), np.unique(expected))
    assert len(_clashing_owners(rel, owner, steps, 2.52, 2.52)) < len(np.unique(expected))  # a smaller reach would miss some


def test_a_segment_over_many_steps_is_measured_even_with_both_ends_far():
    # two drones cruising past each other: samples 40 m either side, the straight stretch between passes 2.4 m off
    rel = np.array([[2.4, -40.0, 0.0], [2.4, 40.0, 0.0], [2.6, -40.0, 0.0], [2.6, 40.0, 0.0]])
    owner = np.array([0, 0, 1, 1])
    steps = np.array([100, 900, 100, 900])
    np.testing.assert_array_equal(_clashing_owners(rel, owner, steps, 2.52, np.hypot(2.52, 0.12)), [0])


def test_window_samples_are_the_ends_and_the_bends_inside_each_window_in_order():
    lo, hi = np.array([10, 0]), np.array([100, 5])
    bends = np.array([[[5, 14], [60, 62], [98, 120], [30, 31]], [[0, 2], [2, 3], [50, 60], [4, 4]]])
    owner, steps = _window_samples(lo, hi, bends)
    assert steps[owner == 0].tolist() == [10, 11, 12, 13, 14, 30, 31, 60, 61, 62, 98, 99, 100]
    assert steps[owner == 1].tolist() == [0, 1, 2, 3, 4, 5]


def test_a_cycle_of_the_ordering_rules_breaks_only_its_own_edges():
    # a sits on b's leg (a leaves first), b's leg passes a's target (b fills first): a cycle;
    # a also sits on c's leg, so a leaves before c, although c's leg is the longest
    a, b, c = 0, 1, 2
    start = np.array([[0.5, 5.0, 0.0], [0.0, 0.0, 0.0], [-30.0, 5.0, 1.0]])
    end = np.array([[1.0, 15.0, 0.0], [0.0, 20.0, 0.0], [30.0, 5.0, 1.0]])
    legs = Legs(start, end, LIMITS, DT)
    order = precedence_order(legs, conflict_pairs(legs, 2.52), 2.52).tolist()
    assert order.index(b) < order.index(a)  # the cycle is broken in favour of the longer leg
    assert order.index(a) < order.index(c)


def test_positions_along_the_legs_are_exact_and_on_the_target_once_arrived():
    from planner.departure_schedule import Schedule

    start = np.array([[0.0, 0.0, 10.0], [5.0, 5.0, 10.0]])
    end = np.array([[10.0, 0.0, 10.0], [5.0, 9.0, 10.0]])  # legs of 10 m along x and 4 m along y
    legs = Legs(start, end, LIMITS, DT)
    profile = np.array([[0.0, 2.5, 7.5, 10.0], [0.0, 0.0, 4.0, 4.0]])  # metres along each leg per step
    schedule = Schedule(np.zeros(2, dtype=np.int64), profile, np.full(2, -1))
    steps = np.array([-1, 1, 2, 3, 9])  # before the first step and after the last: clamped
    np.testing.assert_array_equal(schedule.positions_flat(legs, 0, steps),
                                  [[0, 0, 10], [2.5, 0, 10], [7.5, 0, 10], [10, 0, 10], [10, 0, 10]])
    both = schedule.positions_flat(legs, np.array([1, 0, 1, 1]), np.array([1, 1, 2, 7]))
    np.testing.assert_array_equal(both, [[5, 5, 10], [2.5, 0, 10], [5, 9, 10], [5, 9, 10]])
