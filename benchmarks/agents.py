"""Onboard agents on simulated stock PX4 and ArduPilot against the plain simulated fleet, and the agents' faults, in one run.

    python benchmarks/agents.py [--drones 20] [--fault-drones 10] [--no-faults] [--fault-autopilots px4,ardupilot]
                                [--realtime both|on|off] [--json out.json]

Flights (the demo show, ``--drones`` each, truth-measured by ``droneshow rehearse``'s report): the plain simulated
fleet (droneshow's own firmware, the baseline), the same on ``config/faults/lossy-wifi.yaml`` (20 % loss each way,
20-80 ms latency: the station's LOST alerts counted, all false), then PX4 and ArduPilot with one ``droneshow agent``
process per drone (``gcs.rehearse_agents``), at normal priority and under real-time scheduling (``droneshow agent
--realtime``; ``--realtime on`` or ``off`` flies only that one, and the faults run as it says). Printed: drones landed, start spread, max deviation from the plan,
smallest flown separation, the spacing of the setpoints as they reached the simulated autopilots' sockets (kernel stamps)
(every 40 ms planned; the median of the drones' p50, the highest p99 and max, the highest p99 of the distance
from 40 ms and the highest share of back-to-back setpoints, under 5 ms apart: MAVSDK's resend and a late tick;
then the same of the setpoint loop's stream alone, without the copies of its last setpoint that MAVSDK goes on
sending every 50 ms once the agent has stopped at a land or a return, until it sees the autopilot's new mode),
how late the agents' setpoint loops woke for their ticks (the median of their p50, the highest p99 and max: the
loop's own lateness, against which the wire spacing shows what MAVSDK, the link and the simulator's
reading add) and the agents' CPU (share of one core per agent from ready to stop, mean and max).

Faults (``--fault-drones`` each): an agent killed 8 s into its SHOW stage (the autopilot's own loss action must
take over: PX4 lands after COM_OF_LOSS_T + COM_FAIL_ACT_T, ArduPilot after FS_GCS_TIMEOUT; the station's LOST
alert latency is measured from the kill); an autopilot link cut for 3 s, 8 s into SHOW (the agent reports stage
HOLD and no fix, the station pauses the show under the demo's rtk_loss: hold and continues); one drone's RTK
corrections lost for 8 s mid-show (a station pause and continue: the flown paths are compared with the plan under
the station's paused clock, the drones report how late they applied each, and the delay from each instant to
each drone's first setpoint on the wire is measured).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from config import config_path  # noqa: E402
from gcs.assets import assets_from_plan, show_plan_from  # noqa: E402
from gcs.cli.rehearse import BUNDLED_CAPTURE, rehearse  # noqa: E402
from gcs.rehearse_agents import AgentFaults, AgentOptions, clock_changes, setpoint_delay_s, wire_spacing_ms  # noqa: E402

DEMO = config_path("shows", "demo.yaml")
LOSSY_WIFI = config_path("faults", "lossy-wifi.yaml")
FAULT_DRONE = 3
GROUND_M = 0.3


async def fly(n: int, agents: AgentOptions | None, workdir: Path, name: str, faults_yaml: str | None = None) -> dict:
    """One rehearsal of the demo show for ``n`` drones; the report's figures, the flight log's alerts and events, the truth."""
    plan = show_plan_from(DEMO, n)
    assets = assets_from_plan(plan)
    faults = None
    if faults_yaml is not None:
        faults = workdir / f"{name}-faults.yaml"
        faults.write_text(faults_yaml)
    log_path, truth_path = workdir / f"{name}.jsonl", workdir / f"{name}-truth.npz"
    started = time.monotonic()
    report = await rehearse(plan, assets, faults, f"file:{BUNDLED_CAPTURE}", ui=False, stdin=False, log_path=log_path,
                            keep_truth=truth_path, agents=agents)  # fmt: skip
    records = [json.loads(line) for line in log_path.read_text().splitlines()]
    return {"report": asdict(report), "wall_s": time.monotonic() - started, "records": records,
            "truth": dict(np.load(truth_path)), "takeoff": assets.takeoff}  # fmt: skip


def wire_figures(run: dict, loop_only: bool = False) -> dict | None:
    """The setpoint spacing on the wire (ms) over the drones: median p50, highest p99 and max, highest p99 of |spacing - 40|,
    the highest share (%) of back-to-back setpoints (``gcs.rehearse_agents.BACK_TO_BACK_MS``); ``loop_only``: without
    MAVSDK's copies of the last setpoint that end a stream, after the agent stopped sending (``wire_spacing_ms``)."""
    arrivals = run["truth"].get("setpoint_arrivals_gps_s")
    if arrivals is None:
        return None
    per_drone = wire_spacing_ms(arrivals, run["truth"]["setpoint_repeats"] if loop_only else None)
    return {"p50": float(np.nanmedian(per_drone[:, 0])), "p99": float(np.nanmax(per_drone[:, 1])),
            "max": float(np.nanmax(per_drone[:, 2])), "jitter_p99": float(np.nanmax(per_drone[:, 3])),
            "back_to_back_pct": float(np.nanmax(per_drone[:, 4]))}  # fmt: skip


def lost_alerts(run: dict) -> int:
    return sum(1 for r in run["records"] if r["kind"] == "alert" and "LOST" in r["text"])


def flight_row(label: str, run: dict) -> str:
    r = run["report"]
    extra = r.get("extra", {})
    wire, loop = wire_figures(run), wire_figures(run, loop_only=True)
    wire_text = " / ".join(f"{wire[q]:5.1f}" for q in ("p50", "p99", "max", "jitter_p99", "back_to_back_pct")) if wire else "-"
    loop_text = " / ".join(f"{loop[q]:5.1f}" for q in ("p99", "jitter_p99", "back_to_back_pct")) if loop else "-"
    late = extra.get("tick_lateness_ms")
    late_text = " / ".join(f"{late[q]:5.1f}" for q in ("p50", "p99", "max")) if late else "-"
    cpu = f"{100 * extra['agent_cpu_fraction_mean']:4.1f} / {100 * extra['agent_cpu_fraction_max']:4.1f} %" if "agent_cpu_fraction_max" in extra else "-"
    return (f"{label:<38} {r['landed']:>3}/{r['drones']:<3} {r['start_spread_ms']:>8.1f} {r['max_deviation_m']:>8.2f} "
            f"{r['min_separation_m']:>8.2f} {lost_alerts(run):>5}   {wire_text:<39} {loop_text:<21} {late_text:<21} {cpu}")  # fmt: skip



def first_after(records: list[dict], t_unix: float, predicate) -> float | None:
    """Seconds from ``t_unix`` to the first flight-log record after it that satisfies ``predicate``."""
    for record in records:
        if record["t_unix"] >= t_unix and predicate(record):
            return record["t_unix"] - t_unix
    return None


def fault_time(run: dict, what: str) -> float:
    return next(e["t_unix"] for e in run["report"]["extra"]["agent_events"] if e["what"] == what)


def alert_about(drone: int, kind: str):
    return lambda r: r["kind"] == "alert" and f"/{drone + 1} slot" in r["text"] and kind in r["text"]


def final_height_m(run: dict, drone: int) -> float:
    """The drone's height above its start (truth) at the end of the record (drone index = truth column)."""
    positions = run["truth"]["positions"]
    return float(positions[-1, drone, 2] - positions[0, drone, 2])


def late_pauses(run: dict) -> list:
    return [r["text"] for r in run["records"] if r["kind"] == "alert" and "applied" in r["text"] and "late" in r["text"]]


def fmt(value: float | None, unit: str = "s") -> str:
    return "never" if value is None else f"{value:.2f} {unit}"


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=20)
    parser.add_argument("--fault-drones", type=int, default=10)
    parser.add_argument("--no-faults", action="store_true")
    parser.add_argument("--fault-autopilots", default="px4,ardupilot", help="comma-separated autopilots the faults are run on")
    parser.add_argument("--realtime", choices=("both", "on", "off"), default="both",
                        help="fly the agents at normal priority, under real-time scheduling, or both (default %(default)s)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    console = logging.StreamHandler()
    console.setLevel(logging.WARNING)  # the flight logs keep the INFO lines (stages, pauses) the fault figures read
    logging.basicConfig(level=logging.INFO, handlers=[console], format="%(asctime)s %(name)s: %(message)s")
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="agents-bench-") as tmp:
        workdir = Path(tmp)
        flights = {
            "plain simulated fleet": await fly(args.drones, None, workdir, "plain"),
            "plain fleet, lossy-wifi": await fly(args.drones, None, workdir, "lossy", LOSSY_WIFI.read_text()),
        }
        for realtime in {"off": (False,), "on": (True,), "both": (False, True)}[args.realtime]:
            for autopilot, name in (("px4", "PX4"), ("ardupilot", "ArduPilot")):
                run = await fly(args.drones, AgentOptions(autopilot, realtime=realtime), workdir, f"{autopilot}-{realtime}")
                refused = run["report"]["extra"].get("realtime_refused", 0)
                flights[f"{name} + agents" + (f", real-time{' (refused)' if refused else ''}" if realtime else "")] = run
        faults_realtime = args.realtime != "off"
        print(f"\nDemo show, {args.drones} drones each (truth-measured; LOST alerts; setpoint spacing on the wire, ms; "
              "the agents' setpoint-loop tick lateness, ms; agent CPU mean / max of one core)")
        print(f"{'fleet':<38} {'landed':>7} {'spread ms':>9} {'max dev m':>9} {'min sep m':>9} {'LOST':>5}   "
              f"{'wire p50 / p99 / max / |-40| p99 / <5 %':<39} {'loop p99/|-40|/<5 %':<21} {'tick late p50/p99/max':<21} "
              "agent CPU")  # fmt: skip
        for label, run in flights.items():
            print(flight_row(label, run))
            out[label] = {k: v for k, v in run["report"].items() if k != "extra"} | {
                k: v for k, v in run["report"].get("extra", {}).items() if k != "agent_events"} | {
                "lost_alerts": lost_alerts(run), "wire_spacing_ms": wire_figures(run),
                "loop_wire_spacing_ms": wire_figures(run, loop_only=True)}
        if args.no_faults:
            return _write(args.json, out)
        print(f"\nFaults ({args.fault_drones} drones, drone {FAULT_DRONE} faulted, agents {'under real-time scheduling' if faults_realtime else 'at normal priority'})")
        for autopilot in args.fault_autopilots.split(","):
            kill = await fly(args.fault_drones, AgentOptions(autopilot, AgentFaults(kill_after_s={FAULT_DRONE: 8.0}), faults_realtime), workdir, f"{autopilot}-kill")
            killed_at = fault_time(kill, "agent killed")
            alert_s = first_after(kill["records"], killed_at, alert_about(FAULT_DRONE, "LOST"))
            height = final_height_m(kill, FAULT_DRONE)
            r = kill["report"]
            print(f"{autopilot:<10} agent killed: station's LOST alert {fmt(alert_s)} after the kill (target <= 2 s); the drone ends "
                  f"{height:.2f} m above its start ({'landed by its own loss action' if height < GROUND_M else 'holding in the air'}); "
                  f"others {r['landed']}/{r['drones'] - 1} landed, min sep {r['min_separation_m']:.2f} m")  # fmt: skip
            out[f"{autopilot} agent killed"] = {"alert_s": alert_s, "final_height_m": height, "landed": r["landed"],
                                                "min_separation_m": r["min_separation_m"]}  # fmt: skip

            cut = await fly(args.fault_drones, AgentOptions(autopilot, AgentFaults(cut_link={FAULT_DRONE: (8.0, 3.0)}), faults_realtime), workdir, f"{autopilot}-cut")
            cut_at = fault_time(cut, "link cut")
            reported_s = first_after(cut["records"], cut_at, lambda rec: rec["kind"] == "event" and "autopilot link lost" in rec.get("text", ""))
            error_s = first_after(cut["records"], cut_at, alert_about(FAULT_DRONE, "RTK not fixed"))
            paused_s = first_after(cut["records"], cut_at, lambda rec: rec["kind"] == "event" and "show pause at" in rec.get("text", ""))
            r = cut["report"]
            print(f"{autopilot:<10} autopilot link cut 3 s: agent reports it {fmt(reported_s)} after the cut, station alerts "
                  f"'RTK not fixed' {fmt(error_s)} and pauses the show {fmt(paused_s)} after; {r['landed']}/{r['drones']} landed, "
                  f"max dev {r['max_deviation_m']:.2f} m, min sep {r['min_separation_m']:.2f} m")  # fmt: skip
            out[f"{autopilot} link cut"] = {"reported_s": reported_s, "error_alert_s": error_s, "paused_s": paused_s,
                                            "landed": r["landed"], "max_deviation_m": r["max_deviation_m"],
                                            "min_separation_m": r["min_separation_m"]}  # fmt: skip

            outage = f"drones:\n  {FAULT_DRONE}:\n    rtk_outages:\n      - {{start_s: 45.0, duration_s: 8.0}}\n"
            pause = await fly(args.fault_drones, AgentOptions(autopilot, realtime=faults_realtime), workdir, f"{autopilot}-pause", outage)
            r = pause["report"]
            changes = clock_changes(pause["records"])
            followed_ms = [1000 * float(np.nanmax(setpoint_delay_s(pause["truth"]["setpoint_arrivals_gps_s"], at))) for _, at in changes]
            followed = ", ".join(f"{verb} {ms:.1f} ms" for (verb, _), ms in zip(changes, followed_ms)) or "none"
            print(f"{autopilot:<10} pause and continue (RTK outage, rtk_loss: hold): {len(changes)} clock changes, "
                  f"{len(late_pauses(pause))} applied late; first setpoint on the wire after the instant, slowest drone: {followed} "
                  f"(target <= 40 ms); flown vs the paused plan: max dev {r['max_deviation_m']:.2f} m, "
                  f"start spread {r['start_spread_ms']:.1f} ms, {r['landed']}/{r['drones']} landed")  # fmt: skip
            out[f"{autopilot} pause"] = {"changes": [verb for verb, _ in changes], "followed_ms": followed_ms,
                                         "late": len(late_pauses(pause)), "max_deviation_m": r["max_deviation_m"],
                                         "landed": r["landed"]}  # fmt: skip
    _write(args.json, out)


def _write(path: Path | None, figures: dict) -> None:
    if path is not None:
        path.write_text(json.dumps(figures, indent=2, default=float))


if __name__ == "__main__":
    asyncio.run(main())
