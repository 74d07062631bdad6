"""The MQTT bridge: a station's live picture out to a broker, signed operator commands in.

Topics, under ``droneshow/<show>/``:

- ``drones/<host>:<port>:<sysid>/state`` (retained): one drone's telemetry, the flight log's
  :func:`~gcs.flightlog.drone_record` plus ``t_gps``; each drone at most once per ``state_period_s``;
- ``phase`` (retained): ``{"phase", "start_gps_s", "show_time_s"}``; with several stations each
  publishes its own, ``stations/<station>/phase``, and its events carry ``"station"``;
- ``events/<kind>``: every view event (``alert``, ``event``, ``command``) as ``{"text", "source", "t_unix"}``;
- ``cmd``: operator commands in, ``cmd/result`` the verdict on each out. With several stations, a
  station also publishes its local operator's abort there (:meth:`MqttBridge.send_command`), signed
  like any operator client's, so that every other station acts on it; it ignores its own echo;
- ``fleet``: with several stations, :class:`FleetCommand` s (a pause, a continue: a command for every
  station's drones at one GPS instant), signed the same way. Every station, the sender included, acts
  on them in the order the broker delivers them (:meth:`MqttBridge.send_fleet_command`), so two stations
  pausing at once agree on the one that reached the broker first.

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
from dataclasses import dataclass, field

import aiomqtt

from fleet.state import DroneId
from gcs.station_view import Event, OperatorActions, StationView
from gcs.flightlog import drone_record
from gcs.retry import Backoff
from planner.errors import InputError

log = logging.getLogger("droneshow.mqtt")

COMMAND_VERSION = "droneshow-cmd-v1"
COMMANDS = ("abort", "land", "return")
FLEET_COMMAND_VERSION = "droneshow-fleet-v1"
FLEET_ECHO_TIMEOUT_S = 0.25
"""A station's own fleet command is acted on when the broker echoes it (the broker's order is every
station's); without the echo this long after it was sent (the broker is away or slow) it is acted on
here anyway, once, and still published when the broker is back. Loopback round trips take a few ms
(``benchmarks/mqtt_bridge.py``), and 0.25 s is a quarter of the pause's 1 s lead."""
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


@dataclass(frozen=True)
class FleetCommand:
    """A command that every station of the show gives its own share of the fleet at one instant.

    ``name`` says what (``pause``, ``continue``; a station acts only on names it has a handler for),
    ``at_gps_ms`` when (GPS time, ms), ``station`` who sent it, ``args`` what else it carries (a flat
    mapping of strings and numbers). All of it is covered by the signature."""

    name: str
    at_gps_ms: int
    station: str
    args: dict[str, str | int | float] = field(default_factory=dict)


def canonical_fleet_command(show: str, command: FleetCommand, ts_ms: int, nonce: str) -> bytes:
    """The exact bytes a fleet command's HMAC covers."""
    args = json.dumps(command.args, sort_keys=True, separators=(",", ":"))
    return (f"{FLEET_COMMAND_VERSION}\n{show}\n{command.name}\n{command.at_gps_ms}\n{command.station}\n{ts_ms}\n"
            f"{nonce}\n{args}").encode()


def sign_fleet_command(key: bytes, show: str, command: FleetCommand, nonce: str, ts_ms: int | None = None) -> bytes:
    """A fleet command payload (JSON) signed with the show ``key``, as a station publishes it on ``fleet``."""
    ts_ms = int(time.time() * 1000) if ts_ms is None else ts_ms
    mac = hmac.new(key, canonical_fleet_command(show, command, ts_ms, nonce), hashlib.sha256).hexdigest()
    return json.dumps({"show": show, "command": command.name, "at_gps_ms": command.at_gps_ms, "station": command.station,
                       "args": command.args, "ts_ms": ts_ms, "nonce": nonce, "hmac": mac}).encode()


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
        data = _signed_object(payload)
        command, ts_ms, nonce = data.get("command"), data.get("ts_ms"), data.get("nonce")
        if command not in COMMANDS or not isinstance(ts_ms, int) or not isinstance(nonce, str) or not nonce:
            raise CommandRefused("malformed (needs command in abort|land|return, integer ts_ms, nonce)")
        self._check(data, canonical_command(self.show, command, ts_ms, nonce))
        return command

    def verify_fleet(self, payload: bytes) -> FleetCommand:
        """The fleet command in ``payload``; raises :class:`CommandRefused`."""
        data = _signed_object(payload)
        name, at_gps_ms, station, args = (data.get(k) for k in ("command", "at_gps_ms", "station", "args"))
        ts_ms, nonce = data.get("ts_ms"), data.get("nonce")
        scalar = (str, int, float)
        if (not isinstance(name, str) or not name or isinstance(at_gps_ms, bool) or not isinstance(at_gps_ms, int)
                or not isinstance(station, str) or not isinstance(args, dict)
                or not all(isinstance(v, scalar) and not isinstance(v, bool) for v in args.values())
                or not isinstance(ts_ms, int) or not isinstance(nonce, str) or not nonce):
            raise CommandRefused("malformed fleet command (needs command, integer at_gps_ms, station, flat args, "
                                 "integer ts_ms, nonce)")
        command = FleetCommand(name, at_gps_ms, station, args)
        self._check(data, canonical_fleet_command(self.show, command, ts_ms, nonce))
        return command

    def _check(self, data: dict, canonical: bytes) -> None:
        """Show, signature over ``canonical``, age and nonce of a parsed command; raises :class:`CommandRefused`."""
        if data.get("show") != self.show:
            raise CommandRefused(f"for show {data.get('show')!r}, not {self.show!r}")
        expected = hmac.new(self.key, canonical, hashlib.sha256).hexdigest()
        if not hmac.compare_digest(expected, data["hmac"].lower()):
            raise CommandRefused("bad signature")
        now, ts_ms, nonce = self.clock(), data["ts_ms"], data["nonce"]
        if abs(now - ts_ms / 1000) > self.max_age_s:
            raise CommandRefused(f"stale: {now - ts_ms / 1000:.1f} s from the station clock")
        self._seen = {n: until for n, until in self._seen.items() if until > now}
        if nonce in self._seen:
            raise CommandRefused("replayed nonce")
        self._seen[nonce] = now + 2 * self.max_age_s


def _signed_object(payload: bytes) -> dict:
    """``payload`` as a JSON object with an ``hmac`` string; raises :class:`CommandRefused`."""
    try:
        data = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CommandRefused("not JSON") from None
    if not isinstance(data, dict):
        raise CommandRefused("not a JSON object")
    if not isinstance(data.get("hmac"), str):
        raise CommandRefused("unsigned (no hmac)")
    return data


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
        self._outbox: deque[str | tuple[FleetCommand, str]] = deque(maxlen=EVENT_QUEUE_LIMIT)
        self._outbox_ready = asyncio.Event()
        self._outbox_sent = asyncio.Event()
        self._outbox_sent.set()
        self._own_nonces: set[str] = set()
        self._fleet_handlers: dict[str, Callable[[FleetCommand], None]] = {}
        self._unechoed: dict[str, FleetCommand] = {}  # nonce -> own fleet command not acted on yet

    def send_command(self, command: str) -> None:
        """Publish ``command`` (abort, land, return) on ``cmd``, signed with the show key, for every other
        station and client; sent as soon as the broker is connected (kept across reconnections)."""
        if command not in COMMANDS:
            raise ValueError(f"not a bridged command: {command!r}")
        self._queue(command)

    def on_fleet_command(self, name: str, handler: Callable[[FleetCommand], None]) -> None:
        """Call ``handler`` with every verified fleet command called ``name``, this station's own included
        (when the broker echoes it), each once, in the broker's order."""
        self._fleet_handlers[name] = handler

    def send_fleet_command(self, command: FleetCommand) -> None:
        """Publish ``command`` on ``fleet``, signed with the show key, for every station: this one acts on
        it too, through its handler, once the broker echoes it (or after FLEET_ECHO_TIMEOUT_S without
        the echo). Kept across reconnections, as :meth:`send_command`."""
        if command.name not in self._fleet_handlers:
            raise ValueError(f"no handler for fleet command {command.name!r}")
        nonce = secrets.token_hex(16)
        self._own_nonces.add(nonce)
        self._unechoed[nonce] = command
        asyncio.get_running_loop().call_later(FLEET_ECHO_TIMEOUT_S, self._echo_overdue, nonce)
        self._queue((command, nonce))

    def _queue(self, item: str | tuple[FleetCommand, str]) -> None:
        self._outbox.append(item)
        self._outbox_sent.clear()
        self._outbox_ready.set()

    def _echo_overdue(self, nonce: str) -> None:
        command = self._unechoed.pop(nonce, None)
        if command is not None:
            self.counters["fleet_commands_unechoed"] += 1
            log.warning("[%s] mqtt: no echo of fleet command %s from the broker within %.2f s: acting on it here "
                        "(the other stations get it when the broker does)", self.view.phase(), command.name,
                        FLEET_ECHO_TIMEOUT_S)
            self._fleet_handlers[command.name](command)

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
            await client.subscribe(f"{self.root}/fleet", qos=1)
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
        """Sign and publish what was sent; one is removed only once the broker took it."""
        while True:
            await self._outbox_ready.wait()
            while self._outbox:
                item = self._outbox[0]
                if isinstance(item, str):
                    nonce = secrets.token_hex(16)
                    self._own_nonces.add(nonce)  # signed now, so a reconnection never sends a stale command
                    payload = sign_command(self.verifier.key, self.view.name, item, nonce=nonce)
                    await client.publish(f"{self.root}/cmd", payload, qos=1)
                    log.warning("[%s] mqtt: operator command %s sent to the other stations", self.view.phase(), item)
                else:
                    command, nonce = item
                    payload = sign_fleet_command(self.verifier.key, self.view.name, command, nonce)
                    await client.publish(f"{self.root}/fleet", payload, qos=1)
                    log.info("[%s] mqtt: fleet command %s at GPS %.3f s sent to every station", self.view.phase(),
                             command.name, command.at_gps_ms / 1000)
                self._outbox.popleft()
                self.counters["commands_sent"] += 1
            self._outbox_ready.clear()
            self._outbox_sent.set()

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            if message.topic.matches(f"{self.root}/fleet"):
                self._on_fleet_command(bytes(message.payload or b""))
            else:
                await self._on_command(client, bytes(message.payload or b""))

    def _on_fleet_command(self, payload: bytes) -> None:
        nonce = None
        with contextlib.suppress(ValueError, AttributeError):
            nonce = json.loads(payload).get("nonce")
        if isinstance(nonce, str) and nonce in self._own_nonces:
            command = self._unechoed.pop(nonce, None)
            if command is None:  # acted on already (its echo was overdue), or a second copy
                self.counters["own_commands_echoed"] += 1
                return
        else:
            try:
                command = self.verifier.verify_fleet(payload)
                if command.name not in self._fleet_handlers:
                    raise CommandRefused(f"unknown fleet command {command.name!r}")
            except CommandRefused as exc:
                self.counters["fleet_commands_refused"] += 1
                log.warning("[%s] mqtt: fleet command refused: %s", self.view.phase(), exc)
                return
        self.counters["fleet_commands_accepted"] += 1
        log.info("[%s] mqtt: fleet command %s at GPS %.3f s from station %s", self.view.phase(), command.name,
                 command.at_gps_ms / 1000, command.station)
        self._fleet_handlers[command.name](command)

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
