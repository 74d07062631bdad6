"""The planned landing from any moment of a flying show: pause in step, plan, deliver, activate, fly.

1. The show is paused in step (``ShowWorkflow.pause_show``; already paused: as it is), so the station
   knows the formation every drone will rest on before the drones are there (4 s of ramp later).
2. From it planner.landing plans a landing (each drone on its own spot), in a worker thread so that
   the monitor goes on; the verifier checks it while the files are delivered.
3. Each flying drone gets its part as a show file written by MAVFTP to LANDING_FILE_PATH (accepted
   while armed, CRC32 checked), unless it holds it already (a stored landing, in the landing bundle
   uploaded with the show: gcs.landing_bundles), and, once the pause is acknowledged, ACTIVATE_LANDING
   naming the landing's show id and one instant, at or after the drones are at rest, from which they all fly it.
4. A drone that did not verify the file stays paused where it is; so does every drone whose landing
   comes within the separation of one that stays. Once the others are down, those that stayed are
   landed the same way from where they are (the spots below them are then free).
Drones that are not flying the show (never took off, or down already) stay where they are.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID
from fleet.mavlink.commands import LANDING_FILE_PATH, MavCmd, activate_landing_params, command_long
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from fleet.state import DroneId
from gcs.commands import CommandClient
from gcs.landing_files import StoredLanding, StoredLandings, landing_files
from gcs.retry import Backoff
from gcs.show_pause import PAUSE_LEAD_S
from gcs.upload import upload_fleet
from planner.config import load_planner_config
from planner.errors import InputError
from planner.landing import draft_landing, formation_at, verify_landing
from planner.reshuffle import COLUMN_SAMPLE_MARGIN_M

LANDING_LEAD_S = 1.0
"""ACTIVATE_LANDING names an instant this long after it is first sent (and not before the drones rest), as a
pause does (``gcs.show_pause.PAUSE_LEAD_S``): at 20 % uplink loss a drone misses the 3 copies and the 4 attempts
of the first 0.75 s with p = 0.2**7. A drone that hears it late flies from the moment it does, out of step with
the others (reported); with 0.5 s, one 100-drone layered landing on lossy-wifi came within 0.96 m."""
ACTIVATION_EXTRA_COPIES = 2
"""Unacknowledged ACTIVATE_LANDINGs sent to every drone before the acknowledged one (repeats are harmless)."""
ACTIVATION_BACKOFF = Backoff(max_retries=12, base_timeout_s=0.25, factor=1.0, max_timeout_s=0.25)
"""Activation retries: every 0.25 s for 3.25 s."""
ROUNDS = 3
"""Landing rounds (the first, then those that stayed) before the station gives up and says who is still up."""
LANDING_ON_THEIR_OWN = (ShowStage.LANDING, ShowStage.LANDED, ShowStage.RTL)
"""Stages in which a drone is already coming down by a command of its own (e.g. ``land SLOT``): the planned
landing leaves it to that, rather than waiting rounds for a drone that refuses a landing file."""
DOWN_TIMEOUT_S = 120.0
"""How long a round waits for its drones to be down before the next round plans for those still up."""
MOVING_M = 0.05
"""A slot whose landing ends this far from where it begins flies it (the others are on the ground and stay)."""


@dataclass
class LandingRound:
    """One round's figures: who flies it, who stays, and the times from the command (s, station clock)."""

    method: str
    """How it lands (planner.landing's method)."""
    flying: list[DroneId]
    staying: list[DroneId]
    planned_s: float
    """From the command to the drafted plan (it is verified while the files are delivered; a stored one: at once)."""
    fitted_s: float
    """To the landing files fitted and encoded."""
    delivered_s: float
    """To every file delivered (or given up) and the plan verified."""
    activated_at_s: float
    """From the command to the named instant (the first descent, for drones at rest by then)."""
    duration_s: float
    stored: bool = False
    """Planned, verified and encoded before the flight (gcs.landing_files), not when commanded."""
    bundled: int = 0
    """Drones that flew it from the landing bundle uploaded with the show (gcs.landing_bundles): no file sent then."""


@dataclass(frozen=True)
class FlownLanding:
    """One landing round as the drones fly it: ``positions`` (steps, n, 3) show frame every ``dt`` s, of the
    workflow's n slots, flown from elapsed ``at_s`` (s since the GPS start time) by ``slots``."""

    positions: np.ndarray
    dt: float
    at_s: float
    slots: list[int]


@dataclass
class LandingOutcome:
    """A planned landing's rounds so far, and why it stopped short if it did."""

    rounds: list[LandingRound] = field(default_factory=list)
    failed: str = ""
    finished: bool = False
    """Every round is flown (or the landing failed): drones still up are left to the landing timeout."""


@dataclass(frozen=True)
class LandingShow:
    """What a landing is planned over: the plan of every slot of the show (positions (steps, n, 3) show frame,
    ``dt`` s apart; takeoff (n, 3)) and the landings stored for it before the flight (``stored``, of every
    slot; None: every landing is planned when commanded). With several stations it is the whole show, of which
    this station's workflow slot k is show slot ``first_slot + k``: every station flies the same landing of every drone."""

    positions: np.ndarray
    dt: float
    takeoff: np.ndarray
    first_slot: int = 0
    stored: StoredLandings | None = None

    @classmethod
    def of(cls, assets) -> LandingShow:
        """The show of a station that flies all of it (``assets``: gcs.workflow.ShowAssets)."""
        return cls(assets.positions, assets.dt, assets.takeoff, stored=assets.landings)

    @classmethod
    def of_plan(cls, plan, first_slot: int) -> LandingShow:
        """The whole show of ``plan`` (a planner.show.ShowPlan, or gcs.assets.PlannedShow with stored landings)."""
        return cls(plan.positions, plan.dt, plan.takeoff, first_slot, getattr(plan, "landings", None))

    def stored_at(self, show_time_s: float) -> StoredLanding | None:
        """The landing stored for a show at rest at ``show_time_s``, if it rests on a grid point."""
        return self.stored.at(show_time_s) if self.stored is not None else None


Agreement = Callable[[int, set[int]], Awaitable[tuple[set[int], float]]]
"""The other stations' say in a landing round: takes the round (0-based) and this station's show slots whose
landing file was not delivered, once its own files are delivered and the plan verified; returns those of
every station and the elapsed time (s since the start) from which every station may activate the round."""


async def land_show(workflow, drones: list[DroneId]) -> LandingOutcome:
    """Land every flying drone of ``workflow`` (a gcs.workflow.ShowWorkflow) on a planned, verified path.
    With several stations (``workflow.fleet_landing``, gcs.fleet_landing) the command goes to every station,
    this one included, and each lands its share of one landing planned for the whole show."""
    commanded_s = time.monotonic()
    if workflow.landing is not None:
        workflow.say("land: a planned landing is already under way")
        return workflow.landing
    outcome = workflow.landing = LandingOutcome()
    pausing = None
    if workflow.show_clock.target_rate != 0.0:
        pausing = asyncio.create_task(workflow.pause_show(drones, workflow.last_sample, resume=False, by_operator=True))
        while workflow.show_clock.target_rate != 0.0 and not pausing.done():  # pause_show's retries bound it
            await workflow.wait_for_rate(0.0, PAUSE_LEAD_S)  # woken when the clock takes the pause
    if workflow.fleet_landing is not None:
        if pausing is not None:
            await pausing
        workflow.fleet_landing.send()
        return outcome
    clock = workflow.show_clock
    rest_elapsed_s = clock.ramps[-1].start_s + PAUSE_RAMP_S if clock.ramps else 0.0
    assets, slots = workflow.assets, workflow.result.mapping.slots
    show = LandingShow.of(assets)
    rest_show_s = float(clock.show_time(rest_elapsed_s))
    formation = formation_at(assets.positions, assets.dt, rest_show_s)
    flying_slots = [slots[d] for d in landable(workflow, drones)]
    down = np.setdiff1d(np.arange(len(formation)), flying_slots)
    formation[down] = assets.takeoff[down]  # not flying the show: on the ground, where they stay

    async def alone(_round: int, undelivered: set[int]) -> tuple[set[int], float]:
        return undelivered, _elapsed_s(workflow, drones) + LANDING_LEAD_S

    stored = show.stored_at(rest_show_s)
    if pausing is not None and stored is None:
        await pausing  # acknowledged before the planning thread competes with the link for the interpreter
    # a stored landing's files go out while the pause is still being acknowledged (they share the link)
    landing = land_share(workflow, drones, show, formation, rest_elapsed_s, commanded_s, alone, stored)
    await (asyncio.gather(pausing, landing) if pausing is not None and not pausing.done() else landing)
    return outcome


def landable(workflow, drones: list[DroneId]) -> list[DroneId]:
    """Of ``drones`` (the monitor's), those a planned landing flies: armed, not down, not landing by a command of their own."""
    sample = workflow.last_sample
    return [d for d, armed, done, stage in zip(drones, sample.armed, sample.done, sample.stage)
            if armed and not done and stage not in LANDING_ON_THEIR_OWN]


async def land_share(
    workflow, drones: list[DroneId], show: LandingShow, formation: np.ndarray, rest_elapsed_s: float, commanded_s: float,
    agree: Agreement, stored: StoredLanding | None = None,
) -> None:
    """Land this station's flying ``drones`` in rounds (into ``workflow.landing``): the first from ``formation``
    (n, 3), the show's slots at rest from elapsed ``rest_elapsed_s`` (``stored``: the landing stored for it,
    flown as it is; None: planned now); each later one lands those that stayed paused from where they rest,
    everyone else on their spots, planned then. ``agree`` (:data:`Agreement`) settles with the other stations
    who stays and when a round begins."""
    outcome = workflow.landing
    to_land = landable(workflow, drones)
    try:
        for round_no in range(ROUNDS):
            landing_round, to_land, staying = await _land_round(workflow, to_land, show, formation, rest_elapsed_s,
                                                                commanded_s, agree, round_no, stored if round_no == 0 else None)
            outcome.rounds.append(landing_round)
            workflow.say(
                f"planned landing ({landing_round.method}): {len(landing_round.flying)} drones fly it from "
                f"{landing_round.activated_at_s:.1f} s after the command (planned in {landing_round.planned_s:.1f} s, "
                f"files by {landing_round.fitted_s:.1f} s, delivered and verified by {landing_round.delivered_s:.1f} s), "
                f"{len(to_land)} stay paused"
                f"{f'; stored before the flight, {landing_round.bundled} from their bundles' if landing_round.stored else ''}"
            )
            if not staying:
                break
            await _wait_down(workflow, landing_round.flying, DOWN_TIMEOUT_S + landing_round.duration_s)
            still_up = set(landable(workflow, workflow.monitored))
            down = [d for d in to_land if d not in still_up]  # e.g. it flew the round, and only its ack was lost
            staying -= {show.first_slot + workflow.result.mapping.slots[d] for d in down}
            to_land = [d for d in to_land if d not in down]
            if not staying:
                break
            rested = formation
            formation = show.takeoff.copy()  # the others are down on their spots now
            formation[sorted(staying)] = rested[sorted(staying)]
    except InputError as exc:  # no verified landing: say so; the drones stay paused
        outcome.failed = f"{type(exc).__name__}: {exc}"
        workflow.say(f"planned landing failed ({outcome.failed}); the drones stay paused: 'land SLOT' lands one vertically")
    finally:
        outcome.finished = True


async def _land_round(
    workflow, drones: list[DroneId], show: LandingShow, formation: np.ndarray, rest_elapsed_s: float, commanded_s: float,
    agree: Agreement, round_no: int, stored: StoredLanding | None,
) -> tuple[LandingRound, list[DroneId], set[int]]:
    """Plan the landing from ``formation`` (every show slot; ``stored``: planned before the flight), deliver this
    station's part to ``drones``, settle with ``agree`` and activate it at or after elapsed ``rest_elapsed_s``;
    returns the round, this station's drones that stay paused, and the show slots that stay (every station's)."""
    assets, slots = workflow.assets, workflow.result.mapping.slots
    columns = np.array([show.first_slot + slots[d] for d in drones], dtype=np.int64)
    landing = None
    if stored is not None:  # verified and encoded before the flight: drones holding it in their bundle need no file
        show_id = stored.show_id
        sending = [(d, stored.files[c]) for d, c in zip(drones, columns.tolist()) if d not in workflow.bundled]
        # its tracks (for who stays, and the monitor) are read while files go out; with none to send, after the activation
        checked = asyncio.create_task(asyncio.to_thread(stored.landing, show.dt)) if sending else None
        planned_s = fitted_s = time.monotonic() - commanded_s
    else:
        config = load_planner_config(None)
        landing = await asyncio.to_thread(draft_landing, formation, show.takeoff, show.dt, config)
        checked = asyncio.create_task(asyncio.to_thread(verify_landing, landing, formation, show.takeoff, config))
        planned_s = time.monotonic() - commanded_s
        show_id, files = await asyncio.to_thread(landing_files, landing, show.takeoff, assets.origin, assets.heading_deg,
                                                 columns) if drones else (0, [])
        sending = list(zip(drones, files))
        fitted_s = time.monotonic() - commanded_s
    upload = await upload_fleet(workflow.link, dict(sending), workflow.options.upload, path=LANDING_FILE_PATH)
    if checked is not None:
        landing = await checked  # LandingError (or a damaged stored file): nothing is activated, every drone stays paused
    delivered_s = time.monotonic() - commanded_s
    for drone, reason in upload.failures.items():
        workflow.say(f"drone {drone} slot {slots[drone]}: landing file not delivered ({reason}): it stays paused")
    await workflow.pause_acknowledged()  # a drone takes the activation once paused
    undelivered, ready_s = await agree(round_no, {show.first_slot + slots[d] for d in upload.failures})
    if undelivered and landing is None:
        landing = await asyncio.to_thread(stored.landing, show.dt)
    staying = set() if not undelivered else _staying(landing.positions, undelivered)
    flying = [d for d, column in zip(drones, columns) if column not in staying]
    at_s = float32_not_before(max(rest_elapsed_s, ready_s))
    activated_at_s = time.monotonic() - commanded_s + max(0.0, at_s - _elapsed_s(workflow, drones))
    refused = await _activate(workflow, flying, show_id, at_s)
    if landing is None:
        landing = await asyncio.to_thread(stored.landing, show.dt)
    stay = [d for d, column in zip(drones, columns) if column in staying] + refused
    share = show.first_slot + np.arange(len(assets.files))
    _monitor_from(workflow, landing.positions[:, share], formation[share], [slots[d] for d in stay], at_s,
                  at_s - _elapsed_s(workflow, drones))
    workflow.landing_delay_s = max(workflow.landing_delay_s, at_s + landing.duration_s - assets.duration_s)
    workflow.result.landings.append(FlownLanding(landing.positions[:, share], landing.dt, at_s,
                                                 [slots[d] for d in flying if d not in refused]))
    landing_round = LandingRound(landing.method, [d for d in flying if d not in refused], stay, planned_s, fitted_s,
                                 delivered_s, activated_at_s, landing.duration_s, stored is not None, len(drones) - len(sending))
    return landing_round, stay, staying | {show.first_slot + slots[d] for d in refused}


def _staying(positions: np.ndarray, undelivered: set[int]) -> set[int]:
    """The show slots that stay paused in a landing of tracks ``positions`` (steps, n, 3) when ``undelivered`` lack it."""
    moving = np.flatnonzero(np.linalg.norm(positions[0] - positions[-1], axis=1) > MOVING_M)
    return staying_slots(positions, moving, np.intersect1d(sorted(undelivered), moving), landing_separation_m())


def _elapsed_s(workflow, drones: list[DroneId]) -> float:
    """Fleet GNSS time now, in s since the show's GPS start."""
    return workflow.fleet_gps_now_s(drones) - workflow.result.start_gps_s


def float32_not_before(value: float) -> float:
    """``value`` as the float32 a MAVLink command carries, rounded up: the instant is never before ``value``."""
    rounded = np.float32(value)
    return float(rounded if float(rounded) >= value else np.nextafter(rounded, np.float32(np.inf)))


def landing_separation_m() -> float:
    """How far a landing track must stay from a drone that stays paused (the separation plus the sample margin)."""
    return load_planner_config(None).limits.min_separation_m + COLUMN_SAMPLE_MARGIN_M


def staying_slots(positions: np.ndarray, flying: np.ndarray, undelivered: np.ndarray, clearance_m: float) -> set[int]:
    """Of the ``flying`` slots, those that stay paused: the ``undelivered`` ones, and every one whose landing
    track (``positions`` (steps, n, 3)) comes within ``clearance_m`` of one that stays, until none does."""
    staying = set(undelivered.tolist())
    while staying:
        moving = np.array([s for s in flying.tolist() if s not in staying], dtype=np.int64)
        if not len(moving):
            break
        tree = cKDTree(positions[0, sorted(staying)])
        near = np.isfinite(tree.query(positions[:, moving].reshape(-1, 3), distance_upper_bound=clearance_m)[0])
        blocked = set(moving[near.reshape(len(positions), len(moving)).any(axis=0)].tolist())
        if not blocked:
            break
        staying |= blocked
    return staying


async def _activate(workflow, drones: list[DroneId], show_id: int, at_s: float) -> list[DroneId]:
    """ACTIVATE_LANDING for ``at_s`` to every drone of ``drones`` (copies, then acknowledged); returns those that
    refused it or stayed silent (they stay paused)."""
    params = activate_landing_params(show_id, at_s)
    for _ in range(ACTIVATION_EXTRA_COPIES):
        for drone in drones:
            workflow.link.send(drone, command_long(drone.sysid, AUTOPILOT_COMPONENT_ID, MavCmd.ACTIVATE_LANDING, *params))
    outcome = await CommandClient(workflow.link, ACTIVATION_BACKOFF).command_fleet(drones, MavCmd.ACTIVATE_LANDING, params)
    for drone, ms in outcome.ack_detail.items():
        if ms > 0:
            workflow.say(f"drone {drone}: landing activated {ms} ms late")
    for drone, reason in outcome.failures().items():
        stage = ShowStage(workflow.link.fleet[drone].stage).name
        workflow.say(f"drone {drone}: {reason} (stage {stage}): it stays paused")
    return list(outcome.refused) + outcome.silent


@dataclass(frozen=True)
class LandingClock:
    """Time along a landing plan against elapsed time since the GPS start time: 0 until ``at_s``, then running."""

    at_s: float

    def show_time(self, elapsed_s) -> np.ndarray:
        return np.maximum(np.asarray(elapsed_s, dtype=np.float64) - self.at_s, 0.0)


def _monitor_from(workflow, positions: np.ndarray, formation: np.ndarray, staying: list[int], at_s: float, in_s: float) -> None:
    """From elapsed ``at_s`` (``in_s`` from now) the monitor compares the drones with the landing plan
    (those that stay, with where they rest), not with the show's."""
    plan = positions.copy()
    plan[:, staying] = formation[staying]
    monitor = workflow.show_monitor

    def follow() -> None:
        monitor.positions, monitor.clock = plan, LandingClock(at_s)

    asyncio.get_running_loop().call_later(max(in_s, 0.0), follow)


async def _wait_down(workflow, drones: list[DroneId], timeout_s: float) -> None:
    """Until every one of ``drones`` is down and disarmed (from the monitor's samples), at most ``timeout_s``."""
    index = [workflow.monitored.index(d) for d in drones]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if workflow.last_sample.done[index].all():
            return
        await asyncio.sleep(0.2)  # the monitor's samples come at its rate; bounded by the deadline
    workflow.say(f"planned landing: {int((~workflow.last_sample.done[index]).sum())} drones not down after {timeout_s:.0f} s")
