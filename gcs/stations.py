"""Several stations, one show: each flies its share of the slots, and they agree on the show and its
GPS start time through the MQTT broker (no home-made cluster).

Each station publishes its start proposal, signed with the show key, retained under
``droneshow/<show>/stations/<station>/start``: ``{"station", "round", "digest", "slots",
"start_gps_s", "hmac"}``. A station waits (bounded) for a proposal of the same round from every
station the fleet file lists, refuses a show digest or slot share that does not fit its own, and
then all take the latest proposal. A new round begins when a preflight outlasts the countdown; every
station must join it before the last agreed start (a station that does not is flying that one). Aborts
travel on the show's signed command topic, pauses and continues as signed fleet commands for one
instant on every station's drones (``gcs/mqtt.py``, :func:`relay_pauses`), and so does a planned landing
of the whole show (``gcs/fleet_landing.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import hmac
import json
import logging
import secrets
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

import aiomqtt
import numpy as np

from fleet.state import DroneId
from gcs.fleet_landing import FleetLanding
from gcs.landing import LandingShow
from gcs.mqtt import BrokerConfig, FleetCommand, MqttBridge, topic_root
from gcs.retry import Backoff
from planner.errors import InputError

if TYPE_CHECKING:
    from gcs.workflow import ShowWorkflow

log = logging.getLogger("droneshow.stations")

PROPOSAL_VERSION = "droneshow-station-v1"
CONNECT = Backoff(max_retries=5, base_timeout_s=0.5, factor=2.0, max_timeout_s=4.0)
"""Waits between broker connection attempts of one agreement round."""


class StationConfigError(InputError):
    """A bad ``--station`` / ``--drones`` / ``stations:`` setting; the message names it."""


class StationAgreementError(RuntimeError):
    """The stations did not agree on a start time (missing station, other show, overlapping shares)."""


# -- a station's share of the show ----------------------------------------------------------------


@dataclass(frozen=True)
class SlotRange:
    """Show slots ``first .. first + count - 1`` (0-based, as the fleet file and the show files number
    them); written 1-based on the command line: ``1-250`` is slots 0..249."""

    first: int
    count: int

    @classmethod
    def parse(cls, text: str, n_slots: int, source: str = "--drones") -> SlotRange:
        """``A-B`` or ``A`` (1-based, inclusive) within a show of ``n_slots`` slots."""
        low, dash, high = text.partition("-")
        if not low.strip().isdigit() or (dash and not high.strip().isdigit()):
            raise StationConfigError(f"{source}: expected a slot range like 1-250 (1-based), got {text!r}")
        a, b = int(low), int(high or low)
        if not 1 <= a <= b <= n_slots:
            raise StationConfigError(f"{source}: {text!r} is outside the show's slots 1-{n_slots}")
        return cls(a - 1, b - a + 1)

    @property
    def slots(self) -> range:
        return range(self.first, self.first + self.count)

    def overlaps(self, other: SlotRange) -> bool:
        return self.first < other.first + other.count and other.first < self.first + self.count

    def __str__(self) -> str:
        return f"{self.first + 1}-{self.first + self.count}"


def share_of(plan, share: SlotRange):
    """``plan`` (a ``planner.show.ShowPlan``) cut down to the slots of ``share``; slot k of the result
    is show slot ``share.first + k``."""
    cut = slice(share.first, share.first + share.count)
    return dataclasses.replace(plan, positions=plan.positions[:, cut], colors=plan.colors[:, cut], takeoff=plan.takeoff[cut])


def check_station(station: str | None, stations: StationsConfig | None, fleet_file: object) -> None:
    """``--station``: one of ``fleet_file``'s ``stations.names`` (checked before the show is planned)."""
    if station is None:
        return
    if stations is None:
        raise StationConfigError(f"--station: {fleet_file} has no stations: section naming the show's stations")
    if station not in stations.names:
        raise StationConfigError(f"--station: {station!r} is not in {fleet_file}'s stations.names {list(stations.names)}")


def share_for(station: str | None, drones: str | None, n_slots: int) -> SlotRange | None:
    """``--drones A-B`` of a show of ``n_slots`` slots (None: the whole show), which ``--station`` needs."""
    share = SlotRange.parse(drones, n_slots) if drones is not None else None
    if station is not None and share is None:
        raise StationConfigError("--station: needs --drones A-B, this station's share of the show's slots")
    return share


def configured_in_share(drones: dict[DroneId, int] | None, share: SlotRange | None) -> dict[DroneId, int] | None:
    """The fleet file's drone → show slot table (``drones``) in the workflow's slots of ``share``; every
    listed drone must fly a slot of the share."""
    if drones is None or share is None:
        return drones
    outside = {drone: slot for drone, slot in drones.items() if slot not in share.slots}
    if outside:
        drone, slot = next(iter(outside.items()))
        raise StationConfigError(f"--drones {share}: the fleet file gives {drone} slot {slot}, outside this share "
                                 f"(show slots {share.first}..{share.first + share.count - 1}, 0-based)")
    return {drone: slot - share.first for drone, slot in drones.items()}


def show_digest(plan) -> str:
    """A short hex digest of what every station must fly alike: show id, name, timing, origin, policy,
    and every slot's trajectory (to the millimetre) and colours."""
    h = hashlib.sha256()
    meta = {"name": plan.name, "show_id": int(plan.show_id), "dt": float(plan.dt), "origin": [float(v) for v in plan.origin],
            "heading_deg": float(plan.heading_deg), "policy": plan.policy}
    h.update(json.dumps(meta, sort_keys=True).encode())
    for array in (np.round(plan.positions * 1000).astype(np.int64), np.asarray(plan.colors, dtype=np.uint8),
                  np.round(plan.takeoff * 1000).astype(np.int64)):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:16]


# -- the fleet file's stations: section ------------------------------------------------------------


@dataclass(frozen=True)
class StationsConfig:
    """Every station of the show (names), and how long one agreement round may wait for all of them."""

    names: tuple[str, ...]
    agree_timeout_s: float = 60.0


def stations_config_from_dict(raw: object, source: str = "stations") -> StationsConfig:
    """Validate the fleet file's ``stations:`` mapping (``names``, ``agree_timeout_s``)."""
    if not isinstance(raw, dict):
        raise StationConfigError(f"{source}: expected a mapping with names (and agree_timeout_s)")
    unknown = sorted(set(raw) - {"names", "agree_timeout_s"})
    if unknown:
        raise StationConfigError(f"{source}.{unknown[0]}: unknown key")
    names = raw.get("names")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and _valid_name(n) for n in names):
        raise StationConfigError(f"{source}.names: expected a list of station names (letters, digits, - and _), got {names!r}")
    if len(set(names)) != len(names):
        raise StationConfigError(f"{source}.names: a station is listed twice: {names!r}")
    timeout = raw.get("agree_timeout_s", StationsConfig.agree_timeout_s)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout <= 600:
        raise StationConfigError(f"{source}.agree_timeout_s: must be seconds in (0, 600], got {timeout!r}")
    return StationsConfig(tuple(names), float(timeout))


def _valid_name(name: str) -> bool:
    return bool(name) and all(c.isalnum() or c in "-_" for c in name)


# -- signed proposals --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Proposal:
    """One station's start proposal for one agreement round."""

    station: str
    round: int
    digest: str
    slots: SlotRange
    start_gps_s: float

    def _canonical(self, show: str) -> bytes:
        return (f"{PROPOSAL_VERSION}\n{show}\n{self.station}\n{self.round}\n{self.digest}\n{self.slots}\n"
                f"{round(self.start_gps_s * 1000)}").encode()

    def encode(self, key: bytes, show: str) -> bytes:
        mac = hmac.new(key, self._canonical(show), hashlib.sha256).hexdigest()
        return json.dumps({"station": self.station, "round": self.round, "digest": self.digest, "slots": str(self.slots),
                           "start_gps_s": round(self.start_gps_s, 3), "hmac": mac}).encode()

    @classmethod
    def decode(cls, payload: bytes, key: bytes, show: str, n_slots: int) -> Proposal:
        """The proposal in ``payload``; ValueError when it is malformed or not signed with ``key``."""
        try:
            data = json.loads(payload)
            proposal = cls(str(data["station"]), int(data["round"]), str(data["digest"]),
                           SlotRange.parse(str(data["slots"]), n_slots, "slots"), float(data["start_gps_s"]))
            mac = str(data["hmac"])
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"malformed proposal ({exc})") from None
        expected = hmac.new(key, proposal._canonical(show), hashlib.sha256).hexdigest()
        if not hmac.compare_digest(expected, mac.lower()):
            raise ValueError("bad signature")
        return proposal


class BrokerStartAgreement:
    """The workflow's ``agree_start`` hook for one station of several (``gcs.workflow.StartAgreement``).

    ``await agreement(proposed_gps_s)`` publishes this station's proposal for the next round and
    returns the latest proposal of that round once every station in ``stations`` has one; raises
    :class:`StationAgreementError` when a station stays silent past ``stations.agree_timeout_s``,
    flies another show (digest) or claims slots of this station's share. A proposal whose start lies
    more than ``agree_timeout_s`` before this station's own is a leftover of an earlier run (its
    station no longer waits); each station clears its proposal when its show ends (:meth:`withdraw`).
    """

    def __init__(
        self,
        broker: BrokerConfig,
        key: bytes,
        show: str,
        n_slots: int,
        station: str,
        stations: StationsConfig,
        share: SlotRange,
        digest: str,
        countdown_s: float,
        connect: Backoff = CONNECT,
        landing_show: LandingShow | None = None,
    ) -> None:
        self.broker, self.key, self.show, self.n_slots = broker, key, show, n_slots
        self.landing_show = landing_show
        """The whole show, for the landing every station plans of it (gcs.fleet_landing); None: no planned landing."""
        self.station, self.stations, self.share, self.digest = station, stations, share, digest
        self.countdown_s = countdown_s
        self.connect = connect
        self.root = topic_root(show)
        self.round = 0
        self.agreed_gps_s: float | None = None
        """The start time of the last round agreed on."""
        self.aborted = False
        self.counters: Counter[str] = Counter()

    def abort(self) -> None:
        """The show was aborted (here or at another station): from now on this station proposes nothing,
        so no other station can agree on a start with it."""
        self.aborted = True

    async def __call__(self, proposed_gps_s: float) -> float:
        if self.aborted:
            raise StationAgreementError("stations: the show was aborted before its start; not proposing one")
        self.round += 1
        mine = Proposal(self.station, self.round, self.digest, self.share, proposed_gps_s)
        waits_s = list(self.connect.timeouts_s())[: self.connect.max_retries]  # between connection attempts
        attempt = 0
        while True:  # bounded: at most max_retries + 1 attempts
            try:
                return await self._round(mine)
            except aiomqtt.MqttError as exc:
                self.counters["connection_failures"] += 1
                if attempt == len(waits_s):
                    raise StationAgreementError(f"stations: broker {self.broker.host}:{self.broker.port} unreachable "
                                                f"({attempt + 1} attempts): {exc}") from None
                log.warning("[start] stations: broker %s:%d: %s; retrying in %.1f s", self.broker.host, self.broker.port,
                            exc, waits_s[attempt])
                await asyncio.sleep(waits_s[attempt])  # the backoff between connection attempts
                attempt += 1

    def _wait_s(self, mine: Proposal) -> float:
        """How long this round waits for the others: ``agree_timeout_s``; in a later round no longer than
        until the last agreed start (``mine`` was proposed at "now" + ``countdown_s``), when a station that
        did not join is flying that start."""
        if self.agreed_gps_s is None:
            return self.stations.agree_timeout_s
        now_gps_s = mine.start_gps_s - self.countdown_s
        return min(self.stations.agree_timeout_s, max(self.agreed_gps_s - now_gps_s, 1.0))

    def _client(self, purpose: str) -> aiomqtt.Client:
        b = self.broker
        return aiomqtt.Client(b.host, b.port, username=b.username, password=b.password, keepalive=b.keepalive_s,
                              timeout=b.timeout_s, identifier=f"droneshow-{self.show}-{self.station}-{purpose}-{secrets.token_hex(4)}")

    async def _round(self, mine: Proposal) -> float:
        async with self._client("start") as client:
            await client.subscribe(f"{self.root}/stations/+/start", qos=1)
            await client.publish(f"{self.root}/stations/{self.station}/start", mine.encode(self.key, self.show),
                                 qos=1, retain=True)
            log.info("[start] stations: %s proposes GPS start %.3f s for slots %s (round %d, show %s)",
                     self.station, mine.start_gps_s, mine.slots, mine.round, self.digest)
            heard = {self.station: mine}
            wait_s = self._wait_s(mine)
            try:
                async with asyncio.timeout(wait_s):
                    async for message in client.messages:
                        proposal = self._accept(bytes(message.payload or b""), mine)
                        if proposal is not None:
                            heard[proposal.station] = proposal
                        if set(heard) >= set(self.stations.names):
                            break
            except TimeoutError:
                silent = sorted(set(self.stations.names) - set(heard))
                raise StationAgreementError(
                    f"stations: no round-{mine.round} start proposal from {', '.join(silent)} within {wait_s:.1f} s"
                ) from None
        agreed = self.agreed_gps_s = max(p.start_gps_s for p in heard.values())
        log.info("[start] stations: %d stations agree on GPS start %.3f s (round %d)", len(heard), agreed, mine.round)
        return agreed

    def _accept(self, payload: bytes, mine: Proposal) -> Proposal | None:
        """A current proposal of another station for ``mine``'s round; refusals raise, noise is counted."""
        if not payload:
            return None  # a cleared retained topic
        try:
            proposal = Proposal.decode(payload, self.key, self.show, self.n_slots)
        except ValueError as exc:
            self.counters["proposals_refused"] += 1
            log.warning("[start] stations: proposal refused: %s", exc)
            return None
        if proposal.station == self.station or proposal.station not in self.stations.names:
            if proposal.station != self.station:
                self.counters["proposals_unknown_station"] += 1
                log.warning("[start] stations: proposal from %r, who is not in stations.names", proposal.station)
            return None
        if proposal.round != mine.round or proposal.start_gps_s < mine.start_gps_s - self.stations.agree_timeout_s:
            self.counters["proposals_stale"] += 1
            return None
        if proposal.digest != self.digest:
            raise StationAgreementError(f"stations: station {proposal.station} flies another show "
                                        f"(digest {proposal.digest}, ours {self.digest}): refusing to start")
        if proposal.slots.overlaps(self.share):
            raise StationAgreementError(f"stations: station {proposal.station} claims slots {proposal.slots}, "
                                        f"which overlap ours ({self.share}): refusing to start")
        return proposal

    async def stations_in_show(self, wait_s: float = 1.0) -> set[str]:
        """The stations still in the show: those whose start proposal of the agreed round is on the broker (a
        station withdraws it when its show ends, :meth:`withdraw`; one that crashed leaves it). Every name when
        the broker cannot say within ``wait_s`` plus its timeout: then none is left out."""
        names = set(self.stations.names)
        heard: dict[str, bool] = {}
        try:
            async with asyncio.timeout(wait_s + self.broker.timeout_s), self._client("landing") as client:
                await client.subscribe(f"{self.root}/stations/+/start", qos=1)
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(wait_s):  # the retained proposals come at once; cleared ones never
                        async for message in client.messages:
                            station = str(message.topic).rsplit("/", 2)[-2]
                            heard[station] = self._in_round(bytes(message.payload or b""))
                            if set(heard) >= names:
                                break
        except (aiomqtt.MqttError, TimeoutError) as exc:
            log.warning("[show] stations: could not read which stations are in the show (%s): counting all", exc)
            return names
        return {name for name in names if heard.get(name, False)} | {self.station}

    def _in_round(self, payload: bytes) -> bool:
        """Whether ``payload`` is a signed proposal of the round this station agreed on."""
        try:
            return Proposal.decode(payload, self.key, self.show, self.n_slots).round == self.round
        except ValueError:
            return False

    async def withdraw(self) -> None:
        """Clear this station's retained proposal (at the end of its show), so that a later run does not
        read it; bounded by the broker timeout, and a failure is only logged."""
        try:
            async with asyncio.timeout(2 * self.broker.timeout_s), self._client("end") as client:
                await client.publish(f"{self.root}/stations/{self.station}/start", b"", qos=1, retain=True)
        except (aiomqtt.MqttError, TimeoutError) as exc:
            log.warning("[end] stations: could not clear %s's start proposal: %s", self.station, exc)


# -- one show clock for every station ----------------------------------------------------------------

PAUSE_COMMANDS = {False: "pause", True: "continue"}
"""The fleet command names of a pause and a continue (``FleetCommand.name``)."""


def relay_pauses(workflow: ShowWorkflow, bridge: MqttBridge, station: str) -> None:
    """Several stations, one show clock: ``workflow``'s pauses and continues (the operator's ``hold`` and
    ``continue``, and those on RTK loss) go out through ``bridge`` as fleet commands naming their GPS
    instant, and every station's, this one's included, come back to ``workflow`` in the broker's order,
    so that every share applies the same ramps at the same instants."""

    def send(resume: bool, at_gps_ms: int, by_operator: bool) -> None:
        by = "operator" if by_operator else "station"
        bridge.send_fleet_command(FleetCommand(PAUSE_COMMANDS[resume], at_gps_ms, station, {"by": by}))

    def receive(command: FleetCommand) -> None:
        if command.station != station:
            log.warning("[show] stations: %s at GPS %.3f s from station %s (%s)", command.name, command.at_gps_ms / 1000,
                        command.station, command.args.get("by", "?"))
        workflow.fleet_pause(command.name == PAUSE_COMMANDS[True], command.at_gps_ms, command.args.get("by") == "operator")

    for name in PAUSE_COMMANDS.values():
        bridge.on_fleet_command(name, receive)
    workflow.share_pause = send


def relay_landing(workflow: ShowWorkflow, bridge: MqttBridge, agreement: BrokerStartAgreement) -> None:
    """Several stations, one landing: ``workflow``'s planned landing is one of the whole show that every station
    plans alike and flies its share of (gcs.fleet_landing), when it plans landings and ``agreement`` knows the show."""
    if workflow.plans_landing and agreement.landing_show is not None:
        workflow.fleet_landing = FleetLanding(workflow, bridge, agreement.station, agreement.stations_in_show,
                                              agreement.landing_show, str(agreement.share))
