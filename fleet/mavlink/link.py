"""The ground station's MAVLink 2 link: one UDP socket, drones learnt from heartbeats.

A drone is known by :class:`~fleet.state.DroneId` (endpoint + system id), so more than 255 drones
work. Received messages update the fleet record (:mod:`fleet.mavlink.telemetry`) and are handed to
subscriptions, which user code reads as async iterators or awaits with a timeout; there are no
callbacks. Garbage is counted (``link.counters``), never raised.

With a signing key, everything sent is signed and every frame received must be signed with it:
unsigned, wrongly signed and replayed frames are dropped and counted (``link.rejected["bad_signature"]``),
so an unsigned heartbeat never makes a drone known. Signing timestamps are tracked per
(link id, system id, component id) stream *of each endpoint*, since system ids repeat across
endpoints beyond 250 drones and one drone's timestamps must not make another's look replayed.

A correct signature does not prove the sender is live: a frame captured within the last minute
and replayed from a new endpoint passes it. A drone first heard signed is therefore admitted, and
its messages reach the fleet record, only once it has answered a signed TIMESYNC challenge
(:mod:`fleet.mavlink.admission`); what an unproven sender sent is counted as
``link.rejected["unproven_endpoint"]``. Unsigned links need no challenge: without a key nothing
is authenticated anyway.

The trusted setup link (key provisioning, :mod:`gcs.provision`) sets ``accept_unsigned``: unsigned
frames from keyless drones are then heard too (``is_signed(message)`` tells them apart), while
wrongly signed and replayed frames are still dropped. :meth:`MavlinkLink.set_signing` turns signing
on, or changes the key, on an open link.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter, defaultdict
from collections.abc import AsyncIterator, Callable, Iterable
from dataclasses import dataclass, field

from fleet.mavlink.admission import Admission, ChallengePolicy
from fleet.mavlink.codec import STATION_COMPONENT_ID, STATION_SYSTEM_ID, MavCodec, MAVLinkMessage, RejectReason, mavlink2
from fleet.mavlink.signing import TimestampStore, enable_signing, is_signed, timestamp_now
from fleet.mavlink.telemetry import TelemetryDecoder
from fleet.state import DroneId, FleetState

Endpoint = tuple[str, int]
Predicate = Callable[[DroneId, MAVLinkMessage], bool]

_QUEUE_LIMIT = 10_000
"""A subscription nobody reads drops its oldest messages beyond this many, so memory stays bounded."""


@dataclass(slots=True)
class Subscription:
    """Messages of the given types (and matching ``predicate``) as they arrive; an async iterator."""

    types: frozenset[str]
    drone_id: DroneId | None = None
    predicate: Predicate | None = None
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(_QUEUE_LIMIT))

    def offer(self, drone_id: DroneId, message: MAVLinkMessage) -> None:
        if self.predicate is not None and not self.predicate(drone_id, message):
            return
        if self.queue.full():
            self.queue.get_nowait()
        self.queue.put_nowait((drone_id, message))

    async def get(self, timeout_s: float) -> tuple[DroneId, MAVLinkMessage]:
        """The next message; raises TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(timeout_s):
            return await self.queue.get()

    def __aiter__(self) -> AsyncIterator[tuple[DroneId, MAVLinkMessage]]:
        return self

    async def __anext__(self) -> tuple[DroneId, MAVLinkMessage]:
        return await self.queue.get()


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.link._on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        self.link.counters["socket_errors"] += 1


class MavlinkLink:
    """``async with MavlinkLink(bind=("127.0.0.1", 0)) as link``: the station's side of the fleet network.

    ``broadcast``: an optional (host, port) that fleet-wide messages go to instead of each drone.
    ``signing``: an optional 32-byte MAVLink 2 signing key; when given, everything sent is signed
    and only frames received signed with it are accepted.
    ``accept_unsigned``: also accept unsigned frames (the setup link); may be changed at any time.
    ``timestamps``: where outgoing signing timestamps are reserved, so that they stay monotonic
    across restarts of the station (without one they start from the clock).
    ``challenges``: how a drone first heard signed is challenged before it is admitted.
    """

    def __init__(
        self,
        bind: Endpoint = ("127.0.0.1", 0),
        broadcast: Endpoint | None = None,
        signing: bytes | None = None,
        *,
        accept_unsigned: bool = False,
        timestamps: TimestampStore | None = None,
        challenges: ChallengePolicy = ChallengePolicy(),
    ) -> None:
        self.bind = bind
        self.broadcast = broadcast
        self.fleet = FleetState()
        self.counters: Counter[str] = Counter()
        self._encoder = MavCodec(STATION_SYSTEM_ID, STATION_COMPONENT_ID)
        self._decoder = MavCodec(STATION_SYSTEM_ID, STATION_COMPONENT_ID)
        self._telemetry = TelemetryDecoder(self.fleet)
        self._subscriptions: dict[tuple[str, DroneId | None], list[Subscription]] = defaultdict(list)
        self._transport: asyncio.DatagramTransport | None = None
        self._new_drone = asyncio.Event()
        self._signed_streams: dict[Endpoint, dict] | None = None
        """Per endpoint, the signing timestamp of each of its streams (only endpoints that signed correctly)."""
        self.accept_unsigned = accept_unsigned
        self._timestamps = timestamps
        self._admission = Admission(lambda drone_id, request: self.send_frame(drone_id, request.encode(self._encoder)), challenges)
        if signing is not None:
            self.set_signing(signing)

    def set_signing(self, key: bytes) -> None:
        """Sign everything sent from now on with ``key`` and accept only frames signed with it
        (and unsigned ones while :attr:`accept_unsigned`). Outgoing timestamps never go back."""
        previous = self._encoder.mav.signing.timestamp if self.signing_key is not None else 0
        start = self._timestamps.initial() if self._timestamps is not None else timestamp_now()
        enable_signing(self._encoder.mav, key, timestamp=max(start, previous + 1))
        enable_signing(self._decoder.mav, key, sign_outgoing=False)
        self._decoder.mav.signing.allow_unsigned_callback = lambda _mav, _message_id: self.accept_unsigned
        if self._signed_streams is None:
            self._signed_streams = {}

    @property
    def signing_key(self) -> bytes | None:
        """The key this link signs with, None when it does not sign."""
        return self._encoder.mav.signing.secret_key

    def fresh_signing_timestamp(self) -> int:
        """A signing timestamp beyond every one this link has sent or accepted, and not behind the clock;
        the link's own next frames carry later ones. For SETUP_SIGNING's ``initial_timestamp``."""
        signing = self._encoder.mav.signing
        fresh = max(timestamp_now(), signing.timestamp, self._decoder.mav.signing.timestamp + 1)
        signing.timestamp = fresh + 1
        return fresh

    async def __aenter__(self) -> MavlinkLink:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self), local_addr=self.bind, allow_broadcast=self.broadcast is not None
        )
        return self

    async def __aexit__(self, *exc_info) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def local_address(self) -> Endpoint:
        """The (host, port) the socket is bound to; drones send here."""
        assert self._transport is not None, "link not open"
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def drones(self) -> list[DroneId]:
        """Every drone heard from so far, in discovery order."""
        return list(self.fleet)

    # -- receiving -------------------------------------------------------------------------------

    def _on_datagram(self, data: bytes, endpoint: Endpoint) -> None:
        if self._signed_streams is None:
            messages = self._decoder.parse_datagram(data)
        else:
            messages = self._parse_signed(data, endpoint)
            if self.accept_unsigned:
                messages = self._without_forged(messages)
        now = time.monotonic()
        for message in messages:
            drone_id = DroneId(endpoint[0], endpoint[1], message.get_srcSystem())
            if drone_id in self.fleet or not is_signed(message):
                self._deliver(drone_id, message, now)
            else:
                for admitted, received_s in self._admission.offer(drone_id, message, now):
                    self._deliver(drone_id, admitted, received_s)

    def _deliver(self, drone_id: DroneId, message: MAVLinkMessage, received_s: float) -> None:
        """Apply ``message`` to the fleet record (a HEARTBEAT makes a drone known) and hand it to subscriptions."""
        mtype = message.get_type()
        if drone_id not in self.fleet:
            if mtype != "HEARTBEAT":
                self.counters["unknown_sender"] += 1
                return
            self.fleet.record(drone_id)
            self._new_drone.set()
        self._telemetry.update(drone_id, mtype, message, received_s)
        subscriptions = self._subscriptions
        if subscriptions:
            for subscription in subscriptions.get((mtype, None), ()):
                subscription.offer(drone_id, message)
            for subscription in subscriptions.get((mtype, drone_id), ()):
                subscription.offer(drone_id, message)

    def _without_forged(self, messages: list[MAVLinkMessage]) -> list[MAVLinkMessage]:
        """Drop frames that carry a signature that failed (pymavlink let them through as unsigned)."""
        kept = []
        for message in messages:
            frame = message._msgbuf
            if not message._signed and frame[0] == mavlink2.PROTOCOL_MARKER_V2 and frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED:
                self._decoder.rejects[RejectReason.BAD_SIGNATURE] += 1
            else:
                kept.append(message)
        return kept

    def _parse_signed(self, data: bytes, endpoint: Endpoint) -> list[MAVLinkMessage]:
        """Parse with ``endpoint``'s own stream table, kept once a frame of it passed the signature check."""
        signing = self._decoder.mav.signing
        streams = self._signed_streams.get(endpoint)
        signing.stream_timestamps = {} if streams is None else streams
        messages = self._decoder.parse_datagram(data)
        if streams is None and signing.stream_timestamps:
            self._signed_streams[endpoint] = signing.stream_timestamps
        return messages

    @property
    def rejected(self) -> Counter[str]:
        """Counts of malformed packets, bad CRCs and signatures, unknown messages, unknown senders and
        frames of senders that have not (yet) answered their liveness challenge (``unproven_endpoint``)."""
        out: Counter[str] = Counter({reason.value: n for reason, n in self._decoder.rejects.items()})
        out.update(self.counters)
        if self._admission.unproven:
            out["unproven_endpoint"] = self._admission.unproven
        return out

    def subscribe(
        self, types: Iterable[str], drone_id: DroneId | None = None, predicate: Predicate | None = None
    ) -> _SubscriptionContext:
        """``with link.subscribe({"COMMAND_ACK"}) as sub``: messages of ``types`` from now on,
        only from ``drone_id`` when given (cheap: keyed, not filtered), and matching ``predicate``."""
        return _SubscriptionContext(self, Subscription(frozenset(types), drone_id, predicate))

    def _add(self, subscription: Subscription) -> None:
        for mtype in subscription.types:
            self._subscriptions[(mtype, subscription.drone_id)].append(subscription)

    def _remove(self, subscription: Subscription) -> None:
        for mtype in subscription.types:
            key = (mtype, subscription.drone_id)
            self._subscriptions[key].remove(subscription)
            if not self._subscriptions[key]:
                del self._subscriptions[key]

    async def wait_for_drones(self, count: int, timeout_s: float) -> list[DroneId]:
        """Wait until ``count`` drones are known or ``timeout_s`` passes; returns the known drones."""
        try:
            async with asyncio.timeout(timeout_s):
                while len(self.fleet) < count:
                    self._new_drone.clear()
                    await self._new_drone.wait()
        except TimeoutError:
            pass
        return self.drones

    # -- sending ---------------------------------------------------------------------------------

    def send(self, drone_id: DroneId, message: MAVLinkMessage) -> None:
        """Send ``message`` to one drone's endpoint."""
        self.send_frame(drone_id, self._encoder.encode(message))

    def send_frame(self, drone_id: DroneId, frame: bytes) -> None:
        """Send an already encoded frame (from :attr:`codec`) to one drone's endpoint."""
        assert self._transport is not None, "link not open"
        self._transport.sendto(frame, (drone_id.host, drone_id.port))
        self._checkpoint()

    def send_to_endpoints(self, endpoints: Iterable[Endpoint], message: MAVLinkMessage) -> None:
        """Send one encoding of ``message`` to each endpoint (once per endpoint)."""
        assert self._transport is not None, "link not open"
        frame = self._encoder.encode(message)
        for endpoint in endpoints:
            self._transport.sendto(frame, endpoint)
        self._checkpoint()

    def _checkpoint(self) -> None:
        if self._timestamps is not None and self.signing_key is not None:
            self._timestamps.checkpoint(self._encoder.mav.signing.timestamp)

    def send_fleet(self, message: MAVLinkMessage) -> None:
        """Send ``message`` to the configured broadcast address, or else to every known drone's endpoint."""
        if self.broadcast is not None:
            self.send_to_endpoints([self.broadcast], message)
        else:
            self.send_to_endpoints({(d.host, d.port) for d in self.fleet}, message)

    @property
    def mav(self):
        """The pymavlink object whose ``*_encode`` methods build messages to pass to :meth:`send`."""
        return self._encoder.mav

    @property
    def codec(self) -> MavCodec:
        """The codec that encodes (and signs) everything this link sends."""
        return self._encoder


class _SubscriptionContext:
    def __init__(self, link: MavlinkLink, subscription: Subscription) -> None:
        self.link = link
        self.subscription = subscription

    def __enter__(self) -> Subscription:
        self.link._add(self.subscription)
        return self.subscription

    def __exit__(self, *exc_info) -> None:
        self.link._remove(self.subscription)
