"""The preflight clock check on a bad link: which drones it excludes for their clock, against the old check.

    python benchmarks/clock_check.py [--drones 100] [--runs 3] [--faults config/faults/bad-wifi.yaml]
                                     [--clock-fault 5:0.1]

Each run rehearses the demo show as ``droneshow rehearse --exclude-failing`` does (``droneshow sitl``
as a subprocess on loopback with the fault plan, the station's workflow in this process) up to its
go/no-go: discovery, upload, show parameters, start time, preflight; an ``abort`` waiting in the
operator queue then stops it before arming. On the same fleet record, at the same moment, it also
judges each drone's clock as the check did before: the largest of its last 5 SYSTEM_TIME offsets
(the last 5 s), against the fleet median. Per run it prints the drones each check excludes for
their clock and how far the healthy drones' clocks spread around the fleet median (max |offset|).
``--clock-fault K:S`` also gives simulated drone K a GNSS clock S seconds off (``clock_offset_s``)
in one more run, which both checks must catch.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from config import config_path  # noqa: E402
from fleet import gpstime  # noqa: E402
from fleet.mavlink.link import MavlinkLink  # noqa: E402
from fleet.state import DroneState  # noqa: E402
from gcs.assets import assets_from_plan, show_plan_from  # noqa: E402
from gcs.cli.rehearse import BUNDLED_CAPTURE, CAPTURE_PERIOD_S, stop_sitl, wait_ready  # noqa: E402
from gcs.operation import forwarding_rtk, show_frame_of  # noqa: E402
from gcs.workflow import ShowWorkflow, WorkflowOptions  # noqa: E402
from planner.show import save_show  # noqa: E402

OLD_SAMPLES = 5
"""The old check's estimate: the largest of a drone's last 5 SYSTEM_TIME offsets."""


def old_offset_s(state: DroneState) -> float | None:
    recent = [s for s in state.clock.samples if s.unix_s][-OLD_SAMPLES:]
    return max(s.unix_s - s.received_s for s in recent) if recent else None


def spread_ms(offsets: dict[object, float | None]) -> dict[object, float]:
    """Each drone's offset from the fleet median, ms."""
    known = {d: o for d, o in offsets.items() if o is not None}
    median = float(np.median(list(known.values())))
    return {d: 1000 * (o - median) for d, o in known.items()}


async def one_run(show_dir: Path, assets, faults: Path, drones: int, faulty: set[int]) -> dict:
    """Rehearse up to the go/no-go; the two checks' clock exclusions (by simulated drone index: system id − 1)
    and how far the clocks of the drones not in ``faulty`` spread around the fleet median."""
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        host, port = link.local_address
        sitl = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs.cli", "sitl", "--show", str(show_dir), "--gcs", f"{host}:{port}", "--base-port", "0",
            "--faults", str(faults), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL, stdin=asyncio.subprocess.DEVNULL,
            start_new_session=True, cwd=REPO,
        )
        try:
            await wait_ready(sitl)
            operator: asyncio.Queue[str] = asyncio.Queue()
            operator.put_nowait("abort")  # the run stops at the go/no-go, before arming
            options = WorkflowOptions(expected_drones=drones, exclude_failing=True)
            async with forwarding_rtk(link, f"file:{BUNDLED_CAPTURE}", CAPTURE_PERIOD_S):
                flow = ShowWorkflow(link, assets, options, show_frame_of(assets), gpstime.unix_to_gps, operator)
                result = await flow.run()
            tolerance_ms = 1000 * options.preflight.clock_tolerance_s
            mapped = list(result.mapping.slots) if result.mapping else []
            new = spread_ms({d: link.fleet[d].gnss_clock_offset_s for d in mapped})
            old = spread_ms({d: old_offset_s(link.fleet[d]) for d in mapped})
            rows = result.preflight.rows if result.preflight else []
            clock_failing = {row.drone for row in rows if any("clock" in reason for reason in row.reasons)}
            other_failing = {row.drone for row in rows if not row.ok} - clock_failing
            healthy = [d for d in mapped if d.sysid - 1 not in faulty]
            return {
                "new": {d.sysid - 1: round(new[d]) for d in clock_failing},
                "old": {d.sysid - 1: round(v) for d, v in old.items() if abs(v) > tolerance_ms},
                "new_spread_ms": max((abs(new[d]) for d in healthy if d in new), default=0.0),
                "old_spread_ms": max((abs(old[d]) for d in healthy if d in old), default=0.0),
                "samples": float(np.median([len(link.fleet[d].clock.samples) for d in mapped])) if mapped else 0.0,
                "other": sorted(d.sysid - 1 for d in other_failing),
            }
        finally:
            await stop_sitl(sitl)


def with_clock_fault(faults: Path, spec: str, tmp: Path) -> Path:
    """A copy of the fault plan ``faults`` in which drone K's GNSS clock is S seconds off (``K:S``)."""
    drone, offset = spec.split(":")
    plan = yaml.safe_load(faults.read_text()) or {}
    plan.setdefault("drones", {}).setdefault(int(drone), {})["clock_offset_s"] = float(offset)
    path = tmp / f"{faults.stem}-clock-{drone}.yaml"
    path.write_text(yaml.safe_dump(plan))
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--faults", type=Path, default=REPO / "config" / "faults" / "bad-wifi.yaml")
    parser.add_argument("--clock-fault", help="K:S, one more run with drone K's clock S seconds off (e.g. 5:0.1)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    plan = show_plan_from(config_path("shows", "demo.yaml"), args.drones)
    assets = assets_from_plan(plan)
    with tempfile.TemporaryDirectory(prefix="droneshow-clock-") as tmp:
        show_dir = Path(tmp) / "show"
        save_show(show_dir, plan)
        runs = [(f"run {k + 1}", args.faults, set()) for k in range(args.runs)]
        if args.clock_fault:
            drone, offset_s = args.clock_fault.split(":")
            runs.append((f"drone {drone} clock {float(offset_s):+g} s", with_clock_fault(args.faults, args.clock_fault, Path(tmp)),
                         {int(drone)}))
        print(f"{args.drones} drones, demo show, {args.faults.name}; excluded for the clock: drone (simulator index): ms off the fleet")
        print("| run | median SYSTEM_TIMEs kept | excluded, minimum-delay (now) | excluded, last 5 (before) "
              "| healthy spread now ms | healthy spread before ms | failing for other reasons |")
        print("|---|---|---|---|---|---|---|")
        for name, faults, faulty in runs:
            try:
                out = asyncio.run(one_run(show_dir, assets, faults, args.drones, faulty))
            except RuntimeError as exc:  # e.g. no drone took the show parameters on a starved machine
                print(f"| {name} | rehearsal failed: {exc} | | | | | |", flush=True)
                continue

            def listed(flagged: dict) -> str:
                return ", ".join(f"{k}: {v:+d}" for k, v in sorted(flagged.items())) or "none"

            print(f"| {name} | {out['samples']:.0f} | {listed(out['new'])} | {listed(out['old'])} | "
                  f"{out['new_spread_ms']:.1f} | {out['old_spread_ms']:.1f} | {', '.join(map(str, out['other'])) or '-'} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
