"""Two-phase plans for the pairs straight legs with departure delays cannot fly.

Phase 1 moves the start formation as one body (planner.similarity_motion: turned, shifted onto the
end's centroid, expanded; no two drones ever come closer), phase 2 flies scheduled-lines from
there to the end. A turned copy of the end needs only the turn (phase 2 is then nothing); a
dense pair that blocks itself (a lattice into a lattice) becomes a sparse-to-dense one, which
scheduled-lines flies well. Both phases start and end at rest, so their samples join.

Search budget: the attempts of ``ATTEMPTS``, in that order, the first valid one wins; each is one
scheduled-lines run. When none works, the error names what each attempt ran into.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from planner.plan import Plan
from planner.similarity_motion import registered_rotation, similarity_motion

ATTEMPTS = (1.0, 1.25, 1.6, 2.2, 3.2)  # phase 1's expansion per attempt (1.0: turned and shifted only)
MATCHED_RESIDUAL = 0.25  # a registration whose RMS residual is under this fraction of the end's spacing is a match
MIN_TURN_DEG = 3.0  # a smaller registered turn is left to phase 2


class PhasedError(Exception):
    """No attempt of the search budget gave a plan; ``reasons`` holds one line per attempt."""

    def __init__(self, reasons: list[str]):
        super().__init__("; ".join(reasons))
        self.reasons = reasons


def phased_plan(start: np.ndarray, end: np.ndarray, planning_limits, dt: float,
                straight: Callable[[np.ndarray, np.ndarray], Plan], failure: type[Exception]) -> Plan:
    """A body motion of start (n, 3) then ``straight(moved_start, end)``; the first of ATTEMPTS that ``straight`` can fly.

    ``straight`` raises ``failure`` when it finds no plan. stats: phase 2's, plus ``body_motion_s``,
    ``body_scale`` and ``body_turn_deg``.
    """
    rotation, residual = registered_rotation(start, end)
    spacing = float(cKDTree(end).query(end, k=2)[0][:, 1].min()) if len(end) > 1 else 1.0
    turn_deg = float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))
    if residual > MATCHED_RESIDUAL * spacing or turn_deg < MIN_TURN_DEG:
        rotation, turn_deg = np.eye(3), 0.0
    reasons = []
    for scale in ATTEMPTS:
        if scale == 1.0 and turn_deg == 0.0:
            continue  # nothing but a shift: no better than straight legs
        body = similarity_motion(start, end.mean(axis=0), rotation, scale, planning_limits, dt)
        try:
            rest = straight(body[-1], end)
        except failure as exc:
            reasons.append(f"turned {turn_deg:.0f} deg, expanded x{scale:g}: {str(exc).split(': ', 1)[-1]}")
            continue
        positions = np.concatenate([body[:-1], rest.positions])
        stats = dict(rest.stats, body_motion_s=(len(body) - 1) * dt, body_scale=scale, body_turn_deg=turn_deg)
        return Plan(positions=positions, dt=dt, assignment=rest.assignment, stats=stats)
    raise PhasedError(reasons)
