"""``droneshow rehearse SHOW --stations K``: one show flown by K stations, each on its own simulated network.

The composition root of a several-station rehearsal: plans the show once (a SHOWDIR every process
reads), starts a password-protected MQTT broker on loopback (``gcs.broker``), K ``droneshow sitl``
processes (one network each, flying show slots in K contiguous shares, ``sitl.shards.shard_slice``) and
K ``droneshow fly --station S --drones A-B`` processes, as K operators would in the field (stations
A, B, ...). Operator lines typed here, and Ctrl-C, go to station A, which relays what concerns the
whole show. One report covers the whole show: flown figures from the merged ground truth of every
simulator, the station figures from the stations' flight logs, the show clock from the fleet commands
on the broker (every station applies the same ones).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import os
import re
import secrets
import socket
import string
import sys
import tempfile
from pathlib import Path

import aiomqtt
import numpy as np
import yaml

from fleet.mavlink.signing import write_key
from fleet.show_clock import ShowClock
from gcs.broker import local_broker
from gcs.cli.rehearse import MAX_STATIONS, SITL_READY_TIMEOUT_S, stop_sitl, wait_ready
from gcs.cli.replay import log_report
from gcs.console import operator_commands
from gcs.fleet_landing import LAND, READY, first_round_flown
from gcs.flightlog import read_flight_log
from gcs.landing import LandingShow
from gcs.mqtt import CommandRefused, CommandVerifier, FleetCommand, topic_root
from gcs.policy import ShowPolicy
from gcs.report import ShowReport, show_report
from gcs.stations import PAUSE_COMMANDS, SlotRange
from planner.errors import InputError

log = logging.getLogger("droneshow.rehearse")

AGREE_TIMEOUT_S = 120.0
"""How long the stations wait for each other's start proposal: every one uploads and checks its share first."""
SHOW_MARGIN_S = 600.0
"""How long after the show's planned end (plus the countdown) a station process may still run before it is stopped."""
UPLOAD_LINE = re.compile(r"verified by CRC32 in (?P<s>[\d.]+) s")


def station_names(k: int) -> list[str]:
    """``A``, ``B``, ... for K stations (at most MAX_STATIONS)."""
    if not 2 <= k <= MAX_STATIONS:
        raise InputError(f"--stations: a several-station rehearsal has 2..{MAX_STATIONS} stations, got {k}")
    return list(string.ascii_uppercase[:k])


def shares(n_slots: int, k: int) -> list[SlotRange]:
    """The K contiguous shares of ``n_slots`` slots, as ``droneshow sitl --shard I/K`` splits a fleet."""
    from sitl.shards import shard_slice  # the composition root may know the simulator

    cut = [shard_slice(n_slots, i, k) for i in range(k)]
    if any(c.stop <= c.start for c in cut):
        raise InputError(f"--stations: {k} stations for {n_slots} drones leaves one without drones")
    return [SlotRange(c.start, c.stop - c.start) for c in cut]


@dataclasses.dataclass
class Station:
    """One station of the rehearsal: its name, share, network and processes."""

    name: str
    share: SlotRange
    port: int
    directory: Path
    log_path: Path
    sitl: asyncio.subprocess.Process | None = None
    fly: asyncio.subprocess.Process | None = None
    lines: list[str] = dataclasses.field(default_factory=list)

    @property
    def truth_path(self) -> Path:
        return self.directory / "truth.npz"


async def rehearse_stations(
    plan, k: int, faults: Path | None, rtk_source: str | None, stdin: bool, log_path: Path,
    exclude_failing: bool = False, keep_truth: Path | None = None, station_checkout: Path | None = None,
) -> ShowReport:
    """Fly ``plan`` (a ``planner.show.ShowPlan``) with K stations on K simulated networks and one broker;
    the whole show's report. Station k's flight log is ``log_path`` with ``-<name>`` before its suffix.
    The station processes run this code, or that of ``station_checkout`` (to compare two versions)."""
    from planner.show import save_show
    from sitl.recorder import merge_records

    names = station_names(k)
    cuts = shares(plan.positions.shape[1], k)
    with tempfile.TemporaryDirectory(prefix="droneshow-rehearse-") as tmp:
        root = Path(tmp)
        show_dir, key_file = root / "show", root / "fleet.key"
        save_show(show_dir, plan)
        key = secrets.token_bytes(32)
        write_key(key_file, key)
        users = {f"station-{n.lower()}": secrets.token_hex(8) for n in names} | {"rehearse": secrets.token_hex(8)}
        (root / "broker").mkdir()
        stations = [Station(n, share, _free_udp_port(), root / n, log_path.with_name(f"{log_path.stem}-{n}{log_path.suffix}"))
                    for n, share in zip(names, cuts)]
        if getattr(plan, "landings", None) is not None:
            plan.landings.save(show_dir)  # every station flies the stored landing of the show time it rests at
        pauses: list[tuple[bool, int]] = []
        landing: list[FleetCommand] = []
        with local_broker(root / "broker", users) as broker:
            recording = asyncio.create_task(_record_pauses(broker.port, users["rehearse"], key, plan.name, pauses, landing))
            try:
                for i, station in enumerate(stations):
                    station.directory.mkdir()
                    station.sitl = await _start_sitl(show_dir, station, i, k, key_file, faults)
                for station in stations:
                    await wait_ready(station.sitl)
                    _write_fleet_file(station, names, broker.port, users, key_file, rtk_source)
                for station in stations:
                    station.fly = await _start_fly(show_dir, station, exclude_failing, station_checkout)
                timeout_s = plan.positions.shape[0] * plan.dt + ShowPolicy.from_dict(plan.policy).countdown_s + SHOW_MARGIN_S
                await _run_stations(stations, stdin, timeout_s)
            finally:
                for station in stations:
                    if station.fly is not None and station.fly.returncode is None:
                        station.fly.kill()
                        await station.fly.wait()
                for station in stations:
                    if station.sitl is not None:
                        await stop_sitl(station.sitl)
                recording.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await recording
        truth = merge_records([dict(np.load(s.truth_path)) for s in stations])
        if keep_truth is not None:
            np.savez(keep_truth, **truth)
    return _report(plan, stations, truth, pauses, landing)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


async def _start_sitl(show_dir: Path, station: Station, i: int, k: int, key_file: Path,
                      faults: Path | None) -> asyncio.subprocess.Process:
    command = [sys.executable, "-m", "gcs.cli", "sitl", "--show", str(show_dir), "--shard", f"{i}/{k}",
               "--gcs", f"127.0.0.1:{station.port}", "--base-port", "0", "--record", str(station.truth_path),
               "--signing-key", str(key_file)]
    if faults is not None:
        command += ["--faults", str(faults)]
    return await asyncio.create_subprocess_exec(*command, stdout=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL,
                                                start_new_session=True)


def _write_fleet_file(station: Station, names: list[str], broker_port: int, users: dict[str, str], key_file: Path,
                      rtk_source: str | None) -> None:
    user = f"station-{station.name.lower()}"
    fleet = {
        "bind": f"127.0.0.1:{station.port}", "signing_key_file": str(key_file), "expected_drones": station.share.count,
        "discover_timeout_s": SITL_READY_TIMEOUT_S,
        "mqtt": {"host": "127.0.0.1", "port": broker_port, "username": user, "password": users[user]},
        "stations": {"names": names, "agree_timeout_s": AGREE_TIMEOUT_S},
    }
    if rtk_source:
        fleet["rtk_source"] = rtk_source
    (station.directory / "fleet.yaml").write_text(yaml.safe_dump(fleet))


async def _start_fly(show_dir: Path, station: Station, exclude_failing: bool,
                     checkout: Path | None) -> asyncio.subprocess.Process:
    command = [sys.executable, "-m", "gcs.cli", "fly", str(show_dir), "--fleet", str(station.directory / "fleet.yaml"),
               "--station", station.name, "--drones", str(station.share), "--no-ui", "--log", str(station.log_path.resolve())]
    if exclude_failing:
        command.append("--exclude-failing")
    env = None if checkout is None else {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    return await asyncio.create_subprocess_exec(*command, stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.STDOUT, start_new_session=True, env=env,
                                                cwd=checkout)


async def _run_stations(stations: list[Station], stdin: bool, timeout_s: float) -> None:
    """Relay this console's operator lines (and Ctrl-C, as ``abort``) to the first station, show every
    station's output, and wait (at most ``timeout_s``) until all have exited."""
    operator = operator_commands(stdin)
    first = stations[0].fly

    async def relay() -> None:
        while True:
            line = await operator.get()
            with contextlib.suppress(ConnectionError):
                first.stdin.write(f"{line}\n".encode())
                await first.stdin.drain()

    async def show(station: Station) -> None:
        while line := await station.fly.stdout.readline():
            text = line.decode(errors="replace").rstrip()
            station.lines.append(text)
            print(f"{station.name} | {text}", flush=True)
        await station.fly.wait()

    relaying = asyncio.create_task(relay())
    try:
        async with asyncio.timeout(timeout_s):
            await asyncio.gather(*(show(s) for s in stations))
    except TimeoutError:
        raise RuntimeError(f"the stations did not finish within {timeout_s:.0f} s") from None
    finally:
        relaying.cancel()


async def _record_pauses(port: int, password: str, key: bytes, show: str, pauses: list[tuple[bool, int]],
                         landing: list[FleetCommand]) -> None:
    """Append every verified fleet pause and continue on the broker to ``pauses`` as (continue, GPS ms),
    in the broker's order, which is every station's, and the landing's fleet commands (``land`` and
    ``landing-ready``) to ``landing``; runs until cancelled."""
    verifier = CommandVerifier(key, show)
    try:
        async with aiomqtt.Client("127.0.0.1", port, username="rehearse", password=password) as client:
            await client.subscribe(f"{topic_root(show)}/fleet", qos=1)
            async for message in client.messages:
                with contextlib.suppress(CommandRefused):
                    command = verifier.verify_fleet(bytes(message.payload or b""))
                    if command.name in PAUSE_COMMANDS.values():
                        pauses.append((command.name == PAUSE_COMMANDS[True], command.at_gps_ms))
                    elif command.name in (LAND, READY):
                        landing.append(command)
    except aiomqtt.MqttError as exc:
        log.warning("[end] rehearse: lost the broker, the report's show clock may miss pauses: %s", exc)


def _landings_flown(plan, landing: list[FleetCommand], start_gps_s: float | None) -> list:
    """The planned landing's first round as the stations flew it (gcs.fleet_landing.first_round_flown), if one was."""
    lands = [c for c in landing if c.name == LAND and isinstance(c.args.get("show_time_s"), (int, float))]
    if not lands or start_gps_s is None:
        return []
    readies = [c for c in landing if c.name == READY and c.args.get("round") == 0]
    return [first_round_flown(LandingShow.of_plan(plan, 0), lands[0], readies, start_gps_s)]


def _show_clock(pauses: list[tuple[bool, int]], start_gps_s: float) -> ShowClock:
    """The stations' show clock: ``pauses`` applied as the workflow applies them (``ShowWorkflow.apply_pause``)."""
    clock = ShowClock()
    for resume, at_gps_ms in pauses:
        clock.change_rate(float(np.float32(at_gps_ms / 1000 - start_gps_s)), float(resume))
    return clock


def _report(plan, stations: list[Station], truth: dict, pauses: list[tuple[bool, int]],
            landing: list[FleetCommand]) -> ShowReport:
    """The whole show's report: flown figures from ``truth`` (every simulator's), station figures from
    the flight logs and outputs, the show clock from ``pauses``; from a planned landing's instant on, its
    drones are compared with the landing (its first round, from the fleet commands ``landing``)."""
    from gcs.flown import truth_by_slot

    logs = [log_report(read_flight_log(s.log_path)) if s.log_path.exists() else None for s in stations]
    starts = [r.extra["start_gps_s"] for r in logs if r is not None and r.extra.get("start_gps_s") is not None]
    start_gps_s = round(starts[0], 3) if starts else None
    clock = _show_clock(pauses, start_gps_s) if start_gps_s is not None else None

    flown = truth_by_slot(truth, plan.takeoff, plan.heading_deg)
    flown_slots = [int(s) for s in np.flatnonzero(flown[:, :, 2].max(axis=0) > 0.5)]
    failures: dict[str, str] = {}
    for station, record in zip(stations, logs):
        who = f"station {station.name}"
        if station.fly is not None and station.fly.returncode != 0:
            failures[who] = f"exited with {station.fly.returncode}: {station.lines[-1] if station.lines else 'no output'}"
        for line in record.failures if record is not None else [": no flight log"]:
            subject, _, reason = line.partition(": ")  # "drone 127.0.0.1:14601/2: not landed ..."
            failures[f"{who} {subject}".strip()] = reason
    uploads = [float(m["s"]) for s in stations for line in s.lines if (m := UPLOAD_LINE.search(line))]
    samples = [(r.rtk_fixed_fraction, r.drones) for r in logs if r is not None and r.drones]
    report = show_report(
        name=plan.name, n_slots=plan.positions.shape[1], planned=plan.positions, dt=plan.dt, takeoff=plan.takeoff,
        heading_deg=plan.heading_deg, start_gps_s=start_gps_s, flown_slots=flown_slots,
        landed=sum(r.landed for r in logs if r is not None), upload_s=max(uploads, default=float("nan")),
        rtk_fixed_fraction=sum(f * n for f, n in samples) / max(sum(n for _, n in samples), 1),
        failures=failures, alerts=sum(r.alerts for r in logs if r is not None), truth=truth, show_clock=clock,
        landings=_landings_flown(plan, landing, start_gps_s),
    )
    report.extra["stations"] = {s.name: str(s.share) for s in stations}
    report.extra["pauses"] = [{"continue": r.to_rate == 1.0, "at_s": round(r.start_s, 3)} for r in (clock.ramps if clock else [])]
    return report
