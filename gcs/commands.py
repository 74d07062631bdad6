"""COMMAND_LONG with acknowledgement, timeout and bounded retries, for one drone or the fleet."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, MAVLinkMessage
from fleet.mavlink.commands import CommandRejected, MavResult, command_long, command_name
from fleet.mavlink.link import MavlinkLink
from fleet.state import DroneId
from gcs.retry import Backoff, request_fleet


class CommandTimeout(Exception):
    """A command was never acknowledged within the retry policy."""


@dataclass
class FleetCommandResult:
    """Who accepted a fleet-wide command, who refused it (with its MAV_RESULT), who stayed silent."""

    command: int
    accepted: list[DroneId] = field(default_factory=list)
    refused: dict[DroneId, int] = field(default_factory=dict)
    silent: list[DroneId] = field(default_factory=list)
    ack_detail: dict[DroneId, int] = field(default_factory=dict)
    """Each answer's COMMAND_ACK.result_param2 (command-specific; DO_PAUSE_CONTINUE: how late it was applied, ms)."""

    @property
    def ok(self) -> bool:
        return not self.refused and not self.silent

    @classmethod
    def of_acks(cls, command: int, acks: dict[DroneId, MAVLinkMessage], silent: list[DroneId]) -> FleetCommandResult:
        """The outcome of ``command`` from each answering drone's COMMAND_ACK and the silent ones."""
        outcome = cls(command, silent=silent)
        for drone, ack in acks.items():
            if ack.result == MavResult.ACCEPTED:
                outcome.accepted.append(drone)
            else:
                outcome.refused[drone] = ack.result
            outcome.ack_detail[drone] = getattr(ack, "result_param2", 0)  # a MAVLink 1 ack has none
        return outcome

    def failures(self) -> dict[DroneId, str]:
        """A one-line reason per drone that did not accept."""
        name = command_name(self.command)
        out = {drone: str(CommandRejected(self.command, result)) for drone, result in self.refused.items()}
        out.update({drone: f"{name} not acknowledged" for drone in self.silent})
        return out


class CommandClient:
    """Sends COMMAND_LONG and waits for the matching COMMAND_ACK, retrying per ``backoff``."""

    def __init__(self, link: MavlinkLink, backoff: Backoff = Backoff()) -> None:
        self.link = link
        self.backoff = backoff

    async def command_fleet(
        self, drones: Iterable[DroneId], command: int, params: Sequence[float] = ()
    ) -> FleetCommandResult:
        """Send ``command`` to every drone, repeating to the silent ones until each acks or retries run out."""
        codec = self.link.codec

        def make_request(drone: DroneId, attempt: int) -> bytes:
            return codec.encode(
                command_long(drone.sysid, AUTOPILOT_COMPONENT_ID, command, *params, confirmation=min(attempt, 255))
            )

        def read_reply(drone: DroneId, ack: MAVLinkMessage) -> MAVLinkMessage | None:
            if ack.command != command or ack.result == MavResult.IN_PROGRESS:
                return None
            return ack

        results, silent = await request_fleet(
            self.link, drones, make_request, {"COMMAND_ACK"}, read_reply, self.backoff
        )
        return FleetCommandResult.of_acks(command, results, silent)

    async def command(self, drone: DroneId, command: int, params: Sequence[float] = ()) -> None:
        """Send ``command`` to one drone; raises CommandRejected or :class:`CommandTimeout` unless accepted."""
        outcome = await self.command_fleet([drone], command, params)
        if drone in outcome.refused:
            raise CommandRejected(command, outcome.refused[drone], f"drone {drone}")
        if outcome.silent:
            raise CommandTimeout(f"drone {drone}: {command_name(command)} not acknowledged")
