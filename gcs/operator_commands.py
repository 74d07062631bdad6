"""Operator commands to a flying show, a part of :class:`gcs.workflow.ShowWorkflow`: ``abort``, ``hold``,
``continue``, ``land [SLOT]``, ``return``, each sent until every drone acknowledges or is reported."""

from __future__ import annotations

import logging

from fleet.mavlink.commands import MavCmd
from fleet.stage import ShowStage
from fleet.state import LINK_LOST_S, DroneId
from gcs.commands import CommandClient
from gcs.landing import land_show
from gcs.mapping import SlotMapping
from gcs.retry import Backoff

log = logging.getLogger("droneshow.workflow")

OPERATOR_BACKOFF = Backoff(max_retries=12, base_timeout_s=0.3, factor=1.5, max_timeout_s=2.0, skip_lost_s=LINK_LOST_S)
"""Operator commands (abort, land, return) are repeated this long until acknowledged (a LOST drone: sent once)."""


class OperatorCommands:
    """Parse and serve the operator's command lines."""

    async def operator_command(self, line: str, drones: list[DroneId], mapping: SlotMapping) -> None:
        """Serve one operator command, sending it until every drone acknowledges or is reported."""
        words = line.split()
        if not words:
            return
        self.paused_on_rtk_loss = False  # the operator decides from now on
        verb = asked = words[0].lower()
        by_slot = {slot: drone for drone, slot in mapping.slots.items()}
        if verb == "abort":
            self.result.aborted = True
            verb = self.assets.policy.abort
            self.say(f"ABORT by operator: all {verb}")
        commands = {
            "land": (MavCmd.NAV_LAND, ()),
            "hold": (MavCmd.DO_SET_MODE, (0, ShowStage.HOLD)),  # before the start: cancels the wait
            "return": (MavCmd.NAV_RETURN_TO_LAUNCH, ()),
        }
        started = self.last_sample is not None and self.last_sample.t_s >= 0
        if verb == "continue" and self.landing is not None:
            self.say("continue: the show is landing (a planned landing was commanded)")
            return
        if verb in ("hold", "continue") and started:  # the show's time pauses or continues, in step
            await self.pause_show(drones, self.last_sample, resume=verb == "continue", by_operator=True)
            return
        if verb == "land" and started and self.plans_landing and not (asked == "land" and len(words) > 1):  # planned
            await land_show(self, drones)
            return
        if verb not in commands:
            self.say(f"unknown operator command {line!r} (abort | hold | continue | land [SLOT] | return)")
            return
        targets = drones
        if asked == "land" and len(words) > 1:
            try:
                targets = [by_slot[int(words[1])]]
            except (ValueError, KeyError):
                self.say(f"land: no drone flies slot {words[1]!r}")
                return
        command, params = commands[verb]
        outcome = await CommandClient(self.link, OPERATOR_BACKOFF).command_fleet(targets, command, params)
        self.say(f"{verb}: {len(outcome.accepted)}/{len(targets)} acknowledged")
        for drone, reason in outcome.failures().items():
            self.result.fail(drone, reason)
            log.warning("[%s] drone %s: %s", self.phase, drone, reason)

    def _abort_requested(self) -> bool:
        """Whether an operator asked to abort so far; other commands before the flight are dropped."""
        lines = []
        while not self.operator.empty():
            lines.append(self.operator.get_nowait())
        for line in lines:
            if line.split()[:1] != ["abort"]:
                self.say(f"operator command {line!r} ignored: nothing is flying yet")
        return any(line.split()[:1] == ["abort"] for line in lines)
