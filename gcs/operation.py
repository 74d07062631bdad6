"""One show operation around the workflow: RTK forwarding, operator input, upload progress, the
flight log, and (optionally) the live dashboard, the MQTT bridge and the other stations of the show.

Shared by ``droneshow fly`` (real drones) and ``droneshow rehearse`` (the simulated fleet).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from fleet import gpstime
from fleet.geo import geodetic_to_show
from fleet.mavlink.link import MavlinkLink
from gcs.console import operator_commands, upload_progress
from gcs.dashboard import Dashboard
from gcs.station_view import EventTap, OperatorActions, StationView
from gcs.flightlog import FlightLog, FlightRecorder
from gcs.mqtt import BrokerConfig, MqttBridge
from gcs.reattach import reattach
from gcs.rtk import RtkForwarder, open_source
from gcs.stations import BrokerStartAgreement, SlotRange, StationAgreementError, relay_landing, relay_pauses
from gcs.workflow import ShowAssets, ShowWorkflow, WorkflowOptions, WorkflowResult

log = logging.getLogger("droneshow.operation")
SIDE_TASKS_STOP_TIMEOUT_S = 15.0
"""How long the recorder, dashboard and MQTT bridge get to finish once the workflow has returned."""
STATION_ABORT_TIMEOUT_S = 10.0
"""How long a station that cannot fly its share waits for the broker to take its abort for the others."""


def show_frame_of(assets: ShowAssets):
    """The WGS84 → show-frame conversion of ``assets``' origin and heading, for vectors of lat/lon/alt."""

    def to_show_frame(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
        return geodetic_to_show(np.column_stack([lat_deg, lon_deg, alt_m]), assets.origin, assets.heading_deg)

    return to_show_frame


@contextlib.asynccontextmanager
async def forwarding_rtk(
    link: MavlinkLink, source: str | None, file_period_s: float = 1.0, types: set[int] | None = None, copies: int = 2
):
    """RTK corrections from ``source`` (None: none) forwarded fleet-wide while the block runs;
    a capture file is replayed once per ``file_period_s``; ``types`` limits the RTCM3 message types.
    Each GPS_RTCM_DATA goes out ``copies`` times: it is never acknowledged, and on a lossy Wi-Fi link
    a frame of three fragments is lost half the time at 20 % loss with one copy (see RtkForwarder)."""
    if not source:
        yield None
        return
    rtk = RtkForwarder(link, open_source(source, file_period_s=file_period_s), types=types, copies=copies)
    task = asyncio.create_task(rtk.run(), name="rtk")
    try:
        yield rtk
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):
            await task
        logging.getLogger("droneshow.workflow").info("[end] %s", rtk.stats.line(time.monotonic()))


def default_log_path(show_name: str, now_unix_s: float | None = None) -> Path:
    """``logs/<show>-YYYYmmdd-HHMMSS.jsonl`` under the working directory (local time)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now_unix_s))
    return Path("logs") / f"{show_name.replace('/', '_')}-{stamp}.jsonl"


@contextlib.contextmanager
def tapping_events(view: StationView) -> Iterator[None]:
    """``droneshow`` log records become ``view`` events while the block runs (the handler is removed after)."""
    handler = EventTap(view)
    logger = logging.getLogger("droneshow")
    logger.addHandler(handler)
    try:
        yield
    finally:
        logger.removeHandler(handler)


def station_label(agreement: BrokerStartAgreement | None, share: SlotRange | None) -> str:
    """``station A, slots 1-250`` (1-based, as on the command line), or "" for a station flying the whole show."""
    parts = ([f"station {agreement.station}"] if agreement is not None else []) + ([f"slots {share}"] if share else [])
    return ", ".join(parts)


def local_command(line: str, share: SlotRange | None) -> str | None:
    """An operator line with its show slot (``land SLOT``, 0-based as in the fleet file) turned into the
    workflow's slot of this station's ``share``; None (logged) for a slot another station flies."""
    words = line.split()
    if share is None or len(words) != 2 or words[0].lower() != "land" or not words[1].isdigit():
        return line
    slot = int(words[1])
    if slot not in share.slots:
        log.warning("[operator] land: show slot %d is not flown by this station (slots %d-%d)", slot, share.first,
                    share.first + share.count - 1)
        return None
    return f"land {slot - share.first}"


async def relay_operator(
    source: asyncio.Queue[str], workflow: asyncio.Queue[str], share: SlotRange | None,
    on_abort: list[Callable[[], None]],
) -> None:
    """Move operator lines from ``source`` to the workflow, show slots turned into those of ``share``;
    every ``on_abort`` callable runs for an abort (telling the other stations). Runs until cancelled."""
    while True:
        line = local_command(await source.get(), share)
        if line is None:
            continue
        workflow.put_nowait(line)
        if line.split()[:1] == ["abort"]:
            for callback in on_abort:
                callback()


async def run_show(
    link: MavlinkLink,
    assets: ShowAssets,
    options: WorkflowOptions,
    ui: bool,
    rtk_source: str | None,
    log_path: Path,
    stdin: bool = True,
    rtk_file_period_s: float = 1.0,
    rtk_types: set[int] | None = None,
    mqtt: BrokerConfig | None = None,
    mqtt_key: bytes | None = None,
    resume: bool = False,
    agreement: BrokerStartAgreement | None = None,
    share: SlotRange | None = None,
    workflow_type: type[ShowWorkflow] = ShowWorkflow,
) -> WorkflowResult:
    """Fly ``assets`` over ``link``: forward RTK while the workflow runs, take operator commands, record
    the flight log at ``log_path``; ``ui`` shows the dashboard (which then reads the operator's keys
    instead of stdin lines), ``mqtt`` (with the command HMAC ``mqtt_key``) bridges the view to a broker;
    ``resume`` reattaches to a fleet already flying this show (after a station restart) instead of starting it.
    Several stations: ``assets`` are this station's ``share`` of the show's slots (operators name show
    slots), ``agreement`` sets the start time with the others, and a local abort reaches them all.
    ``workflow_type`` is the workflow of the fleet's firmware (``gcs.skybrush.SkybrushWorkflow``)."""
    if mqtt is not None and mqtt_key is None:
        raise ValueError("an MQTT bridge needs the command key")
    if agreement is not None and mqtt is None:
        raise ValueError("stations agree through the MQTT broker: pass mqtt")
    async with forwarding_rtk(link, rtk_source, rtk_file_period_s, rtk_types):
        # the dashboard is the one live display when it is on, so the upload then reports in log lines
        with upload_progress(sum(len(f) for f in assets.files), ui=False) as progress:
            local_operator = operator_commands(stdin and not ui)
            workflow = workflow_type(
                link, assets, options, show_frame_of(assets), gpstime.unix_to_gps, asyncio.Queue(), progress,
                agree_start=agreement,
            )
            view = StationView(link.fleet, phase=lambda: workflow.phase, start_gps_s=lambda: workflow.result.start_gps_s,
                               deviation_m=workflow.deviation_m, name=assets.name, label=station_label(agreement, share))
            show_info = {"origin": list(assets.origin), "heading_deg": assets.heading_deg, "drones": len(assets.files),
                         "label": view.label}
            stop, view_closed = asyncio.Event(), asyncio.Event()
            with FlightLog(log_path, gps_now_s=view.fleet_gps_now_s, start_gps_s=view.start_gps_s) as flight_log, \
                    tapping_events(view):
                tasks = {"flight log": asyncio.create_task(FlightRecorder(view, flight_log, show_info, link=link).run(stop))}
                if ui:
                    tasks["dashboard"] = asyncio.create_task(
                        Dashboard(view, OperatorActions.to_queue(local_operator)).run(view_closed))
                bridge, remote_operator = None, asyncio.Queue()
                if mqtt is not None:
                    bridge = MqttBridge(view, OperatorActions.to_queue(remote_operator), mqtt, mqtt_key,
                                        station=agreement.station if agreement is not None else None)
                    tasks["mqtt"] = asyncio.create_task(bridge.run(stop))
                    if agreement is not None:
                        relay_pauses(workflow, bridge, agreement.station)
                        relay_landing(workflow, bridge, agreement)
                relays = _operator_relays(local_operator, remote_operator, workflow.operator, share, agreement, bridge)
                try:
                    return await (reattach(workflow) if resume else workflow.run())
                except StationAgreementError as exc:
                    if bridge is not None and not assets.policy.allow_exclude:
                        await _abort_every_station(bridge, exc)
                    raise
                finally:
                    for relay in relays:
                        relay.cancel()
                    if agreement is not None:
                        await agreement.withdraw()
                    stop.set()
                    view_closed.set()
                    await _finish(tasks)


def _operator_relays(
    local: asyncio.Queue[str], remote: asyncio.Queue[str], workflow: asyncio.Queue[str], share: SlotRange | None,
    agreement: BrokerStartAgreement | None, bridge: MqttBridge | None,
) -> list[asyncio.Task]:
    """The tasks that feed the workflow this station's operator lines (``local``) and the MQTT bridge's
    (``remote``). With several stations an abort from anywhere cancels this station's start proposal,
    and one from this station's own operator goes to the other stations."""
    on_remote_abort = [agreement.abort] if agreement is not None else []
    on_local_abort = on_remote_abort + ([lambda: bridge.send_command("abort")] if agreement is not None else [])
    return [asyncio.create_task(relay_operator(local, workflow, share, on_local_abort)),
            asyncio.create_task(relay_operator(remote, workflow, None, on_remote_abort))]


async def _abort_every_station(bridge: MqttBridge, why: Exception) -> None:
    """The show flies whole or not at all: this station's share cannot, so nobody's does."""
    log.error("[start] %s; the show does not allow excluding drones: aborting every station", why)
    bridge.send_command("abort")
    if not await bridge.flush(STATION_ABORT_TIMEOUT_S):
        log.error("[start] the abort did not reach the broker within %.0f s", STATION_ABORT_TIMEOUT_S)


async def _finish(tasks: dict[str, asyncio.Task]) -> None:
    """Wait (bounded) for the side tasks; one that failed or hung is logged, never raised: the show is over."""
    _, pending = await asyncio.wait(tasks.values(), timeout=SIDE_TASKS_STOP_TIMEOUT_S)
    for name, task in tasks.items():
        if task in pending:
            task.cancel()
            log.error("[end] %s did not stop within %.0f s; cancelled", name, SIDE_TASKS_STOP_TIMEOUT_S)
        elif not task.cancelled() and task.exception() is not None:
            log.error("[end] %s failed: %r", name, task.exception())
    if pending:
        await asyncio.wait(pending, timeout=1.0)
