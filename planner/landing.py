"""A planned landing from any moment of a show: every drone down on its own spot from the formation at rest.

The show is paused in step (fleet.show_clock), so every drone comes to rest at the plan's positions of
one show time. From that formation the landing is the show's own ending (planner.show), planned anew:
- drones already on the ground stay there;
- when every airborne drone is above its own spot (the takeoff climb, the final descents), each
  descends in its own column as soon as no other drone can cross it (planner.reshuffle.land_when_clear);
- otherwise the staged return (straight above the own spot, then down), or where scheduled-lines
  finds none, the return to the takeoff grid with the layered reshuffle (planner.show).
The result is verified (planner.verify) against the true limits before it is returned.

Planning must be quick, so scheduled-lines runs without its repair rounds and target-exchange search
(:data:`LANDING_SCHEDULED`): a landing lasts a little longer, and is planned in a fraction of the time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from planner.config import PlannerConfig
from planner.errors import InputError
from planner.reshuffle import land_when_clear
from planner.scheduled import NoValidPlanError, build_scheduled_plan, plan_scheduled, planning_limits, verify_tracks
from planner.show import layered_return, staged_return
from planner.verify import ARRIVAL_TOLERANCE_M

LANDING_SCHEDULED = {"repair_rounds": 0, "search_drones": 0, "search_drones_late": 0}
"""scheduled-lines options of a landing plan: no repair and no exchange search. From the 500-drone demo's
cube the layered return is planned in 2.4-3.4 s instead of 5-18 s, and lasts 0-10 % longer
(``python -m benchmarks.landing --plan-only``)."""
ABOVE_SPOT_M = 0.05
"""A drone this close (horizontally) to its own spot is above it: it may descend in its own column."""
STAGING_ALTITUDE_M = 5.0
"""The lowest drone of a staged return, or the takeoff grid of a layered one, is this high (the demo's takeoff altitude)."""


class LandingError(InputError):
    """No verified landing could be planned from that formation; the message says why."""


@dataclass
class Landing:
    """A landing plan. positions: (steps, n, 3) float64 metres, show frame, every ``dt`` s, row 0 the
    formation at rest; method: "vertical", "staged" or "layered"; figures: planner.verify's figures."""

    positions: np.ndarray
    dt: float
    method: str
    figures: dict

    @property
    def duration_s(self) -> float:
        return (self.positions.shape[0] - 1) * self.dt


def formation_at(positions: np.ndarray, dt: float, show_time_s: float) -> np.ndarray:
    """(n, 3) the plan's positions at ``show_time_s`` (linear between samples; the end holds)."""
    k = min(max(show_time_s / dt, 0.0), positions.shape[0] - 1)
    k0 = min(int(k), positions.shape[0] - 2) if positions.shape[0] > 1 else 0
    s = k - k0
    if positions.shape[0] == 1:
        return positions[0].copy()
    return (1 - s) * positions[k0] + s * positions[k0 + 1]


def landing_config(config: PlannerConfig) -> PlannerConfig:
    """``config`` with scheduled-lines set for a quick landing plan (:data:`LANDING_SCHEDULED`)."""
    return dataclasses.replace(config, scheduled={**(config.scheduled or {}), **LANDING_SCHEDULED})


def plan_landing(formation: np.ndarray, ground: np.ndarray, dt: float, config: PlannerConfig) -> Landing:
    """Land the drones at rest on ``formation`` (n, 3), drone k on its own spot ``ground[k]`` (n, 3).

    Metres, show frame. ``config``: the show's planner config (its limits are checked); LandingError
    if no verified landing is found.
    """
    return verify_landing(draft_landing(formation, ground, dt, config), formation, ground, config)


def verify_landing(landing: Landing, formation: np.ndarray, ground: np.ndarray, config: PlannerConfig) -> Landing:
    """``landing`` with planner.verify's figures, or LandingError naming the first violations."""
    report = verify_tracks(landing.positions, landing.dt, formation, ground, config.limits)
    if not report.ok:
        raise LandingError(f"landing ({landing.method}) fails verification: {'; '.join(report.violations[:3])}")
    return dataclasses.replace(landing, figures=report.figures)


def draft_landing(formation: np.ndarray, ground: np.ndarray, dt: float, config: PlannerConfig) -> Landing:
    """:func:`plan_landing` before its verification (``figures`` empty): to be flown only once
    :func:`verify_landing` passes it (the station delivers the files meanwhile)."""
    formation = np.asarray(formation, dtype=np.float64)
    ground = np.asarray(ground, dtype=np.float64)
    if formation.shape != ground.shape or formation.ndim != 2 or formation.shape[1] != 3:
        raise InputError(f"landing: formation {formation.shape} and ground {ground.shape} must both be (n, 3)")
    up = np.flatnonzero(formation[:, 2] - ground[:, 2] > ARRIVAL_TOLERANCE_M)  # the others are down: they stay
    positions = np.repeat(formation[None], 2, axis=0)  # everyone on the ground: at rest, nothing to fly
    method = "vertical"
    if len(up):
        flight, method = _land_airborne(formation[up], ground[up], dt, landing_config(config))
        positions = np.repeat(formation[None], len(flight), axis=0)
        positions[:, up] = flight
    return Landing(positions=positions, dt=dt, method=method, figures={})


def _land_airborne(formation: np.ndarray, ground: np.ndarray, dt: float, config: PlannerConfig) -> tuple[np.ndarray, str]:
    """(steps, m, 3) from ``formation`` to ``ground`` for airborne drones, and the method used."""
    slot = np.arange(len(formation))
    if np.all(np.hypot(*(formation[:, :2] - ground[:, :2]).T) <= ABOVE_SPOT_M):
        flight, landing = land_when_clear(formation[None], ground, dt, planning_limits(config))
        return np.concatenate([flight, landing[1:]]), "vertical"
    ending = staged_return(formation, slot, ground, STAGING_ALTITUDE_M, dt, config)
    method = "staged"
    if ending is None:
        air = ground + np.array([0.0, 0.0, STAGING_ALTITUDE_M])
        ending, method = layered_return(_return_home(formation, air, config), slot, air, STAGING_ALTITUDE_M, dt,
                                        config), "layered"
    return np.concatenate([ending[0][1]] + [pos[1:] for _, pos in ending[1:]]), method


def _return_home(formation: np.ndarray, air: np.ndarray, config: PlannerConfig):
    """The free-assignment scheduled-lines return from ``formation`` to ``air`` (a planner.plan.Plan). Straight
    legs are not verified on their own (verify_landing checks the whole landing, this leg included: 0.2-0.6 s
    saved at 500 drones); where they find no schedule, plan_scheduled tries synchronised legs, then its body motions."""
    try:
        return build_scheduled_plan(formation, air, config, None)
    except NoValidPlanError:
        pass
    try:
        return plan_scheduled(formation, air, config, None)
    except NoValidPlanError as exc:
        raise LandingError(f"landing: no return to the takeoff grid: {exc}") from None
