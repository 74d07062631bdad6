"""The MQTT bridge: a station's live picture out to a broker, signed operator commands in.

Topics, under ``droneshow/<show>/``:

- ``drones/<host>:<port>:<sysid>/state`` (retained): one drone's telemetry, the flight log's
  :func:`~gcs.flightlog.drone_record` plus ``t_gps``; each drone at most once per ``state_period_s``;
- ``phase`` (retained): ``{"phase", "start_gps_s", "show_time_s"}``; with several stations each
  publishes its own, ``stations/<station>/phase``, and its events carry ``"station"``;
- ``events/<kind>``: every view event (``alert``, ``event``, ``command``) as ``{"text", "source", "t_unix"}``;
- ``cmd``: operator commands in, ``cmd/result`` the verdict on each out. With several stations, a
  station also publishes its local operator's abort there (:meth:`MqttBridge.send_command`), signed
  like any operator client's, so that every other station acts on it; it ignores its own echo.

A command needs both a broker login (the broker runs with ``allow_anonymous false``) and an
HMAC-SHA256 with the show key over :func:`canonical_command` (version, show, command, timestamp
and nonce), so neither a stolen broker password nor a recorded message is enough: stale
timestamps and reused nonces are refused. Refusals are logged and counted, never raised.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
import logging
import secrets
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import aiomqtt

from fleet.state import DroneId
from gcs.dashboard import Event, OperatorActions, StationView
from gcs.flightlog import drone_record
from gcs.retry import Backoff
from planner.errors import InputError

log = logging.getLogger("droneshow.mqtt")

COMMAND_VERSION = "droneshow-cmd-v1"
COMMANDS = ("abort", "land", "return")
RECONNECT = Backoff(max_retries=20, base_timeout_s=0.5, factor=2.0, max_timeout_s=5.0)
"""Waits between connection attempts; the bridge gives up after ``max_retries + 1`` failures in a row."""
EVENT_QUEUE_LIMIT = 1000
"""Events waiting for the broker beyond this many drop their oldest (counted)."""


class MqttConfigError(InputError):
    """A show name or broker setting that cannot be used; the message names it."""


@dataclass(frozen=True)
class BrokerConfig:
    """Where the broker is and the station's login (from the fleet config)."""

    host: str = "127.0.0.1"
    port: int = 1883
    username: str | None = None
    password: str | None = None
    keepalive_s: int = 5
    timeout_s: float = 5.0


def broker_config_from_dict(raw: object, source: str = "mqtt") -> BrokerConfig:
    """Validate the fleet file's ``mqtt:`` mapping (host, port, username, password, keepalive_s);
    errors name ``source`` and the key. The broker refuses anonymous clients, so a login is required."""
    if not isinstance(raw, dict):
        raise MqttConfigError(f"{source}: expected a mapping with host, port, username, password")
    unknown = sorted(set(raw) - {"host", "port", "username", "password", "keepalive_s"})
    if unknown:
        raise MqttConfigError(f"{source}.{unknown[0]}: unknown key")
    host = raw.get("host", BrokerConfig.host)
    for key, value in (("host", host), ("username", raw.get("username")), ("password", raw.get("password"))):
        if not isinstance(value, str) or not value:
            raise MqttConfigError(f"{source}.{key}: expected a non-empty string, got {value!r}")
    port = raw.get("port", BrokerConfig.port)
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise MqttConfigError(f"{source}.port: expected an integer 1..65535, got {port!r}")
    keepalive = raw.get("keepalive_s", BrokerConfig.keepalive_s)
    if isinstance(keepalive, bool) or not isinstance(keepalive, int) or not 1 <= keepalive <= 600:
        raise MqttConfigError(f"{source}.keepalive_s: expected whole seconds 1..600, got {keepalive!r}")
    return BrokerConfig(host, port, raw["username"], raw["password"], keepalive)


def topic_root(show: str) -> str:
    if not show or any(c in show for c in "/+#\0"):
        raise MqttConfigError(f"mqtt: show name {show!r} cannot be an MQTT topic level (no '/', '+', '#')")
    return f"droneshow/{show}"


def drone_topic_id(drone_id: DroneId) -> str:
    """A drone's topic level: ``host:port:sysid`` (``str(DroneId)`` has a '/', which would split the topic)."""
    return f"{drone_id.host}:{drone_id.port}:{drone_id.sysid}"


# -- signed commands ------------------------------------------------------------------------------


def canonical_command(show: str, command: str, ts_ms: int, nonce: str) -> bytes:
    """The exact bytes the HMAC covers."""
    return f"{COMMAND_VERSION}\n{show}\n{command}\n{ts_ms}\n{nonce}".encode()


def sign_command(key: bytes, show: str, command: str, ts_ms: int | None = None, nonce: str | None = None) -> bytes:
    """A command payload (JSON) signed with the show ``key``; what an operator client publishes on ``cmd``."""
    ts_ms = int(time.time() * 1000) if ts_ms is None else ts_ms
    nonce = secrets.token_hex(16) if nonce is None else nonce
    mac = hmac.new(key, canonical_command(show, command, ts_ms, nonce), hashlib.sha256).hexdigest()
    return json.dumps({"show": show, "command": command, "ts_ms": ts_ms, "nonce": nonce, "hmac": mac}).encode()


class CommandRefused(Exception):
    """A command that is not acted on; the message says why."""


class CommandVerifier:
    """Accepts a command payload only when well formed, for this show, signed with ``key``,
    at most ``max_age_s`` from the station's UNIX clock, and with a nonce not seen before."""

    def __init__(self, key: bytes, show: str, max_age_s: float = 30.0, clock: Callable[[], float] = time.time) -> None:
        if len(key) < 16:
            raise MqttConfigError("mqtt: the show key must be at least 16 bytes")
        self.key = key
        self.show = show
        self.max_age_s = max_age_s
        self.clock = clock
        self._seen: dict[str, float] = {}  # nonce -> UNIX time it expires from the window

    def verify(self, payload: bytes) -> str:
        """The command name; raises :class:`CommandRefused`."""
        try:
            data = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise CommandRefused("not JSON") from None
        if not isinstance(data, dict):
            raise CommandRefused("not a JSON object")
        command, ts_ms, nonce, mac = (data.get(k) for k in ("command", "ts_ms", "nonce", "hmac"))
        if not isinstance(mac, str):
            raise CommandRefused("unsigned (no hmac)")
        if command not in COMMANDS or not isinstance(ts_ms, int) or not isinstance(nonce, str) or not nonce:
            raise CommandRefused("malformed (needs command in abort|land|return, integer ts_ms, nonce)")
        if data.get("show") != self.show:
            raise CommandRefused(f"for show {data.get('show')!r}, not {self.show!r}")
        expected = hmac.new(self.key, canonical_command(self.show, command, ts_ms, nonce), hashlib.sha256).hexdigest()
        if not hmac.compare_digest(expected, mac.lower()):
            raise CommandRefused("bad signature")
        now = self.clock()
        if abs(now - ts_ms / 1000) > self.max_age_s:
            raise CommandRefused(f"stale: {now - ts_ms / 1000:.1f} s from the station clock")
        self._seen = {n: until for n, until in self._seen.items() if until > now}
        if nonce in self._seen:
            raise CommandRefused("replayed nonce")
        self._seen[nonce] = now + 2 * self.max_age_s
        return command


# -- the bridge -----------------------------------------------------------------------------------


class MqttBridge:
    """Publishes ``view`` to the broker and turns verified commands on ``cmd`` into ``actions``.

    ``await bridge.run(stop)`` until ``stop`` is set; it reconnects per ``reconnect`` and returns
    (logging an error) after that many failed attempts in a row. The show never waits on it.
    ``station`` names this station when several fly the show (its phase topic and events say so).
    """

    def __init__(
        self,
        view: StationView,
        actions: OperatorActions,
        broker: BrokerConfig,
        key: bytes,
        state_period_s: float = 1.0,
        reconnect: Backoff = RECONNECT,
        station: str | None = None,
    ) -> None:
        self.view = view
        self.actions = actions
        self.broker = broker
        self.root = topic_root(view.name)
        self.verifier = CommandVerifier(key, view.name)
        self.state_period_s = state_period_s
        self.reconnect = reconnect
        self.station = station
        self.phase_topic = f"{self.root}/stations/{station}/phase" if station else f"{self.root}/phase"
        self.counters: Counter[str] = Counter()
        self.connected = asyncio.Event()
        self._events: asyncio.Queue[Event] = asyncio.Queue(EVENT_QUEUE_LIMIT)
        self._outbox: deque[str] = deque(maxlen=EVENT_QUEUE_LIMIT)
        self._outbox_ready = asyncio.Event()
        self._outbox_sent = asyncio.Event()
        self._outbox_sent.set()
        self._own_nonces: set[str] = set()

    def send_command(self, command: str) -> None:
        """Publish ``command`` (abort, land, return) on ``cmd``, signed with the show key, for every other
        station and client; sent as soon as the broker is connected (kept across reconnections)."""
        if command not in COMMANDS:
            raise ValueError(f"not a bridged command: {command!r}")
        self._outbox.append(command)
        self._outbox_sent.clear()
        self._outbox_ready.set()

    async def flush(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s``) until the broker took every :meth:`send_command`; whether it did."""
        try:
            await asyncio.wait_for(self._outbox_sent.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    def _on_event(self, event: Event) -> None:
        if self._events.full():
            self._events.get_nowait()
            self.counters["events_dropped"] += 1
        self._events.put_nowait(event)

    async def run(self, stop: asyncio.Event) -> None:
        self.view.listeners.append(self._on_event)
        try:
            failures = 0
            delays = list(self.reconnect.timeouts_s())
            while not stop.is_set():
                try:
                    await self._session(stop)
                    failures = 0
                except aiomqtt.MqttError as exc:
                    self.connected.clear()
                    self.counters["connection_failures"] += 1
                    if failures >= self.reconnect.max_retries:
                        log.error("[%s] mqtt: broker %s:%d unreachable %d times in a row, bridge stopped: %s",
                                  self.view.phase(), self.broker.host, self.broker.port, failures, exc)
                        return
                    log.warning("[%s] mqtt: broker %s:%d: %s; retrying in %.1f s", self.view.phase(),
                                self.broker.host, self.broker.port, exc, delays[failures])
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(stop.wait(), delays[failures])
                    failures += 1
        finally:
            self.connected.clear()
            self.view.listeners.remove(self._on_event)

    async def _session(self, stop: asyncio.Event) -> None:
        """One connection: subscribe, then publish and receive until ``stop`` or the broker goes away."""
        b = self.broker
        async with aiomqtt.Client(
            b.host, b.port, username=b.username, password=b.password, keepalive=b.keepalive_s, timeout=b.timeout_s,
            identifier=f"droneshow-{self.view.name}-{secrets.token_hex(4)}",
        ) as client:
            await client.subscribe(f"{self.root}/cmd", qos=1)
            self.counters["connections"] += 1
            self.connected.set()
            log.info("[%s] mqtt: connected to %s:%d as %s", self.view.phase(), b.host, b.port, b.username)
            tasks = [asyncio.create_task(self._publish(client)), asyncio.create_task(self._receive(client)),
                     asyncio.create_task(self._send_outbox(client)), asyncio.create_task(stop.wait())]
            try:
                done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for task in tasks:
                    task.cancel()
                await asyncio.wait(tasks, timeout=b.timeout_s)  # bounded: stopping never hangs on the broker
            for task in done:
                if not task.cancelled():
                    task.result()  # re-raises the MqttError of a lost connection

    async def _publish(self, client: aiomqtt.Client) -> None:
        last_phase = None
        loop = asyncio.get_running_loop()
        next_cycle_s = loop.time()
        while True:
            next_cycle_s = max(next_cycle_s + self.state_period_s, loop.time())
            now_gps = self.view.fleet_gps_now_s()
            phase = {"phase": self.view.phase(), "start_gps_s": self.view.start_gps_s(),
                     "show_time_s": self.view.show_time_s()}
            if phase["phase"] != last_phase:
                await client.publish(self.phase_topic, json.dumps(phase), qos=1, retain=True)
                last_phase = phase["phase"]
            while not self._events.empty():
                event = self._events.get_nowait()
                fields = {"text": event.text, "source": event.source, "t_unix": event.t_unix}
                payload = json.dumps(fields | {"station": self.station} if self.station else fields)
                await client.publish(f"{self.root}/events/{event.kind}", payload, qos=1)
                self.counters["events_published"] += 1
            now_s = self.view.now_s()
            deviations = self.view.deviation_m()
            for state in list(self.view.fleet.values()):
                record = drone_record(state, now_s, deviations.get(state.drone_id))
                record["t_gps"] = round(now_gps, 3)
                topic = f"{self.root}/drones/{drone_topic_id(state.drone_id)}/state"
                await client.publish(topic, json.dumps(record), qos=0, retain=True)
                self.counters["states_published"] += 1
            await asyncio.sleep(max(0.0, next_cycle_s - loop.time()))  # the publishing rate limit

    async def _send_outbox(self, client: aiomqtt.Client) -> None:
        """Sign and publish :meth:`send_command` s; one is removed only once the broker took it."""
        while True:
            await self._outbox_ready.wait()
            while self._outbox:
                nonce = secrets.token_hex(16)
                self._own_nonces.add(nonce)  # signed now, so a reconnection never sends a stale command
                payload = sign_command(self.verifier.key, self.view.name, self._outbox[0], nonce=nonce)
                await client.publish(f"{self.root}/cmd", payload, qos=1)
                log.warning("[%s] mqtt: operator command %s sent to the other stations", self.view.phase(), self._outbox[0])
                self._outbox.popleft()
                self.counters["commands_sent"] += 1
            self._outbox_ready.clear()
            self._outbox_sent.set()

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            await self._on_command(client, bytes(message.payload or b""))

    async def _on_command(self, client: aiomqtt.Client, payload: bytes) -> None:
        nonce = None
        try:
            with contextlib.suppress(ValueError, AttributeError):
                nonce = json.loads(payload).get("nonce")
            if isinstance(nonce, str) and nonce in self._own_nonces:
                self.counters["own_commands_echoed"] += 1
                return  # this station's own command, already acted on here
            command = self.verifier.verify(payload)
        except CommandRefused as exc:
            self.counters["commands_refused"] += 1
            log.warning("[%s] mqtt: command refused: %s", self.view.phase(), exc)
            verdict = {"nonce": nonce, "accepted": False, "reason": str(exc)}
        else:
            self.counters["commands_accepted"] += 1
            log.warning("[%s] mqtt: operator command %s accepted (signed)", self.view.phase(), command)
            self.actions.invoke(command)
            self.view.emit("command", command, "mqtt")
            verdict = {"nonce": nonce, "accepted": True, "command": command}
        await client.publish(f"{self.root}/cmd/result", json.dumps(verdict), qos=1)
