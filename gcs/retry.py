"""Request/reply over an unreliable link: a backoff policy and a fleet-wide "repeat until answered".

Every protocol client (commands, parameters, FTP) retries through :class:`Backoff`, so retry
counts and timeouts are data, not loops with magic numbers.
"""

from __future__ import annotations

import asyncio
import time

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TypeVar

from fleet.mavlink.codec import MAVLinkMessage
from fleet.mavlink.link import MavlinkLink
from fleet.state import DroneId

T = TypeVar("T")


@dataclass(frozen=True)
class Backoff:
    """Exponential backoff: attempt k waits ``min(base_timeout_s * factor**k, max_timeout_s)``.

    ``max_retries`` counts the attempts after the first, so there are ``max_retries + 1`` in all.

    The default is sized for lossy field links. At 20 % datagram loss each way a round trip fails
    with p = 0.36, and 21 attempts fail together with p < 1e-9; with 1 % of bytes corrupted (40 %
    of datagrams each way, p = 0.64) with p < 1e-4. A drone that is gone costs at most about 18 s
    (0.3 + 0.45 + 0.68 + 18 x 1.0 s) per exchange.
    """

    max_retries: int = 20
    base_timeout_s: float = 0.3
    factor: float = 1.5
    max_timeout_s: float = 1.0
    skip_lost_s: float | None = None
    """Retries skip a drone silent longer than this (LOST), and nobody waits for it, unless every drone
    asked is LOST (then it is the station's link, or the station was stalled); None: retry everyone."""

    def timeouts_s(self) -> Iterator[float]:
        """The reply timeout of each attempt, in seconds."""
        for attempt in range(self.max_retries + 1):
            yield min(self.base_timeout_s * self.factor**attempt, self.max_timeout_s)


async def request_fleet(
    link: MavlinkLink,
    drones: Iterable[DroneId],
    make_request: Callable[[DroneId, int], bytes],
    reply_types: set[str],
    read_reply: Callable[[DroneId, MAVLinkMessage], T | None],
    backoff: Backoff,
) -> tuple[dict[DroneId, T], list[DroneId]]:
    """Send the frame ``make_request(drone, attempt)`` to every drone and repeat to those not yet answered.

    ``read_reply`` turns a reply into a result, or None when the message is not this request's
    reply. Returns (results by drone, drones that never answered within the backoff policy).
    With ``backoff.skip_lost_s``, a LOST drone gets the first attempt and is retried only once it is heard
    again: the request ends when only LOST drones are left unanswered (unless every drone asked is LOST).
    """
    pending = dict.fromkeys(drones)  # ordered: requests go out in the caller's order (e.g. takeoff order)
    asked_all = list(pending)
    results: dict[DroneId, T] = {}
    only = next(iter(pending)) if len(pending) == 1 else None
    with link.subscribe(reply_types, drone_id=only) as replies:
        for attempt, timeout_s in enumerate(backoff.timeouts_s()):
            if not pending:
                break
            asked = list(pending)
            if attempt and backoff.skip_lost_s is not None:
                lost = _lost(link, asked_all, backoff.skip_lost_s)
                if len(lost) < len(asked_all):
                    asked = [d for d in pending if d not in lost]
                    if not asked:
                        break
            for drone in asked:
                link.send_frame(drone, make_request(drone, attempt))
            try:
                async with asyncio.timeout(timeout_s):
                    while pending:
                        drone, message = await replies.queue.get()
                        if drone in pending:
                            result = read_reply(drone, message)
                            if result is not None:
                                results[drone] = result
                                del pending[drone]
            except TimeoutError:
                continue
    return results, list(pending)


def _lost(link: MavlinkLink, drones: list[DroneId], after_s: float) -> set[DroneId]:
    """The ``drones`` the station has not heard for longer than ``after_s``."""
    now_s = time.monotonic()
    return {d for d in drones if (state := link.fleet.get(d)) is not None and state.lost(now_s, after_s)}
