"""One planned landing for every station of a show.

Neighbours in the air belong to different stations' shares, so a landing planned for one share could
cross another's paused drones. Instead every station plans the landing of the *whole* show from the same
paused formation (the landing stored for it in the SHOWDIR when the show rests on a grid point, else
planned then: planner.landing is deterministic, the same formation gives the same tracks and show id on
every station), delivers and activates only its own share, and the stations agree, over signed
fleet commands (gcs.mqtt), on when each round begins and who stays paused:

- ``land``: sent by the station whose operator asked (``land``, or ``abort`` under ``abort: land``)
  once its clock has the pause; ``at_gps_ms`` is the GPS instant the show rests, ``args["show_time_s"]``
  the show time it rests at. Every station, the sender included, lands its share of the first one in the
  broker's order; a later one changes nothing.
- ``landing-ready``: each station's, per round, once its files are delivered and the plan verified:
  ``at_gps_ms`` then, ``args`` the round, the station's share (``1-250``) and its show slots without a
  landing file (``undelivered``, comma-separated). Every station activates the round at the latest
  ready plus LANDING_LEAD_S. The stations waited for are those still in the show when the landing begins
  (their start proposal is on the broker: gcs.stations.BrokerStartAgreement.stations_in_show); one of them
  that is not ready READY_TIMEOUT_S after the round's first ready counts as having delivered nothing (its
  drones get no activation, and no track passes near them), and the round begins then.

Slots that no station flies (no drone, or excluded at preflight) are planned as the show has them: the
landing keeps clear of where such a drone would be, and its track is flown by nobody.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable

import numpy as np

from fleet.show_clock import PAUSE_RAMP_S
from gcs.landing import (
    LANDING_LEAD_S,
    MOVING_M,
    FlownLanding,
    LandingOutcome,
    LandingShow,
    float32_not_before,
    land_share,
    landing_separation_m,
    staying_slots,
)
from gcs.mqtt import FleetCommand, MqttBridge
from planner.config import load_planner_config
from planner.landing import draft_landing, formation_at

log = logging.getLogger("droneshow.landing")

LAND = "land"
READY = "landing-ready"
RELAYED_PAUSE_WAIT_S = 1.0
"""How long a station that gets a ``land`` before the pause it rests on has reached its clock waits for that
pause at least (it waits until the pause begins, if that is later), before pausing its share on its own."""
READY_TIMEOUT_S = 30.0
"""How long after a round's first ready the stations wait for the others' (planning and delivering a share
of 250 files over a lossy link takes well under it; a station that is down never answers)."""


class FleetLanding:
    """The landing of ``workflow``'s share (a gcs.workflow.ShowWorkflow) as part of the landing of the whole
    ``show``, agreed through ``bridge`` with the stations ``stations_in_show()`` names when it begins (this
    ``station`` among them; a station whose show ended has none of its drones in the air)."""

    def __init__(self, workflow, bridge: MqttBridge, station: str, stations_in_show: Callable[[], Awaitable[set[str]]],
                 show: LandingShow, share: str) -> None:
        self.workflow, self.bridge, self.station, self.show = workflow, bridge, station, show
        self.stations_in_show, self.share = stations_in_show, share
        self.stations: set[str] = {station}
        """The stations that take part in the landing: those still in the show when it was commanded."""
        self.order: FleetCommand | None = None
        """The land command flown (the first one the broker delivered)."""
        self.readies: dict[int, dict[str, FleetCommand]] = {}
        self._ready_changed = asyncio.Event()
        self._task: asyncio.Task | None = None
        bridge.on_fleet_command(LAND, self._on_land)
        bridge.on_fleet_command(READY, self._on_ready)

    def send(self) -> None:
        """Ask every station to land the show from the rest of this station's last pause (its clock has it)."""
        workflow = self.workflow
        clock = workflow.show_clock
        if clock.target_rate != 0.0:
            log.warning("[show] landing: the pause has not reached this station's clock: not landing the show; "
                        "'land' again once it is paused")
            workflow.landing = None
            return
        rest_elapsed_s = clock.ramps[-1].start_s + PAUSE_RAMP_S
        rest_gps_ms = round((workflow.result.start_gps_s + rest_elapsed_s) * 1000)
        show_time_s = float(clock.show_time(rest_gps_ms / 1000 - workflow.result.start_gps_s))
        self.bridge.send_fleet_command(FleetCommand(LAND, rest_gps_ms, self.station, {"show_time_s": show_time_s}))

    def _on_land(self, command: FleetCommand) -> None:
        workflow = self.workflow
        if self.order is not None:
            log.info("[show] landing: a land from station %s changes nothing: the show lands already", command.station)
            return
        if workflow.last_sample is None or workflow.result.start_gps_s is None:
            log.warning("[%s] landing: a land from station %s before this station flies: ignored", workflow.phase,
                        command.station)
            return
        show_time_s = command.args.get("show_time_s")
        if not isinstance(show_time_s, (int, float)):
            log.warning("[show] landing: a land from station %s without show_time_s: ignored", command.station)
            return
        self.order = command
        if workflow.landing is None:
            workflow.landing = LandingOutcome()
        log.warning("[show] landing: the whole show lands from show time %.2f s (asked by station %s)", show_time_s,
                    command.station)
        self._task = asyncio.create_task(self._land(command, float(show_time_s)))

    async def _land(self, command: FleetCommand, show_time_s: float) -> None:
        workflow = self.workflow
        # the pause this land rests on was relayed before it, and reaches the clock at the monitor's next pass
        pause_gps_s = command.at_gps_ms / 1000 - PAUSE_RAMP_S
        wait_s = max(pause_gps_s - workflow.fleet_gps_now_s(workflow.monitored), RELAYED_PAUSE_WAIT_S)
        if not await workflow.wait_for_rate(0.0, wait_s):  # the pause missed this station: its drones rest elsewhere
            log.warning("[show] landing: this station's share is not paused: pausing it now; its drones will refuse "
                        "a landing planned from show time %.2f s and stay paused", show_time_s)
            await workflow.pause_show(workflow.monitored, workflow.last_sample, resume=False, by_operator=True)
        formation = formation_at(self.show.positions, self.show.dt, show_time_s)  # every slot: the same on every station
        rest_elapsed_s = command.at_gps_ms / 1000 - workflow.result.start_gps_s
        self.stations = await self.stations_in_show()
        log.info("[show] landing: stations in the show: %s", ", ".join(sorted(self.stations)))
        await land_share(workflow, workflow.monitored, self.show, formation, rest_elapsed_s, time.monotonic(), self.agree,
                         self.show.stored_at(show_time_s))

    def _on_ready(self, command: FleetCommand) -> None:
        round_no = command.args.get("round")
        if not isinstance(round_no, int):
            log.warning("[show] landing: a ready from station %s with round %r: ignored", command.station, round_no)
            return
        self.readies.setdefault(round_no, {}).setdefault(command.station, command)
        self._ready_changed.set()

    async def agree(self, round_no: int, undelivered: set[int]) -> tuple[set[int], float]:
        """:data:`gcs.landing.Agreement` with the other stations: publish this station's ready for ``round_no``,
        wait (bounded) for every station's, and return every station's undelivered slots and the instant."""
        workflow = self.workflow
        now_gps_ms = round(workflow.fleet_gps_now_s(workflow.monitored) * 1000)
        args = {"round": round_no, "share": self.share, "undelivered": ",".join(map(str, sorted(undelivered)))}
        self.bridge.send_fleet_command(FleetCommand(READY, now_gps_ms, self.station, args))
        heard = self.readies.setdefault(round_no, {})
        while not self.stations <= set(heard):
            first_gps_s = min(c.at_gps_ms for c in heard.values()) / 1000 if heard else now_gps_ms / 1000
            left_s = first_gps_s + READY_TIMEOUT_S - workflow.fleet_gps_now_s(workflow.monitored)
            if left_s <= 0:
                break
            self._ready_changed.clear()
            try:
                await asyncio.wait_for(self._ready_changed.wait(), left_s)
            except TimeoutError:
                break
        return self._settle(round_no)

    def _settle(self, round_no: int) -> tuple[set[int], float]:
        """Every station's undelivered slots of round ``round_no`` (a silent station's whole share among them)
        and the elapsed time from which the round may begin, from the readies heard in time."""
        heard = self.readies.get(round_no, {})
        if not heard:  # not even this station's own ready came back: nobody is known to be ready
            return set(range(self.show.positions.shape[1])), 0.0
        first_gps_ms = min(c.at_gps_ms for c in heard.values())
        timely = {s: c for s, c in heard.items()
                  if s in self.stations and c.at_gps_ms <= first_gps_ms + 1000 * READY_TIMEOUT_S}
        undelivered = {int(v) for c in timely.values() for v in str(c.args.get("undelivered", "")).split(",") if v.isdigit()}
        covered = np.zeros(self.show.positions.shape[1], dtype=bool)
        for ready in timely.values():
            first, _, last = str(ready.args.get("share", "")).partition("-")
            if first.isdigit() and (last or first).isdigit():
                covered[int(first) - 1:int(last or first)] = True
        silent = sorted(set(self.stations) - set(timely))
        if silent:
            log.warning("[show] landing: round %d: no ready from station %s in time: its drones stay paused", round_no,
                        ", ".join(silent))
            ready_gps_ms = first_gps_ms + 1000 * READY_TIMEOUT_S
        else:
            ready_gps_ms = max(c.at_gps_ms for c in timely.values())
        undelivered |= set(np.flatnonzero(~covered).tolist()) if silent else set()
        return undelivered, ready_gps_ms / 1000 - self.workflow.result.start_gps_s + LANDING_LEAD_S


def first_round_flown(show: LandingShow, land: FleetCommand, readies: list[FleetCommand], start_gps_s: float) -> FlownLanding:
    """The first round of the landing of the whole ``show`` as the stations flew it, from the fleet commands on
    the broker (the first ``land``, the round's ``readies``): the landing every station flies from its show
    time (the stored one, else planned alike), from the instant they activate it, by every slot but those
    that stay paused (undelivered, or whose landing passes one that is). The show's slot numbers."""
    show_time_s = float(land.args["show_time_s"])
    stored = show.stored_at(show_time_s)
    formation = formation_at(show.positions, show.dt, show_time_s)
    landing = stored.landing(show.dt) if stored is not None else draft_landing(formation, show.takeoff, show.dt,
                                                                               load_planner_config(None))
    rest_elapsed_s = land.at_gps_ms / 1000 - start_gps_s
    ready_s = max((c.at_gps_ms for c in readies), default=land.at_gps_ms) / 1000 - start_gps_s + LANDING_LEAD_S
    undelivered = {int(v) for c in readies for v in str(c.args.get("undelivered", "")).split(",") if v.isdigit()}
    moving = np.flatnonzero(np.linalg.norm(landing.positions[0] - landing.positions[-1], axis=1) > MOVING_M)
    staying = staying_slots(landing.positions, moving, np.intersect1d(sorted(undelivered), moving), landing_separation_m())
    flying = [int(s) for s in moving if int(s) not in staying]
    return FlownLanding(landing.positions, landing.dt, float32_not_before(max(rest_elapsed_s, ready_s)), flying)
