"""CAPT reference: min-sum-of-squares assignment, straight lines, one shared time profile.

Every drone follows ``start + (goal - start) * beta(t)``, where beta is the rest-to-rest
trapezoid (bang-bang acceleration, no jerk limit) of the longest leg, so all drones leave and
arrive together (Turpin et al., "CAPT: Concurrent assignment and planning of trajectories").
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from planner.assignment import reduced_assignment
from planner.limits import Limits
from planner.plan import Plan
from planner.profiles import rest_to_rest_time, sample_rest_to_rest


def plan_capt(start: np.ndarray, end: np.ndarray, limits: Limits, dt: float) -> Plan:
    """CAPT plan start (n,3) -> end (n,3) in metres, sampled every dt seconds."""
    assignment = reduced_assignment(cdist(start, end, "sqeuclidean"))
    legs = end[assignment] - start
    longest = float(np.linalg.norm(legs, axis=1).max(initial=0.0))
    total = rest_to_rest_time(longest, limits.vmax_mps, limits.amax_mps2)
    t = np.arange(int(np.ceil(total / dt)) + 2) * dt
    along, _, _ = sample_rest_to_rest([longest], t, limits.vmax_mps, limits.amax_mps2)
    beta = np.where(t >= total, 1.0, along[0] / longest) if longest > 0 else np.ones_like(t)
    positions = start[None] + beta[:, None, None] * legs[None]
    positions[-1] = end[assignment]
    return Plan(positions, dt, assignment, {"iterations": 0, "exchanges": 0})
