"""Show parameters: set with readback, read, and the GPS start time as two INT32 parameters."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, MAVLinkMessage
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.params import (
    SHOW_PARAMS,
    SHOW_START_MS,
    SHOW_START_S,
    decode_param,
    encode_param_set,
    gps_start_to_params,
    param_id_bytes,
)
from fleet.state import DroneId
from gcs.retry import Backoff, request_fleet


@dataclass
class FleetParamResult:
    """Drones whose readback agreed, and a one-line reason for each that did not."""

    ok: list[DroneId] = field(default_factory=list)
    failures: dict[DroneId, str] = field(default_factory=dict)


class ParamClient:
    """PARAM_SET answered by PARAM_VALUE, retried per ``backoff`` until the echoed value agrees."""

    def __init__(self, link: MavlinkLink, backoff: Backoff = Backoff()) -> None:
        self.link = link
        self.backoff = backoff

    async def set_fleet(self, drones: Iterable[DroneId], name: str, value: int | float) -> FleetParamResult:
        """Set ``name`` to ``value`` on every drone and read it back from the PARAM_VALUE echo."""
        return await self.set_many_fleet(drones, {name: value})

    async def set_many_fleet(self, drones: Iterable[DroneId], values: dict[str, int | float]) -> FleetParamResult:
        """Set every parameter of ``values`` on every drone in one exchange, each read back from its echo.

        Each attempt sends a drone one datagram holding a PARAM_SET per parameter it has not yet
        echoed (in ``values`` order), so the fleet waits for one round of retries, not one per parameter.
        """
        codec = self.link.codec
        echoes: dict[DroneId, dict[str, int | float]] = {}

        def make_request(drone: DroneId, attempt: int) -> bytes:
            echoed = echoes.setdefault(drone, {})
            return b"".join(
                encode_param_set(codec, drone.sysid, AUTOPILOT_COMPONENT_ID, name, value, SHOW_PARAMS[name].param_type)
                for name, value in values.items()
                if name not in echoed
            )

        def read_reply(drone: DroneId, message: MAVLinkMessage) -> dict[str, int | float] | None:
            echoed_name, echoed, _ = decode_param(message)
            echoed_so_far = echoes.setdefault(drone, {})
            if echoed_name in values and echoed_so_far.get(echoed_name) != values[echoed_name]:
                echoed_so_far[echoed_name] = echoed  # a late echo of an older value is overtaken by the right one
            return echoed_so_far if len(echoed_so_far) == len(values) else None

        results, silent = await request_fleet(
            self.link, drones, make_request, {"PARAM_VALUE"}, read_reply, self.backoff
        )
        outcome = FleetParamResult()
        for drone, echoed in results.items():
            wrong = [f"{name} read back {echoed[name]!r}, wanted {value!r}" for name, value in values.items() if echoed[name] != value]
            if wrong:
                outcome.failures[drone] = "; ".join(wrong)
            else:
                outcome.ok.append(drone)
        for drone in silent:
            missing = [name for name in values if name not in echoes.get(drone, {})]
            outcome.failures[drone] = f"{', '.join(missing)} not acknowledged"
        return outcome

    async def get_fleet(self, drones: Iterable[DroneId], name: str) -> tuple[dict[DroneId, int | float], list[DroneId]]:
        """Read ``name`` from every drone: (values, drones that never answered)."""
        mav, codec = self.link.mav, self.link.codec
        raw_name = param_id_bytes(name)

        def make_request(drone: DroneId, attempt: int) -> bytes:
            return codec.encode(mav.param_request_read_encode(drone.sysid, AUTOPILOT_COMPONENT_ID, raw_name, -1))

        def read_reply(drone: DroneId, message: MAVLinkMessage) -> int | float | None:
            echoed_name, value, _ = decode_param(message)
            return value if echoed_name == name else None

        return await request_fleet(self.link, drones, make_request, {"PARAM_VALUE"}, read_reply, self.backoff)

    async def set_start_time_fleet(self, drones: Iterable[DroneId], start_gps_s: float) -> FleetParamResult:
        """Write the GPS start time as SHOW_START_S and SHOW_START_MS on every drone, each read back."""
        values = gps_start_to_params(start_gps_s)
        return await self.set_many_fleet(drones, {SHOW_START_S: values[SHOW_START_S], SHOW_START_MS: values[SHOW_START_MS]})
