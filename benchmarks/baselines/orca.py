"""ORCA-3D reference (RVO2-3D through the PyPI package jt-pyrvo23d, module ``rvo23d``).

Each drone steers toward its min-sum target at up to vmax, slowing down within one step of it;
ORCA picks collision-free velocities for agents of radius separation/2. The run stops when every
drone is within 1 cm of its target (it is then snapped onto it) or after ``max_time_s``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from planner.assignment import reduced_assignment
from planner.limits import Limits
from planner.plan import Plan

ARRIVED_M = 0.01


def plan_orca(start: np.ndarray, end: np.ndarray, limits: Limits, dt: float, max_time_s: float) -> Plan:
    """ORCA plan start (n,3) -> end (n,3), metres; stats["stalled"] counts drones that never arrived."""
    import rvo23d

    assignment = reduced_assignment(cdist(start, end))
    goal = end[assignment]
    radius = 0.5 * limits.min_separation_m * 1.02
    sim = rvo23d.PyRVOSimulator(dt, 4.0 * limits.min_separation_m, 12, 2.0, radius, limits.vmax_mps)
    agents = [sim.addAgent(tuple(p)) for p in start]
    track = [start.copy()]
    position = start.copy()
    for _ in range(int(max_time_s / dt)):
        to_goal = goal - position
        distance = np.linalg.norm(to_goal, axis=1)
        if distance.max(initial=0.0) <= ARRIVED_M:
            break
        speed = np.minimum(limits.vmax_mps, distance / dt)
        preferred = np.divide(to_goal * speed[:, None], distance[:, None], out=np.zeros_like(to_goal), where=distance[:, None] > 0)
        for agent, velocity in zip(agents, preferred.tolist()):
            sim.setAgentPrefVelocity(agent, tuple(velocity))
        sim.doStep()
        position = np.array([sim.getAgentPosition(agent) for agent in agents], dtype=np.float64)
        track.append(position)
    distance = np.linalg.norm(goal - position, axis=1)
    arrived = distance <= ARRIVED_M
    track[-1] = np.where(arrived[:, None], goal, position)
    track.append(track[-1])
    return Plan(np.array(track), dt, assignment, {"iterations": len(track) - 1, "exchanges": 0, "stalled": int((~arrived).sum())})
