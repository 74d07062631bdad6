"""Body motions (turn, shift, expand) and the two-phase plans built on them, checked by brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from planner.config import PlannerConfig
from planner.formations import cube_lattice
from planner.limits import Limits
from planner.phased import phased_plan
from planner.scheduled import (
    NoValidPlanError,
    build_scheduled_plan,
    plan_scheduled,
    planning_limits,
)
from planner.similarity_motion import registered_rotation, similarity_motion

CONFIG = PlannerConfig()
LIMITS = Limits()


def turned_lattice(n: int, degrees: float, shift) -> tuple[np.ndarray, np.ndarray]:
    start = cube_lattice(n, 2.6, center=(0, 0, 40))
    turn = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    return start, (start - start.mean(axis=0)) @ turn.T + np.asarray(shift)


def brute_force_violations(positions, dt, start, end, limits) -> list[str]:
    """Continuous separation over every pair and segment, speed / acceleration / jerk, start, arrival at rest."""
    found = []
    i, j = np.triu_indices(positions.shape[1], 1)
    rel0 = positions[:-1, i] - positions[:-1, j]
    step = positions[1:, i] - positions[1:, j] - rel0
    denom = (step * step).sum(-1)
    t = np.clip(np.divide(-(rel0 * step).sum(-1), denom, out=np.zeros_like(denom), where=denom > 0), 0, 1)
    closest = np.linalg.norm(rel0 + t[..., None] * step, axis=-1).min(initial=np.inf)
    if closest < limits.min_separation_m:
        found.append(f"separation {closest:.3f}")
    padded = np.concatenate([positions[:1], positions[:1], positions, positions[-1:], positions[-1:]])
    for name, limit in (("speed", limits.vmax_mps), ("acceleration", limits.amax_mps2), ("jerk", limits.jmax_mps3)):
        padded = np.diff(padded, axis=0) / dt
        peak = np.linalg.norm(padded, axis=-1).max()
        if peak > limit * (1 + 1e-9):
            found.append(f"{name} {peak:.4f}")
    if not np.allclose(positions[0], start, atol=1e-9):
        found.append("does not start at the start")
    to_targets = np.linalg.norm(positions[-1][:, None] - end[None], axis=-1)
    if not (np.all(to_targets.min(axis=1) < 1e-6) and len(set(to_targets.argmin(axis=1))) == len(end)):
        found.append("does not end one-to-one on the targets")
    return found


def test_a_dense_lattice_turned_by_37_degrees_gets_a_body_turn():
    start, end = turned_lattice(64, 37.0, (3.0, 2.0, 41.0))
    with pytest.raises(NoValidPlanError):  # straight legs with departure delays cannot keep 2.5 m here
        build_scheduled_plan(start, end, CONFIG)
    plan = phased_plan(start, end, planning_limits(CONFIG), CONFIG.dt_s,
                       lambda moved, target: build_scheduled_plan(moved, target, CONFIG), NoValidPlanError)
    assert brute_force_violations(plan.positions, plan.dt, start, end, LIMITS) == []
    # the 4 x 4 x 4 lattice is symmetric under quarter turns: 37 degrees one way is 53 the other
    assert min(abs(plan.stats["body_turn_deg"] - 37.0), abs(plan.stats["body_turn_deg"] - 53.0)) < 0.5


def test_registered_rotation_recovers_a_turn_about_a_tilted_axis():
    # an oblong cloud: no other turn lays it onto itself
    start = np.random.default_rng(1).normal(0, 1, (300, 3)) * [12.0, 7.0, 4.0] + [5, 5, 40]
    turn = Rotation.from_rotvec(np.radians(50) * np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93]))
    end = (start - start.mean(axis=0)) @ turn.as_matrix().T + np.array([40.0, 0.0, 45.0])
    rotation, residual = registered_rotation(start, end)
    assert residual < 0.05
    assert np.degrees((Rotation.from_matrix(rotation) * turn.inv()).magnitude()) < 0.5


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), degrees=st.floats(-120, 120), scale=st.floats(1.0, 2.5), shift_m=st.floats(0, 40))
def test_a_body_motion_never_brings_drones_closer_and_holds_the_limits(seed, degrees, scale, shift_m):
    rng = np.random.default_rng(seed)
    start = cube_lattice(27, 2.6, center=(0, 0, 40)) + rng.normal(0, 0.05, (27, 3))
    axis = rng.normal(size=3)
    turn = Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis)).as_matrix()
    centre_to = start.mean(axis=0) + shift_m * axis / np.linalg.norm(axis)
    positions = similarity_motion(start, centre_to, turn, scale, LIMITS, 0.04)
    expected_end = (start - start.mean(axis=0)) @ turn.T * scale + centre_to
    assert brute_force_violations(positions, 0.04, start, expected_end, Limits(min_separation_m=0.0)) == []
    initial = pdist(start)
    assert all((pdist(row) >= initial * (1 - 1e-9)).all() for row in positions[:: max(1, len(positions) // 20)])


def test_no_plan_within_the_budget_is_one_line_naming_every_attempt():
    start = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    end = np.array([[0.0, 20.0, 10.0], [2.0, 20.0, 10.0]])  # 2 m apart: no plan can keep 2.5 m
    with pytest.raises(NoValidPlanError) as caught:
        plan_scheduled(start, end, CONFIG)
    message = str(caught.value)
    assert "\n" not in message
    assert "search budget" in message and "straight legs: drone" in message and "synchronised legs: " in message
    assert message.count("expanded x") == 4  # 1.25, 1.6, 2.2, 3.2 (no turn to try alone)
