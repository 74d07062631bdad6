"""Admission of new senders on a signed link: a correct signature is not enough, the sender must be live.

A signed frame captured within the last minute and replayed from a new endpoint passes every
signing check (a new stream may lag the clock by one minute, as the spec allows), so on its own
it would make a phantom drone. A new drone (endpoint + system id) is therefore *admitted*, and its
messages reach the fleet record, only once it has answered a liveness challenge: a signed TIMESYNC
request whose ``ts1`` is a fresh random 63-bit number, which only a live key holder can echo back
in a signed answer. Until then its messages are held (at most :data:`HELD_MESSAGES`), and delivered
in order, with their arrival times, when the answer comes.

The challenge is re-sent with the same number when the sender is still talking ``timeout_s`` after
the last one, at most ``attempts`` times in all; a silent sender costs nothing more. A sender that
never answers is refused for ``refused_for_s`` (a captured frame is useless after a minute anyway)
and challenged afresh when it talks after that. Every frame that was not applied because its sender
is unproven counts in :attr:`Admission.unproven` (the link's ``unproven_endpoint``).
"""

from __future__ import annotations

import logging
import secrets
from collections.abc import Callable
from dataclasses import dataclass, field

from fleet.mavlink.codec import MAVLinkMessage
from fleet.mavlink.timesync import Timesync
from fleet.state import DroneId

log = logging.getLogger("droneshow.link")  # the station's loggers feed the dashboard's events and the flight log

HELD_MESSAGES = 64
"""Messages held per unproven sender; later ones are dropped (and counted) until it answers."""
MAX_PENDING = 1024
"""Unproven senders challenged at once; beyond this the oldest challenge is dropped (its held messages
counted) and that sender is challenged afresh when it talks again. Bounds the held messages to 64 Ki."""

Delivery = list[tuple[MAVLinkMessage, float]]
"""Messages to deliver, each with its station monotonic arrival time (s)."""


@dataclass(frozen=True, slots=True)
class ChallengePolicy:
    """At most ``attempts`` challenges per sender, at least ``timeout_s`` apart; then refused for ``refused_for_s``.

    The default, like the station's other exchanges, gets through 20 % loss each way with p > 1 - 1e-9.
    """

    attempts: int = 21
    timeout_s: float = 0.25
    refused_for_s: float = 60.0


@dataclass(slots=True)
class _Challenge:
    nonce: int
    first_sent_s: float
    last_sent_s: float
    attempts: int = 1
    held: Delivery = field(default_factory=list)


class Admission:
    """Which senders of correctly signed frames reach the fleet record: those that answered a challenge.

    ``challenge(drone_id, request)`` sends a TIMESYNC request (signed) to the drone.
    """

    def __init__(self, challenge: Callable[[DroneId, Timesync], None], policy: ChallengePolicy = ChallengePolicy()) -> None:
        self._challenge = challenge
        self.policy = policy
        self.admitted: set[DroneId] = set()
        self._pending: dict[DroneId, _Challenge] = {}
        self._refused_until_s: dict[DroneId, float] = {}
        self._dropped = 0

    @property
    def unproven(self) -> int:
        """Frames from senders not (yet) admitted that were not applied: held now, dropped or refused."""
        return self._dropped + sum(len(pending.held) for pending in self._pending.values())

    def offer(self, drone_id: DroneId, message: MAVLinkMessage, received_s: float) -> Delivery:
        """What to deliver now of a signed ``message`` from ``drone_id``, received at ``received_s``
        (station monotonic s): the message itself once admitted, the held ones on the answer that
        admits it, nothing while the sender is unproven."""
        if drone_id in self.admitted:
            return [(message, received_s)]
        if self._refused_until_s.get(drone_id, 0.0) > received_s:
            self._dropped += 1
            return []
        pending = self._pending.get(drone_id)
        if pending is None:
            self._refused_until_s.pop(drone_id, None)
            pending = self._start(drone_id, message, received_s)
        elif message.get_type() == "TIMESYNC" and _answers(message, pending.nonce):
            del self._pending[drone_id]
            self.admitted.add(drone_id)
            log.debug("%s admitted: answered a liveness challenge after %.3f s", drone_id, received_s - pending.first_sent_s)
            return pending.held
        elif received_s - pending.last_sent_s >= self.policy.timeout_s:
            if pending.attempts >= self.policy.attempts:
                self._refuse(drone_id, pending, received_s)
                self._dropped += 1
                return []
            pending.attempts += 1
            pending.last_sent_s = received_s
            self._send(drone_id, message, pending.nonce)
        if len(pending.held) < HELD_MESSAGES:
            pending.held.append((message, received_s))
        else:
            self._dropped += 1
        return []

    def _start(self, drone_id: DroneId, message: MAVLinkMessage, now_s: float) -> _Challenge:
        if len(self._pending) >= MAX_PENDING:
            oldest = next(iter(self._pending))
            self._dropped += len(self._pending.pop(oldest).held)
        pending = self._pending[drone_id] = _Challenge(secrets.randbits(63), now_s, now_s)
        self._send(drone_id, message, pending.nonce)
        return pending

    def _send(self, drone_id: DroneId, message: MAVLinkMessage, nonce: int) -> None:
        self._challenge(drone_id, Timesync(0, nonce, drone_id.sysid, message.get_srcComponent()))

    def _refuse(self, drone_id: DroneId, pending: _Challenge, now_s: float) -> None:
        del self._pending[drone_id]
        self._dropped += len(pending.held)
        if len(self._refused_until_s) >= MAX_PENDING:
            self._refused_until_s = {d: until for d, until in self._refused_until_s.items() if until > now_s}
        self._refused_until_s[drone_id] = now_s + self.policy.refused_for_s
        log.warning(
            "%s: correctly signed frames, but no answer to %d liveness challenges (TIMESYNC) in %.1f s: not admitted "
            "for %.0f s (a replayed frame, or firmware that does not answer TIMESYNC)",
            drone_id, pending.attempts, now_s - pending.first_sent_s, self.policy.refused_for_s,
        )  # fmt: skip


def _answers(message: MAVLinkMessage, nonce: int) -> bool:
    answer = Timesync.decode(message)
    return not answer.is_request and answer.ts1_ns == nonce
