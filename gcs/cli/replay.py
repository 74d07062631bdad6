"""``droneshow replay LOG [--no-ui] [--speed X] [--report OUT.json]``: play a flight log back.

The log's records drive a :class:`~gcs.dashboard.StationView` in their own time (``--speed``
times faster), shown by the dashboard, or as plain lines with ``--no-ui``. The report is rebuilt
from what a log carries: drones, landed, alerts, RTK fixed fraction, the largest deviation the
monitor logged, and the smallest flown separation measured from the logged GNSS positions.
Figures that need the simulator's ground truth or the upload (start spread, upload time) are not
in a log and are left out.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from scipy.spatial import cKDTree

from fleet.geo import geodetic_to_show
from fleet.mavlink.codec import mavlink2
from fleet.stage import ShowStage
from fleet.state import DroneId, FleetState
from gcs.dashboard import Dashboard, stage_name
from gcs.station_view import StationView
from gcs.flightlog import LogContents, apply_drone_record, parse_drone_id, read_flight_log
from planner.errors import InputError

RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED
MAX_GAP_S = 2.0
"""A longer silence in the log is played back as this many (log) seconds."""
FRESH_S = 2.0
"""Only positions heard at most this long before a snapshot count for the flown separation."""
AIRBORNE = frozenset({ShowStage.TAKEOFF, ShowStage.SHOW, ShowStage.LANDING, ShowStage.HOLD, ShowStage.RTL})
"""The stages whose drones count for the flown separation (not those on the ground, fallen or not)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="flight log (JSONL; rotated parts LOG.1, LOG.2 … are read too)")
    parser.add_argument("--no-ui", action="store_true", help="plain lines instead of the dashboard, for CI")
    parser.add_argument("--speed", type=float, default=10.0, help="playback speed, times real time (default 10)")
    parser.add_argument("--report", type=Path, help="write the rebuilt report JSON here")


def run(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise InputError(f"--speed: must be > 0, got {args.speed}")
    contents = read_flight_log(args.log)
    if not contents.records:
        raise InputError(f"{args.log}: no readable records")
    if args.no_ui:
        for line in plain_lines(contents.records):
            print(line)
    else:
        asyncio.run(play(contents.records, args.speed))
    report = log_report(contents)
    print(report.summary())
    if args.report is not None:
        args.report.write_text(json.dumps(asdict(report), indent=2) + "\n")
        print(f"replay: report written to {args.report}")
    return 0


# -- playback ------------------------------------------------------------------------------------


class LogPlayer:
    """Applies records, in order, to a :class:`StationView` whose clocks are the log's."""

    def __init__(self, name: str = "show") -> None:
        self.fleet = FleetState()
        self.t_unix = 0.0
        self.t_gps = 0.0
        self.start_gps: float | None = None
        self.phase = "idle"
        self.deviations: dict[DroneId, float] = {}
        self.view = StationView(
            self.fleet, phase=lambda: self.phase, start_gps_s=lambda: self.start_gps,
            deviation_m=lambda: self.deviations, now_s=lambda: self.t_unix, gps_now_s=lambda: self.t_gps, name=name,
        )

    def apply(self, record: dict) -> None:
        self.t_unix, self.t_gps = float(record.get("t_unix", 0.0)), float(record["t_gps"])
        if record.get("t_show") is not None:
            self.start_gps = self.t_gps - float(record["t_show"])
        kind = record["kind"]
        if kind == "show":
            self.view.name = str(record.get("name", self.view.name))
            self.view.label = str(record.get("label", ""))
        elif kind == "phase":
            self.phase = str(record.get("phase"))
        elif kind == "telemetry":
            for item in record.get("drones", []):
                deviation = apply_drone_record(self.fleet, item, self.t_unix)
                if deviation is not None:
                    self.deviations[parse_drone_id(item["id"])] = float(deviation)
        elif kind in ("alert", "event"):
            self.view.emit(kind, str(record.get("text", "")), "log", self.t_unix)
        elif kind == "command":
            self.view.emit("command", str(record.get("command", "")), str(record.get("source", "log")), self.t_unix)


async def play(records: list[dict], speed: float, console: Console | None = None) -> None:
    """Show ``records`` on the dashboard, paced by their log times divided by ``speed``."""
    player = LogPlayer()
    dashboard = Dashboard(player.view)
    stop = asyncio.Event()
    live = asyncio.create_task(dashboard.run(stop, console=console))
    try:
        previous = float(records[0]["t_gps"])
        for record in records:
            gap_s = min(max(float(record["t_gps"]) - previous, 0.0), MAX_GAP_S)
            previous = float(record["t_gps"])
            if gap_s > 0:
                try:
                    await asyncio.wait_for(asyncio.shield(live), gap_s / speed)
                    return  # the operator closed the view
                except TimeoutError:
                    pass
            player.apply(record)
    finally:
        stop.set()
        await asyncio.wait_for(live, 5.0)


def plain_lines(records: list[dict]) -> list[str]:
    """One line per phase change, alert, event, command and ack, with its show time."""
    lines = []
    for r in records:
        when = "t=   n/a  " if r.get("t_show") is None else f"t={r['t_show']:8.1f} s"
        kind = r["kind"]
        if kind == "phase":
            lines.append(f"{when} phase {r.get('phase')}")
        elif kind in ("alert", "event"):
            lines.append(f"{when} {kind.upper()} {r.get('text')}")
        elif kind == "command":
            lines.append(f"{when} COMMAND {r.get('command')} ({r.get('source', '?')})")
        elif kind == "ack":
            lines.append(f"{when} ACK drone {r.get('drone')} command {r.get('command')} result {r.get('result')}")
        elif kind == "show":
            lines.append(f"{when} SHOW {r.get('name')}")
    return lines


# -- the report a log can carry ------------------------------------------------------------------


@dataclass
class LogReport:
    """The show figures that a flight log carries (names as in :class:`gcs.report.ShowReport`)."""

    show: str
    drones: int
    landed: int
    max_deviation_m: float | None
    min_separation_m: float | None
    rtk_fixed_fraction: float
    alerts: int
    failures: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        def metres(value: float | None) -> str:
            return "n/a" if value is None else f"{value:.2f} m"

        lines = [
            f"show {self.show} (from its flight log): {self.landed}/{self.drones} landed",
            f"  max deviation {metres(self.max_deviation_m)}, min separation {metres(self.min_separation_m)}",
            f"  RTK fixed {100 * self.rtk_fixed_fraction:.1f} % of samples, {self.alerts} alerts, "
            f"{self.extra.get('commands', 0)} operator commands",
        ]
        lines += [f"  failure: {line}" for line in self.failures]
        return "\n".join(lines)


def log_report(contents: LogContents) -> LogReport:
    """Rebuild the report from a log's records. Flown figures use the telemetry from show time 0 on."""
    records = contents.records
    show = next((r for r in records if r["kind"] == "show"), {})
    snapshots = [r for r in records if r["kind"] == "telemetry"]
    flown = [r for r in snapshots if r.get("t_show") is not None and r["t_show"] >= 0] or snapshots
    last: dict[str, dict] = {}
    rtk_samples = rtk_fixed = 0
    deviations: list[float] = []
    for record in snapshots:
        for item in record.get("drones", []):
            last[item["id"]] = item
    for record in flown:
        items = record.get("drones", [])
        rtk_samples += len(items)
        rtk_fixed += sum(1 for item in items if item.get("fix") == RTK_FIXED)
        deviations += [item["dev"] for item in items if item.get("dev") is not None]
    landed = [i for i, item in last.items() if item["stage"] == ShowStage.LANDED and not item["armed"]]
    failures = [
        f"drone {i}: not landed and disarmed (stage {stage_name(item['stage'])})"
        for i, item in last.items() if i not in set(landed)
    ]
    kinds = Counter(r["kind"] for r in records)
    acks = Counter(str(r.get("result")) for r in records if r["kind"] == "ack")
    start = next((r["t_gps"] - r["t_show"] for r in records if r.get("t_show") is not None), None)
    return LogReport(
        show=str(show.get("name", "show")),
        drones=len(last),
        landed=len(landed),
        max_deviation_m=max(deviations) if deviations else None,
        min_separation_m=_min_separation_m(flown, show.get("origin"), float(show.get("heading_deg", 0.0))),
        rtk_fixed_fraction=rtk_fixed / rtk_samples if rtk_samples else 0.0,
        alerts=kinds["alert"],
        failures=failures,
        extra={
            "source": "flight log",
            "station": show.get("label", ""),
            "start_gps_s": start,
            "commands": kinds["command"],
            "acks_by_result": dict(acks),
            "telemetry_snapshots": len(snapshots),
            "torn_lines": contents.torn_lines,
            "malformed_lines": contents.malformed_lines,
            "files": [str(f) for f in contents.files],
        },
    )


def _min_separation_m(snapshots: list[dict], origin: list[float] | None, heading_deg: float) -> float | None:
    """The smallest distance between two airborne drones' fresh logged GNSS positions in any one snapshot, or None."""
    best = float("inf")
    for record in snapshots:
        lla = np.array(
            [[item["lat"], item["lon"], item["alt"]] for item in record.get("drones", [])
             if item.get("lat") is not None and (item.get("age") or 0.0) <= FRESH_S and item["stage"] in AIRBORNE],
            dtype=np.float64,
        )
        if len(lla) < 2:
            continue
        points = geodetic_to_show(lla, origin if origin is not None else lla[0], heading_deg)
        best = min(best, float(cKDTree(points).query(points, k=2)[0][:, 1].min()))
    return best if np.isfinite(best) else None
