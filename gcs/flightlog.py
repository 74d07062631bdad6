"""Flight logs: JSON Lines, one record per line, each written whole and rotated by size.

Every record carries ``kind``, ``t_unix`` (host UNIX seconds), ``t_gps`` (GPS seconds, fleet
GNSS time when the station knows it) and ``t_show`` (seconds since the GPS start time, or null
before one is set). Kinds and their fields:

- ``show``: ``name``, ``origin`` ([lat_deg, lon_deg, alt_m]), ``heading_deg``, ``drones`` (count),
  ``label`` (which station and share of the slots, when several stations fly: ``station A, slots 1-250``)
- ``phase``: ``phase``
- ``telemetry``: ``drones``, a list of :func:`drone_record` dictionaries
- ``command``: ``command`` (abort, land, return, hold, land SLOT), ``source`` (dashboard, mqtt, ...)
- ``ack``: ``drone``, ``command`` (MAV_CMD id), ``result`` (MAV_RESULT)
- ``alert``, ``event``: ``text``, ``source``

A line reaches the kernel in one ``write`` of the whole line, so a crashed station leaves every
written line intact; at most a power loss tears the last one, which the reader skips and counts.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fleet.gpstime import gps_now
from fleet.state import DroneId, DroneState, FleetState
from planner.errors import InputError

if TYPE_CHECKING:
    from fleet.mavlink.link import MavlinkLink
    from gcs.station_view import Event, StationView

KINDS = frozenset({"show", "phase", "telemetry", "command", "ack", "alert", "event"})
_FSYNC_KINDS = frozenset({"show", "phase", "command", "ack", "alert"})
"""Rare records that matter after an incident are forced to disk; telemetry is only written."""


class FlightLogError(InputError):
    """A flight log that cannot be read at all (missing, unreadable)."""


class FlightLog:
    """Appends records to ``path``; beyond ``max_bytes`` the file becomes ``path.1`` (``path.1`` → ``path.2`` …),
    keeping ``keep`` rotated files. ``gps_now_s`` and ``start_gps_s`` give the record times.

    ``with FlightLog(path) as log: log.write("alert", text=...)``.
    """

    def __init__(
        self,
        path: str | Path,
        max_bytes: int = 64_000_000,
        keep: int = 5,
        gps_now_s: Callable[[], float] = gps_now,
        start_gps_s: Callable[[], float | None] = lambda: None,
    ) -> None:
        if max_bytes <= 0 or keep < 0:
            raise ValueError("max_bytes must be > 0 and keep >= 0")
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.keep = keep
        self.gps_now_s = gps_now_s
        self.start_gps_s = start_gps_s
        self.lines_written = 0
        self._fd: int | None = None
        self._size = 0

    def __enter__(self) -> FlightLog:
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self._size = os.fstat(self._fd).st_size

    def close(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None

    def write(self, kind: str, **fields: Any) -> dict:
        """Append one record of ``kind`` with ``fields`` (JSON-able; NaN/inf become null); returns it."""
        if kind not in KINDS:
            raise ValueError(f"unknown flight log record kind {kind!r}")
        if self._fd is None:
            raise RuntimeError("flight log not open")
        t_gps = self.gps_now_s()
        start = self.start_gps_s()
        record = {
            "kind": kind,
            "t_unix": round(time.time(), 3),
            "t_gps": round(t_gps, 3),
            "t_show": None if start is None else round(t_gps - start, 3),
            **fields,
        }
        line = (json.dumps(_finite(record), separators=(",", ":")) + "\n").encode()
        if self._size > 0 and self._size + len(line) > self.max_bytes:
            self._rotate()
        _write_all(self._fd, line)
        self._size += len(line)
        self.lines_written += 1
        if kind in _FSYNC_KINDS:
            os.fsync(self._fd)
        return record

    def _rotate(self) -> None:
        self.close()
        if self.keep == 0:
            self.path.unlink()
        else:
            rotated = [self.path.with_name(f"{self.path.name}.{k}") for k in range(1, self.keep + 1)]
            rotated[-1].unlink(missing_ok=True)
            for older, newer in zip(reversed(rotated[1:]), reversed(rotated[:-1])):
                if newer.exists():
                    newer.rename(older)
            self.path.rename(rotated[0])
        self.open()


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


# -- telemetry records -------------------------------------------------------------------------


def drone_record(state: DroneState, now_s: float, deviation_m: float | None = None) -> dict:
    """One drone's telemetry as a compact dictionary (``now_s``: station monotonic time, for the link age);
    ``status`` is ``LOST`` for a drone silent longer than ``fleet.state.LINK_LOST_S``, else its stage's name."""
    return {
        "id": str(state.drone_id),
        "status": state.status(now_s),
        "stage": state.stage,
        "armed": state.armed,
        "lat": round(state.lat_deg, 7) if math.isfinite(state.lat_deg) else None,
        "lon": round(state.lon_deg, 7) if math.isfinite(state.lon_deg) else None,
        "alt": round(state.alt_m, 2) if math.isfinite(state.alt_m) else None,
        "fix": state.fix_type,
        "sats": state.satellites,
        "bat": state.battery_pct,
        "age": round(now_s - state.last_seen_s, 2),
        "dev": None if deviation_m is None or not math.isfinite(deviation_m) else round(deviation_m, 2),
    }


def parse_drone_id(text: str) -> DroneId:
    """The inverse of ``str(DroneId)``: ``"host:port/sysid"``."""
    endpoint, _, sysid = text.rpartition("/")
    host, _, port = endpoint.rpartition(":")
    return DroneId(host, int(port), int(sysid))


def apply_drone_record(fleet: FleetState, item: dict, now_s: float) -> float | None:
    """Update ``fleet`` from one :func:`drone_record` as if heard ``item['age']`` s before ``now_s``;
    returns the drone's deviation (m) or None."""
    state = fleet.record(parse_drone_id(item["id"]))
    state.stage = int(item["stage"])
    state.armed = bool(item["armed"])
    state.lat_deg = _or_nan(item.get("lat"))
    state.lon_deg = _or_nan(item.get("lon"))
    state.alt_m = _or_nan(item.get("alt"))
    state.fix_type = int(item.get("fix", 0))
    state.satellites = int(item.get("sats", 0))
    state.battery_pct = _or_nan(item.get("bat"))
    state.last_seen_s = now_s - float(item.get("age") or 0.0)
    return item.get("dev")


def _or_nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


# -- recording a live station -----------------------------------------------------------------


class FlightRecorder:
    """Writes a live :class:`~gcs.dashboard.StationView` into a :class:`FlightLog`: a ``show`` header,
    a telemetry snapshot every ``period_s``, phase changes, every view event, and the COMMAND_ACKs
    heard on ``link`` (when given).

    ``await FlightRecorder(view, log, show_info).run(stop)`` until ``stop`` is set.
    """

    def __init__(
        self,
        view: StationView,
        log: FlightLog,
        show_info: dict | None = None,
        period_s: float = 1.0,
        link: MavlinkLink | None = None,
    ) -> None:
        self.view = view
        self.log = log
        self.show_info = show_info or {}
        self.period_s = period_s
        self.link = link
        self._phase: str | None = None

    def on_event(self, event: Event) -> None:
        self._check_phase()  # a phase usually begins with a line of its own, between snapshots
        kind = event.kind if event.kind in ("alert", "command") else "event"
        fields = {"command": event.text} if kind == "command" else {"text": event.text}
        self.log.write(kind, source=event.source, **fields)

    def snapshot(self) -> None:
        """Write the phase (when it changed) and one telemetry record of every drone."""
        self._check_phase()
        now_s = self.view.now_s()
        deviations = self.view.deviation_m()
        drones = [drone_record(s, now_s, deviations.get(s.drone_id)) for s in list(self.view.fleet.values())]
        self.log.write("telemetry", drones=drones)

    def _check_phase(self) -> None:
        phase = self.view.phase()
        if phase != self._phase:
            self._phase = phase
            self.log.write("phase", phase=phase)

    async def run(self, stop: asyncio.Event) -> None:
        self.log.write("show", name=self.view.name, **self.show_info)
        self.view.listeners.append(self.on_event)
        acks = asyncio.create_task(self._acks()) if self.link is not None else None
        try:
            while not stop.is_set():
                self.snapshot()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), self.period_s)
            self.snapshot()
        finally:
            self.view.listeners.remove(self.on_event)
            if acks is not None:
                acks.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await acks

    async def _acks(self) -> None:
        with self.link.subscribe({"COMMAND_ACK"}) as acks:
            async for drone_id, message in acks:
                self.log.write("ack", drone=str(drone_id), command=message.command, result=message.result)


# -- reading -----------------------------------------------------------------------------------


@dataclass
class LogContents:
    """The records of a log (oldest first), and the lines that were skipped."""

    records: list[dict] = field(default_factory=list)
    torn_lines: int = 0
    """Last lines of a file without their newline (a write cut short)."""
    malformed_lines: int = 0
    """Complete lines that are not a JSON object with a known ``kind``."""
    files: list[Path] = field(default_factory=list)


def log_files(path: str | Path) -> list[Path]:
    """``path`` and its rotated files, oldest first."""
    path = Path(path)
    rotated = sorted(
        (p for p in path.parent.glob(path.name + ".*") if p.suffix[1:].isdigit()),
        key=lambda p: int(p.suffix[1:]),
        reverse=True,
    )
    return rotated + ([path] if path.exists() else [])


def read_flight_log(path: str | Path) -> LogContents:
    """Every record of the log at ``path`` and its rotated files; raises FlightLogError if there is none."""
    files = log_files(path)
    if not files:
        raise FlightLogError(f"{path}: no such flight log")
    contents = LogContents(files=files)
    for file in files:
        try:
            data = file.read_bytes()
        except OSError as exc:
            raise FlightLogError(f"{file}: cannot read: {exc.strerror}") from None
        for line, complete in _lines(data):
            if not complete:
                contents.torn_lines += 1
                continue
            record = _parse(line)
            if record is None:
                contents.malformed_lines += 1
            else:
                contents.records.append(record)
    return contents


def _lines(data: bytes) -> Iterator[tuple[bytes, bool]]:
    lines = data.split(b"\n")
    for line in lines[:-1]:
        if line.strip():
            yield line, True
    if lines[-1]:
        yield lines[-1], False


def _parse(line: bytes) -> dict | None:
    try:
        record = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(record, dict) or record.get("kind") not in KINDS or not isinstance(record.get("t_gps"), (int, float)):
        return None
    return record
